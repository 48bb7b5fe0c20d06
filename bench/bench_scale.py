"""Large teams: cold formation solves at n = 3 ... 200 (issue 13), three solvers, same starts.

For each n (``bench_formation.make_system``: identical drones on a ring payload, cables
1.0-1.5 m, safe distance 0.7 m; cable clearance switched off so that all three solvers solve the
same equations) and the same starts (the deterministic splayed pattern plus random starts of
``FormationSolver.random_start``):

* **active**: ``FormationSolver`` with ``safe_pairs="auto"`` (opt-in: active set of pairs for
  n > 12), the whole ``solve`` path (growth of the active set, verification);
* **all pairs**: the former code path in the same run (``safe_pairs="all"``);
* **SLSQP exact**: scipy SLSQP with exact CasADi derivatives (bench/_slsqp_exact.py), all pairs.

Reported: wall time of the multistart (sum over starts), best verified cost, rows. Every x is
judged by ``verify_formation`` against ALL pairs. Also the default warm path at n = 3.

Ratios against SLSQP (``sq/act``, and the finite-difference line) compare the two from the same
given starts: SLSQP is handed the starts, so the active path's time there leaves out its own
start generation (the spread starts of a large team, measured around ``_multistart_starts``;
column ``(old)``: against the whole solve, as reported before 2026-12-16, late evening).
``all/act`` leaves out both paths' start generation too. The active path's constructor (not
timed, like every NLP build) prepares the two deterministic spread starts of the level payload;
``--rpy`` (degrees) solves at a tilted pose instead, where the solve carries them with the
payload up to a 10 degree tilt and computes them at the pose above it
(``FormationSolver._deterministic_spreads``; before 2026-12-17 it computed them at every tilt).

    python bench/bench_scale.py                 # ~10 min
    python bench/bench_scale.py --sizes 3 6 10  # quick
"""

from __future__ import annotations

import os

# One BLAS thread (before numpy loads): scipy's SLSQP and L-BFGS-B call OpenBLAS for tiny dense
# products, and its spinning threads made them 10-80x slower on the loaded 2-core machine, which
# would flatter every ratio against SLSQP. Export OPENBLAS_NUM_THREADS yourself to override.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time
from pathlib import Path

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from _slsqp_baseline import SlsqpFormation  # noqa: E402
from _slsqp_exact import SlsqpExact  # noqa: E402
from bench_formation import judge, make_system  # noqa: E402

import formation_opt as fo  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
POS = np.array([0.0, 0.0, 1.0])
R0 = np.eye(3)


def no_clearance(s: fo.System) -> fo.System:
    c = dataclasses.replace(s.constraints, cable_clearance_m=0.0, rotor_radius_m=np.zeros(s.n))
    return dataclasses.replace(s, constraints=c)


def starts_for(n: int) -> int:
    return 4 if n <= 20 else 2


def ours(system, mode: str, k: int, seed: int, time_limit_s: float | None = None,
         continuation: float | None = None, **solver_kw) -> dict:
    t = time.perf_counter()
    sol = fo.FormationSolver(system, fo.SolverOptions(safe_pairs=mode, seed=seed, large_team=12,
                                                      time_limit_s=time_limit_s,
                                                      continuation=continuation, **solver_kw))
    build = time.perf_counter() - t
    its = []
    run = sol._run

    def counted(which, *args, **kw):    # the iterations of every IPOPT run (--detail)
        att = run(which, *args, **kw)
        its.append(f"{which} {att.iterations}")
        return att
    sol._run = counted
    gen = {"s": 0.0}
    make_starts = sol._multistart_starts

    def timed_starts(*args, **kw):   # the start generation, which SLSQP is given for free
        t0 = time.perf_counter()
        out = make_starts(*args, **kw)
        gen["s"] += time.perf_counter() - t0
        return out
    sol._multistart_starts = timed_starts
    c = time.process_time()
    t = time.perf_counter()
    r = sol.solve(POS, R0, starts=k, rng=np.random.default_rng(seed))
    dt = time.perf_counter() - t
    cpu = time.process_time() - c
    ok = bool(r.success) and r.x is not None
    verified, cost = judge(system, POS, R0, r.x)[:2] if ok else (False, float("nan"))
    return {"time_s": dt, "cpu_s": cpu, "iterations": its, "build_s": build,
            "starts_s": gen["s"], "solve_s": dt - gen["s"],
            "verified": ok and verified,
            "cost_w": cost, "safe_rows": sol.n_safe_rows, "n_nlps_built": len(sol._nlps),
            "n_starts": r.n_starts, "iterations_kept": r.n_iterations,
            "status": r.status.value, "message": r.message[:300]}


