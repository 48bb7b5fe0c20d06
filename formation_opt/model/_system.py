"""The system model: a YAML file (the mission file of the README) loaded into frozen, validated dataclasses.

Everything is checked before any solve: a malformed or non-physical value raises
:class:`~formation_opt._errors.InputError` naming the file, the key path and what was expected.
Arrays stored on the dataclasses are read-only.
"""

from __future__ import annotations

import difflib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..core import InputError
from ._inertia import parse_inertia
from ._rotation import matrix_to_rpy, quat_to_matrix, rpy_to_matrix

TOP_KEYS = ("gravity", "name", "description", "drones", "payload", "constraints", "controller",
            "mission", "trajectory", "calibration", "export", "liftoff")
DRONE_KEYS = ("name", "mass", "cable_length", "max_thrust", "power_coeff", "kp", "kd", "delay")
PAYLOAD_KEYS = ("mass", "attachments", "inertia", "frame", "name", "description", "estimate")
CONSTRAINT_KEYS = ("safe_distance", "equal_altitude", "min_altitude", "max_altitude",
                   "min_tension", "thrust_margin", "cable_clearance", "rotor_radius")
DEFAULT_CABLE_CLEARANCE_M = 0.05
CONTROLLER_KEYS = ("model", "kp", "kd", "kp_coupling", "kd_coupling", "delay", "graph",
                   "feedforward")
FEEDFORWARD = ("none", "velocity", "velocity_acceleration")
DEFAULT_GAIN = 1.0   # kp, kd not given (N/m, N s/m, every axis): soft; Controller.gains_defaulted
WAYPOINT_KEYS = ("t", "position", "rpy_deg", "quaternion", "name")
# Per-drone keys each command needs (the others are optional for it; see Drone):
SOLVE_DRONE_KEYS = ("mass", "cable_length", "max_thrust")     # formations, trajectories
CALIBRATE_DRONE_KEYS = ("cable_length",)                        # eqs. 8.2, 8.6: no thrust, no mass
CERTIFY_DRONE_KEYS = ("mass",)                                  # eqs. 7.22-7.25: masses, gains
_REQUIRABLE = ("mass", "cable_length", "max_thrust")

# Drone names become file names (crazyswarm/<name>.csv) and Crazyswarm/ROS names (``cf1``):
# letters, digits, '_' and '-', starting with a letter or digit, unique ignoring case (so two
# names never become one file on a case-insensitive file system). See docs/reliability.md.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]*")
MAX_NAME_LENGTH = 32
MAX_DRONES = 256
MAX_WAYPOINTS = 10_000

# Physical range of every quantity in a system file: (lowest, highest, unit). Values outside
# are refused at load time (exit 2), naming the key and the range (docs/reliability.md).
RANGES: dict[str, tuple[float, float, str]] = {
    "gravity": (0.1, 100.0, "m/s^2"),
    "drone_mass": (1e-3, 1e4, "kg"),
    "cable_length": (1e-3, 1e3, "m"),
    "max_thrust": (1e-3, 1e6, "N"),
    "power_coeff": (1e-6, 1e3, "W/N^1.5"),
    "payload_mass": (1e-6, 1e5, "kg"),
    "attachment": (-1e3, 1e3, "m"),
    "safe_distance": (0.0, 1e3, "m"),
    "altitude": (-1e5, 1e5, "m"),
    "min_tension": (0.0, 1e6, "N"),
    "gain": (-1e6, 1e6, "N/m or N s/m"),
    "graph": (0.0, 1e3, ""),
    "delay": (0.0, 1e3, "s"),
    "position": (-1e7, 1e7, "m"),
    "time": (0.0, 1e7, "s"),
    "rpy_deg": (-720.0, 720.0, "deg"),
}


def number_text(x: float, digits: int = 4) -> str:
    """A number for a message: whole numbers below a million in full (``100000``, not ``1e+05``),
    others with ``digits`` significant digits."""
    x = float(x)
    if math.isfinite(x) and x == round(x) and abs(x) < 1e6:
        return str(int(x))
    return f"{x:.{digits}g}"


def _range_txt(bounds: tuple[float, float, str]) -> str:
    lo, hi, unit = bounds
    return f"[{number_text(lo)}, {number_text(hi)}]{(' ' + unit) if unit else ''}"


