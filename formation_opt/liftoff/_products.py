"""Lift-off and set-down in the files a user flies (``liftoff: {enabled: true}``).

After ``formation-opt solve`` has written and verified the mission's trajectory,
:func:`add_to_outputs` plans the lift-off to the first formation and the set-down from the
last one, writes their references as polynomial pieces (degree 7 in the Crazyswarm format,
Hermite in position, velocity and acceleration at the breaks), flies exactly those pieces in
the closed-loop simulation with a floor (:func:`validate`), and rewrites in OUTDIR:

- ``trajectory.csv``: lift-off, mission, set-down on one clock that starts at the lift-off,
  with a ``phase`` column (``liftoff``, ``mission``, ``setdown``);
- ``payload_trajectory.csv``: the payload on the floor, lifted, ... (``phase`` column too);
- ``crazyswarm/<drone>.csv``: the lift-off's pieces, the mission's, the set-down's;
- ``liftoff.json``: where the flight starts and ends on the floor, the phases' times, the
  intervals in which slack cables are planned, and the two validations.

The mission's own times (``formations.csv``, ``summary.json`` ``trajectory``) stay on the
mission's clock: add ``liftoff.mission_offset_s``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..core import atomic_write_csv, atomic_write_json
from ..model import System
from ._options import LiftoffOptions
from ._plan import LiftPlan, plan_liftoff, plan_setdown
from ._validate import DISTANCE_TOL_M, validate

LIFTOFF_JSON = "liftoff.json"
KI_PER_S = 1.0      # integral loop: the K_I = ki K_p the references assume (the simulator's)
HOLD_DECAY = 50.0   # the hold before the set-down: the loaded loop decays by this factor ...
HOLD_MAX_S = 30.0   # ... in at most this long
REST_SPEED_MPS = 1e-3  # liftoff.json rest_s: every reference slower than this
PHASES = ("liftoff", "mission", "setdown")


def _marks(plan: LiftPlan) -> np.ndarray:
    """Phase boundaries of every drone (every drone and reference is at rest there)."""
    t0, t1 = float(plan.t_s[0]), float(plan.t_s[-1])
    marks = [t0, t1, *plan.lift_s, *np.ravel(plan.turn_s), *plan.stages_s]
    return np.unique(np.clip(np.round(np.asarray(marks, float), 9), t0, t1))


def _rest_marks(plan: LiftPlan, polys: list, shift_s: float = 0.0) -> list:
    """The :func:`_marks` at which every drone's reference (the pieces ``polys``) is at rest:
    speed below :data:`REST_SPEED_MPS` (an integral loop's inverted references still move at
    phase boundaries of the drones' motion). ``shift_s``: where the plan starts on the
    pieces' clock (the hold before a set-down)."""
    out = []
    for m in _marks(plan):
        tm = m - float(plan.t_s[0]) + shift_s
        if max(float(np.linalg.norm(p(tm, 1)[:3])) for p in polys) < REST_SPEED_MPS:
            out.append(float(m))
    return out


def _breaks(plan: LiftPlan, knot_s: float) -> np.ndarray:
    """Piece breaks: every phase boundary of every drone, then at most ``knot_s`` apart."""
    marks = _marks(plan)
    out = [marks[0]]
    for b in marks[1:]:
        k = int(np.ceil((b - out[-1]) / knot_s - 1e-9))
        if b - out[-1] < 1e-6:
            continue
        out += list(np.linspace(out[-1], b, k + 1)[1:])
    return np.asarray(out)


def to_pieces(plan: LiftPlan, yaw_rad: np.ndarray, knot_s: float = 0.25) -> list:
    """Each drone's references as a :class:`scipy.interpolate.PPoly` (8, P, 4): x, y, z, yaw.

    Quintic Hermite pieces through the planned position, velocity and acceleration at the
    breaks (:func:`_breaks`), written with degree-7 coefficients (the top two zero); yaw is
    held at ``yaw_rad[i]``.
    """
    from scipy.interpolate import BPoly, PPoly

    br = _breaks(plan, knot_s)
    t = plan.t_s
    out = []
    for i in range(plan.position_m.shape[1]):
        cols = []
        for a in range(3):
            p = np.interp(br, t, plan.position_m[:, i, a])
            v = np.interp(br, t, plan.velocity_mps[:, i, a])
            acc = np.interp(br, t, plan.accel_mps2[:, i, a])
            bp = BPoly.from_derivatives(br, np.column_stack([p, v, acc]))
            cols.append(PPoly.from_bernstein_basis(bp).c)
        c = np.stack(cols, axis=-1)                              # (6, P, 3)
        yaw = np.zeros((c.shape[0], c.shape[1], 1))
        yaw[-1] = yaw_rad[i]
        c = np.concatenate([np.zeros((8 - c.shape[0], c.shape[1], 4)),
                            np.concatenate([c, yaw], axis=-1)])
        out.append(PPoly(c, br - br[0]))
    return out


def _sampled(plan: LiftPlan, polys: list) -> LiftPlan:
    """``plan`` with its references replaced by the pieces' (what the files hold)."""
    t = plan.t_s - plan.t_s[0]
    ev = [np.stack([p(t, nu)[:, :3] for p in polys], axis=1) for nu in (0, 1, 2)]
    return dataclasses.replace(plan, position_m=ev[0], velocity_mps=ev[1], accel_mps2=ev[2])


def hold_before_setdown(system: System, last, ki_per_s: float = KI_PER_S) -> dict:
    """How long the set-down waits at the last waypoint, holding its references.

    ``pd`` loops fly the mission's inverted references and arrive at rest: no hold. An
    ``integral`` loop's mission references are not inverted, so the team reaches the last
    waypoint off its plan and still moving; it holds until the whole loaded loop (drones,
    cables, payload, integrators: :func:`._integral.loaded_decay_rate_per_s`) has decayed by
    :data:`HOLD_DECAY`, at most :data:`HOLD_MAX_S`; not at all when it does not decay.

    Returns
    -------
    dict
        ``hold_s``, ``decay_rate_per_s`` (None for ``pd``) and ``reason``.
    """
    if system.controller.model != "integral":
        return {"hold_s": 0.0, "decay_rate_per_s": None,
                "reason": "not needed: the mission's references are inverted"}
    from ._integral import loaded_decay_rate_per_s

    rate = loaded_decay_rate_per_s(system, last, ki_per_s)
    if not rate > 0:
        return {"hold_s": 0.0, "decay_rate_per_s": rate,
                "reason": f"none: the loaded integral loop does not settle (it grows at "
                          f"{-rate:.3g}/s with ki = {ki_per_s:g}); raise kd or lower ki"}
    want = float(np.log(HOLD_DECAY) / rate)
    hold_s = float(np.ceil(min(want, HOLD_MAX_S) / 0.01) * 0.01)
    return {"hold_s": hold_s, "decay_rate_per_s": rate,
            "reason": (f"the loaded loop decays at {rate:.3g}/s: {want:.1f} s to 1/{HOLD_DECAY:g}"
                       + (f", capped at {HOLD_MAX_S:g} s" if want > HOLD_MAX_S else ""))}


def _held(poly, hold_s: float):
    """``poly`` (each starting at its own 0) after a constant piece of ``hold_s`` at its start."""
    from scipy.interpolate import PPoly

    c = np.zeros((poly.c.shape[0], 1, poly.c.shape[2]))
    c[-1, 0] = poly(0.0)
    return _concat([PPoly(c, np.array([0.0, hold_s])), poly])


def _concat(polys: list) -> object:
    """One PPoly from pieces that follow each other (each starting at its own 0)."""
    from scipy.interpolate import PPoly

    c = np.concatenate([p.c for p in polys], axis=1)
    x = [0.0]
    for p in polys:
        x += list(x[-1] + p.x[1:] - p.x[0])
    return PPoly(c, np.asarray(x))


def _report_dict(rep) -> dict:
    return {"success": rep.success, "status": str(rep.status), "message": rep.message,
            "peak_tension_n": float(max(rep.peak_tension_n)),
            "formation_max_tension_n": float(max(rep.formation_tension_n)),
            "peak_ratio_of_max": rep.peak_ratio_of_max,
            "peak_tension_ratio_per_cable": rep.peak_tension_ratio, "peak_t_s": rep.peak_t_s,
            "excess_impulse_n_s": rep.excess_impulse_n_s, "swing_m": rep.swing_m,
            "tilt_deg": rep.tilt_deg, "order_ok": rep.order_ok, "taut_s": rep.taut_s,
            "planned_taut_s": rep.planned_taut_s, "floor_s": rep.liftoff_s,
            "final_error_m": rep.final_error_m, "late_s": rep.late_s,
            "min_distance_m": rep.min_distance_m, "safe_distance_m": rep.safe_distance_m,
            "min_distance_pair": list(rep.min_distance_pair),
            "min_distance_t_s": rep.min_distance_t_s,
            "sim_min_distance_m": rep.sim_min_distance_m,
            "sim_min_distance_pair": list(rep.sim_min_distance_pair),
            "sim_min_distance_t_s": rep.sim_min_distance_t_s, "distance_ok": rep.distance_ok,
            "tracking_m": rep.tracking_m, "distance_tol_m": rep.distance_tol_m,
            "reference_lead_m": rep.reference_lead_m,
            "min_reference_z_m": rep.min_reference_z_m}


def _frame_rows(t_s: np.ndarray, names, polys: list, phase: str):
    import pandas as pd

    N, n = len(t_s), len(names)
    ev = [np.stack([p(t_s, nu) for p in polys], axis=1) for nu in (0, 1, 2)]   # (N, n, 4)
    cols = {"t": np.repeat(t_s, n), "drone": np.tile(np.array(names, dtype=object), N)}
    for pre, e in (("", ev[0]), ("v", ev[1]), ("a", ev[2])):
        for k, ax in enumerate("xyz"):
            cols[f"{pre}{ax}"] = e[..., k].ravel()
    cols["yaw"] = ev[0][..., 3].ravel()
    df = pd.DataFrame(cols)
    df["phase"] = phase
    return df


def _payload_rows(plan: LiftPlan, t_rel: np.ndarray, air_m, air_quat, offset_s: float):
    """The planned payload: on the floor, then moved with the lift's law to the air pose."""
    import pandas as pd
    from scipy.spatial.transform import Rotation, Slerp

    from ._plan import _law

    t0, t1 = plan.lift_s
    T = t1 - t0
    s, ds, _ = _law((t_rel - t0) / T)
    if plan.kind == "setdown":
        a, b = np.asarray(air_m, float), plan.ground_payload_m
        qa, qb = np.asarray(air_quat, float), plan.ground_quat
    else:
        a, b = plan.ground_payload_m, np.asarray(air_m, float)
        qa, qb = plan.ground_quat, np.asarray(air_quat, float)
    pos = a + s[:, None] * (b - a)
    vel = (ds / T)[:, None] * (b - a)
    key = Rotation.from_quat(np.stack([qa, qb])[:, [1, 2, 3, 0]])
    R = Slerp([0.0, 1.0], key)(np.clip(s, 0.0, 1.0))
    xyzw = R.as_quat()
    omega = (ds / T)[:, None] * (key[1] * key[0].inv()).as_rotvec()[None, :]
    data = np.column_stack([t_rel + offset_s, pos, xyzw[:, [3, 0, 1, 2]], vel, omega])
    df = pd.DataFrame(data, columns=["t", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy",
                                     "vz", "wx", "wy", "wz"])
    df["segment"] = -1
    df["s"] = s
    df["phase"] = plan.kind
    return df


def add_to_outputs(system: System, mission, folder: str | Path, opts: LiftoffOptions,
                   *, rate_hz: float = 500.0) -> dict:
    """Plan, validate and add the lift-off and set-down to a solve's files in ``folder``.

    Parameters
    ----------
    system : System
    mission : MissionResult
        The verified mission (its first and last formations).
    folder : path
        Where ``solve`` wrote trajectory.csv, payload_trajectory.csv and (if any)
        crazyswarm/<drone>.csv (its staging folder); rewritten in place.
    opts : LiftoffOptions
    rate_hz : float
        Control rate of the validating simulation.

    Returns
    -------
    dict
        The ``liftoff`` section of summary.json (also written to ``liftoff.json``).
    """
    import pandas as pd

    from ..trajectory import read_crazyswarm, write_crazyswarm

    folder = Path(folder)
    names = list(system.names)
    traj = pd.read_csv(folder / "trajectory.csv")
    pay = pd.read_csv(folder / "payload_trajectory.csv")
    t_m = np.unique(traj["t"].to_numpy(float))
    h = float(np.median(np.diff(t_m))) if len(t_m) > 1 else 0.01
    yaw0 = np.array([traj[traj["drone"] == n]["yaw"].iloc[0] for n in names], float)
    yaw1 = np.array([traj[traj["drone"] == n]["yaw"].iloc[-1] for n in names], float)
    from ..simulation import distance_tol

    tol_m = distance_tol(system)       # the mission's trajectory.distance_tol (default 5 mm)
    kw = {**opts.plan_kwargs(), "distance_tol_m": tol_m}
    phases = [("liftoff", plan_liftoff, mission.formations[0], system.waypoints[0], yaw0)]
    if opts.setdown:
        phases.append(("setdown", plan_setdown, mission.formations[-1], system.waypoints[-1],
                       yaw1))
    from ..model import matrix_to_quat

    done = {}
    for kind, planner, f, w, yaw in phases:
        plan = planner(system, f.positions_m, f.references_m, w.position_m, w.rotation,
                       tensions_n=f.tensions_n, **kw)
        polys = to_pieces(plan, yaw, opts.knot_s)
        flown = _sampled(plan, polys)
        fit = float(np.abs(flown.position_m - plan.position_m).max())
        rep = validate(system, flown, f, rate_hz=rate_hz, ground_z_m=opts.ground_z_m,
                       distance_tol_m=tol_m)
        done[kind] = (flown, polys, f, rep, fit)
    lo = done["liftoff"]
    T_lo = float(lo[1][0].x[-1])
    T_m = float(t_m[-1] - t_m[0])
    # trajectory.csv: lift-off samples before the mission's first, set-down after its last
    frames = []
    t_lo = np.arange(0.0, T_lo - 0.5 * h, h)
    frames.append(_frame_rows(t_lo, names, lo[1], "liftoff"))
    mid = traj.copy()
    mid["t"] = mid["t"] + T_lo - t_m[0]
    mid["phase"] = "mission"
    frames.append(mid)
    pay_frames = [_payload_rows(lo[0], t_lo, lo[2].position_m, matrix_to_quat(lo[2].rotation), 0.0)]
    pm = pay.copy()
    pm["t"] = pm["t"] + T_lo - t_m[0]
    pm["phase"] = "mission"
    pay_frames.append(pm)
    t_end = T_lo + T_m
    sd_info = None
    hold = {"hold_s": 0.0, "decay_rate_per_s": None, "reason": "not needed"}
    if "setdown" in done:
        sd = done["setdown"]
        hold = hold_before_setdown(system, sd[2], kw.get("ki_per_s", KI_PER_S))
        if hold["hold_s"] > 0:     # the mission's last references held first
            sd = (sd[0], [_held(p, hold["hold_s"]) for p in sd[1]], *sd[2:])
            done["setdown"] = sd
        T_sd = float(sd[1][0].x[-1])
        t_sd = np.arange(h, T_sd + 0.5 * h, h)
        t_sd[-1] = T_sd
        frames.append(_frame_rows(t_sd, names, sd[1], "setdown").assign(
            t=lambda d: d["t"] + t_end))
        pay_frames.append(_payload_rows(sd[0], t_sd - hold["hold_s"], sd[2].position_m,
                                        matrix_to_quat(sd[2].rotation),
                                        t_end + hold["hold_s"]))
        sd_info = (t_end, T_sd)
    cols = list(traj.columns) + ["phase"]
    atomic_write_csv(folder / "trajectory.csv", pd.concat(frames, ignore_index=True)[cols])
    pcols = list(pay.columns) + ["phase"]
    atomic_write_csv(folder / "payload_trajectory.csv",
                     pd.concat(pay_frames, ignore_index=True)[pcols])
    written_cs = []
    for i, n in enumerate(names):
        path = _cs_path(folder, n)
        if path is None:
            continue
        parts = [lo[1][i], read_crazyswarm(path)]
        if sd_info is not None:
            parts.append(done["setdown"][1][i])
        write_crazyswarm(path, _concat(parts))
        written_cs.append(str(path.relative_to(folder)))
    # where the flight starts and ends, and when slack cables are planned
    lo_plan = lo[0]
    end = done.get("setdown")
    info = {
        "enabled": True, "mission_offset_s": T_lo, "ground_z_m": opts.ground_z_m,
        "liftoff_s": [0.0, T_lo], "mission_s": [T_lo, t_end],
        "setdown_s": [t_end, t_end + sd_info[1]] if sd_info else None,
        "start": {"drones_m": {n: lo_plan.start_drones_m[i].tolist() for i, n in enumerate(names)},
                  "payload_m": lo_plan.ground_payload_m.tolist(),
                  "payload_quat": lo_plan.ground_quat.tolist()},
        "end": None,
        # slack is planned until the lift starts and after the lowering ends (None: open)
        "slack_allowed_s": [[0.0, float(lo_plan.lift_s[0])]],
        "rest_s": _rest_marks(lo_plan, lo[1]),
        "options": dataclasses.asdict(opts), "distance_tol_m": tol_m,
        # the integral loop's references assume K_I = ki K_p: `simulate --ki` must match
        "ki_per_s": kw.get("ki_per_s", KI_PER_S) if system.controller.model == "integral"
        else None,
        "hold_before_setdown": hold,
        "liftoff": {**_report_dict(lo[3]), "fit_error_m": lo[4],
                    "floor_spread_m": lo_plan.spread_m},
    }
    if end is not None:
        sd_plan = end[0]
        info["end"] = {"drones_m": {n: sd_plan.drones_m[-1, i].tolist()
                                    for i, n in enumerate(names)},
                       "payload_m": sd_plan.ground_payload_m.tolist(),
                       "payload_quat": sd_plan.ground_quat.tolist()}
        t_sd0 = t_end + hold["hold_s"]       # the set-down's plan starts after the hold
        info["slack_allowed_s"].append([t_sd0 + float(sd_plan.lift_s[1]), None])   # to the end
        info["rest_s"] += [t_sd0 + x for x in _rest_marks(sd_plan, end[1], hold["hold_s"])]
        info["setdown"] = {**_report_dict(end[3]), "fit_error_m": end[4],
                           "floor_spread_m": end[0].spread_m}
    info["files"] = ["trajectory.csv", "payload_trajectory.csv", *written_cs, LIFTOFF_JSON]
    info["success"] = bool(lo[3].success and (end is None or end[3].success))
    atomic_write_json(folder / LIFTOFF_JSON, info)
    return info


def _cs_path(folder: Path, name: str) -> Path | None:
    from ..trajectory import safe_name

    p = folder / "crazyswarm" / f"{safe_name(name)}.csv"
    return p if p.is_file() else None


def _closest(r: dict) -> str:
    """The closest pair of a phase: planned, or simulated when only the simulation failed."""
    if len(set(r["min_distance_pair"])) < 2:
        return "one drone"
    planned_ok = r["min_distance_m"] >= r["safe_distance_m"] - r.get("distance_tol_m",
                                                                      DISTANCE_TOL_M)
    if r["distance_ok"] or not planned_ok:
        return (f"closest drones {' and '.join(r['min_distance_pair'])} "
                f"{r['min_distance_m']:.3f} m (safe {r['safe_distance_m']:g} m)"
                f"{'' if r['distance_ok'] else ' TOO CLOSE'}")
    return (f"closest drones {' and '.join(r['min_distance_pair'])} {r['min_distance_m']:.3f} m "
            f"planned (safe {r['safe_distance_m']:g} m), simulated "
            f"{' and '.join(r['sim_min_distance_pair'])} {r['sim_min_distance_m']:.3f} m TOO CLOSE")


def report_line(info: dict) -> str:
    """One terminal line per phase: peak tension against the formation's, swing, verdict."""
    lines = []
    for kind in ("liftoff", "setdown"):
        r = info.get(kind)
        if not r:
            continue
        lines.append(f"{kind}: {'ok' if r['success'] else 'FAILED'}; peak tension "
                     f"{r['peak_tension_n']:.3g} N = {r['peak_ratio_of_max']:.2f} x the "
                     f"formation's largest, payload swing {1e3 * r['swing_m']:.1f} mm, tilt "
                     f"{r['tilt_deg']:.2f} deg, cables in turn: "
                     f"{'yes' if r['order_ok'] else 'NO'}, {_closest(r)}, references lead "
                     f"the drones by up to {r.get('reference_lead_m', float('nan')):.3f} m")
        if kind == "setdown" and info.get("hold_before_setdown"):
            hd = info["hold_before_setdown"]
            if hd["decay_rate_per_s"] is not None:
                lines[-1] += (f"; held {hd['hold_s']:g} s at the last waypoint first "
                              f"({hd['reason']})")
    if info.get("ki_per_s") is not None:
        lines.append(f"integral loop: the references assume ki = {info['ki_per_s']:g} "
                     "(formation-opt simulate --ki must match)")
    return "\n".join(lines)
