"""The work of one task, run in a worker process (local pool or Dask worker).

Tasks carry plain data only (mission dicts, arrays, indices), so they pickle to any backend.
Each worker keeps the systems and formation solvers it built in a small cache keyed by the mission
content: a worker that gets several tasks of one system builds its NLP once.
"""

from __future__ import annotations

import json
import time
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from ..core import InputError
from ..model import check_statically_determinate, forward_statics
from ._cases import build, sample_params


@lru_cache(maxsize=16)
def _system(raw_json: str, source: str):
    return build(json.loads(raw_json), source)


@lru_cache(maxsize=16)
def _solver(raw_json: str, source: str, starts: int | None, seed: int, refresh: int):
    from ..formation import (  # CasADi only where formations are solved
        FormationSolver,
        SolverOptions,
    )

    system = _system(raw_json, source)
    return system, FormationSolver(system, SolverOptions(starts=starts, seed=seed,
                                                         refresh_starts=refresh))


def _options(solver_opts: dict) -> tuple:
    return solver_opts.get("starts"), int(solver_opts.get("seed", 0)), int(solver_opts.get("refresh", 1))


def _min_distance(q: np.ndarray) -> float:
    d = np.linalg.norm(q[:, None, :] - q[None, :, :], axis=2)
    return float(d[np.triu_indices(len(q), 1)].min()) if len(q) > 1 else float("inf")


def _formation_row(system, res) -> dict:
    frac = np.linalg.norm(res.thrusts_n, axis=1) / system.max_thrusts_n
    return {"success": bool(res.success), "status": res.status.value, "cost_w": res.cost_w,
            "lower_bound_w": res.lower_bound_w, "gap": res.gap,
            "max_thrust_fraction": float(frac.max()) if res.success else float("nan"),
            "min_distance_m": _min_distance(res.positions_m) if res.success else float("nan"),
            "solve_time_s": res.solve_time_s}


def solve_waypoints(raw: dict, source: str, waypoints: tuple, solver_opts: dict):
    """Solve the formations of ``waypoints`` for one mission, warm-started along the list."""
    system, solver = _solver(json.dumps(raw, sort_keys=True), source, *_options(solver_opts))
    out, prev = [], None
    for k in waypoints:
        w = system.waypoints[k]
        res = solver.solve(w.position_m, w.rotation, warm=prev if prev is not None and prev.success
                           else None)
        out.append((k, res))
        prev = res
    return system, out


def grid_task(raw_list: list, source: str, waypoints: tuple, solver_opts: dict,
              cases: list) -> list[dict]:
    """Formations for each grid point ``cases[i] = (case_id, point)`` with mission ``raw_list[i]``."""
    rows = []
    for raw, (cid, point) in zip(raw_list, cases):
        t0 = time.perf_counter()
        try:
            system, results = solve_waypoints(raw, source, waypoints, solver_opts)
        except ValueError as exc:          # an InputError: this grid point is not a valid team
            rows += [{"case_id": cid, **point, "waypoint": k, "success": False,
                      "status": "invalid_input", "message": str(exc)} for k in waypoints]
            continue
        for k, res in results:
            rows.append({"case_id": cid, **point, "waypoint": k, **_formation_row(system, res),
                         "message": res.message})
        rows[-1]["case_time_s"] = time.perf_counter() - t0
    return rows


def monte_carlo_task(raw: dict, source: str, nominal: list, spec_sigma: dict, seed: int,
                     cases: np.ndarray) -> list[dict]:
    """Forward statics of Monte Carlo ``cases`` flying the nominal references.

    ``nominal``: per waypoint ``(k, references (n, 3), position (3,), rotation (3, 3),
    formation positions (n, 3), tensions (n,))``.
    """
    from ._spec import StudySpec

    system = _system(json.dumps(raw, sort_keys=True), source)
    spec = StudySpec(kind="monte_carlo", mission_raw=raw, mission_source=source, waypoints=(),
                     sigma=spec_sigma, seed=seed)
    params = sample_params(system, spec, np.asarray(cases))
    rows = []
    cap = system.max_thrusts_n
    for k, refs, pos, rot, q0, t0 in nominal:
        e = forward_statics(system, refs, params, initial_rotation=rot,
                            initial_guess={"positions_m": q0, "payload_position_m": pos,
                                           "tensions_n": t0})
        err = np.linalg.norm(e.payload_position_m - pos[None, :], axis=1)
        rel = Rotation.from_matrix(np.einsum("ji,bjk->bik", rot, e.payload_rotation))
        ang = np.degrees(rel.magnitude())
        frac = np.linalg.norm(e.thrusts_n, axis=2) / cap[None, :]
        for b, c in enumerate(cases):
            rows.append({"case": int(c), "waypoint": k, "success": bool(e.success[b]),
                         "status": str(e.status[b]),
                         "payload_position_error_m": float(err[b]),
                         "payload_orientation_error_deg": float(ang[b]),
                         "max_thrust_fraction": float(frac[b].max()),
                         "thrust_margin": float(1.0 - frac[b].max()),
                         "min_tension_n": float(e.tensions_n[b].min()),
                         "n_slack": int(e.slack[b].sum()),
                         "min_distance_m": _min_distance(e.positions_m[b]),
                         "power_w": float(e.power_w[b].sum())})
    return rows