def check_drone_names(names, source: str = "<system>") -> list[str]:
    """Refuse drone names that are not safe, distinct file names (see :data:`NAME_PATTERN`).

    Raises
    ------
    InputError
        Naming ``drones[i].name`` and the rule.
    """
    seen: dict[str, int] = {}
    for i, name in enumerate(names):
        key = f"drones[{i}].name"
        if not isinstance(name, str):
            raise InputError(f"expected a text name like 'cf1', got {short_repr(name)} "
                             f"({type(name).__name__}; quote it in YAML)", source=source, key=key)
        if len(name) > MAX_NAME_LENGTH or not NAME_PATTERN.fullmatch(name):
            raise InputError(f"expected a name of 1 to {MAX_NAME_LENGTH} letters, digits, '_' or "
                             f"'-', starting with a letter or digit (it becomes the file name "
                             f"crazyswarm/<name>.csv), got {short_repr(name)}",
                             source=source, key=key)
        low = name.lower()
        if low in seen:
            raise InputError(f"drone names must be unique (ignoring case: they become file "
                             f"names), {name!r} repeats drones[{seen[low]}].name",
                             source=source, key=key)
        seen[low] = i
    return list(names)


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Drone:
    """One quadcopter. Units: kg, m, N, W/N^1.5.

    A key that the loading command does not need may be absent from the file (see
    ``require_drone`` of :func:`system_from_dict`): ``max_thrust_n`` is then ``inf`` (no
    limit given), ``mass_kg`` and ``cable_length_m`` are ``nan``.
    """

    name: str
    mass_kg: float
    cable_length_m: float
    max_thrust_n: float
    power_coeff: float = 1.0


@dataclass(frozen=True, eq=False)
class Payload:
    """The carried body.

    Attributes
    ----------
    mass_kg : float
    attachments_m : ndarray, shape (n, 3)
        ``r_i``, payload centre of mass to cable i's attachment point, in the payload frame.
    attachments_given : bool
        False when the file did not give them (they default to zeros: a point mass).
    inertia_kgm2 : ndarray, shape (3, 3), or None
        Inertia about the centre of mass in the payload frame (``payload.inertia``); None when
        the file gives none (a point mass needs none).
    """

    mass_kg: float
    attachments_m: np.ndarray
    attachments_given: bool = True
    inertia_kgm2: np.ndarray | None = None

    @property
    def is_point_mass(self) -> bool:
        """True when every cable is attached at the centre of mass (all ``r_i`` zero)."""
        return not np.any(self.attachments_m)


@dataclass(frozen=True, eq=False)
class Constraints:
    """Formation constraints.

    Attributes
    ----------
    safe_distance_m : ndarray, shape (n, n)
        Symmetric, zero diagonal: the minimum distance between drones i and j.
    equal_altitude : bool
        All drones at one altitude (the thesis' lab constraint).
    min_altitude_m, max_altitude_m : float or None
        Bounds on the drones' z.
    min_tension_n : float
        Lower bound on every cable tension (0: taut cables may carry zero tension).
    thrust_margin : float
        Fraction of each drone's ``max_thrust`` that formations and trajectories may use
        (``0 < thrust_margin <= 1``; 1: the whole of it).
    cable_clearance_m : float
        Least distance between two cables, and between a cable and another drone's rotor disc.
    rotor_radius_m : ndarray, shape (n,)
        Radius of each drone's rotor disc around its centre (default: a quarter of its largest
        safe distance; set it for your airframe).
    """

    safe_distance_m: np.ndarray
    equal_altitude: bool = False
    min_altitude_m: float | None = None
    max_altitude_m: float | None = None
    min_tension_n: float = 0.0
    thrust_margin: float = 1.0
    cable_clearance_m: float = DEFAULT_CABLE_CLEARANCE_M
    rotor_radius_m: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class Controller:
    """Gains of control law 7.8, per drone and per pair.

    Attributes
    ----------
    model : {"pd", "integral"}
    kp, kd : ndarray, shape (n, 3, 3)
    kp_coupling, kd_coupling : ndarray, shape (n, n, 3, 3)
        ``K_p_ij``; zero on the diagonal and for non-neighbours, symmetric in (i, j).
    delay_s : ndarray, shape (n,)
        ``T_i``: the delay of drone i's transmitted signals.
    graph : ndarray, shape (n, n)
        Communication weights (1 = neighbour, 0 = none); the coupling gains are already scaled.
    feedforward : {"none", "velocity", "velocity_acceleration"}
        What the flight controller adds to law 7.8 from the reference: nothing (the damping
        acts on ``-q_i'``), the reference velocity (``v_ref_i - q_i'``), or that plus
        ``m_i a_ref_i`` (``controller.feedforward``, default ``none``).
    gains_defaulted : tuple of str
        The stabilising gains (``"kp"``, ``"kd"``) the file did not give for at least one drone
        (neither ``controller.kp``/``kd`` nor the drone's own): those drones got
        :data:`DEFAULT_GAIN` on every axis. Empty for a system built in code. The coupling
        gains' default is zero (no coupling) and is not listed.
    defaulted_drones : tuple of str
        The drones that got a default (all of them unless some give their own gains).
    """

    model: str
    kp: np.ndarray
    kd: np.ndarray
    kp_coupling: np.ndarray
    kd_coupling: np.ndarray
    delay_s: np.ndarray
    graph: np.ndarray
    feedforward: str = "none"
    gains_defaulted: tuple[str, ...] = ()
    defaulted_drones: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class Waypoint:
    """A desired payload pose at time ``t_s``."""

    t_s: float
    position_m: np.ndarray
    rotation: np.ndarray
    name: str = ""

    @property
    def rpy_deg(self) -> np.ndarray:
        return matrix_to_rpy(self.rotation)


