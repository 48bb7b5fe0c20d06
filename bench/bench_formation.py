"""Benchmark: formation-opt's IPOPT formation solver against scipy SLSQP (finite differences).

Both solvers run in the same process, on the same generated systems and payload poses, from the
same initial points (``FormationSolver.random_start``). Every answer of either solver is judged by
``formation_opt.verify_formation`` (independent numpy physics check), never by the solver's own
success flag; costs are recomputed from the returned positions and tensions with
``formation_opt.hover_power``.

Sections
--------
1. comparison, n = 3, 4, 6, 8, 12 (level and tilted payload): cold time per start (raw
   ``solver.nlp.cold`` call), SLSQP time from the same starts, success rates, best-cost
   agreement, speed ratio; warm path of nearby poses (raw ``solver.nlp.warm`` call, full
   ``solver.solve(..., warm=...)``, SLSQP warm-started from its previous answer).
2. scaling, n = 16, 25, 50: IPOPT cold; SLSQP with a wall-time cap.
3. bundled missions (``data/*.yaml`` with a mission): ``solve_mission(audit_starts=50)``, and how
   multimodal the problem is (n = 8: how often a random start stops above the best).

Run ``python bench/bench_formation.py`` (``--quick`` for a short smoke run). Writes
``bench/out/formation.json`` (untracked, so a run leaves the tree clean; ``--json
bench/results/formation.json`` refreshes the recorded result) and prints a table.
"""

from __future__ import annotations

import os

# Single-threaded BLAS/OpenMP for both solvers (set before numpy/casadi load): on a small,
# shared machine multithreaded OpenBLAS contends with other jobs and slows small solves by
# 2-5x, unevenly between the solvers. Override by exporting the variables yourself.
THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
for _v in THREAD_VARS:
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import glob  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import formation_opt as fo  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _slsqp_baseline import SlsqpFormation  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
RTOL_SAME = 1e-6  # two costs within this relative difference are "the same minimum"
REPEAT = 3  # each timed call is repeated (same inputs, deterministic) and the minimum kept


def repeat_min(fn, repeat: int | None = None) -> dict:
    """Run ``fn()`` (returns a dict with ``time_s``) ``repeat`` times; keep the fastest time.

    Every solver here is deterministic for given inputs, so the repeats return the same answer;
    the minimum filters out the time stolen by other jobs on the shared machine.
    """
    k = REPEAT if repeat is None else repeat
    times, cpus = [], []
    for _ in range(max(1, k)):
        r = fn()
        times.append(r["time_s"])
        cpus.append(r.get("cpu_s", float("nan")))
        if r.get("timed_out"):
            break
    r["time_s"] = float(min(times))
    r["cpu_s"] = float(min(cpus))
    r["time_all_s"] = times
    return r

POSES = {
    "level": (np.array([0.0, 0.0, 1.0]), np.zeros(3)),
    "tilted": (np.array([0.0, 0.0, 1.0]), np.array([10.0, -8.0, 25.0])),  # roll, pitch, yaw deg
}


# --------------------------------------------------------------------------- systems
SPACED_FRACTION = 0.5   # layout "spaced": attachment spacing along the ring, in safe distances


def make_system(n: int, *, equal_altitude: bool = False, layout: str = "ring") -> fo.System:
    """n identical drones (0.6 kg, 30 N), cables 1.0-1.5 m, ring payload 0.25 kg per drone.

    ``layout="ring"``: ring radius ``0.3 sqrt(n / 4)`` m (the payload's area grows with n, its
    perimeter only with sqrt(n): at n = 200 the attachments are 0.067 m = 0.1 d apart, and the
    team is near the packing limit of the space its cables reach, see
    ``bench/feasibility_big.py``). ``layout="spaced"``: the radius grows so that neighbouring
    attachments stay ``SPACED_FRACTION`` safe distances apart (0.35 m; at least the "ring"
    radius), a long ring truss carried by many drones.
    """
    if layout not in ("ring", "spaced"):
        raise ValueError(f"layout must be 'ring' or 'spaced', got {layout!r}")
    radius = 0.3 * np.sqrt(n / 4.0)
    if layout == "spaced":
        radius = max(radius, n * SPACED_FRACTION * 0.7 / (2 * np.pi))
    ang = 2 * np.pi * np.arange(n) / n
    lengths = np.linspace(1.0, 1.5, n)
    data = {
        "name": f"generated {layout}, {n} drones",
        "drones": [{"name": f"d{i + 1}", "mass": 0.6, "cable_length": float(lengths[i]),
                    "max_thrust": 30.0, "power_coeff": 1.0} for i in range(n)],
        "payload": {"mass": 0.25 * n,
                    "attachments": [[float(radius * np.cos(a)), float(radius * np.sin(a)), 0.0]
                                    for a in ang]},
        "constraints": {"safe_distance": 0.7, "equal_altitude": equal_altitude},
        "controller": {"model": "integral"},
    }
    return fo.system_from_dict(data, source=f"<generated n={n}>")


def pose_R(rpy) -> np.ndarray:
    return fo.rpy_to_matrix(rpy)


