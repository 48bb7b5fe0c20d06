"""Comparing formations by what they really cost: each at its own equilibrium.

The structure of the thesis' Table 8.1: the optimised formation against other reference sets,
each flown to rest (forward statics), by total hover power ``sum xi ||mu_i||^1.5``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import InputError, Status
from ..model import KeyContext, System, forward_statics, read_yaml, short_repr

# Table 8.1 of the thesis: q_d2 - q_d1 and q_d3 - q_d1 of the four hovering experiments.
TABLE_8_1 = {
    "optimised (printed)": ([2.6, 0.3, 0.0], [1.8, -1.3, 0.0], 68.95),
    "arbitrary 1": ([2.0, -0.6, 0.0], [1.2, -2.3, 0.0], 71.65),
    "arbitrary 2": ([3.0, 0.0, 0.0], [2.0, -1.8, 0.0], 72.11),
    "arbitrary 3": ([1.38, -0.55, 0.0], [0.88, -1.25, 0.0], 73.88),
}


@dataclass(frozen=True)
class Evaluated:
    """One reference set at its equilibrium."""

    name: str
    success: bool
    status: Status
    message: str
    references_m: np.ndarray
    positions_m: np.ndarray
    payload_position_m: np.ndarray
    tensions_n: np.ndarray
    power_w: float
    payload_error_m: float
    min_distance_m: float
    safe_distance_ok: bool
    max_thrust_fraction: float
    altitude_spread_m: float
    thesis_index: float | None = None

    def row(self) -> dict:
        return {"name": self.name, "success": self.success, "status": self.status.value,
                "message": self.message, "power_w": self.power_w,
                "payload_error_m": self.payload_error_m, "min_distance_m": self.min_distance_m,
                "safe_distance_ok": self.safe_distance_ok,
                "max_thrust_fraction": self.max_thrust_fraction,
                "altitude_spread_m": self.altitude_spread_m,
                "references_m": self.references_m.tolist(), "positions_m": self.positions_m.tolist(),
                "payload_position_m": self.payload_position_m.tolist(),
                "tensions_n": self.tensions_n.tolist(), "thesis_index": self.thesis_index}


@dataclass(frozen=True)
class Comparison:
    success: bool
    status: Status
    message: str
    waypoint: int
    formations: list = field(default_factory=list)
    placement: str = ""

    def to_dict(self) -> dict:
        return {"success": self.success, "status": self.status.value, "message": self.message,
                "waypoint": self.waypoint, "placement": self.placement,
                "formations": [f.row() for f in self.formations]}


def evaluate(system: System, name: str, refs: np.ndarray, target_m: np.ndarray, rotation,
             thesis_index: float | None = None) -> Evaluated:
    """Fly ``refs`` to rest and measure power, payload error, distances and thrust."""
    e = forward_statics(system, refs, initial_rotation=rotation)
    q = e.positions_m[0]
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    iu = np.triu_indices(system.n, 1)
    ds = system.constraints.safe_distance_m
    frac = np.linalg.norm(e.thrusts_n[0], axis=1) / system.max_thrusts_n
    ok = bool(e.success[0])
    return Evaluated(
        name=name, success=ok, status=Status(e.status[0]),
        message="at rest" if ok else "did not settle (no equilibrium near these references)",
        references_m=np.asarray(refs, float), positions_m=q,
        payload_position_m=e.payload_position_m[0], tensions_n=e.tensions_n[0],
        power_w=float(e.power_w[0].sum()),
        payload_error_m=float(np.linalg.norm(e.payload_position_m[0] - target_m)),
        min_distance_m=float(d[iu].min()), safe_distance_ok=bool(np.all(d[iu] >= ds[iu] - 1e-9)),
        max_thrust_fraction=float(frac.max()), altitude_spread_m=float(np.ptp(q[:, 2])),
        thesis_index=thesis_index)


def place(system: System, refs: np.ndarray, target_m: np.ndarray, rotation) -> np.ndarray:
    """Translate ``refs`` so that the payload settles at ``target_m``.

    Gravity is uniform and the controller acts on ``q - q_ref``, so translating every reference
    by ``d`` translates the whole rest state by ``d``: one forward-statics solve gives ``d``.
    """
    refs = np.asarray(refs, float)
    e = forward_statics(system, refs, initial_rotation=rotation)
    if not e.success[0]:
        raise InputError("these references do not settle (no rest state near them)",
                         key="--references")
    return refs + (np.asarray(target_m, float) - e.payload_position_m[0])


def _rest_margins(system: System, refs: np.ndarray) -> tuple[float, float]:
    """(smallest drone distance, smallest tension) at rest; NaN when it does not settle."""
    e = forward_statics(system, refs)
    if not e.success[0]:
        return float("nan"), float("nan")
    q = e.positions_m[0]
    d = np.linalg.norm(q[:, None] - q[None], axis=2)
    return float(d[np.triu_indices(system.n, 1)].min()), float(e.tensions_n[0].min())


def thesis_triangles(system: System) -> dict[str, tuple]:
    """Table 8.1's three arbitrary triangles, sized for this system.

    The printed vectors cannot be metres for the chapter 8 cables (arbitrary 2 puts drones 1 and
    2 3.0 m apart, more than l_1 + l_2 = 2.67 m, so no payload could hang from both taut cables),
    so only their shapes are used. Each keeps its printed shape, orientation and drone order and
    is scaled about its centroid to the smallest size at which, at rest, its drones keep the
    mission's safe distance and every cable is taut with at least 1 % of the payload's weight
    (the most compact version of that shape the mission allows: tilting cables costs power, so
    this is the arbitrary formation's best case). Both limits are found with ``brentq`` on the
    scale; :func:`place` then translates the triangle under the waypoint.
    """
    from scipy.optimize import brentq

    if system.n != 3:
        raise InputError("the thesis' Table 8.1 triangles are for 3 drones", key="--thesis-table-8-1")
    ds = float(system.constraints.safe_distance_m[np.triu_indices(3, 1)].max())
    t_min = max(system.constraints.min_tension_n, 0.01 * system.payload.mass_kg * system.gravity)
    out = {}
    for name, (a, b, index) in TABLE_8_1.items():
        if not name.startswith("arbitrary"):
            continue
        shape = np.array([[0, 0, 0], a, b], float)
        centre = shape.mean(axis=0) + np.array([0, 0, system.cable_lengths_m.max() + 1.0])
        shape = shape - shape.mean(axis=0)

        def sized(k, shape=shape, centre=centre):
            return centre + k * shape

        scales = []
        for which, limit in ((0, ds), (1, t_min)):
            def margin(k, which=which, limit=limit):
                return _rest_margins(system, sized(k))[which] - limit
            hi = 1.0
            while not margin(hi) > 0 and hi < 100:
                hi *= 2
            scales.append(brentq(margin, 1e-3, hi, xtol=1e-12))
        out[f"thesis {name}"] = (sized(max(scales)), index)
    return out


def read_references(path: str | Path, system: System, waypoint: int) -> np.ndarray:
    """References (n, 3) from a ``formations.csv`` (rows of the waypoint) or a YAML mapping
    ``references: {drone: [x, y, z]}`` / a list of n triples."""
    path = Path(path)
    if not path.is_file():
        raise InputError("file not found", source=str(path))
    if path.suffix.lower() == ".csv":
        import pandas as pd

        try:   # (blank lines kept, then dropped: row k of the frame is line k + 2 of the file)
            df = pd.read_csv(path, skip_blank_lines=False)
        except (ValueError, OSError) as exc:
            raise InputError(f"cannot read CSV ({exc})", source=str(path)) from None
        need = {"drone", "x_ref", "y_ref", "z_ref"}
        if not need <= set(df.columns):
            raise InputError(f"expected columns {sorted(need)}, got {list(df.columns)}",
                             source=str(path))
        df = df.dropna(how="all")
        if "waypoint" in df.columns:
            df = df[df["waypoint"] == waypoint]
        rows = {}
        for k, r in zip(df.index, df.itertuples()):
            rows[str(r.drone)] = [r.x_ref, r.y_ref, r.z_ref]
            for col, v in zip(("x_ref", "y_ref", "z_ref"), rows[str(r.drone)]):
                try:
                    ok = not isinstance(v, bool) and math.isfinite(float(v))
                except (TypeError, ValueError):
                    ok = False
                if not ok:
                    raise InputError(f"expected a finite number in column {col} (drone "
                                     f"{r.drone}), got {short_repr(v)}", source=str(path),
                                     key=f"line {k + 2}")
    else:
        data = read_yaml(path)
        refs = data.get("references") if isinstance(data, dict) else None
        if isinstance(refs, list):
            rows = dict(zip(system.names, refs))
            keys = {nm: f"references[{k}]" for k, nm in enumerate(system.names)}
        elif isinstance(refs, dict):
            rows = {str(k): v for k, v in refs.items()}
            keys = {nm: f"references.{nm}" for nm in rows}
        else:
            raise InputError("expected a mapping 'references: {drone: [x, y, z]}'", source=str(path),
                             key="references")
        ctx = KeyContext(str(path))
        for nm in system.names:
            if nm in rows:
                ctx.array(rows[nm], keys[nm], (3,))   # (names the drone's key)
    missing = [nm for nm in system.names if nm not in rows]
    if missing:
        raise InputError(f"no reference for drone(s) {', '.join(missing)}", source=str(path))
    try:
        arr = np.array([rows[nm] for nm in system.names], float)
    except (TypeError, ValueError):
        raise InputError("expected three numbers per drone", source=str(path)) from None
    if arr.shape != (system.n, 3) or not np.all(np.isfinite(arr)):
        raise InputError(f"expected finite references of shape ({system.n}, 3)", source=str(path))
    return arr


def compare(system: System, *, waypoint: int = 0, references: dict | None = None,
            thesis: bool = False, place_given: bool = False, solver_options=None) -> Comparison:
    """The optimised formation against ``references`` (name -> (n, 3)) and/or Table 8.1's."""
    from ..formation import FormationSolver, SolverOptions

    if not 0 <= waypoint < len(system.waypoints):
        raise InputError(f"expected a waypoint index in 0..{len(system.waypoints) - 1}",
                         key="--waypoint")
    w = system.waypoints[waypoint]
    res = FormationSolver(system, solver_options or SolverOptions()).solve(w.position_m, w.rotation)
    if not res.success:
        return Comparison(False, res.status, f"the optimised formation failed: {res.message}",
                          waypoint)
    out = [evaluate(system, "optimised", res.references_m, w.position_m, w.rotation,
                    TABLE_8_1["optimised (printed)"][2] if thesis else None)]
    for name, refs in (references or {}).items():
        if place_given:
            refs = place(system, refs, w.position_m, w.rotation)
        out.append(evaluate(system, name, refs, w.position_m, w.rotation))
    if thesis:
        for name, (shape, index) in thesis_triangles(system).items():
            refs = place(system, shape, w.position_m, w.rotation)
            out.append(evaluate(system, name, refs, w.position_m, w.rotation, index))
    best = min((f for f in out if f.success), key=lambda f: f.power_w, default=None)
    msg = ("no formation settled" if best is None else
           f"lowest power at rest: {best.name} ({best.power_w:.3f} W)")
    placement = ("Table 8.1 triangles: printed shape, orientation and drone order, scaled to the "
                 "smallest size whose drones keep the safe distance and whose cables are all taut "
                 "(tension >= 1 % of the payload weight) at rest, translated so that "
                 "the payload settles at the waypoint" if thesis else "")
    return Comparison(best is not None, Status.OPTIMAL if best else Status.NOT_CONVERGED, msg,
                      waypoint, out, placement)