@dataclass(frozen=True, eq=False)
class System:
    """A team of drones, its payload, constraints, controller and (optionally) a mission.

    ``extra`` holds the raw ``trajectory``, ``calibration``, ``export`` and ``liftoff`` sections, validated by
    the modules that own them.
    """

    drones: tuple[Drone, ...]
    payload: Payload
    constraints: Constraints
    controller: Controller
    waypoints: tuple[Waypoint, ...] = ()
    gravity: float = 9.81
    source: str = "<dict>"
    has_controller: bool = True
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.drones)

    @property
    def names(self) -> list[str]:
        return [d.name for d in self.drones]

    @property
    def masses_kg(self) -> np.ndarray:
        return np.array([d.mass_kg for d in self.drones])

    @property
    def cable_lengths_m(self) -> np.ndarray:
        return np.array([d.cable_length_m for d in self.drones])

    @property
    def max_thrusts_n(self) -> np.ndarray:
        return np.array([d.max_thrust_n for d in self.drones])

    @property
    def usable_thrusts_n(self) -> np.ndarray:
        """``max_thrust`` times ``constraints.thrust_margin``: the limit formations respect."""
        return self.max_thrusts_n * self.constraints.thrust_margin

    @property
    def rotor_radii_m(self) -> np.ndarray:
        """Rotor disc radius per drone (``constraints.rotor_radius``, default d_s / 4)."""
        c = self.constraints
        if c.rotor_radius_m is not None:
            return np.asarray(c.rotor_radius_m, float)
        return np.asarray(c.safe_distance_m, float).max(axis=1) / 4.0

    @property
    def power_coeffs(self) -> np.ndarray:
        return np.array([d.power_coeff for d in self.drones])


