"""IPOPT's barrier update for large teams: monotone against adaptive, same starts.

For each team size ``n`` (``bench_formation.make_system`` ring, cable clearance off) and
``--cases`` payload rotations (case 0 level, then seeded random attitudes within
``--max-tilt-deg`` degrees, default 15, in roll, pitch and yaw; before 2026-12-17 they were
0.25 degrees, meant as radians, see bench_sqp_quality.py), the spread starts are computed once
and handed to two solvers that differ only in ``SolverOptions(ipopt={"mu_strategy": ...})``.
Reported: the CPU time of the solves (start generation left out; the two variants interleaved
case by case) and the best verified cost (``bench_formation.judge``, all pairs; unverified
answers are counted, not compared), counted as monotone higher / lower than adaptive
(relative 1e-6). ``--warm`` also times warm solves along a tilted path (the warm solver's
barrier update forced, the cold one the product's). The product uses the adaptive update for
cold solves above ``formation._nlp.ADAPTIVE_MU_ABOVE_N`` and for warm solves above
``large_team``.

    python bench/bench_barrier.py --sizes 13 14 16 18 20 24 30 40 50 --warm    # ~10 min
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench_formation import judge, make_system  # noqa: E402
from bench_scale import POS, no_clearance  # noqa: E402
from bench_sqp_quality import study_arguments, tilted_path  # noqa: E402

import formation_opt as fo  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
STRATEGIES = ("adaptive", "monotone")


def run_size(n: int, cases: int, starts: int, tilt_deg: float = 15.0) -> dict:
    s = no_clearance(make_system(n))
    rr = np.random.default_rng(123)
    rots = [np.eye(3)] + [fo.rpy_to_matrix(rr.uniform(-tilt_deg, tilt_deg, 3))
                          for _ in range(cases - 1)]
    out = {mu: {"cpu_s": 0.0, "costs": []} for mu in STRATEGIES}
    for c, R in enumerate(rots):
        x0s = None
        for mu in STRATEGIES:          # interleaved: both variants see the same machine load
            sol = fo.FormationSolver(s, fo.SolverOptions(seed=0, ipopt={"mu_strategy": mu}))
            if x0s is None:
                x0s = sol._multistart_starts(starts, np.random.default_rng(c), POS, R)
            sol._multistart_starts = lambda *a, _x=x0s, **k: _x   # the same given starts
            t = time.process_time()
            r = sol.solve(POS, R, starts=starts, rng=np.random.default_rng(c))
            out[mu]["cpu_s"] += time.process_time() - t
            ok, cost, _ = judge(s, POS, R, r.x) if r.success else (False, float("nan"), None)
            out[mu]["costs"].append(cost if ok else float("nan"))
    a, m = (np.array(out[k]["costs"]) for k in STRATEGIES)
    d = (m - a) / a
    out.update(n=n, monotone_higher=int(np.sum(d > 1e-6)), monotone_lower=int(np.sum(d < -1e-6)),
               unverified={k: int(np.sum(np.isnan(out[k]["costs"]))) for k in STRATEGIES},
               mean_rel=float(np.nanmean(d)) if np.isfinite(d).any() else float("nan"),
               max_rel=float(np.nanmax(d)) if np.isfinite(d).any() else float("nan"),
               min_rel=float(np.nanmin(d)) if np.isfinite(d).any() else float("nan"),
               speedup=out["adaptive"]["cpu_s"] / out["monotone"]["cpu_s"])
    return out


class _WarmBarrier:
    """Stands in for ``casadi`` inside ``formation._nlp``: every warm IPOPT instance it builds
    gets ``mu_strategy = self.mu`` (the cold ones keep the product's choice)."""

    def __init__(self, real):
        self.real, self.mu = real, None

    def __getattr__(self, name):
        return getattr(self.real, name)

    def nlpsol(self, name, plugin, nlp, opts):
        if name == "formation_warm" and self.mu is not None:
            opts = {**opts, "ipopt.mu_strategy": self.mu}
        return self.real.nlpsol(name, plugin, nlp, opts)


def warm_path(n: int) -> dict:
    """Warm solves along a tilted 30-waypoint path (product defaults, clearance on) with the
    barrier update forced for the warm solves only, so that both variants start from the same
    cold formation (until 2026-12-17 the cold solve was forced too, which compared two paths
    from different formations): median CPU ms and iterations."""
    import formation_opt.formation._nlp as nlp_module

    s = make_system(n)
    out = {}
    fake = _WarmBarrier(nlp_module.ca)
    nlp_module.ca = fake
    try:
        for mu in STRATEGIES:
            fake.mu = mu
            sol = fo.FormationSolver(s, fo.SolverOptions(seed=0))
            p = tilted_path(sol, time.process_time, refresh=0)
            out[mu] = {"median_ms": 1e3 * float(np.median(p["times_s"])),
                       "median_iterations": float(np.median(p["iterations"])),
                       "costs": p["costs"]}
    finally:
        nlp_module.ca = fake.real
    d = np.array(out["monotone"]["costs"]) / np.array(out["adaptive"]["costs"]) - 1.0
    out["max_abs_rel"] = float(np.nanmax(np.abs(d)))
    return out


def main(argv=None) -> int:
    a = study_arguments(__doc__, [13, 14, 16, 18, 20, 24, 30, 40, 50], 8, "barrier.json", argv)
    rows = []
    print(" n | adaptive CPU s | monotone CPU s | adaptive/monotone | monotone higher / lower | "
          "mean rel | max | min", flush=True)
    for n in a.sizes:
        r = run_size(n, a.cases, a.starts, a.max_tilt_deg)
        rows.append(r)
        print(f"{n:>2} | {r['adaptive']['cpu_s']:14.3f} | {r['monotone']['cpu_s']:14.3f} | "
              f"{r['speedup']:17.2f} | {r['monotone_higher']:>7} / {r['monotone_lower']:<7} | "
              f"{r['mean_rel']:+.1e} | {r['max_rel']:+.1e} | {r['min_rel']:+.1e} | unverified "
              f"{r['unverified']}", flush=True)
        if a.warm:
            r["warm"] = w = warm_path(n)
            print(f"    warm path: adaptive {w['adaptive']['median_ms']:.1f} ms "
                  f"({w['adaptive']['median_iterations']:g} iterations), monotone "
                  f"{w['monotone']['median_ms']:.1f} ms ({w['monotone']['median_iterations']:g}); "
                  f"costs within {w['max_abs_rel']:.1e}", flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rows, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