def slsqp(system, k: int, seed: int, exact: bool = True) -> dict:
    sol = fo.FormationSolver(system, fo.SolverOptions(safe_pairs="all"))  # only for its starts
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    x0s = [sol.multistart_start(i, rng, POS, R0) for i in range(k)]
    starts_s = time.perf_counter() - t
    t = time.perf_counter()
    sl = SlsqpExact(system) if exact else SlsqpFormation(system)
    build = time.perf_counter() - t
    t = time.perf_counter()
    res = [sl.solve(x0, POS, R0) for x0 in x0s]
    dt = time.perf_counter() - t
    js = [judge(system, POS, R0, r.x) for r in res]
    good = [c for ok, c, _ in js if ok]
    return {"time_s": dt, "build_s": build, "starts_s": starts_s, "verified": bool(good),
            "cost_w": float(min(good)) if good else float("nan"),
            "n_verified": len(good), "iterations": [r.nit for r in res]}


def warm_n3(repeat: int) -> dict:
    """The warm path at n = 3: default policy, no comparison, and a comparison at every call."""
    s = fo.load_system(ROOT / "data" / "point_mass_ch8.yaml")
    out = {}
    for name, kw in (("default", {}), ("refresh0", {"refresh": 0}), ("refresh1", {"refresh": 1})):
        sol = fo.FormationSolver(s)
        a = sol.solve([0, 0, 0.6])
        ts, fresh = [], 0
        for k in range(repeat):
            t = time.perf_counter()
            b = sol.solve([0.01 * (k % 5), 0, 0.6], warm=a, **kw)
            ts.append(time.perf_counter() - t)
            fresh += b.n_starts - 1
            assert b.success
        out[name + "_min_ms"] = 1e3 * min(ts)
        out[name + "_median_ms"] = 1e3 * float(np.median(ts))
        out[name + "_mean_ms"] = 1e3 * float(np.mean(ts))
        out[name + "_fresh_starts"] = fresh
    return out