# --------------------------------------------------------------------------- parsing helpers
class KeyContext:
    """Carries the source name so every error names the file."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, msg: str) -> InputError:
        return InputError(msg, source=self.source, key=key)

    def mapping(self, value: Any, key: str, allowed: tuple[str, ...]) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.fail(key, f"expected a mapping, got {type(value).__name__}")
        for k in value:
            if k not in allowed:
                hint = difflib.get_close_matches(str(k), allowed, n=1, cutoff=0.6)
                extra = f"; did you mean '{hint[0]}'?" if hint else f"; allowed: {', '.join(allowed)}"
                raise self.fail(f"{key}.{k}" if key else str(k), f"unknown key{extra}")
        return value

    def number(self, value: Any, key: str, *, positive: bool = False, nonneg: bool = False,
               bounds: str | None = None) -> float:
        """A finite number; ``bounds`` names its physical range in :data:`RANGES`."""
        if isinstance(value, str):
            raise self.fail(key, f"expected a number, got the text {short_repr(value)}"
                                 + _QUOTED_HINT * _is_numeric_text(value))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(key, f"expected a number, got {short_repr(value)}")
        try:
            x = float(value)
        except OverflowError:
            raise self.fail(key, f"expected a finite number, got {short_repr(value)}") from None
        if not math.isfinite(x):
            raise self.fail(key, f"expected a finite number, got {value!r}")
        if positive and x <= 0:
            raise self.fail(key, f"expected a positive number, got {value!r}")
        if nonneg and x < 0:
            raise self.fail(key, f"expected a non-negative number, got {value!r}")
        if bounds is not None:
            self.within(np.array([x]), key, bounds)
        return x

    def within(self, a: np.ndarray, key: str, bounds: str) -> np.ndarray:
        """Refuse entries of ``a`` outside the physical range ``RANGES[bounds]``."""
        lo, hi, _ = RANGES[bounds]
        bad = (a < lo) | (a > hi)
        if np.any(bad):
            x = float(np.asarray(a)[bad].flat[0])
            raise self.fail(key, f"expected a value in {_range_txt(RANGES[bounds])}, got {number_text(x)}")
        return a

    def array(self, value: Any, key: str, shape: tuple[int, ...] | None = None,
              bounds: str | None = None) -> np.ndarray:
        text = _first_text(value)
        if text is not None:   # (numpy would convert '1e0' silently)
            raise self.fail(key, f"expected finite numbers{_shape_txt(shape)}, got the text "
                                 f"{short_repr(text)}" + _QUOTED_HINT * _is_numeric_text(text))
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError, OverflowError):
            raise self.fail(key, f"expected finite numbers{_shape_txt(shape)}, got {short_repr(value)}") from None
        if a.dtype == object or (shape is not None and a.shape != shape):
            raise self.fail(key, f"expected shape {_shape_txt(shape).strip()}, got {_describe(value)}")
        if not np.all(np.isfinite(a)):
            raise self.fail(key, "expected finite numbers (found NaN or inf)")
        if bounds is not None:
            self.within(a, key, bounds)
        return a

    def gain(self, value: Any, key: str, *, definite: bool) -> np.ndarray:
        """A 3-vector (diagonal), a scalar (isotropic) or a 3x3 matrix; symmetric and PD/PSD."""
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            m = np.eye(3) * self.number(value, key, bounds="gain")
        else:
            a = self.array(value, key, bounds="gain")
            if a.shape == (3,):
                m = np.diag(a)
            elif a.shape == (3, 3):
                m = a
            else:
                raise self.fail(key, f"expected a 3-vector (diagonal) or a 3x3 matrix, got shape {a.shape}")
        if np.abs(m - m.T).max() > 1e-12 * max(1.0, np.abs(m).max()):
            hint = ("; a 3x3 list is read as one full gain matrix (for one gain per drone, give "
                    "a mapping {drone name: gain} or the drone's own kp/kd)")
            raise self.fail(key, "expected a symmetric gain matrix" + hint)
        m = 0.5 * (m + m.T)
        ev = np.linalg.eigvalsh(m)
        if definite and ev.min() <= 0:
            raise self.fail(key, f"expected a positive definite gain, eigenvalues {np.round(ev, 6).tolist()}")
        if not definite and ev.min() < -1e-12:
            raise self.fail(key, f"expected a positive semidefinite gain, eigenvalues {np.round(ev, 6).tolist()}")
        return m


_QUOTED_HINT = " (a quoted number is text in YAML: write it without quotes)"


def _is_numeric_text(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _first_text(value: Any, depth: int = 0) -> str | None:
    """The first string inside nested lists (None when there is none)."""
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)) and depth < 8:
        for v in value:
            t = _first_text(v, depth + 1)
            if t is not None:
                return t
    return None


def short_repr(value: Any) -> str:
    txt = repr(value)
    return txt if len(txt) <= 60 else txt[:57] + "..."


def _shape_txt(shape: tuple[int, ...] | None) -> str:
    return "" if shape is None else " (" + " x ".join(str(s) for s in shape) + ")"


def _describe(value: Any) -> str:
    try:
        return f"shape {np.shape(value)}"
    except Exception:  # ragged lists
        return repr(value)


# --------------------------------------------------------------------------- sections
def _parse_drones(ctx: KeyContext, raw: Any, require: tuple[str, ...] = SOLVE_DRONE_KEYS
                  ) -> tuple[list[Drone], list[Mapping]]:
    if not isinstance(raw, list) or len(raw) < 2:
        raise ctx.fail("drones", "expected a list of at least 2 drones")
    if len(raw) > MAX_DRONES:
        raise ctx.fail("drones", f"expected at most {MAX_DRONES} drones, got {len(raw)}")
    drones, raws = [], []
    absent = {"mass": math.nan, "cable_length": math.nan, "max_thrust": math.inf}

    bounds = {"mass": "drone_mass", "cable_length": "cable_length", "max_thrust": "max_thrust"}

    def value(d: Mapping, k: str, key: str) -> float:
        if k not in d:
            return absent[k]
        return ctx.number(d[k], f"{key}.{k}", positive=True, bounds=bounds[k])

    for i, d in enumerate(raw):
        key = f"drones[{i}]"
        d = ctx.mapping(d, key, DRONE_KEYS)
        for req in require:
            if req not in d:
                raise ctx.fail(f"{key}.{req}", "missing (required)")
        name = d.get("name", f"uav{i + 1}")
        drones.append(Drone(
            name=name,
            mass_kg=value(d, "mass", key),
            cable_length_m=value(d, "cable_length", key),
            max_thrust_n=value(d, "max_thrust", key),
            power_coeff=ctx.number(d.get("power_coeff", 1.0), f"{key}.power_coeff",
                                   positive=True, bounds="power_coeff"),
        ))
        raws.append(d)
    check_drone_names([d.name for d in drones], ctx.source)
    return drones, raws


def _parse_payload(ctx: KeyContext, raw: Any, n: int, required: bool) -> Payload:
    if raw is None:
        if required:
            raise ctx.fail("payload", "missing (required: mass and attachments)")
        return Payload(mass_kg=0.0, attachments_m=_ro(np.zeros((n, 3))), attachments_given=False)
    p = ctx.mapping(raw, "payload", PAYLOAD_KEYS)
    if "mass" not in p:
        raise ctx.fail("payload.mass", "missing (required)")
    mass = ctx.number(p["mass"], "payload.mass", positive=True, bounds="payload_mass")
    if "attachments" in p:
        att = ctx.array(p["attachments"], "payload.attachments", bounds="attachment")
        if att.ndim != 2 or att.shape[1] != 3:
            raise ctx.fail("payload.attachments", f"expected {n} rows of 3 numbers (one per drone), got shape {att.shape}")
        if att.shape[0] != n:
            raise ctx.fail("payload.attachments", f"expected {n} attachment vectors (one per drone), got {att.shape[0]}")
        given = True
    else:
        att, given = np.zeros((n, 3)), False
    inertia = None if "inertia" not in p else _ro(parse_inertia(ctx, p["inertia"], mass))
    return Payload(mass_kg=mass, attachments_m=_ro(att), attachments_given=given,
                   inertia_kgm2=inertia)


def _pair_matrix(ctx: KeyContext, value: Any, key: str, n: int, bounds: str) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        d = ctx.number(value, key, nonneg=True, bounds=bounds)
        m = np.full((n, n), d)
    else:
        m = ctx.array(value, key, bounds=bounds)
        if m.shape != (n, n):
            raise ctx.fail(key, f"expected a scalar or a matrix of {n} x {n} entries (one row "
                                f"per drone), got shape {m.shape}")
        if not np.allclose(m, m.T):
            raise ctx.fail(key, "expected a symmetric matrix")
        if (m < 0).any():
            raise ctx.fail(key, "expected non-negative entries")
    np.fill_diagonal(m, 0.0)
    return m


def _parse_constraints(ctx: KeyContext, raw: Any, n: int) -> Constraints:
    c = ctx.mapping(raw or {}, "constraints", CONSTRAINT_KEYS)
    ds = _pair_matrix(ctx, c.get("safe_distance", 0.0), "constraints.safe_distance", n,
                      "safe_distance")
    eq = c.get("equal_altitude", False)
    if not isinstance(eq, bool):
        raise ctx.fail("constraints.equal_altitude", f"expected true or false, got {eq!r}")
    lo = c.get("min_altitude")
    hi = c.get("max_altitude")
    lo = None if lo is None else ctx.number(lo, "constraints.min_altitude", bounds="altitude")
    hi = None if hi is None else ctx.number(hi, "constraints.max_altitude", bounds="altitude")
    if lo is not None and hi is not None and hi < lo:
        raise ctx.fail("constraints.max_altitude", f"expected >= min_altitude ({lo}), got {hi}")
    tmin = ctx.number(c.get("min_tension", 0.0), "constraints.min_tension", nonneg=True,
                      bounds="min_tension")
    margin = ctx.number(c.get("thrust_margin", 1.0), "constraints.thrust_margin", positive=True)
    if margin > 1.0:
        raise ctx.fail("constraints.thrust_margin", f"expected a fraction of max_thrust in (0, 1], "
                                                    f"got {number_text(margin)}")
    clear = ctx.number(c.get("cable_clearance", DEFAULT_CABLE_CLEARANCE_M),
                       "constraints.cable_clearance", nonneg=True, bounds="safe_distance")
    if "rotor_radius" in c:
        rr = c["rotor_radius"]
        if isinstance(rr, list):
            rad = ctx.array(rr, "constraints.rotor_radius")
            if rad.shape != (n,) or (rad < 0).any():
                raise ctx.fail("constraints.rotor_radius", f"expected a non-negative number or {n} "
                                                           f"(one per drone), got {short_repr(rr)}")
        else:
            rad = np.full(n, ctx.number(rr, "constraints.rotor_radius", nonneg=True,
                                        bounds="safe_distance"))
    else:
        rad = ds.max(axis=1) / 4.0
    return Constraints(safe_distance_m=_ro(ds), equal_altitude=eq, min_altitude_m=lo,
                       max_altitude_m=hi, min_tension_n=tmin, thrust_margin=margin,
                       cable_clearance_m=clear, rotor_radius_m=_ro(rad))


def _per_drone_gains(ctx: KeyContext, c: Mapping, name: str, drones_raw: list[Mapping]) -> np.ndarray:
    """``controller.kp`` (or kd) for every drone, shape (n, 3, 3).

    Accepted: one gain for all (scalar, 3-vector diagonal, 3x3), one per drone as a mapping
    ``{drone name: gain}`` or as an n x 3 x 3 list; a drone's own ``kp``/``kd`` overrides.
    """
    n = len(drones_raw)
    names = [str(d.get("name", f"uav{i + 1}")) for i, d in enumerate(drones_raw)]
    raw = c.get(name, [DEFAULT_GAIN] * 3)
    key = f"controller.{name}"
    per: list[Any]
    if isinstance(raw, Mapping):
        unknown = [k for k in raw if k not in names]
        if unknown:
            raise ctx.fail(f"{key}.{unknown[0]}", f"unknown drone; drones: {', '.join(names)}")
        missing = [x for i, x in enumerate(names) if x not in raw and name not in drones_raw[i]]
        if missing:
            raise ctx.fail(key, f"no {name} for drone(s) {', '.join(missing)}")
        per = [(raw.get(x), f"{key}.{x}") for x in names]
    elif isinstance(raw, list) and np.ndim(raw) == 3 and len(raw) == n:
        per = [(raw[i], f"{key}[{i}]") for i in range(n)]
    elif isinstance(raw, list) and n != 3 and np.shape(raw) == (n, 3):
        per = [(raw[i], f"{key}[{i}]") for i in range(n)]  # one diagonal per drone
    else:
        per = [(raw, key)] * n
    out = []
    for i, d in enumerate(drones_raw):
        value, k = (d[name], f"drones[{i}].{name}") if name in d else per[i]
        out.append(ctx.gain(value, k, definite=True))
    return np.stack(out)


def _coupling_gain(ctx: KeyContext, value: Any, key: str) -> np.ndarray:
    """One coupling gain ``K_*_ij`` for every neighbour pair (scale pairs with ``graph``)."""
    if isinstance(value, list) and np.shape(value) == (3, 3):
        a = np.asarray(value, dtype=float) if all(isinstance(x, list) for x in value) else None
        if a is not None and np.allclose(a, a[0]) and not np.allclose(a, np.diag(np.diag(a))):
            raise ctx.fail(key, "three equal rows look like one diagonal per drone; a coupling gain "
                                "is one 3-vector or 3x3 matrix for every neighbour pair (weights "
                                "per pair go in controller.graph)")
    return ctx.gain(value, key, definite=False)


def _parse_controller(ctx: KeyContext, raw: Any, drones_raw: list[Mapping], n: int) -> Controller:
    c = ctx.mapping(raw or {}, "controller", CONTROLLER_KEYS)
    model = c.get("model", "pd")
    if model not in ("pd", "integral"):
        raise ctx.fail("controller.model", f"expected 'pd' or 'integral', got {model!r}")
    if model == "pd" and "kp" not in c and not all("kp" in d for d in drones_raw):
        raise ctx.fail("controller.kp", "missing (required for model 'pd': the 8.2 offsets depend on it)")
    kp = _per_drone_gains(ctx, c, "kp", drones_raw)
    kd = _per_drone_gains(ctx, c, "kd", drones_raw)
    graph = np.ones((n, n)) if "graph" not in c else _pair_matrix(ctx, c["graph"], "controller.graph", n,
                                                                     "graph")
    np.fill_diagonal(graph, 0.0)
    kpc = _coupling_gain(ctx, c.get("kp_coupling", 0.0), "controller.kp_coupling")
    kdc = _coupling_gain(ctx, c.get("kd_coupling", 0.0), "controller.kd_coupling")
    kp_ij = graph[:, :, None, None] * kpc[None, None]
    kd_ij = graph[:, :, None, None] * kdc[None, None]
    delay_default = c.get("delay", 0.0)
    if isinstance(delay_default, list):
        dl = ctx.array(delay_default, "controller.delay", bounds="delay")
        if dl.shape != (n,):
            raise ctx.fail("controller.delay", f"expected a scalar or {n} delays (one per drone), got shape {dl.shape}")
        if (dl < 0).any():
            raise ctx.fail("controller.delay", "expected non-negative delays in seconds")
    else:
        dl = np.full(n, ctx.number(delay_default, "controller.delay", nonneg=True, bounds="delay"))
    for i, d in enumerate(drones_raw):
        if "delay" in d:
            dl[i] = ctx.number(d["delay"], f"drones[{i}].delay", nonneg=True, bounds="delay")
    ff = c.get("feedforward", "none")
    if ff not in FEEDFORWARD:
        raise ctx.fail("controller.feedforward", f"expected one of {', '.join(FEEDFORWARD)}, got {ff!r}")
    defaulted = tuple(g for g in ("kp", "kd")
                      if g not in c and not all(g in d for d in drones_raw))
    which = tuple(str(d.get("name", f"uav{i + 1}")) for i, d in enumerate(drones_raw)
                  if any(g not in c and g not in d for g in defaulted))
    return Controller(model=model, kp=_ro(kp), kd=_ro(kd), kp_coupling=_ro(kp_ij),
                      kd_coupling=_ro(kd_ij), delay_s=_ro(dl), graph=_ro(graph), feedforward=ff,
                      gains_defaulted=defaulted, defaulted_drones=which)


def _parse_waypoints(ctx: KeyContext, raw: Any) -> list[Waypoint]:
    m = ctx.mapping(raw, "mission", ("waypoints", "name", "description"))
    wps = m.get("waypoints")
    if not isinstance(wps, list) or not wps:
        raise ctx.fail("mission.waypoints", "expected a non-empty list of waypoints")
    if len(wps) > MAX_WAYPOINTS:
        raise ctx.fail("mission.waypoints", f"expected at most {MAX_WAYPOINTS} waypoints, got "
                                            f"{len(wps)} (split the mission)")
    out: list[Waypoint] = []
    for k, w in enumerate(wps):
        key = f"mission.waypoints[{k}]"
        w = ctx.mapping(w, key, WAYPOINT_KEYS)
        if "position" not in w:
            raise ctx.fail(f"{key}.position", "missing (required: payload position [x, y, z] in m)")
        pos = ctx.array(w["position"], f"{key}.position", (3,), bounds="position")
        if "rpy_deg" in w and "quaternion" in w:
            raise ctx.fail(key, "give either rpy_deg or quaternion, not both")
        if "quaternion" in w:
            q = ctx.array(w["quaternion"], f"{key}.quaternion", (4,))
            if np.linalg.norm(q) < 1e-9:
                raise ctx.fail(f"{key}.quaternion", "expected a non-zero quaternion [w, x, y, z]")
            R = quat_to_matrix(q)
        else:
            R = rpy_to_matrix(ctx.array(w.get("rpy_deg", [0, 0, 0]), f"{key}.rpy_deg", (3,),
                                        bounds="rpy_deg"))
        t = ctx.number(w.get("t", float(k)), f"{key}.t", nonneg=True, bounds="time")
        if out and t <= out[-1].t_s:
            raise ctx.fail(f"{key}.t", f"waypoint times must increase strictly; {t} follows {out[-1].t_s}")
        out.append(Waypoint(t_s=t, position_m=_ro(pos), rotation=_ro(R), name=str(w.get("name", ""))))
    return out


# --------------------------------------------------------------------------- public
def system_from_dict(data: Any, source: str = "<dict>", *, require_payload: bool = True,
                     require_mission: bool = False,
                     require_drone: tuple[str, ...] = SOLVE_DRONE_KEYS) -> System:
    """Build a validated :class:`System` from a parsed YAML mapping.

    Parameters
    ----------
    data : mapping
        The file's content (the mission file of the README).
    source : str
        Name used in error messages (normally the file path).
    require_payload, require_mission : bool
        Whether a missing ``payload`` / ``mission`` section is an error.
    require_drone : tuple of str
        Per-drone keys that must be present (default :data:`SOLVE_DRONE_KEYS`: mass,
        cable_length, max_thrust). ``calibrate`` needs only :data:`CALIBRATE_DRONE_KEYS` and
        ``certify`` only :data:`CERTIFY_DRONE_KEYS`; an absent key is ``nan`` (``inf`` for
        ``max_thrust``) on :class:`Drone`. ``power_coeff`` is always optional.

    Raises
    ------
    InputError
        Naming ``source``, the key path and what was expected.
    """
    ctx = KeyContext(source)
    top = ctx.mapping(data, "", TOP_KEYS)
    if "drones" not in top:
        raise ctx.fail("drones", "missing (required: a list of drones)")
    g = ctx.number(top.get("gravity", 9.81), "gravity", positive=True, bounds="gravity")
    unknown = [k for k in require_drone if k not in _REQUIRABLE]
    if unknown:
        raise ValueError(f"require_drone: unknown key(s) {unknown}; allowed: {_REQUIRABLE}")
    drones, drones_raw = _parse_drones(ctx, top["drones"], tuple(require_drone))
    n = len(drones)
    payload = _parse_payload(ctx, top.get("payload"), n, require_payload)
    constraints = _parse_constraints(ctx, top.get("constraints"), n)
    controller = _parse_controller(ctx, top.get("controller"), drones_raw, n)
    waypoints: list[Waypoint] = []
    if "mission" in top:
        waypoints = _parse_waypoints(ctx, top["mission"])
    elif require_mission:
        raise ctx.fail("mission", "missing (required: mission.waypoints)")
    extra = {k: top[k] for k in ("trajectory", "calibration", "export", "liftoff") if k in top}
    return System(drones=tuple(drones), payload=payload, constraints=constraints,
                  controller=controller, waypoints=tuple(waypoints), gravity=g, source=source,
                  has_controller="controller" in top, extra=extra)


class _UniqueKeyLoader(yaml.SafeLoader):
    """A safe loader that refuses a key repeated in one mapping (YAML would keep the last)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"a mapping key must be plain text or a number, got a "
                f"{type(key).__name__} (a YAML complex key '? ...')", key_node.start_mark) from None
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"key {key!r} appears twice in one mapping", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
# YAML 1.1 (PyYAML) reads a plain 1e9, 5e-3 or 1.5e3 (no dot, or no exponent sign) as text;
# YAML 1.2 and every other reader read a number: so does every file read by read_yaml (the
# mission/system loader and the study loader alike). A quoted '1e9' stays text (and is refused
# where a number is expected: see KeyContext.number).
EXPONENT_NUMBER = re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][-+]?[0-9]+$")
_UniqueKeyLoader.add_implicit_resolver("tag:yaml.org,2002:float", EXPONENT_NUMBER,
                                       list("-+0123456789."))