def failure_task(raw_after: dict, source: str, waypoints: tuple, solver_opts: dict, failed: int,
                 failed_name: str, before: list, com_shift_m=(0.0, 0.0, 0.0),
                 distance_tol_m: float = 0.005) -> list[dict]:
    """After drone ``failed`` stops: a new formation of the others, and the rest state they reach
    if they keep their old references (``before``: per waypoint ``(k, references (n, 3),
    position (3,), rotation (3, 3), cost_w)`` of the full team). ``com_shift_m``: where the
    failed team's payload centre of mass moved (payload frame), to compare like with like.
    ``distance_tol_m``: the accepted shortfall below the safe distance at rest (the study's
    ``failure.distance_tol``, by default the mission's ``trajectory.distance_tol``, as
    ``formation-opt simulate``)."""
    rows = []
    try:
        system, results = solve_waypoints(raw_after, source, waypoints, solver_opts)
    except ValueError as exc:
        return [{"failed_drone": failed_name, "waypoint": k, "holdable": False,
                 "status": "invalid_input", "message": str(exc)} for k in waypoints]
    keep = [i for i in range(system.n + 1) if i != failed]
    by_k = {k: (refs, pos, rot, cost) for k, refs, pos, rot, cost in before}
    try:
        check_statically_determinate(system)
        no_rest = None
    except InputError as exc:     # (model 'integral', too many cables: no rest state to find)
        no_rest = f"not computed: {exc.message}"
    for k, res in results:
        refs, pos, rot, cost = by_k[k]
        row = {"failed_drone": failed_name, "waypoint": k, "holdable": bool(res.success),
               "status": res.status.value, "message": res.message,
               "cost_w": res.cost_w if res.success else float("nan"), "cost_before_w": cost}
        tol = {"rest_distance_tol_m": float(distance_tol_m)}
        if no_rest is not None:
            rows.append({**row, "survivable_at_rest": False, "rest_converged": False,
                         "rest_payload_shift_m": float("nan"),
                         "rest_max_thrust_fraction": float("nan"),
                         "rest_min_distance_m": float("nan"), "rest_n_slack": 0, **tol,
                         "rest_broken": no_rest})
            continue
        e = forward_statics(system, np.asarray(refs)[keep], initial_rotation=rot)
        frac = np.linalg.norm(e.thrusts_n[0], axis=1) / system.max_thrusts_n
        ds = system.constraints.safe_distance_m
        iu = np.triu_indices(system.n, 1)
        gap = np.linalg.norm(e.positions_m[0][:, None] - e.positions_m[0][None], axis=2)[iu] - ds[iu]
        dmin_ok = bool(np.all(gap >= -distance_tol_m))   # simulate's test: margin < -tol breaks
        old_com = e.payload_position_m[0] - e.payload_rotation[0] @ np.asarray(com_shift_m, float)
        broke = [what for what, bad in (("not settled", not e.success[0]),
                                        ("thrust", frac.max() > 1.0),
                                        ("safe_distance", not dmin_ok)) if bad]
        rows.append({**row, "survivable_at_rest": not broke,
                     "rest_converged": bool(e.success[0]),
                     "rest_payload_shift_m": float(np.linalg.norm(old_com - pos)),
                     "rest_max_thrust_fraction": float(frac.max()),
                     "rest_min_distance_m": _min_distance(e.positions_m[0]),
                     "rest_n_slack": int(e.slack[0].sum()), **tol, "rest_broken": ", ".join(broke)})
    return rows