# --------------------------------------------------------------------------- judging
def judge(system: fo.System, pos, R, x) -> tuple[bool, float, dict]:
    """(verified, cost W recomputed in numpy, residuals) of a raw x = [q, T]."""
    n = system.n
    x = np.asarray(x, float).ravel()
    q, T = x[:3 * n].reshape(n, 3), x[3 * n:]
    ver = fo.verify_formation(system, pos, R, q, T)
    if not np.all(np.isfinite(x)):
        return False, float("nan"), ver.residuals
    f = fo.cable_forces(system, q, T, fo.attachment_points(system, pos, R))
    cost = float(fo.hover_power(system, fo.thrust_vectors(system, f)).sum())
    return bool(ver.success), cost, ver.residuals


def nlp_args(solver: fo.FormationSolver, x0, par, lam_g=None, lam_x=None) -> dict:
    kw = dict(x0=x0, p=par, lbx=solver.nlp.lbx, ubx=solver.nlp.ubx, lbg=solver.nlp.lbg,
              ubg=solver.nlp.ubg)
    if lam_g is not None:
        kw.update(lam_g0=lam_g, lam_x0=lam_x)
    return kw


def ipopt_cold(solver, x0, pos, R) -> dict:
    par = solver.problem.parameter(pos, R)
    kw = nlp_args(solver, x0, par)
    c = time.process_time()
    t = time.perf_counter()
    sol = solver.nlp.cold(**kw)
    dt = time.perf_counter() - t
    dc = time.process_time() - c
    st = solver.nlp.cold.stats()
    x = np.asarray(sol["x"]).ravel()
    ok, cost, _ = judge(solver.system, pos, R, x)
    return {"time_s": dt, "cpu_s": dc, "verified": ok, "cost_w": cost,
            "iterations": int(st.get("iter_count", -1)),
            "status": str(st.get("return_status", "")), "x": x,
            "lam_g": np.asarray(sol["lam_g"]).ravel(), "lam_x": np.asarray(sol["lam_x"]).ravel()}


def slsqp_run(sl: SlsqpFormation, x0, pos, R) -> dict:
    r = sl.solve(x0, pos, R)
    if r.timed_out:
        return {"time_s": r.time_s, "cpu_s": r.cpu_s, "verified": False, "cost_w": float("nan"), "iterations": -1,
                "status": r.message, "timed_out": True, "x": r.x}
    ok, cost, _ = judge(sl.system, pos, R, r.x)
    return {"time_s": r.time_s, "cpu_s": r.cpu_s, "verified": ok, "cost_w": cost, "iterations": r.nit,
            "nfev": r.nfev,
            "status": r.message, "scipy_success": r.success_flag, "timed_out": False, "x": r.x}


def best_cost(runs) -> float:
    c = [r["cost_w"] for r in runs if r["verified"]]
    return float(min(c)) if c else float("nan")