MAX_YAML_VALUES = 1_000_000  # values after expanding aliases (a system file has a few hundred)


def _check_size(data: Any, source: str) -> None:
    """Refuse YAML whose aliases expand to more than MAX_YAML_VALUES values ("billion laughs")."""
    count, stack = 0, [data]
    while stack:
        x = stack.pop()
        count += 1
        if count > MAX_YAML_VALUES:
            raise InputError(f"invalid YAML: more than {MAX_YAML_VALUES:,} values once its "
                             "aliases (*name) are expanded", source=source)
        if isinstance(x, dict):
            stack.extend(x.values())
        elif isinstance(x, list):
            stack.extend(x)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file; a missing file or a syntax error raises InputError naming it."""
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found" if not p.exists() else "not a file", source=str(path))
    try:
        with open(p, encoding="utf-8") as fh:
            data = yaml.load(fh, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise InputError(f"invalid YAML: {problem}", source=str(path), key=where) from None
    except UnicodeDecodeError:
        raise InputError("expected a UTF-8 text (YAML) file", source=str(path)) from None
    except RecursionError:
        raise InputError("invalid YAML: nested too deeply (a system file needs a few levels)",
                         source=str(path)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", source=str(path)) from None
    _check_size(data, str(path))
    return data


def load_system(path: str | Path, *, require_payload: bool = True,
                require_mission: bool = False,
                require_drone: tuple[str, ...] = SOLVE_DRONE_KEYS) -> System:
    """Load and validate a system / mission YAML file (see :func:`system_from_dict`)."""
    data = read_yaml(path)
    if data is None:
        raise InputError("the file is empty", source=str(path))
    return system_from_dict(data, str(path), require_payload=require_payload,
                            require_mission=require_mission, require_drone=require_drone)
