"""SQP first against IPOPT alone and SLSQP-exact: best cost of the multistart, same starts.

For each team size ``n`` (``bench_formation.make_system``, ring payload, cable clearance off as
in ``bench_scale.py``) and ``--cases`` payload rotations (case 0 level, the others random
attitudes of up to ``--max-tilt-deg`` degrees (default 15) in roll, pitch and yaw, seeded;
before 2026-12-17 they were 0.25 degrees: the numbers were meant as radians but
``rpy_to_matrix`` takes degrees), ``--starts`` starts:

* **sqp**: ``FormationSolver`` with SQP first forced on (``sqp_max_n=64``);
* **ipopt**: the same solver with ``nlp_solver="ipopt"``;
* **slsqp**: scipy SLSQP with exact CasADi derivatives (bench/_slsqp_exact.py) from the same
  starts (``multistart_start`` with the same seeded generator), all pairs.

Every answer is judged by ``verify_formation`` against all pairs (``bench_formation.judge``);
the cost is the best verified one. Counted per n: higher / lower / equal (relative 1e-6) for
sqp against slsqp, ipopt against slsqp and sqp against ipopt, and the median time ratios (the
solver's whole solve, including start generation, against SLSQP's solve from given starts: for
n > 12, whose starts are spread starts, this is not bench_scale.py's like-for-like ratio).
``--warm`` also follows a tilted 30-waypoint path warm (product defaults, clearance on) with
both solvers and compares the costs waypoint by waypoint.

    python bench/bench_sqp_quality.py --sizes 9 10 11 12 --cases 16      # 0.5-4 min (load)
    python bench/bench_sqp_quality.py --sizes 14 16 20 --cases 8 --warm
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as bench_scale.py: fair to SLSQP

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from _slsqp_exact import SlsqpExact  # noqa: E402
from bench_formation import judge, make_system  # noqa: E402
from bench_scale import POS, no_clearance  # noqa: E402

import formation_opt as fo  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def one_case(s, sl, R, k: int, c: int) -> dict:
    res = {}
    for name, kw in (("ipopt", {"nlp_solver": "ipopt"}), ("sqp", {"sqp_max_n": 64})):
        sol = fo.FormationSolver(s, fo.SolverOptions(seed=0, large_team=12, **kw))
        t = time.perf_counter()
        r = sol.solve(POS, R, starts=k, rng=np.random.default_rng(c))
        dt = time.perf_counter() - t
        ok, cost, _ = judge(s, POS, R, r.x) if r.success else (False, np.nan, None)
        res[name] = (cost if ok else np.nan, dt)
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="all", large_team=12))
    rng = np.random.default_rng(c)
    x0s = [sol.multistart_start(i, rng, POS, R) for i in range(k)]
    t = time.perf_counter()
    out = [sl.solve(x0, POS, R) for x0 in x0s]
    dt = time.perf_counter() - t
    good = [cc for ok, cc, _ in (judge(s, POS, R, o.x) for o in out) if ok]
    res["slsqp"] = (min(good) if good else np.nan, dt)
    return res


def compare(a: float, b: float) -> str:
    if np.isnan(a):
        return "unverified"
    if np.isnan(b):
        return "lower"
    d = (a - b) / b
    return "equal" if abs(d) < 1e-6 else ("higher" if d > 0 else "lower")


def tilted_path(sol, clock=time.perf_counter, **solve_kw) -> dict:
    """``sol`` cold at ``POS``, then warm along a tilted 29-step path (translation and
    rotation growing each step, 0.5 degrees of roll, -0.25 of pitch and 1 of yaw per step, so
    14.5 / -7.25 / 29 degrees at the end; before 2026-12-17 a fiftieth of that, see above):
    the cold cost, each step's cost (nan when it failed), time (``clock``) and iterations, and
    whether every solve succeeded."""
    a = sol.solve(POS)
    out = {"cold_cost_w": a.cost_w, "costs": [], "times_s": [], "iterations": [],
           "all_success": bool(a.success)}
    for k in range(1, 30):
        R = fo.rpy_to_matrix([0.5 * k, -0.25 * k, 1.0 * k])   # degrees
        t = clock()
        b = sol.solve(POS + np.array([0.02 * k, 0.0, 0.01 * k]), R, warm=a, **solve_kw)
        out["times_s"].append(clock() - t)
        out["iterations"].append(b.n_iterations)
        out["costs"].append(b.cost_w if b.success else float("nan"))
        out["all_success"] &= bool(b.success)
        a = b
    return out


def warm_path(n: int) -> dict:
    """Both solvers along the same tilted path, warm, product defaults (clearance on)."""
    s = make_system(n)
    out = {}
    for name, kw in (("ipopt", {"nlp_solver": "ipopt"}), ("sqp", {"sqp_max_n": 64})):
        p = tilted_path(fo.FormationSolver(s, fo.SolverOptions(seed=0, **kw)))
        out[name] = {"costs": [p["cold_cost_w"]] + p["costs"],
                     "median_ms": 1e3 * float(np.median(p["times_s"])),
                     "all_success": p["all_success"]}
    d = (np.array(out["sqp"]["costs"]) - out["ipopt"]["costs"]) / np.array(out["ipopt"]["costs"])
    out["rel_diff_max"], out["rel_diff_min"] = float(d.max()), float(d.min())
    return out


def study_arguments(doc: str, sizes: list[int], cases: int, json_name: str,
                    argv=None) -> argparse.Namespace:
    """The options this study shares with bench_barrier.py: sizes, cases (payload
    attitudes), starts, the attitudes' range, the warm path and the JSON output."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=sizes)
    ap.add_argument("--cases", type=int, default=cases)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--max-tilt-deg", type=float, default=15.0,
                    help="random attitudes: roll, pitch and yaw uniform within +- this (degrees)")
    ap.add_argument("--warm", action="store_true", help="also the warm path at each size")
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / json_name))
    return ap.parse_args(argv)