def pool(n: int, k: int, seed: int) -> dict:
    """The multistart of k starts at size n on 1 and on 2 worker processes, same run."""
    s = no_clearance(make_system(n))
    out = {"n": n, "starts": k}
    for w in (1, 2):
        sol = fo.FormationSolver(s, fo.SolverOptions(seed=seed, workers=w))
        sol.solve(POS, R0, starts=4)        # pool start-up and the workers' NLP builds, untimed
        t = time.perf_counter()
        r = sol.solve(POS, R0, starts=k, rng=np.random.default_rng(seed))
        out[f"workers{w}_s"] = time.perf_counter() - t
        out[f"workers{w}_cost_w"] = r.cost_w if r.success else float("nan")
        sol.close()
    out["speedup"] = out["workers1_s"] / out["workers2_s"]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 10, 20, 50, 100, 200])
    ap.add_argument("--all-max", type=int, default=100, help="largest n for the all-pairs path")
    ap.add_argument("--slsqp-max", type=int, default=50, help="largest n for SLSQP exact")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--fd-max", type=int, default=0,
                    help="largest n for the finite-difference SLSQP baseline (0: none)")
    ap.add_argument("--pool", action="store_true", help="also 1 against 2 worker processes")
    ap.add_argument("--layout", default="ring", choices=["ring", "spaced"],
                    help="bench_formation.make_system layout: 'ring' (radius 0.3 sqrt(n/4) m) "
                         "or 'spaced' (attachments 0.5 d apart along the ring)")
    ap.add_argument("--time-limit", type=float, default=None,
                    help="SolverOptions.time_limit_s of each solve (default: none)")
    ap.add_argument("--no-warm", action="store_true", help="skip the n = 3 warm-path timing")
    ap.add_argument("--continuation", type=float, default=None,
                    help="also SolverOptions(continuation=F) (active pairs), same starts")
    ap.add_argument("--detail", action="store_true",
                    help="also print the active path's constructor time, solve CPU time, NLP "
                         "builds and the IPOPT iterations of every run")
    ap.add_argument("--sqp-max-n", type=int, default=None,
                    help="SolverOptions.sqp_max_n of the active path (default: the solver's)")
    ap.add_argument("--rpy", type=float, nargs=3, default=None, metavar=("ROLL", "PITCH", "YAW"),
                    help="payload attitude in degrees for every solve (default level). The "
                         "active path's constructor prepares the two deterministic spread starts "
                         "for the level payload; a solve tilted up to 10 degrees carries them "
                         "with the payload, a steeper one computes them at its pose")
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "scale.json"))
    a = ap.parse_args(argv)
    if a.rpy is not None:
        global R0
        R0 = fo.rpy_to_matrix(a.rpy)
    kw = {} if a.sqp_max_n is None else {"sqp_max_n": a.sqp_max_n}
    rows = []
    print(f"{'n':>4} {'k':>2} | {'active s':>9} {'cost W':>11} {'rows':>5} | {'all s':>8} "
          f"{'cost W':>11} {'rows':>5} | {'SLSQPx s':>9} {'cost W':>11} | all/act  sq/act  (old)", flush=True)
    for n in a.sizes:
        s = no_clearance(make_system(n, layout=a.layout))
        k = starts_for(n)
        act = ours(s, "auto", k, a.seed, a.time_limit, **kw)
        if a.detail:
            print(f"     active path: constructor {act['build_s']:.3f} s, solve wall "
                  f"{act['time_s']:.3f} s (start generation {act['starts_s']:.3f} s; CPU "
                  f"{act['cpu_s']:.3f} s), {act['n_nlps_built']} NLPs built, NLP iterations "
                  f"(SQP or IPOPT) "
                  f"{act['iterations']}", flush=True)
        ipo = None
        if fo.SolverOptions(**kw).sqp_first(n):    # today's IPOPT-only path, same starts
            ipo = ours(s, "auto", k, a.seed, a.time_limit, nlp_solver="ipopt")
            print(f"     IPOPT only (nlp_solver='ipopt'): {ipo['time_s']:.3f} s, "
                  f"{ipo['cost_w']:.4f} W; {ipo['time_s'] / act['time_s']:.2f}x the active "
                  f"path (SQP first)", flush=True)
        if act["n_starts"] < k:
            print(f"     WARNING: the active path ran {act['n_starts']} of {k} starts (time "
                  "limit): its ratios against SLSQP's k starts are not like for like", flush=True)
        if not act["verified"]:
            print(f"     active path: {act['status']}: {act['message']}", flush=True)
        full = ours(s, "all", k, a.seed, a.time_limit) if n <= a.all_max else None
        cont = None
        if a.continuation is not None and n > 12:
            cont = ours(s, "auto", k, a.seed, a.time_limit, a.continuation)
            print(f"     continuation {a.continuation}: {cont['time_s']:.3f} s (constructor "
                  f"{cont['build_s']:.2f} s), {cont['cost_w']:.4f} W, verified "
                  f"{cont['verified']}, {cont['safe_rows']} rows, {cont['status']}; "
                  f"{cont['time_s'] / act['time_s']:.2f}x the active path", flush=True)
        sq = slsqp(s, k, a.seed) if n <= a.slsqp_max else None
        fd = slsqp(s, k, a.seed, exact=False) if n <= a.fd_max else None
        row = {"n": n, "starts": k, "active": act, "ipopt_only": ipo, "all_pairs": full,
               "continuation": cont,
               "slsqp_exact": sq,
               "slsqp_fd": fd}
        if fd:
            print(f"     SLSQP finite differences: {fd['time_s']:.3f} s, {fd['cost_w']:.4f} W, "
                  f"{fd['time_s'] / act['solve_s']:.1f}x the active path ("
                  f"{fd['time_s'] / act['time_s']:.1f}x its whole solve)", flush=True)
        rows.append(row)

        def f(r, key, fmt):
            return format(r[key], fmt) if r else "-"
        r_all = full["solve_s"] / act["solve_s"] if full else float("nan")   # starts left out
        # sq/act: both solvers from the same given starts (the active path's time without its
        # start generation, which SLSQP is handed); (old): against the whole solve
        r_sq = sq["time_s"] / act["solve_s"] if sq else float("nan")
        r_old = sq["time_s"] / act["time_s"] if sq else float("nan")
        print(f"{n:>4} {k:>2} | {act['time_s']:>9.3f} {act['cost_w']:>11.4f} {act['safe_rows']:>5} | "
              f"{f(full, 'time_s', '8.3f'):>8} {f(full, 'cost_w', '11.4f'):>11} "
              f"{f(full, 'safe_rows', '5d'):>5} | {f(sq, 'time_s', '9.3f'):>9} "
              f"{f(sq, 'cost_w', '11.4f'):>11} | {r_all:6.2f} {r_sq:6.2f} {r_old:6.2f}", flush=True)
    w = {} if a.no_warm else warm_n3(40)
    print("warm path n = 3:", {k: round(v, 3) for k, v in w.items()}, flush=True)
    pl = [pool(n, k, a.seed) for n, k in ((10, 32), (50, 8))] if a.pool else []
    for r in pl:
        print("pool:", {k: round(v, 3) for k, v in r.items()}, flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "warm_n3": w, "pool": pl}, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
