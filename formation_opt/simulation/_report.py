"""Judge a simulated flight against the mission's limits and summarise it.

The limits are the mission's own: every pair of drones at least its safe distance apart (less
the trajectory's ``distance_tol``), every commanded thrust within ``max_thrust``, every cable
taut (tension above ``slack_tension_n``), and a flight planned to end on the floor (a set-down)
ending with the payload settled within 20 mm of its planned spot. The payload's tracking error
is otherwise reported, not judged.

A mission whose file leaves ``controller.kp`` or ``kd`` out flies the soft defaults (1 N/m,
1 N s/m; ``Controller.gains_defaulted``): the formations assume a loop that settles, and a
large team on those gains strays from the plan (a 30-drone ring on ``model: integral``: 0.2 to
0.56 m). The report then says so (:func:`default_gains_warning`, in ``warnings`` and at the end
of ``message``), naming the gains, their values and how to set them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..model import DEFAULT_GAIN, System
from ._engine import SimOptions, SimRun
from ._references import References

FLOOR_END_TOL_M = 0.02   # a flight ending on the floor: settled payload within this of the plan
                         # (the lift-off's final-error limit, liftoff PAYLOAD_TOL_M)


@dataclass(frozen=True, eq=False)
class SimReport:
    """The verdict on one simulated flight (the content of ``sim_summary.json``).

    ``success`` is True when no limit was broken; ``status`` is ``within_limits``,
    ``violations`` or ``numerical_error`` (the integration blew up); ``violations`` lists each
    broken limit with its check, drones, first and worst time and value. ``summary["warnings"]``
    lists what the verdict does not judge but the user should know (gains left at their
    defaults, :func:`default_gains_warning`); each is also appended to ``message``.
    """

    success: bool
    status: str
    message: str
    violations: list[dict]
    summary: dict[str, Any] = field(default_factory=dict)
    payload_error_m: np.ndarray | None = None
    payload_angle_deg: np.ndarray | None = None
    plan_payload_m: np.ndarray | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"success": self.success, "status": self.status, "message": self.message,
                **self.summary, "violations": self.violations[:500],
                "n_violations": len(self.violations)}


def default_gains_warning(system: System, ki_per_s: float = 1.0) -> str | None:
    """The warning for a controller flown on default gains, or None when every gain was given.

    Names the gains the mission file left out (``Controller.gains_defaulted``), the value they
    took (:data:`~formation_opt.model.DEFAULT_GAIN` on every axis), the integral ratio ``ki``
    of a ``model: integral`` loop (``K_I = ki K_p``: soft with ``kp``) and where to set them.
    """
    c = system.controller
    if not c.gains_defaulted:
        return None
    unit = {"kp": "N/m", "kd": "N s/m"}
    vals = ", ".join(f"{g} = {DEFAULT_GAIN:g} {unit[g]}" for g in c.gains_defaulted)
    keys = " and ".join(f"controller.{g}" for g in c.gains_defaulted)
    ki = (f", with the integral term K_I = ki K_p at ki = {ki_per_s:g}/s (simulate --ki)"
          if c.model == "integral" else "")
    names = c.defaulted_drones
    who = ("" if not names or len(names) == system.n else
           f" for {', '.join(names[:6])}{', ...' if len(names) > 6 else ''} ({len(names)} of "
           f"{system.n} drones give no value of their own)")
    return (f"{system.source} gives no {keys}: the closed loop flew the soft defaults "
            f"({vals} on every axis{ki}){who}, and the formations assume a loop that settles; "
            f"set {keys} in the mission file (formation-opt tune MISSION --out GAINS.yaml "
            "searches them)")


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [a, b) where ``mask`` is True."""
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _stats(t: np.ndarray, x: np.ndarray) -> dict:
    if x is None or len(x) == 0:
        return {"max": None, "rms": None, "t_max": None}
    k = int(np.argmax(x))
    return {"max": float(x[k]), "rms": float(np.sqrt(np.mean(x ** 2))), "t_max": float(t[k])}


