"""Design-study benchmarks (issue: studies on a cluster).

1. Forward statics: 10,000 Monte Carlo cases of the 4-drone rigid plate (one waypoint), through
   ``formation-opt sweep``'s engine, on 1 and 2 local workers; against the baseline a user would
   write otherwise: ``scipy.optimize.fsolve`` on the same equilibrium equations, case by case.
2. Parallel efficiency from 1 to 2 workers on a 1,000-case sweep (a grid of 10 payload masses x
   10 cable lengths x 10 safe distances on the chapter 8 team: one formation per case), locally
   and on a Dask ``LocalCluster`` (loopback, 1 vs 2 worker processes, warmed before timing).

Run: ``python bench/bench_study.py [--out bench/out/study.json] [--cases 10000] [--only grid]
[--fixed-cases-per-task 2]``.
Results go to an untracked file; the numbers quoted in docs/performance.md come from it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from formation_opt.study import DaskBackend, LocalBackend, load_study, run_study  # noqa: E402


def _study(tmp: Path, mission: str, cases: int, waypoints, name: str) -> Path:
    doc = {"kind": "monte_carlo", "mission": mission, "waypoints": waypoints,
           "monte_carlo": {"cases": cases, "seed": 0,
                           "sigma": {"cable_length_m": 0.01, "drone_mass_kg": 0.005,
                                     "payload_mass_kg": 0.02, "attachment_m": 0.003,
                                     "gain_rel": 0.05}}}
    f = tmp / f"{name}.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def _timed(spec_path: Path, out: Path, backend) -> float:
    t = time.perf_counter()
    res = run_study(load_study(spec_path), out, backend, fresh=True, progress=False, plot=False)
    assert res.success, res.message
    return time.perf_counter() - t


def fsolve_baseline(n_cases: int) -> tuple[float, float]:
    """Case-by-case fsolve on the taut equilibrium equations (what one would write by hand)."""
    from scipy.optimize import fsolve
    from scipy.spatial.transform import Rotation

    import formation_opt as fo
    from formation_opt.model import stiffness_matrix

    s = fo.load_system(ROOT / "data" / "rigid_plate_4.yaml")
    w = s.waypoints[0]
    f0 = fo.FormationSolver(s).solve(w.position_m, w.rotation)
    L = stiffness_matrix(s.controller)
    n = s.n
    rng = np.random.default_rng(0)
    x0 = np.concatenate([f0.positions_m.ravel(), w.position_m, np.zeros(3), f0.tensions_n])
    worst = 0.0
    t = time.perf_counter()
    for _ in range(n_cases):
        l = s.cable_lengths_m + 0.01 * rng.standard_normal(n)

        def F(x, l=l):
            q = x[:3 * n].reshape(n, 3)
            qL, phi, T = x[3 * n:3 * n + 3], x[3 * n + 3:3 * n + 6], x[-n:]
            R = w.rotation @ Rotation.from_rotvec(phi).as_matrix()
            arm = s.payload.attachments_m @ R.T
            c = q - qL - arm
            f = T[:, None] * c / l[:, None]
            return np.concatenate([-(L @ (q - f0.references_m).ravel()) - f.ravel(),
                                   f.sum(0) - [0, 0, s.payload.mass_kg * s.gravity],
                                   np.cross(arm, f).sum(0), (np.sum(c * c, 1) - l ** 2) / (2 * l)])
        x = fsolve(F, x0, xtol=1e-12)
        worst = max(worst, float(np.abs(F(x)).max()))
    return time.perf_counter() - t, worst


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "out" / "study.json"))
    ap.add_argument("--cases", type=int, default=10_000)
    ap.add_argument("--baseline-cases", type=int, default=500)
    ap.add_argument("--grid", type=int, default=10, help="values per grid axis (cases: cube)")
    ap.add_argument("--only", choices=("statics", "grid"), default=None,
                    help="run one of the two benchmarks")
    ap.add_argument("--fixed-cases-per-task", type=int, nargs="*", default=[2],
                    help="grid: also time these fixed task sizes in the same run (the split "
                         "before the adaptive one was 2 cases a task; none: adaptive only)")
    args = ap.parse_args(argv)
    out = {"load_average": list(os.getloadavg())}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if args.only != "grid":
            out["forward_statics_plate"] = _statics(tmp, args)
        if args.only != "statics":
            out["parallel_efficiency_grid"] = _grid(tmp, args)
    out["load_average_after"] = list(os.getloadavg())
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(f"load average {out['load_average'][0]:.2f} -> {out['load_average_after'][0]:.2f}; "
          f"written {args.out}")
    return 0


def _statics(tmp: Path, args) -> dict:
    plate = _study(tmp, "rigid_plate_4.yaml", args.cases, [0], "plate")
    t1 = _timed(plate, tmp / "p1", LocalBackend(1))
    t2 = _timed(plate, tmp / "p2", LocalBackend(2))
    tb, worst = fsolve_baseline(args.baseline_cases)
    per_case_b = tb / args.baseline_cases
    res = {
        "cases": args.cases, "workers_1_s": t1, "workers_2_s": t2,
        "fsolve_per_case_s": per_case_b, "fsolve_worst_residual": worst,
        "fsolve_projected_s": per_case_b * args.cases,
        "speedup_vs_fsolve_2_workers": per_case_b * args.cases / t2}
    print(json.dumps(res, indent=1))
    return res


def _grid(tmp: Path, args) -> dict:
    """1 vs 2 workers, local and Dask, for the adaptive split and each fixed task size.

    The splits are timed back to back under each configuration (same load, same cluster), the
    configurations in the order local 1, local 2, Dask 1, Dask 2.
    """
    from formation_opt.study import _run

    adaptive = _run.grid_cases_per_task
    splits = {"adaptive": None, **{f"fixed_{k}": k for k in args.fixed_cases_per_task}}
    sweep = tmp / "grid.yaml"
    sweep.write_text(yaml.safe_dump({
        "kind": "grid", "mission": "point_mass_ch8.yaml", "solver": {"starts": 4},
        "grid": {"payload_mass": np.linspace(0.2, 0.6, args.grid).round(4).tolist(),
                 "cable_length": np.linspace(0.9, 1.4, args.grid).round(4).tolist(),
                 "safe_distance": np.linspace(0.4, 0.8, args.grid).round(4).tolist()}}))
    times: dict = {label: {} for label in splits}

    def run_splits(name: str, k: int, backend) -> None:
        for label, size in splits.items():
            _run.grid_cases_per_task = adaptive if size is None else (lambda n, w, s=size: s)
            try:
                t = _timed(sweep, tmp / f"{label}-{name}{k}", backend)
            finally:
                _run.grid_cases_per_task = adaptive
            times[label].setdefault(name, {})[f"workers_{k}_s"] = t
            print(f"{label:10s} {name:5s} {k} worker(s): {t:6.2f} s (load "
                  f"{os.getloadavg()[0]:.2f})", flush=True)

    for k in (1, 2):
        run_splits("local", k, LocalBackend(k))
    from distributed import Client, LocalCluster

    for k in (1, 2):
        with LocalCluster(n_workers=k, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None) as cl, Client(cl) as client:
            # warm workers: the task code and CasADi imported before timing
            client.run(lambda: [__import__(m) for m in ("formation_opt.study._evaluate",
                                                        "formation_opt.formation")])
            run_splits("dask", k, DaskBackend(client=client))
    out = {"cases": args.grid ** 3}
    for label, by in times.items():
        for r in by.values():
            r["efficiency"] = r["workers_1_s"] / (2 * r["workers_2_s"])
        out[label] = by
        print(label, json.dumps(by, indent=1))
    return out


if __name__ == "__main__":
    sys.exit(main())
