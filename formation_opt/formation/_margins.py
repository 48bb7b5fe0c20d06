"""Thrust margins a pilot expects: each drone's worst thrust as a fraction of its max_thrust.

Whatever ``constraints.thrust_margin`` allows, a drone above :data:`WARN_FRACTION` (80 %) of
its ``max_thrust`` anywhere (at a waypoint's formation or along the trajectory, quasi-static
thrust plus ``m a``) has little authority left to reject a gust: that is warned about in
summary.json (``thrust_margins``) and on the terminal.
"""

from __future__ import annotations

import numpy as np

from ..model import System
from ._mission import MissionResult

WARN_FRACTION = 0.8
# a drone whose cable carries less than this (N; the optimum puts 0 +- 1e-9 N where a drone
# carries nothing) lifts none of the payload: its cable is slack in flight
UNLOADED_N = 1e-6


def unloaded_drones(system: System, mission: MissionResult) -> dict[str, list[int]]:
    """Drones that carry no load (tension below :data:`UNLOADED_N`) and at which waypoints."""
    out: dict[str, list[int]] = {}
    for k, f in enumerate(mission.formations):
        if f.success:
            for i in np.flatnonzero(np.asarray(f.tensions_n) < UNLOADED_N):
                out.setdefault(system.names[i], []).append(k)
    return out


def _unloaded_warning(system: System, unloaded: dict[str, list[int]]) -> str:
    names = list(unloaded)
    shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)" if len(names) > 8 else "")
    wps = sorted({k for ks in unloaded.values() for k in ks})
    where = (f"waypoint {wps[0]}" if len(wps) == 1 else
             "waypoints " + ", ".join(str(k) for k in wps[:10]) + (", ..." if len(wps) > 10 else ""))
    verb = "carries" if len(names) == 1 else "carry"
    return (f"{shown} {verb} no load at {where} (cable tension 0 N, so the cable is slack in "
            f"flight and a simulation flags it): the team is larger than the payload needs "
            f"there; constraints.min_tension (N) makes every drone lift")


def formation_fractions(system: System, mission: MissionResult) -> dict[str, dict]:
    """Per drone: the largest ``||mu_i|| / max_thrust_i`` over the solved waypoints.

    Returns
    -------
    dict
        ``{drone: {"fraction": f, "waypoint": k}}`` (drones without a solved waypoint omitted).
    """
    out = {}
    cap = system.max_thrusts_n
    for i, name in enumerate(system.names):
        best = None
        for k, f in enumerate(mission.formations):
            if not f.success:
                continue
            frac = float(np.linalg.norm(f.thrusts_n[i]) / cap[i])
            if best is None or frac > best[0]:
                best = (frac, k)
        if best is not None:
            out[name] = {"fraction": best[0], "waypoint": best[1]}
    return out


def margin_summary(system: System, mission: MissionResult,
                   trajectory_fraction: dict | None = None) -> dict:
    """summary.json's ``thrust_margins``: worst fractions, the warning level and warnings."""
    forms = formation_fractions(system, mission)
    traj = dict(trajectory_fraction or {})
    worst = {}
    for n in system.names:
        vals = ([forms[n]["fraction"]] if n in forms else []) + ([traj[n]] if n in traj else [])
        worst[n] = max(vals) if vals else float("nan")
    warnings = []
    for n in system.names:
        if not worst[n] > WARN_FRACTION:
            continue
        where = []
        if n in forms and forms[n]["fraction"] > WARN_FRACTION:
            where.append(f"waypoint {forms[n]['waypoint']}")
        if n in traj and traj[n] > WARN_FRACTION:
            where.append("along the trajectory")
        warnings.append(f"{n} uses {100 * worst[n]:.1f} % of its max_thrust "
                        f"({' and '.join(where)}): above {100 * WARN_FRACTION:.0f} % little "
                        f"authority is left for gusts (constraints.thrust_margin, e.g. 0.8, "
                        f"keeps formations and trajectories below a fraction)")
    unloaded = unloaded_drones(system, mission) if system.constraints.min_tension_n < UNLOADED_N \
        else {}
    if unloaded:
        warnings.append(_unloaded_warning(system, unloaded))
    return {"warn_above": WARN_FRACTION, "thrust_margin": system.constraints.thrust_margin,
            "worst_fraction": worst,
            "formations": forms, "trajectory": traj, "unloaded": unloaded, "warnings": warnings}


def margin_line(summary: dict) -> str:
    """One terminal line with each drone's worst thrust fraction."""
    parts = [f"{n} {100 * f:.0f}%" for n, f in summary["worst_fraction"].items() if f == f]
    if len(parts) > 12:
        order = sorted(summary["worst_fraction"].items(), key=lambda kv: -(kv[1] if kv[1] == kv[1]
                                                                               else -1))
        parts = [f"{n} {100 * f:.0f}%" for n, f in order[:8]] + [f"... ({len(parts) - 8} more)"]
    if not parts:
        return ""
    lim = summary["thrust_margin"]
    txt = "worst thrust / max_thrust: " + ", ".join(parts)
    return txt + (f" (limit {100 * lim:.0f}% by thrust_margin)" if lim < 1 else "")