def evaluate(system: System, refs: References, run: SimRun, options: SimOptions, *,
             distance_tol_m: float = 0.005, engine: str = "mujoco") -> SimReport:
    """Check ``run`` against the mission's limits and compute the summary.

    Parameters
    ----------
    system, refs, run, options
        What was simulated and how.
    distance_tol_m : float
        Accepted shortfall below the safe distance (the trajectory's ``distance_tol``).

    Returns
    -------
    SimReport
    """
    from scipy.spatial.transform import Rotation

    t = run.t_s
    n = system.n
    names = system.names
    viol: list[dict] = []

    plan_p, plan_R = refs.payload_at(t)
    perr = np.linalg.norm(run.payload_m - plan_p, axis=1)
    point = system.payload.is_point_mass
    if point:
        ang = None
    else:
        R_sim = Rotation.from_quat(run.payload_quat[:, [1, 2, 3, 0]])
        ang = np.degrees((Rotation.from_matrix(plan_R).inv() * R_sim).magnitude())

    # safe distance, pair by pair
    ds = system.constraints.safe_distance_m
    best = (np.inf, None, None, None)   # margin, i, j, k
    min_d = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(run.drones_m[:, i] - run.drones_m[:, j], axis=1)
            k = int(np.argmin(d))
            min_d = min(min_d, float(d[k]))
            margin = d - ds[i, j]
            if ds[i, j] > 0 and margin[k] < best[0]:
                best = (float(margin[k]), i, j, k)
            for a, b in _runs(margin < -distance_tol_m):
                w = a + int(np.argmin(margin[a:b]))
                viol.append({"check": "safe_distance", "drones": [names[i], names[j]],
                             "t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                             "t_worst_s": float(t[w]), "value": float(d[w]),
                             "limit": float(ds[i, j] - distance_tol_m)})
    # thrust
    umax = system.max_thrusts_n
    for i in range(n):
        un = run.thrust_cmd_norm_n[:, i]
        for a, b in _runs(un > umax[i] * (1 + 1e-9)):
            w = a + int(np.argmax(un[a:b]))
            viol.append({"check": "thrust", "drones": [names[i]], "t_start_s": float(t[a]),
                         "t_end_s": float(t[b - 1]), "t_worst_s": float(t[w]),
                         "value": float(un[w]), "limit": float(umax[i])})
    # slack cables
    slack = []
    blips = 0
    for i in range(n):
        T = run.tension_n[:, i]
        for a, b in _runs(T < options.slack_tension_n):
            ev = {"drone": names[i], "t_start_s": float(t[a]), "t_end_s": float(t[b - 1]),
                  "duration_s": float(t[b - 1] - t[a] + 1.0 / options.rate_hz),
                  "min_tension_n": float(T[a:b].min())}
            if ev["duration_s"] < options.slack_min_s - 1e-12:
                blips += 1
                continue
            if any(a - 1e-9 <= ev["t_start_s"] and ev["t_end_s"] <= b + 1e-9
                   for a, b in refs.slack_allowed_s):
                continue                  # planned: on the floor before the lift-off / after the set-down
            slack.append(ev)
            viol.append({"check": "slack_cable", "drones": [names[i]], "t_start_s": ev["t_start_s"],
                         "t_end_s": ev["t_end_s"], "t_worst_s": ev["t_start_s"],
                         "value": ev["min_tension_n"], "limit": options.slack_tension_n})
    viol.sort(key=lambda v: v["t_start_s"])

    # the settled end, against the last formation (mean over the last 0.5 s, at most the hold)
    avg_s = min(0.5, options.hold_s) if options.hold_s > 0 else 0.0
    tail = t >= t[-1] - avg_s - 1e-12
    q_end = run.drones_m[tail].mean(axis=0)
    p_end = run.payload_m[tail].mean(axis=0)
    derr = np.linalg.norm(q_end - refs.final_drones_m, axis=1)
    final = {
        "averaged_over_s": avg_s, "t_s": float(t[-1]),
        "payload_position_error_m": float(np.linalg.norm(p_end - refs.final_payload_m)),
        "payload_orientation_error_deg": None,
        "drone_position_error_m": {nm: float(e) for nm, e in zip(names, derr)},
        "max_drone_position_error_m": float(derr.max()),
    }
    if refs.final_tension_n is not None:
        terr = np.abs(run.tension_n[tail].mean(axis=0) - refs.final_tension_n)
        final["tension_error_n"] = {nm: float(e) for nm, e in zip(names, terr)}
        final["max_tension_error_n"] = float(terr.max())
    if not point:
        qf = refs.final_payload_quat
        Rf = Rotation.from_quat([qf[1], qf[2], qf[3], qf[0]])
        qe = run.payload_quat[-1]
        final["payload_orientation_error_deg"] = float(np.degrees(
            (Rf.inv() * Rotation.from_quat([qe[1], qe[2], qe[3], qe[0]])).magnitude()))

    # a flight planned to end on the floor (liftoff.json with a set-down: slack allowed to the
    # end): the payload's settled end must be within the lift-off's final-error limit of the
    # planned spot
    if refs.ground_z_m is not None and refs.slack_allowed_s and \
            np.isinf(refs.slack_allowed_s[-1][1]) and \
            final["payload_position_error_m"] > FLOOR_END_TOL_M:
        viol.append({"check": "floor_end", "drones": [], "t_start_s": float(t[-1]),
                     "t_end_s": float(t[-1]), "t_worst_s": float(t[-1]),
                     "value": final["payload_position_error_m"], "limit": FLOOR_END_TOL_M,
                     "payload_m": p_end.tolist(),
                     "planned_payload_m": np.asarray(refs.final_payload_m, float).tolist()})
    duration = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    summary = {
        "engine": {"name": engine, "version": run.engine_version},
        "references": refs.source,
        "controller": {"model": system.controller.model, "feedforward": run.feedforward,
                       "delay_s": (run.delay_steps / options.rate_hz).tolist(),
                       "rate_hz": options.rate_hz},
        "options": {"substeps": options.substeps, "hold_s": options.hold_s,
                    "noise_m": options.noise_m, "perturb_m": options.perturb_m,
                    "seed": options.seed, "wind_n": list(options.wind_n),
                    "thrust_lag_s": options.thrust_lag_s, "ki_per_s": options.ki_per_s,
                    "slack_tension_n": options.slack_tension_n,
                    "slack_min_s": options.slack_min_s},
        "duration_s": duration, "n_steps": int(len(t)),
        "wall_time_s": run.wall_time_s,
        "real_time_factor": duration / run.wall_time_s if run.wall_time_s > 0 else None,
        "payload_position_error_m": _stats(t, perr),
        "payload_orientation_error_deg": _stats(t, ang) if ang is not None else
        {"max": None, "rms": None, "t_max": None, "note": "point-mass payload: no orientation"},
        "min_distance_m": min_d if np.isfinite(min_d) else None,
        "safe_distance_m": None if best[1] is None else float(ds[best[1], best[2]]),
        "min_distance_margin_m": None if best[1] is None else best[0],
        "closest_pair": None if best[1] is None else
        {"drones": [names[best[1]], names[best[2]]], "t_s": float(t[best[3]])},
        "distance_tol_m": distance_tol_m,
        "max_thrust_n": float(run.thrust_cmd_norm_n.max()),
        "max_thrust_per_drone_n": {nm: float(x) for nm, x in
                                   zip(names, run.thrust_cmd_norm_n.max(axis=0))},
        "thrust_limit_n": {nm: float(x) for nm, x in zip(names, umax)},
        "min_tension_n": float(run.tension_n.min()),
        "max_tension_n": float(run.tension_n.max()),
        "max_cable_stretch_m": float((run.cable_length_m - system.cable_lengths_m).max()),
        "slack_events": slack[:500], "n_slack_events": len(slack),
        "n_slack_blips": blips, "slack_min_s": options.slack_min_s,
        "final": final,
    }
    if not run.completed:
        status = "numerical_error"
        msg = (f"the simulation became unstable at t = {t[-1]:.3f} s (NaN or MuJoCo "
               "acceleration warning); the series stop there")
        success = False
    elif viol:
        status, success = "violations", False
        msg = f"{len(viol)} violation(s): " + "; ".join(_describe(v) for v in viol[:5])
        if len(viol) > 5:
            msg += f"; ... ({len(viol) - 5} more)"
    else:
        status, success = "within_limits", True
        e = summary["payload_position_error_m"]
        msg = (f"within limits: min distance {min_d:.4f} m, peak thrust "
               f"{summary['max_thrust_n']:.2f} N, no slack cable; payload error max "
               f"{1e3 * e['max']:.1f} mm at t = {e['t_max']:.2f} s")
    warning = default_gains_warning(system, options.ki_per_s)
    summary["warnings"] = [warning] if warning else []
    if warning:
        msg += f"; warning: {warning}"
    return SimReport(success=success, status=status, message=msg, violations=viol,
                     summary=summary, payload_error_m=perr, payload_angle_deg=ang,
                     plan_payload_m=plan_p)


def _describe(v: dict) -> str:
    who = " / ".join(v["drones"])
    when = (f"at t = {v['t_start_s']:.3f} s" if v["t_end_s"] == v["t_start_s"] else
            f"from t = {v['t_start_s']:.3f} to {v['t_end_s']:.3f} s")
    if v["check"] == "safe_distance":
        return f"safe distance: {who} {v['value']:.4f} m < {v['limit']:.4f} m {when}"
    if v["check"] == "thrust":
        return f"thrust: {who} commanded {v['value']:.2f} N > max_thrust {v['limit']:.2f} N {when}"
    if v["check"] == "floor_end":
        return ("the payload came to rest on the floor at ({}) m, {:.0f} mm from its planned "
                "end spot ({}) m (liftoff.json end.payload_m; accepted {:g} mm)").format(
                    ", ".join(f"{x:.3f}" for x in v["payload_m"]), 1e3 * v["value"],
                    ", ".join(f"{x:.3f}" for x in v["planned_payload_m"]), 1e3 * v["limit"])
    return f"slack cable: {who} {when}"