def med(v) -> float:
    v = [x for x in v if np.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def strip(runs):
    return [{k: v for k, v in r.items() if k not in ("x", "lam_g", "lam_x")} for r in runs]


# --------------------------------------------------------------------------- section 1
def compare_cold(system, solver, sl, pos, R, starts: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    x0s = [solver.random_start(rng, pos, R) for _ in range(starts)]
    ip = [repeat_min(lambda x0=x0: ipopt_cold(solver, x0, pos, R)) for x0 in x0s]
    sq = [repeat_min(lambda x0=x0: slsqp_run(sl, x0, pos, R)) for x0 in x0s]
    bi, bs = best_cost(ip), best_cost(sq)
    same_start = [abs(a["cost_w"] - b["cost_w"]) <= RTOL_SAME * a["cost_w"]
                  for a, b in zip(ip, sq) if a["verified"] and b["verified"]]
    ti, ts = med([r["time_s"] for r in ip]), med([r["time_s"] for r in sq])
    return {
        "starts": starts,
        "ipopt_cold_median_s": ti,
        "ipopt_cold_max_s": float(max(r["time_s"] for r in ip)),
        "ipopt_iterations_median": med([r["iterations"] for r in ip]),
        "slsqp_median_s": ts,
        "slsqp_max_s": float(max(r["time_s"] for r in sq)),
        "slsqp_iterations_median": med([r["iterations"] for r in sq]),
        "ipopt_success_rate": float(np.mean([r["verified"] for r in ip])),
        "slsqp_success_rate": float(np.mean([r["verified"] for r in sq])),
        "slsqp_claimed_but_unverified": int(sum(bool(r.get("scipy_success")) and not r["verified"] for r in sq)),
        "ipopt_best_cost_w": bi,
        "slsqp_best_cost_w": bs,
        "best_cost_rel_diff": float((bs - bi) / bi) if np.isfinite(bi) and np.isfinite(bs) else float("nan"),
        "same_minimum_same_start_fraction": float(np.mean(same_start)) if same_start else float("nan"),
        "ipopt_at_own_best_fraction": float(np.mean([r["verified"] and r["cost_w"] <= bi * (1 + RTOL_SAME) for r in ip])) if np.isfinite(bi) else 0.0,
        "speed_ratio_slsqp_over_ipopt": ts / ti if ti > 0 else float("nan"),
        "ipopt_cold_cpu_median_s": med([r["cpu_s"] for r in ip]),
        "slsqp_cpu_median_s": med([r["cpu_s"] for r in sq]),
        "speed_ratio_cpu": med([r["cpu_s"] for r in sq]) / med([r["cpu_s"] for r in ip]),
        "per_start_ratio_median": med([b["time_s"] / a["time_s"] for a, b in zip(ip, sq)]),
        "ipopt_runs": strip(ip),
        "slsqp_runs": strip(sq),
    }


def path_poses(steps: int):
    """Nearby poses: 2 cm / step in x, 1 cm in y, 0.5 deg roll and pitch, 1 deg yaw per step."""
    out = []
    for k in range(steps + 1):
        pos = np.array([0.02 * k, 0.01 * k, 1.0 + 0.002 * k])
        out.append((pos, pose_R([0.5 * k, 0.5 * k, 1.0 * k])))
    return out


def warm_path(system, solver, sl, steps: int, seed: int) -> dict:
    poses = path_poses(steps)
    pos0, R0 = poses[0]
    first = solver.solve(pos0, R0, rng=np.random.default_rng(seed))
    if not first.success:
        return {"error": f"first waypoint failed: {first.message}"}
    # (a) raw nlp.warm calls, chained from the previous raw answer and multipliers
    raw_t, raw_c, raw_ok, raw_it, raw_cost = [], [], [], [], []
    x, lg, lx = first.x, first.lam_g, first.lam_x
    for pos, R in poses[1:]:
        par = solver.problem.parameter(pos, R)
        kw = nlp_args(solver, x, par, lg, lx)
        ts, cs = [], []
        for _ in range(max(1, REPEAT)):
            c = time.process_time()
            t = time.perf_counter()
            sol = solver.nlp.warm(**kw)
            ts.append(time.perf_counter() - t)
            cs.append(time.process_time() - c)
        raw_t.append(min(ts))
        raw_c.append(min(cs))
        st = solver.nlp.warm.stats()
        x = np.asarray(sol["x"]).ravel()
        lg, lx = np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()
        ok, cost, _ = judge(system, pos, R, x)
        raw_ok.append(ok)
        raw_it.append(int(st.get("iter_count", -1)))
        raw_cost.append(cost)
    # (b) full solver.solve(..., warm=prev): warm + fresh comparison start(s) + verification
    full_t, full_c, full_ok, full_multi, full_cost, full_tried = [], [], [], 0, [], []
    prev = first
    rng = np.random.default_rng(seed + 1)
    for pos, R in poses[1:]:
        state = rng.bit_generator.state
        ts, cs = [], []
        for _ in range(max(1, REPEAT)):
            rng.bit_generator.state = state  # same fresh start in every repeat
            c = time.process_time()
            t = time.perf_counter()
            res = solver.solve(pos, R, warm=prev, rng=rng)
            ts.append(time.perf_counter() - t)
            cs.append(time.process_time() - c)
        full_t.append(min(ts))
        full_c.append(min(cs))
        ok = bool(res.success) and fo.verify_formation(system, pos, R, res.positions_m, res.tensions_n).success
        full_ok.append(ok)
        full_tried.append(int(res.n_starts))
        full_multi += int(res.origin == "multistart")
        full_cost.append(float(res.cost_w))
        if res.success:
            prev = res
    # (b') the same without the fresh comparison start: solve(..., refresh=0) (pure continuation);
    # falls back to SolverOptions(refresh_starts=0) on versions without the keyword
    nofresh_t, nofresh_c, nofresh_ok = [], [], []
    prev0 = first
    rng0 = np.random.default_rng(seed + 1)
    solver0, kw0 = solver, {"refresh": 0}
    for pos, R in poses[1:]:
        state = rng0.bit_generator.state
        ts, cs = [], []
        for _ in range(max(1, REPEAT)):
            rng0.bit_generator.state = state
            c = time.process_time()
            t = time.perf_counter()
            try:
                res = solver0.solve(pos, R, warm=prev0, rng=rng0, **kw0)
            except TypeError:
                solver0, kw0 = fo.FormationSolver(system, fo.SolverOptions(
                    seed=solver.options.seed, refresh_starts=0)), {}
                c = time.process_time()
                t = time.perf_counter()
                res = solver0.solve(pos, R, warm=prev0, rng=rng0)
            ts.append(time.perf_counter() - t)
            cs.append(time.process_time() - c)
        nofresh_t.append(min(ts))
        nofresh_c.append(min(cs))
        nofresh_ok.append(bool(res.success) and fo.verify_formation(
            system, pos, R, res.positions_m, res.tensions_n).success)
        if res.success:
            prev0 = res
    # (c) SLSQP warm-started from its previous answer (first from the same IPOPT first answer)
    sq_t, sq_c, sq_ok, sq_cost = [], [], [], []
    xs = first.x
    for pos, R in poses[1:]:
        r = repeat_min(lambda xs=xs, pos=pos, R=R: slsqp_run(sl, xs, pos, R))
        sq_t.append(r["time_s"])
        sq_c.append(r["cpu_s"])
        sq_ok.append(r["verified"])
        sq_cost.append(r["cost_w"])
        if r["verified"]:
            xs = r["x"]
    rel = [abs(a - b) / a for a, b in zip(full_cost, sq_cost) if np.isfinite(a) and np.isfinite(b)]
    raw_med = med(raw_t)
    return {
        "waypoints": steps,
        "raw_warm_median_s": raw_med,
        "raw_warm_max_s": float(max(raw_t)),
        "raw_warm_iterations_median": med(raw_it),
        "raw_warm_success_rate": float(np.mean(raw_ok)),
        "solve_warm_median_s": med(full_t),
        "solve_warm_max_s": float(max(full_t)),
        "solve_warm_success_rate": float(np.mean(full_ok)),
        "solve_warm_multistart_fallbacks": full_multi,
        "solve_warm_starts_tried_median": med(full_tried),
        "solve_warm_refresh0_median_s": med(nofresh_t) if nofresh_t else float("nan"),
        "solve_warm_refresh0_max_s": float(max(nofresh_t)) if nofresh_t else float("nan"),
        "solve_warm_refresh0_success_rate": float(np.mean(nofresh_ok)) if nofresh_ok else float("nan"),
        "slsqp_warm_median_s": med(sq_t),
        "slsqp_warm_success_rate": float(np.mean(sq_ok)),
        "raw_vs_solve_cost_max_rel_diff": float(max(abs(a - b) / b for a, b in zip(raw_cost, full_cost)
                                                    if np.isfinite(a) and np.isfinite(b)) if full_cost else float("nan")),
        "slsqp_vs_solve_cost_median_rel_diff": med(rel),
        "speed_ratio_slsqp_warm_over_raw_warm": med(sq_t) / raw_med if raw_med > 0 else float("nan"),
        "speed_ratio_slsqp_warm_over_solve_warm": med(sq_t) / med(full_t),
        "cpu": {"raw_warm_median_s": med(raw_c), "solve_warm_median_s": med(full_c),
                "solve_warm_refresh0_median_s": med(nofresh_c), "slsqp_warm_median_s": med(sq_c)},
    }


# --------------------------------------------------------------------------- section 2
def scaling(n: int, starts: int, slsqp_starts: int, cap_s: float, seed: int) -> dict:
    system = make_system(n)
    t = time.perf_counter()
    solver = fo.FormationSolver(system, fo.SolverOptions(seed=seed))
    build = time.perf_counter() - t
    pos, rpy = POSES["level"]
    R = pose_R(rpy)
    rng = np.random.default_rng(seed)
    x0s = [solver.random_start(rng, pos, R) for _ in range(max(starts, slsqp_starts))]
    rep = REPEAT if n <= 25 else 1  # n = 50: one timing per start (each takes seconds)
    ip = [repeat_min(lambda x0=x0: ipopt_cold(solver, x0, pos, R), rep) for x0 in x0s[:starts]]
    sl = SlsqpFormation(system, time_cap_s=cap_s)
    sq = [repeat_min(lambda x0=x0: slsqp_run(sl, x0, pos, R), rep if n <= 16 else 1)
          for x0 in x0s[:slsqp_starts]]
    out = {
        "n": n, "nx": 4 * n, "ng": int(solver.nlp.lbg.size), "build_s": build, "starts": starts,
        "ipopt_repeats": rep, "slsqp_repeats": rep if n <= 16 else 1,
        "ipopt_cold_median_s": med([r["time_s"] for r in ip]),
        "ipopt_cold_cpu_median_s": med([r["cpu_s"] for r in ip]),
        "slsqp_cpu_median_s": med([r["cpu_s"] for r in sq]),
        "ipopt_cold_min_s": float(min(r["time_s"] for r in ip)),
        "ipopt_cold_max_s": float(max(r["time_s"] for r in ip)),
        "ipopt_iterations_median": med([r["iterations"] for r in ip]),
        "ipopt_success_rate": float(np.mean([r["verified"] for r in ip])),
        "ipopt_best_cost_w": best_cost(ip),
        "slsqp_starts": slsqp_starts, "slsqp_cap_s": cap_s,
        "slsqp_timed_out": int(sum(r.get("timed_out", False) for r in sq)),
        # a timed-out run counts with its (capped) time: the median is then a lower bound
        "slsqp_median_s": med([r["time_s"] for r in sq]),
        "slsqp_median_is_lower_bound": bool(any(r.get("timed_out") for r in sq)),
        "slsqp_success_rate": float(np.mean([r["verified"] for r in sq])) if sq else float("nan"),
        "slsqp_best_cost_w": best_cost(sq) if sq else float("nan"),
        "ipopt_runs": strip(ip), "slsqp_runs": strip(sq),
    }
    # timing breakdown of one cold IPOPT solve (where the time goes)
    st = solver.nlp.cold.stats()
    out["ipopt_last_stats"] = {k: float(v) for k, v in st.items()
                               if k.startswith("t_wall_") or k.startswith("n_call_")}
    return out


# --------------------------------------------------------------------------- section 3
def missions(audit_starts: int) -> list[dict]:
    out = []
    for path in sorted(glob.glob(str(ROOT / "data" / "*.yaml"))):
        system = fo.load_system(path)
        if not system.waypoints:
            continue
        t = time.perf_counter()
        mres = fo.solve_mission(system, audit_starts=audit_starts)
        dt = time.perf_counter() - t
        wps = []
        for k, (w, f, a) in enumerate(zip(system.waypoints, mres.formations, mres.audit)):
            ver = fo.verify_formation(system, w.position_m, w.rotation, f.positions_m, f.tensions_n) \
                if f.success else None
            wps.append({"waypoint": k, "t": w.t_s, "mission_cost_w": a["mission_cost_w"],
                        "best_of_starts_cost_w": a["best_cost_w"], "matches": bool(a["matches"]),
                        "fraction_at_best": a["fraction_at_best"],
                        "mission_verified": bool(ver.success) if ver else False,
                        "mission_solve_s": f.solve_time_s, "origin": f.origin,
                        "starts_tried": f.n_starts})
        out.append({"file": os.path.relpath(path, ROOT), "n": system.n, "waypoints": len(wps),
                    "audit_starts": audit_starts, "success": bool(mres.success),
                    "all_match": all(w["matches"] for w in wps),
                    "mission_solve_s": mres.solve_time_s, "with_audit_s": dt, "per_waypoint": wps})
    return out


def multimodality(system, solver, poses, starts: int, seed: int) -> list[dict]:
    """Classify single random cold starts: at the best / verified but above it / failed."""
    out = []
    rng = np.random.default_rng(seed)
    for label, pos, R in poses:
        runs = [ipopt_cold(solver, solver.random_start(rng, pos, R), pos, R) for _ in range(starts)]
        b = best_cost(runs)
        at = [r["verified"] and r["cost_w"] <= b * (1 + RTOL_SAME) for r in runs]
        above = [r["verified"] and r["cost_w"] > b * (1 + RTOL_SAME) for r in runs]
        excess = [(r["cost_w"] - b) / b for r, ab in zip(runs, above) if ab]
        distinct = len({round(r["cost_w"] / b, 6) for r in runs if r["verified"]})
        out.append({"pose": label, "starts": starts, "best_cost_w": b,
                    "fraction_at_best": float(np.mean(at)),
                    "fraction_above_best": float(np.mean(above)),
                    "fraction_failed": float(np.mean([not r["verified"] for r in runs])),
                    "excess_median_rel": med(excess), "excess_max_rel": float(max(excess)) if excess else 0.0,
                    "distinct_minima": distinct})
    return out


# --------------------------------------------------------------------------- reporting
def fmt_ms(s) -> str:
    if s is None or not np.isfinite(s):
        return "-"
    return f"{s * 1e3:.1f}" if s < 10 else f"{s * 1e3:.0f}"


def machine_info() -> dict:
    import casadi
    import scipy
    try:
        head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = bool(subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "formation_opt"],
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except Exception:  # pragma: no cover
        head, dirty = "", True
    h = hashlib.sha256()
    for p in sorted((ROOT / "formation_opt").glob("*.py")):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    return {"date_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()), "nproc": os.cpu_count(),
            "python": platform.python_version(), "casadi": casadi.__version__, "scipy": scipy.__version__,
            "numpy": np.__version__, "platform": platform.platform(), "git_head": head,
            "formation_opt_dirty": dirty, "formation_opt_sha256": h.hexdigest()[:16],
            "loadavg_at_start": list(load), "shared_machine": True,
            "threads": {v: os.environ.get(v) for v in THREAD_VARS}}


def print_tables(R: dict) -> str:
    lines = []
    p = lines.append
    p("== 1. IPOPT (formation-opt) vs SLSQP (finite differences), same starts; times in ms ==")
    p(f"{'n':>3} {'pose':<7} {'ipopt cold':>10} {'slsqp':>8} {'ratio':>6} {'cpu ratio':>9} {'ok ip/sq':>9} "
      f"{'best ip W':>10} {'best sq W':>10} {'rel diff':>9} {'ip@best':>7} {'same min':>8}")
    for row in R["comparison"]:
        for pose, c in row["cold"].items():
            p(f"{row['n']:>3} {pose:<7.7} {fmt_ms(c['ipopt_cold_median_s']):>10} {fmt_ms(c['slsqp_median_s']):>8} "
              f"{c['speed_ratio_slsqp_over_ipopt']:>6.1f} {c['speed_ratio_cpu']:>9.1f} "
              f"{c['ipopt_success_rate']:>4.0%}/{c['slsqp_success_rate']:<4.0%} "
              f"{c['ipopt_best_cost_w']:>10.4f} {c['slsqp_best_cost_w']:>10.4f} {c['best_cost_rel_diff']:>9.1e} "
              f"{c['ipopt_at_own_best_fraction']:>7.0%} {c['same_minimum_same_start_fraction']:>8.0%}")
    if R.get("bundled"):
        p("")
        p("== 1c. bundled examples, first waypoint, same comparison (cold, same starts; ms) ==")
        p(f"{'file':<26} {'n':>3} {'ipopt cold':>10} {'slsqp':>8} {'ratio':>6} {'cpu ratio':>9} {'ok ip/sq':>9} "
          f"{'best ip W':>10} {'best sq W':>10} {'rel diff':>9} {'same min':>8}")
        for b in R["bundled"]:
            c = b["cold"]
            p(f"{b['file']:<26} {b['n']:>3} {fmt_ms(c['ipopt_cold_median_s']):>10} {fmt_ms(c['slsqp_median_s']):>8} "
              f"{c['speed_ratio_slsqp_over_ipopt']:>6.1f} {c['speed_ratio_cpu']:>9.1f} "
              f"{c['ipopt_success_rate']:>4.0%}/{c['slsqp_success_rate']:<4.0%} "
              f"{c['ipopt_best_cost_w']:>10.4f} {c['slsqp_best_cost_w']:>10.4f} {c['best_cost_rel_diff']:>9.1e} "
              f"{c['same_minimum_same_start_fraction']:>8.0%}")
    p("")
    p("== 1b. warm path of nearby poses, per waypoint (median ms) ==")
    p(f"{'n':>3} {'wps':>4} {'raw warm':>9} {'it':>4} {'solve(warm)':>11} {'fallbk':>6} {'refresh=0':>9} {'slsqp warm':>10} "
      f"{'ok raw/solve/sq':>16} {'sq/raw':>7} {'sq/solve':>8} | cpu: {'raw':>5} {'solve':>6} {'refr0':>6} {'slsqp':>6}")
    for row in R["comparison"]:
        w = row["warm"]
        if "error" in w:
            p(f"{row['n']:>3}  {w['error']}")
            continue
        p(f"{row['n']:>3} {w['waypoints']:>4} {fmt_ms(w['raw_warm_median_s']):>9} {w['raw_warm_iterations_median']:>4.0f} "
          f"{fmt_ms(w['solve_warm_median_s']):>11} {w['solve_warm_multistart_fallbacks']:>6} "
          f"{fmt_ms(w['solve_warm_refresh0_median_s']):>9} "
          f"{fmt_ms(w['slsqp_warm_median_s']):>10} "
          f"{w['raw_warm_success_rate']:>5.0%}/{w['solve_warm_success_rate']:.0%}/{w['slsqp_warm_success_rate']:.0%} "
          f"{w['speed_ratio_slsqp_warm_over_raw_warm']:>7.1f} {w['speed_ratio_slsqp_warm_over_solve_warm']:>8.1f} |      "
          f"{fmt_ms(w['cpu']['raw_warm_median_s']):>5} {fmt_ms(w['cpu']['solve_warm_median_s']):>6} "
          f"{fmt_ms(w['cpu']['solve_warm_refresh0_median_s']):>6} {fmt_ms(w['cpu']['slsqp_warm_median_s']):>6}")
    p("")
    p("== 2. scaling, level payload, cold (ms) ==")
    p(f"{'n':>3} {'nx':>4} {'ng':>5} {'build':>7} {'ipopt med':>9} {'cpu':>7} {'min-max':>13} {'it':>4} {'ok':>4} "
      f"{'slsqp med':>20} {'sq ok':>5} {'best ip W':>10} {'best sq W':>10}")
    for s in R["scaling"]:
        sq = "-" if not s["slsqp_starts"] else (
            f"TO>{s['slsqp_cap_s']:g}s x{s['slsqp_timed_out']}" if s["slsqp_timed_out"] == s["slsqp_starts"]
            else (">=" if s["slsqp_timed_out"] else "") + fmt_ms(s["slsqp_median_s"])
            + (f" ({s['slsqp_timed_out']} TO>{s['slsqp_cap_s']:g}s)" if s["slsqp_timed_out"] else ""))
        p(f"{s['n']:>3} {s['nx']:>4} {s['ng']:>5} {fmt_ms(s['build_s']):>7} {fmt_ms(s['ipopt_cold_median_s']):>9} "
          f"{fmt_ms(s['ipopt_cold_cpu_median_s']):>7} "
          f"{fmt_ms(s['ipopt_cold_min_s']) + '-' + fmt_ms(s['ipopt_cold_max_s']):>13} {s['ipopt_iterations_median']:>4.0f} "
          f"{s['ipopt_success_rate']:>4.0%} {sq:>20} "
          f"{(s['slsqp_success_rate'] if s['slsqp_starts'] else float('nan')):>5.0%} "
          f"{s['ipopt_best_cost_w']:>10.3f} {s['slsqp_best_cost_w']:>10.3f}")
    p("")
    p("== 3. bundled missions: solve_mission(audit_starts) vs best of the audit's random starts ==")
    p(f"{'file':<26} {'wp':>3} {'mission W':>11} {'best W':>11} {'match':>5} {'at best':>7} {'origin':>10}")
    for m in R["missions"]:
        for w in m["per_waypoint"]:
            p(f"{m['file']:<26} {w['waypoint']:>3} {w['mission_cost_w']:>11.5f} {w['best_of_starts_cost_w']:>11.5f} "
              f"{'yes' if w['matches'] else 'NO':>5} {w['fraction_at_best']:>7.0%} {w['origin']:>10}")
    p("")
    p("== 3b. multimodality at n = 8: single random cold starts (IPOPT) ==")
    p(f"{'system':<22} {'pose':<10} {'starts':>6} {'at best':>7} {'above':>6} {'failed':>6} "
      f"{'excess med':>10} {'excess max':>10} {'minima':>6}")
    for sysname, rows in R["multimodality"].items():
        for r in rows:
            p(f"{sysname:<22} {r['pose']:<10} {r['starts']:>6} {r['fraction_at_best']:>7.0%} "
              f"{r['fraction_above_best']:>6.0%} {r['fraction_failed']:>6.0%} {r['excess_median_rel']:>10.2e} "
              f"{r['excess_max_rel']:>10.2e} {r['distinct_minima']:>6}")
    p("")
    p("== targets ==")
    for t in R["targets"]:
        p(f"[{'MET' if t['met'] else 'NOT MET'}] {t['target']}: {t['measured']}")
    return "\n".join(lines)


def targets(R: dict) -> list[dict]:
    out = []
    c3 = next((r for r in R["comparison"] if r["n"] == 3), None)
    if c3 and "error" not in c3["warm"]:
        w = c3["warm"]
        out.append({"target": "warm per-waypoint solve <= 2 ms at n = 3 (solver.solve(warm=...))",
                    "met": w["solve_warm_median_s"] <= 2e-3,
                    "measured": f"solve(warm) median {w['solve_warm_median_s'] * 1e3:.2f} ms "
                                f"(max {w['solve_warm_max_s'] * 1e3:.2f} ms; CPU median "
                                f"{w['cpu']['solve_warm_median_s'] * 1e3:.2f} ms)"})
        out.append({"target": "warm per-waypoint solve <= 2 ms at n = 3 with solve(warm=..., refresh=0)",
                    "met": w["solve_warm_refresh0_median_s"] <= 2e-3,
                    "measured": f"median {w['solve_warm_refresh0_median_s'] * 1e3:.2f} ms "
                                f"(max {w['solve_warm_refresh0_max_s'] * 1e3:.2f} ms; CPU median "
                                f"{w['cpu']['solve_warm_refresh0_median_s'] * 1e3:.2f} ms)"})
        out.append({"target": "warm per-waypoint raw IPOPT call <= 2 ms at n = 3 (nlp.warm only)",
                    "met": w["raw_warm_median_s"] <= 2e-3,
                    "measured": f"{w['raw_warm_median_s'] * 1e3:.2f} ms median "
                                f"(CPU {w['cpu']['raw_warm_median_s'] * 1e3:.2f} ms)"})
    big = [r for r in R["comparison"] if r["n"] >= 6]
    if big:
        ratios = {f"n={r['n']} {pose}": c["speed_ratio_slsqp_over_ipopt"] for r in big for pose, c in r["cold"].items()}
        for b in R.get("bundled", []):
            if b["n"] >= 6:
                ratios[f"{Path(b['file']).stem} wp0"] = b["cold"]["speed_ratio_slsqp_over_ipopt"]
        for s in R["scaling"]:
            if s["slsqp_starts"]:
                key = f"n={s['n']} level" + (" (lower bound, SLSQP timed out)" if s["slsqp_median_is_lower_bound"] else "")
                ratios[key] = s["slsqp_median_s"] / s["ipopt_cold_median_s"]
        out.append({"target": ">= 20x faster than SLSQP for n >= 6 (cold, same starts, median/median)",
                    "met": all(v >= 20 for v in ratios.values()),
                    "measured": ", ".join(f"{k}: {v:.1f}x" for k, v in ratios.items())})
        cr = {f"n={r['n']} {pose}": c["speed_ratio_cpu"] for r in big for pose, c in r["cold"].items()}
        for s in R["scaling"]:
            if s["slsqp_starts"]:
                key = f"n={s['n']} level" + (" (lower bound, SLSQP timed out)" if s["slsqp_median_is_lower_bound"] else "")
                cr[key] = s["slsqp_cpu_median_s"] / s["ipopt_cold_cpu_median_s"]
        out.append({"target": ">= 20x faster than SLSQP for n >= 6 (cold, same starts, CPU time)",
                    "met": all(v >= 20 for v in cr.values()),
                    "measured": ", ".join(f"{k}: {v:.1f}x" for k, v in cr.items())})
        wr = {f"n={r['n']}": r["warm"].get("speed_ratio_slsqp_warm_over_solve_warm", float("nan")) for r in big}
        w0 = {f"n={r['n']}": r["warm"]["slsqp_warm_median_s"] / r["warm"]["solve_warm_refresh0_median_s"]
              for r in big if np.isfinite(r["warm"].get("solve_warm_refresh0_median_s", float("nan")))}
        out.append({"target": ">= 20x faster than SLSQP for n >= 6 (warm path: SLSQP warm vs solve(warm), default refresh)",
                    "met": all(v >= 20 for v in wr.values()),
                    "measured": ", ".join(f"{k}: {v:.1f}x" for k, v in wr.items())})
        out.append({"target": ">= 20x faster than SLSQP for n >= 6 (warm path: SLSQP warm vs solve(warm, refresh=0))",
                    "met": bool(w0) and all(v >= 20 for v in w0.values()),
                    "measured": ", ".join(f"{k}: {v:.1f}x" for k, v in w0.items())})
    s50 = next((s for s in R["scaling"] if s["n"] == 50), None)
    if s50:
        out.append({"target": "n = 50 cold solve <= 1 s (one start, raw nlp.cold call)",
                    "met": s50["ipopt_cold_median_s"] <= 1.0,
                    "measured": f"median {s50['ipopt_cold_median_s']:.2f} s (CPU {s50['ipopt_cold_cpu_median_s']:.2f} s) "
                                f"over {s50['starts']} starts "
                                f"(min {s50['ipopt_cold_min_s']:.2f}, max {s50['ipopt_cold_max_s']:.2f}), "
                                f"{s50['ipopt_iterations_median']:.0f} iterations"})
    if R["missions"]:
        bad = [(m["file"], w["waypoint"]) for m in R["missions"] for w in m["per_waypoint"] if not w["matches"]]
        out.append({"target": f"mission answers = best of {R['missions'][0]['audit_starts']} random starts on every bundled example",
                    "met": not bad,
                    "measured": "all waypoints match" if not bad else "mismatch at " + ", ".join(f"{f} wp {k}" for f, k in bad)})
    return out


def to_jsonable(o):
    if isinstance(o, dict):
        return {k: to_jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [to_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return None if not np.isfinite(o) else float(o)
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return to_jsonable(o.tolist())
    return o


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short smoke run (fewer sizes and starts)")
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "formation.json"),
                    help="results file (default bench/out/formation.json, untracked; give "
                         "bench/results/formation.json to refresh the recorded run)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=None,
                    help="timing repeats per call, minimum kept (default 3; --quick: 1)")
    ap.add_argument("--slsqp-cap", type=float, default=None, help="SLSQP wall-time cap per start, s")
    a = ap.parse_args(argv)
    if a.quick:
        sizes, starts, steps = [3, 6], 3, 5
        scal, scal_starts, scal_sq, cap = [16], 2, {16: 1}, a.slsqp_cap or 20.0
        audit, mm_starts = 10, 10
    else:
        sizes, starts, steps = [3, 4, 6, 8, 12], 10, 20
        scal, scal_starts, scal_sq, cap = [16, 25, 50], 5, {16: 3, 25: 3, 50: 2}, a.slsqp_cap or 60.0
        audit, mm_starts = 50, 50
    global REPEAT
    REPEAT = a.repeat if a.repeat is not None else (1 if a.quick else 3)
    t_all = time.perf_counter()
    R: dict = {"meta": machine_info(), "command": " ".join(["python", "bench/bench_formation.py"]
                                                          + list(sys.argv[1:] if argv is None else argv)),
               "settings": {"sizes": sizes, "cold_starts": starts, "warm_waypoints": steps,
                            "scaling_sizes": scal, "scaling_starts": scal_starts,
                            "scaling_slsqp_starts": scal_sq, "slsqp_cap_s": cap, "audit_starts": audit,
                            "multimodality_starts": mm_starts, "seed": a.seed,
                            "timing_repeats": REPEAT,
                            "poses": {k: {"position": v[0].tolist(), "rpy_deg": v[1].tolist()} for k, v in POSES.items()},
                            "slsqp": {"ftol": 1e-9, "maxiter": 500, "jac": "2-point finite differences (scipy default)"},
                            "ipopt": "formation-opt defaults (SolverOptions())",
                            "same_minimum_rtol": RTOL_SAME}}
    R["comparison"] = []
    for n in sizes:
        system = make_system(n)
        solver = fo.FormationSolver(system, fo.SolverOptions(seed=a.seed))
        sl = SlsqpFormation(system, time_cap_s=cap)
        row = {"n": n, "cold": {}}
        for k, (pose, (pos, rpy)) in enumerate(POSES.items()):
            row["cold"][pose] = compare_cold(system, solver, sl, pos, pose_R(rpy), starts, a.seed + 100 * n + k)
        row["warm"] = warm_path(system, solver, sl, steps, a.seed + 7)
        R["comparison"].append(row)
        print(f"  section 1: n = {n} done ({time.perf_counter() - t_all:.0f} s)", file=sys.stderr, flush=True)
    R["bundled"] = []
    for path in sorted(glob.glob(str(ROOT / "data" / "*.yaml"))):
        system = fo.load_system(path)
        if not system.waypoints:
            continue
        w = system.waypoints[0]
        solver = fo.FormationSolver(system, fo.SolverOptions(seed=a.seed))
        sl = SlsqpFormation(system, time_cap_s=cap)
        R["bundled"].append({"file": os.path.relpath(path, ROOT), "n": system.n,
                             "equal_altitude": bool(system.constraints.equal_altitude),
                             "moment_rows": int(solver.problem.moment_basis.shape[0]),
                             "cold": compare_cold(system, solver, sl, w.position_m, w.rotation,
                                                  starts, a.seed + 31)})
    print(f"  section 1c: bundled done ({time.perf_counter() - t_all:.0f} s)", file=sys.stderr, flush=True)
    R["scaling"] = []
    for n in scal:
        R["scaling"].append(scaling(n, scal_starts, scal_sq.get(n, 1), cap, a.seed))
        print(f"  section 2: n = {n} done ({time.perf_counter() - t_all:.0f} s)", file=sys.stderr, flush=True)
    R["missions"] = missions(audit)
    print(f"  section 3: missions done ({time.perf_counter() - t_all:.0f} s)", file=sys.stderr, flush=True)
    R["multimodality"] = {}
    s8 = make_system(8)
    sol8 = fo.FormationSolver(s8, fo.SolverOptions(seed=a.seed))
    R["multimodality"]["generated ring n=8"] = multimodality(
        s8, sol8, [(k, v[0], pose_R(v[1])) for k, v in POSES.items()], mm_starts, a.seed + 11)
    hl = ROOT / "data" / "heavy_lift_8.yaml"
    if hl.exists():
        shl = fo.load_system(hl)
        solhl = fo.FormationSolver(shl, fo.SolverOptions(seed=a.seed))
        R["multimodality"]["heavy_lift_8.yaml"] = multimodality(
            shl, solhl, [(f"wp {k}", w.position_m, w.rotation) for k, w in enumerate(shl.waypoints)],
            mm_starts, a.seed + 13)
    R["targets"] = targets(R)
    R["total_time_s"] = time.perf_counter() - t_all
    try:
        R["meta"]["loadavg_at_end"] = list(os.getloadavg())
    except OSError:
        pass
    text = print_tables(R)
    print(text)
    print(f"\ntotal {R['total_time_s']:.0f} s; machine shared with other jobs "
          f"(nproc {R['meta']['nproc']}, load at start {R['meta']['loadavg_at_start'][0]:.2f})")
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(to_jsonable(R), indent=1, allow_nan=False))
    tmp.replace(out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
