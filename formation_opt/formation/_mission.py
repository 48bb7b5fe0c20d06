"""A whole mission: one verified formation per waypoint, warm-started along the path.

The NLP is built once (:class:`FormationSolver`); waypoint k is warm-started from waypoint k-1's
solution and multipliers, compared with one fresh start, and falls back to a seeded multistart
when the warm start fails or lands worse. Among equally good formations the one closest to the
previous waypoint's is kept, so drone identities stay continuous.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from ..core import InputError, Status
from ..model import System
from ._problem import SolverOptions
from ._solver import FormationResult, FormationSolver

AUDIT_RTOL = 1e-5     # a waypoint's cost this close to the audit's best (or below) matches it


@dataclass(frozen=True, eq=False)
class MissionResult:
    """All waypoints of a mission.

    Attributes
    ----------
    success : bool
        Every waypoint solved and verified (``status.success``).
    status : Status
        The first failing waypoint's status; when every waypoint succeeded ``OPTIMAL``, or
        ``OPTIMAL_INACCURATE`` when one of them was solved to reduced accuracy.
    message : str
    formations : list of FormationResult
        One per waypoint, in mission order.
    times_s : ndarray, shape (N,)
        Waypoint times.
    solve_time_s : float
        Wall time for solving the mission (the audit, if any, is not included).
    audit : list of dict or None
        Per waypoint (when requested): best cost of ``audit_starts`` cold random starts and
        whether the mission's answer matches it.
    """

    success: bool
    status: Status
    message: str
    formations: list[FormationResult]
    times_s: np.ndarray
    solve_time_s: float
    audit: list[dict] | None = None

    @property
    def failed(self) -> list[int]:
        return [k for k, f in enumerate(self.formations) if not f.success]


def solve_mission(system: System, options: SolverOptions | None = None, *,
                  solver: FormationSolver | None = None, audit_starts: int = 0,
                  progress: bool = False) -> MissionResult:
    """Solve every waypoint of ``system.waypoints``.

    Parameters
    ----------
    system : System
        Must hold at least one waypoint.
    options : SolverOptions, optional
    solver : FormationSolver, optional
        Reuse an already built solver (it must belong to ``system``).
    audit_starts : int
        When positive, also solve each waypoint from this many cold random starts (a separate
        seeded generator) and record whether the mission's answer equals their best.
    progress : bool
        Show a progress bar (tqdm) on missions with more than a few waypoints.

    Returns
    -------
    MissionResult
    """
    if not isinstance(system, System):
        raise InputError(f"expected a System, got {type(system).__name__}", key="system")
    if not system.waypoints:
        raise InputError("no waypoints to solve", source=system.source, key="mission.waypoints")
    solver = solver or FormationSolver(system, options)
    opts = solver.options
    rng = np.random.default_rng(opts.seed)
    t0 = time.perf_counter()
    out: list[FormationResult] = []
    prev: FormationResult | None = None
    wps = system.waypoints
    bar = _bar(len(wps), progress and len(wps) > 3, "formations")
    for w in wps:
        res = solver.solve(w.position_m, w.rotation, warm=prev if (prev and prev.success) else None,
                           rng=rng)
        out.append(res)
        if res.success:
            prev = res
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    solve_time = time.perf_counter() - t0
    audit = audit_mission(solver, out, audit_starts, seed=opts.seed + 1, progress=progress) \
        if audit_starts > 0 else None
    bad = [k for k, f in enumerate(out) if not f.success]
    if bad:
        k = bad[0]
        msg = (f"{len(bad)} of {len(out)} waypoints failed; waypoint {k} (t = {wps[k].t_s:g} s): "
               f"{out[k].message}")
        status = out[k].status
    else:
        msg = f"all {len(out)} waypoints solved and verified"
        status = (Status.OPTIMAL_INACCURATE if any(f.status is Status.OPTIMAL_INACCURATE for f in out)
                  else Status.OPTIMAL)
    return MissionResult(success=not bad, status=status, message=msg, formations=out,
                         times_s=np.array([w.t_s for w in wps]), solve_time_s=solve_time,
                         audit=audit)


def with_formations(mission: MissionResult, formations: list[FormationResult],
                    rtol: float = AUDIT_RTOL) -> MissionResult:
    """``mission`` with some waypoint formations replaced (the trajectory's arrivals, see
    ``trajectory.waypoint_formations``); the audit entries of the replaced waypoints are
    re-judged against their new cost (``replaced: true``), the others are kept."""
    audit = None
    if mission.audit is not None:
        audit = []
        for a, old, new in zip(mission.audit, mission.formations, formations):
            if new is old:
                audit.append(a)
                continue
            best, cost = a["best_cost_w"], new.cost_w
            finite = bool(np.isfinite(best))
            audit.append({**a, "mission_cost_w": cost, "replaced": True,
                          "matches": bool(finite and cost <= best * (1 + rtol) + 1e-12),
                          "excess_rel": cost / best - 1 if finite else None})
    return replace(mission, formations=list(formations), audit=audit)


def audit_mission(solver: FormationSolver, formations: list[FormationResult], starts: int,
                  seed: int = 1, progress: bool = False, rtol: float = AUDIT_RTOL) -> list[dict]:
    """Compare each waypoint's answer with the best of ``starts`` cold random starts.

    Returns
    -------
    list of dict
        Per waypoint: ``best_cost_w``, ``mission_cost_w``, ``matches`` (mission cost within
        ``rtol`` of the best, or better), ``n_starts`` (``starts``: deprecated, one version),
        ``fraction_at_best`` (how often a single
        random start reaches the best: a measure of how multimodal the waypoint is) and
        ``excess_rel`` (mission cost / best - 1; negative when the mission found better).
    """
    rng = np.random.default_rng(seed)
    out = []
    bar = _bar(len(formations), progress, "audit")
    for f in formations:
        costs = []
        for _ in range(starts):
            r = solver.solve(f.position_m, f.rotation, starts=1, rng=rng)
            costs.append(r.cost_w if r.success else np.inf)
        costs = np.array(costs)
        best = float(costs.min()) if costs.size else np.inf
        mission = f.cost_w if f.success else np.inf
        ok = bool(np.isfinite(best) and mission <= best * (1 + rtol) + 1e-12) or \
            bool(not np.isfinite(best) and not f.success)
        at_best = float(np.mean(costs <= best * (1 + rtol) + 1e-12)) if np.isfinite(best) else 0.0
        excess = mission / best - 1 if np.isfinite(best) and np.isfinite(mission) else None
        out.append({"best_cost_w": best, "mission_cost_w": mission, "matches": ok,
                    "excess_rel": excess,
                    "n_starts": int(starts), "fraction_at_best": at_best,
                    "starts": int(starts)})  # deprecated key (one version): "n_starts"
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return out


def _bar(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="wp", leave=False)
