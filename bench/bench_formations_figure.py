"""Benchmark: ``formations.png`` (build + save) of the 50-waypoint, 4-drone mission, against a
baseline revision in the same run.

The mission is bench_trajectory.py's generated one (rigid_plate_4's team), solved once with the
tree under test; both trees then draw the same solved mission. Each round runs one fresh
subprocess per tree (interleaved, so both see the same load) that draws the figure ``--calls``
times and reports the CPU seconds (``time.process_time``) of each call, and one more that
counts the Python function calls of a second call (cProfile: independent of the load).

Usage::

    python bench/bench_formations_figure.py --baseline main [--rounds 4] [--calls 4]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "bench" / "out"

CHILD = r"""
import cProfile, io, json, pickle, pstats, sys, time
sys.path.insert(0, sys.argv[1])
from matplotlib.backends.backend_agg import FigureCanvasAgg
from formation_opt.formation._plot import plot_formations
from formation_opt.model import load_system
system = load_system(sys.argv[2])
mission = pickle.loads(open(sys.argv[3], "rb").read())

def draw():
    fig = plot_formations(system, mission)
    FigureCanvasAgg(fig)
    fig.savefig(io.BytesIO(), format="png", dpi=120)      # atomic_savefig's dpi

if sys.argv[4] == "calls":
    draw()
    pr = cProfile.Profile(); pr.enable(); draw(); pr.disable()
    print(json.dumps(pstats.Stats(pr).total_calls))
else:
    cpu = []
    for _ in range(int(sys.argv[4])):
        t = time.process_time(); draw(); cpu.append(time.process_time() - t)
    print(json.dumps(cpu))
"""


def _child(src: Path, mission: Path, solved: Path, arg: str):
    out = subprocess.run([sys.executable, "-c", CHILD, str(src), str(mission), str(solved), arg],
                         check=True, capture_output=True, text=True, cwd=OUT).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default="main")
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--calls", type=int, default=4)
    ap.add_argument("--waypoints", type=int, default=50)
    args = ap.parse_args(argv)
    import yaml

    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_cli import _extract
    from bench_trajectory import mission_data

    import formation_opt as fo

    OUT.mkdir(parents=True, exist_ok=True)
    mission = OUT / f"figure_mission_{args.waypoints}wp.yaml"
    mission.write_text(yaml.safe_dump(mission_data(args.waypoints,
                                                   trajectory={"dynamic": False}),
                                      sort_keys=False))
    system = fo.load_system(mission)
    solved = OUT / f"figure_mission_{args.waypoints}wp.pkl"
    solved.write_bytes(pickle.dumps(fo.solve_mission(system, fo.SolverOptions(seed=0))))
    trees = {"baseline": _extract(args.baseline), "current": ROOT}
    first = {k: [] for k in trees}
    later = {k: [] for k in trees}
    load0 = os.getloadavg()
    for _ in range(args.rounds):
        for label, src in trees.items():
            cpu = _child(src, mission, solved, str(args.calls))
            first[label].append(cpu[0])
            later[label] += cpu[1:]
    calls = {label: _child(src, mission, solved, "calls") for label, src in trees.items()}
    print(f"load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}; {args.rounds} rounds x "
          f"{args.calls} calls per tree, baseline {args.baseline}")
    for label in trees:
        print(f"{label:9s} first call CPU median {statistics.median(first[label]):.3f} s; "
              f"later calls min {min(later[label]):.3f} median "
              f"{statistics.median(later[label]):.3f} s; function calls {calls[label]}")
    r = statistics.median(later["current"]) / statistics.median(later["baseline"])
    print(f"current / baseline: later-call median CPU {r:.3f}, function calls "
          f"{calls['current'] / calls['baseline']:.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
