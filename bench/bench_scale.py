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

    python bench/bench_scale.py                 # ~10 min
    python bench/bench_scale.py --sizes 3 6 10  # quick
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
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


def ours(system, mode: str, k: int, seed: int) -> dict:
    t = time.perf_counter()
    sol = fo.FormationSolver(system, fo.SolverOptions(safe_pairs=mode, seed=seed, large_team=12))
    build = time.perf_counter() - t
    t = time.perf_counter()
    r = sol.solve(POS, R0, starts=k, rng=np.random.default_rng(seed))
    dt = time.perf_counter() - t
    ok = bool(r.success) and r.x is not None
    cost = judge(system, POS, R0, r.x)[1] if ok else float("nan")
    return {"time_s": dt, "build_s": build, "verified": ok and judge(system, POS, R0, r.x)[0],
            "cost_w": cost, "safe_rows": sol.n_safe_rows, "n_nlps_built": len(sol._nlps),
            "n_starts": r.n_starts, "iterations_kept": r.n_iterations}


def slsqp(system, k: int, seed: int) -> dict:
    sol = fo.FormationSolver(system, fo.SolverOptions(safe_pairs="all"))  # only for its starts
    rng = np.random.default_rng(seed)
    x0s = [sol.multistart_start(i, rng, POS, R0) for i in range(k)]
    t = time.perf_counter()
    sl = SlsqpExact(system)
    build = time.perf_counter() - t
    t = time.perf_counter()
    res = [sl.solve(x0, POS, R0) for x0 in x0s]
    dt = time.perf_counter() - t
    js = [judge(system, POS, R0, r.x) for r in res]
    good = [c for ok, c, _ in js if ok]
    return {"time_s": dt, "build_s": build, "verified": bool(good),
            "cost_w": float(min(good)) if good else float("nan"),
            "n_verified": len(good), "iterations": [r.nit for r in res]}


def warm_n3(repeat: int) -> dict:
    s = fo.load_system(ROOT / "data" / "point_mass_ch8.yaml")
    sol = fo.FormationSolver(s)
    a = sol.solve([0, 0, 0.6])
    out = {}
    for name, kw in (("default", {}), ("refresh0", {"refresh": 0})):
        ts = []
        for k in range(repeat):
            t = time.perf_counter()
            b = sol.solve([0.01 * (k % 5), 0, 0.6], warm=a, **kw)
            ts.append(time.perf_counter() - t)
            assert b.success
        out[name + "_min_ms"] = 1e3 * min(ts)
        out[name + "_median_ms"] = 1e3 * float(np.median(ts))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 6, 10, 20, 50, 100, 200])
    ap.add_argument("--all-max", type=int, default=100, help="largest n for the all-pairs path")
    ap.add_argument("--slsqp-max", type=int, default=50, help="largest n for SLSQP exact")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "scale.json"))
    a = ap.parse_args(argv)
    rows = []
    print(f"{'n':>4} {'k':>2} | {'active s':>9} {'cost W':>11} {'rows':>5} | {'all s':>8} "
          f"{'cost W':>11} {'rows':>5} | {'SLSQPx s':>9} {'cost W':>11} | all/act  sq/act", flush=True)
    for n in a.sizes:
        s = no_clearance(make_system(n))
        k = starts_for(n)
        act = ours(s, "auto", k, a.seed)
        full = ours(s, "all", k, a.seed) if n <= a.all_max else None
        sq = slsqp(s, k, a.seed) if n <= a.slsqp_max else None
        row = {"n": n, "starts": k, "active": act, "all_pairs": full, "slsqp_exact": sq}
        rows.append(row)

        def f(r, key, fmt):
            return format(r[key], fmt) if r else "-"
        r_all = full["time_s"] / act["time_s"] if full else float("nan")
        r_sq = sq["time_s"] / act["time_s"] if sq else float("nan")
        print(f"{n:>4} {k:>2} | {act['time_s']:>9.3f} {act['cost_w']:>11.4f} {act['safe_rows']:>5} | "
              f"{f(full, 'time_s', '8.3f'):>8} {f(full, 'cost_w', '11.4f'):>11} "
              f"{f(full, 'safe_rows', '5d'):>5} | {f(sq, 'time_s', '9.3f'):>9} "
              f"{f(sq, 'cost_w', '11.4f'):>11} | {r_all:6.2f} {r_sq:6.2f}", flush=True)
    w = warm_n3(30)
    print("warm path n = 3:", {k: round(v, 3) for k, v in w.items()}, flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "warm_n3": w}, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