def main(argv=None) -> int:
    a = study_arguments(__doc__, [9, 10, 11, 12], 16, "sqp_quality.json", argv)
    rows, summary = [], {}
    for n in a.sizes:
        s = no_clearance(make_system(n))
        sl = SlsqpExact(s)
        rr = np.random.default_rng(123)
        for c in range(a.cases):
            R = fo.rpy_to_matrix(rr.uniform(-a.max_tilt_deg, a.max_tilt_deg, 3)) if c else np.eye(3)
            res = one_case(s, sl, R, a.starts, c)
            rows.append({"n": n, "case": c, **res})
            print(n, c, "  ".join(f"{k} {v[0]:.4f} W {1e3 * v[1]:.0f} ms" for k, v in res.items()),
                  flush=True)
        rs = [r for r in rows if r["n"] == n]
        summ = {}
        for x, y in (("sqp", "slsqp"), ("ipopt", "slsqp"), ("sqp", "ipopt")):
            cs = [compare(r[x][0], r[y][0]) for r in rs]
            rel = [(r[x][0] - r[y][0]) / r[y][0] for r in rs
                   if np.isfinite(r[x][0]) and np.isfinite(r[y][0])]
            nan = float("nan")
            summ[f"{x}_vs_{y}"] = {**{w: cs.count(w) for w in sorted(set(cs))},
                                   "mean_rel": float(np.mean(rel)) if rel else nan,
                                   "max_rel": float(np.max(rel)) if rel else nan,
                                   "min_rel": float(np.min(rel)) if rel else nan}
            print(f"  n = {n}: {x} against {y}: {summ[f'{x}_vs_{y}']}", flush=True)
        for x in ("sqp", "ipopt"):
            summ[f"slsqp_over_{x}_median"] = float(np.median([r["slsqp"][1] / r[x][1] for r in rs]))
            print(f"  n = {n}: SLSQP time / {x} time, median {summ[f'slsqp_over_{x}_median']:.2f}",
                  flush=True)
        if a.warm:
            summ["warm"] = w = warm_path(n)
            print(f"  n = {n}: warm path: sqp - ipopt relative cost {w['rel_diff_min']:+.2e} .. "
                  f"{w['rel_diff_max']:+.2e}; median warm solve ipopt {w['ipopt']['median_ms']:.1f}"
                  f" ms, sqp {w['sqp']['median_ms']:.1f} ms", flush=True)
        summary[n] = summ
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
