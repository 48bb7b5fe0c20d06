"""Benchmark: export the reference trajectories of a 50-waypoint, 4-drone mission.

The mission is generated from data/rigid_plate_4.yaml's system (same drones, payload,
constraints and controller): a seeded random walk of the payload with tilts up to 10 degrees
and yaw steps up to 30 degrees, one waypoint every 3 s. Prints the time split (formations,
continuation, fitting, checking, writing) and the trajectory report's headline numbers.

Usage::

    python bench/bench_trajectory.py [--waypoints 50] [--repeat 3] [--intermediate N]
                                     [--out DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import formation_opt as fo  # noqa: E402
from formation_opt.trajectory._output import write_trajectories  # noqa: E402


def make_mission(n_waypoints: int, seed: int = 0, dt: float = 3.0,
                 trajectory: dict | None = None) -> fo.System:
    """rigid_plate_4's system with a generated ``n_waypoints`` mission."""
    data = mission_data(n_waypoints, seed, dt, trajectory)
    return fo.system_from_dict(data, source=f"<bench: {n_waypoints} waypoints>")


def mission_data(n_waypoints: int, seed: int = 0, dt: float = 3.0,
                 trajectory: dict | None = None) -> dict:
    """The mission document of :func:`make_mission` (plain data: can be written as YAML)."""
    data = fo.read_yaml(ROOT / "data" / "rigid_plate_4.yaml")
    rng = np.random.default_rng(seed)
    pos = np.array([0.0, 0.0, 1.0])
    yaw = 0.0
    wps = []
    for k in range(n_waypoints):
        if k:
            step = rng.normal(size=2)
            pos = pos + np.array([*(0.8 * step / max(np.linalg.norm(step), 1e-9)), 0.0])
            pos[2] = float(np.clip(pos[2] + rng.uniform(-0.15, 0.15), 0.8, 1.4))
            yaw += rng.uniform(-30.0, 30.0)
        roll, pitch = (0.0, 0.0) if k == 0 else rng.uniform(-10.0, 10.0, 2)
        wps.append({"t": dt * k, "position": [float(x) for x in pos],
                    "rpy_deg": [float(roll), float(pitch), float(yaw)]})
    data["mission"] = {"waypoints": wps}
    if trajectory:
        data["trajectory"] = trajectory
    return data


def run_once(system: fo.System, outdir: Path) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    solver = fo.FormationSolver(system)
    mission = fo.solve_mission(system, solver=solver)
    t1 = time.perf_counter()
    rep = write_trajectories(system, mission, outdir, solver=solver)
    t2, c2 = time.perf_counter(), time.process_time()
    split = {"formations": t1 - t0, **rep.timings_s, "total": t2 - t0, "cpu_total": c2 - c0}
    return {"split": split, "report": rep}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--waypoints", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--intermediate", type=int, default=None,
                    help="trajectory.intermediate (default: the package default, 10)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default: a temp dir)")
    ap.add_argument("--dynamic", action="store_true",
                    help="trajectory.dynamic: true (default false, the quasi-static baseline)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    traj_opts = {"dynamic": bool(args.dynamic)}
    if args.intermediate is not None:
        traj_opts["intermediate"] = args.intermediate
    system = make_mission(args.waypoints, trajectory=traj_opts)
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        for _ in range(args.repeat):
            runs.append(run_once(system, out))
    keys = list(runs[0]["split"])
    med = {k: statistics.median(r["split"][k] for r in runs) for k in keys}
    rep = runs[-1]["report"]
    print(f"{args.waypoints} waypoints, {system.n} drones, {args.repeat} runs (median wall seconds; "
          f"cpu_total: CPU seconds of this process; load average {os.getloadavg()[0]:.2f}):")
    for k in keys:
        print(f"  {k:15s} {med[k]:7.3f}")
    print(f"status {rep.status}: {rep.message}")
    print(f"pieces per drone {sorted(set(rep.n_pieces.values()))}, "
          f"intermediate solves {rep.n_continuation_solves}, stretched {len(rep.stretched_segments)}, "
          f"min distance {rep.min_distance_m:.4f} m (safe {rep.safe_distance_m:g}), "
          f"max thrust {rep.max_thrust_n:.3f} N, max cable error {rep.max_cable_error_m:.2e} m")
    for w in rep.warnings:
        print(f"  warning: {w}")
    if args.json:
        args.json.write_text(json.dumps({"waypoints": args.waypoints, "median_s": med,
                                         "runs": [r["split"] for r in runs],
                                         "report": rep.to_dict()}, indent=2, default=str))
    return 0 if med["total"] <= 5.0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
