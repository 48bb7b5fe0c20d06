"""Options of the ``trajectory:`` section of a mission file, validated before any solve."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._config import System
from ._errors import InputError
from ._polynomial import SHAPES

OPTION_KEYS = ("shape", "rate_hz", "max_speed", "max_accel", "max_thrust", "yaw_deg",
               "intermediate", "crazyswarm", "pieces_per_segment", "hold", "fit_tol",
               "cable_tol", "distance_tol")


# --------------------------------------------------------------------------- options
@dataclass(frozen=True, eq=False)
class TrajectoryOptions:
    """The mission file's ``trajectory:`` section (docs/trajectory.md).

    Attributes
    ----------
    shape : {"min_snap", "min_jerk"}
    rate_hz : float
        Sampling rate of trajectory.csv and of the dense check.
    max_speed, max_accel : float or None
        Limits on every drone reference's speed (m/s) and acceleration (m/s^2).
    max_thrust_n : ndarray, shape (n,)
        Thrust limit per drone for ``||mu_i + m_i a_i||`` (default: the drones' ``max_thrust``).
    yaw_rad : ndarray, shape (n,), or None
        Constant yaw per drone; None means "follow the payload's yaw".
    intermediate : int
        Interior continuation formations per segment.
    crazyswarm : bool
        Write crazyswarm/<drone>.csv.
    pieces_per_segment : int or None
        Polynomial pieces per segment; None chooses the fewest meeting ``fit_tol``.
    hold_s : float
        Duration of the hold trajectory written for a one-waypoint mission (two pieces).
    fit_tol, cable_tol, distance_tol : float
        Polynomial fit tolerance, allowed cable-length error and safe-distance shortfall (m).
    """

    shape: str = "min_snap"
    rate_hz: float = 100.0
    max_speed: float | None = None
    max_accel: float | None = None
    max_thrust_n: np.ndarray | None = None
    yaw_rad: np.ndarray | None = None
    intermediate: int = 10
    crazyswarm: bool = True
    pieces_per_segment: int | None = None
    hold_s: float = 2.0
    fit_tol: float = 1e-3
    cable_tol: float = 0.01
    distance_tol: float = 0.005


def _num(raw: Any, key: str, src: str, *, lo: float = 0.0, strict: bool = True,
         hi: float = math.inf) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise InputError(f"expected a finite number, got {raw!r}", source=src, key=f"trajectory.{key}")
    x = float(raw)
    if (strict and x <= lo) or (not strict and x < lo) or x > hi:
        rel = ">" if strict else ">="
        rng = f" and <= {hi:g}" if math.isfinite(hi) else ""
        raise InputError(f"expected a number {rel} {lo:g}{rng}, got {raw!r}", source=src,
                         key=f"trajectory.{key}")
    return x


def _int(raw: Any, key: str, src: str, lo: int, hi: int) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int) or not lo <= raw <= hi:
        raise InputError(f"expected an integer from {lo} to {hi}, got {raw!r}", source=src,
                         key=f"trajectory.{key}")
    return int(raw)


def parse_options(system: System, raw: Mapping[str, Any] | None = None) -> TrajectoryOptions:
    """Validate the ``trajectory:`` section (``system.extra["trajectory"]`` unless ``raw``).

    Raises
    ------
    InputError
        Naming the file and ``trajectory.<key>`` for an unknown key or a bad value.
    """
    src = system.source
    raw = system.extra.get("trajectory") if raw is None else raw
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise InputError(f"expected a mapping of trajectory options, got {type(raw).__name__}",
                         source=src, key="trajectory")
    for k in raw:
        if k not in OPTION_KEYS:
            hint = difflib.get_close_matches(str(k), OPTION_KEYS, n=1, cutoff=0.6)
            extra = f"did you mean '{hint[0]}'?" if hint else f"allowed: {', '.join(OPTION_KEYS)}"
            raise InputError(f"unknown key; {extra}", source=src, key=f"trajectory.{k}")
    n = system.n
    kw: dict[str, Any] = {}
    if "shape" in raw:
        if raw["shape"] not in SHAPES:
            raise InputError(f"expected one of {', '.join(SHAPES)}, got {raw['shape']!r}",
                             source=src, key="trajectory.shape")
        kw["shape"] = raw["shape"]
    if "rate_hz" in raw:
        kw["rate_hz"] = _num(raw["rate_hz"], "rate_hz", src, hi=10000.0)
    for k in ("max_speed", "max_accel"):
        if raw.get(k) is not None:
            kw[k] = _num(raw[k], k, src)
    thrust = system.max_thrusts_n
    if raw.get("max_thrust") is not None:
        v = raw["max_thrust"]
        if isinstance(v, list):
            if len(v) != n:
                raise InputError(f"expected a number or {n} numbers (one per drone), got {len(v)}",
                                 source=src, key="trajectory.max_thrust")
            thrust = np.array([_num(x, f"max_thrust[{i}]", src) for i, x in enumerate(v)])
        else:
            thrust = np.full(n, _num(v, "max_thrust", src))
        over = np.flatnonzero(thrust > system.max_thrusts_n * (1 + 1e-12))
        if over.size:
            i = int(over[0])
            raise InputError(f"expected at most drones[{i}].max_thrust "
                             f"({system.max_thrusts_n[i]:g} N) for {system.names[i]}, got "
                             f"{thrust[i]:g}", source=src, key="trajectory.max_thrust")
    kw["max_thrust_n"] = thrust
    yaw = raw.get("yaw_deg", 0.0)
    if yaw == "payload":
        kw["yaw_rad"] = None
    elif isinstance(yaw, list):
        if len(yaw) != n:
            raise InputError(f"expected a number, 'payload' or {n} numbers (one per drone), "
                             f"got {len(yaw)}", source=src, key="trajectory.yaw_deg")
        kw["yaw_rad"] = np.radians([_num(y, f"yaw_deg[{i}]", src, lo=-720, strict=False, hi=720)
                                    for i, y in enumerate(yaw)])
    else:
        if isinstance(yaw, str):
            raise InputError(f"expected degrees, a per-drone list or 'payload', got {yaw!r}",
                             source=src, key="trajectory.yaw_deg")
        kw["yaw_rad"] = np.full(n, math.radians(_num(yaw, "yaw_deg", src, lo=-720, strict=False,
                                                     hi=720)))
    if "intermediate" in raw:
        kw["intermediate"] = _int(raw["intermediate"], "intermediate", src, 0, 200)
    if "crazyswarm" in raw:
        if not isinstance(raw["crazyswarm"], bool):
            raise InputError(f"expected true or false, got {raw['crazyswarm']!r}", source=src,
                             key="trajectory.crazyswarm")
        kw["crazyswarm"] = raw["crazyswarm"]
    pps = raw.get("pieces_per_segment", "auto")
    if pps != "auto":
        kw["pieces_per_segment"] = _int(pps, "pieces_per_segment", src, 1, 64)
    if "hold" in raw:
        kw["hold_s"] = _num(raw["hold"], "hold", src, hi=3600.0)
    for k in ("fit_tol", "cable_tol", "distance_tol"):
        if k in raw:
            kw[k] = _num(raw[k], k, src, hi=1.0)
    return TrajectoryOptions(**kw)
