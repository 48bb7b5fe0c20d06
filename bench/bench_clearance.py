"""Cable-clearance rounds: the current tree against a git revision, same missions, same seeds.

Before 2026-12-17 a team of at most ``large_team`` (12) drones whose cables came closer than
``constraints.cable_clearance`` (default 0.05 m) re-ran its whole multistart once per round of
added clearance rows; since then only the candidates that broke a row are solved again. For each
mission this solves every waypoint (``solve_mission``, default options) in a subprocess for each
tree, alternately, and reports CPU seconds, IPOPT runs and the costs (which should be equal).

    python bench/bench_clearance.py --baseline bfca78f
    python bench/bench_clearance.py --baseline bfca78f --missions data/heavy_lift_8.yaml --repeat 3

Writes ``bench/out/bench_clearance.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cli import OUT, ROOT, _extract  # noqa: E402

CHILD = r"""
import json, sys, time
import numpy as np
import formation_opt as fo
sys.path.insert(0, {tests!r})
from conftest import ring_team_data
out = {{}}
for spec in {missions!r}:
    if spec.startswith("ring"):
        n = int(spec[4:])
        d = ring_team_data(n, lengths_m=[1.0, 1.5] * (n // 2))
        d["mission"] = {{"waypoints": [{{"t": 0.0, "position": [0.0, 0.0, 1.5]}}]}}
        system = fo.system_from_dict(d, source=spec)
    else:
        system = fo.load_system(spec)
    solver = fo.FormationSolver(system)
    runs = []
    solver.on_solve = lambda: runs.append(1)
    c = time.process_time()
    m = fo.solve_mission(system, solver=solver)
    out[spec] = {{"cpu_s": time.process_time() - c, "ipopt_runs": len(runs),
                  "costs_w": [float(f.cost_w) for f in m.formations],
                  "success": bool(m.success), "clearance_pairs": len(solver.clearance_pairs)}}
print(json.dumps(out))
"""


def run_tree(src: Path, missions: list[str]) -> dict:
    code = CHILD.format(tests=str(ROOT / "tests"), missions=missions)
    env = dict(os.environ, PYTHONPATH=str(src), MPLBACKEND="Agg", OPENBLAS_NUM_THREADS="1")
    r = subprocess.run([sys.executable, "-c", code], cwd=src, env=env, capture_output=True,
                       text=True)
    if r.returncode != 0:
        raise SystemExit(f"run in {src} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare with")
    ap.add_argument("--missions", nargs="+",
                    default=["data/crazyflie_3.yaml", "data/heavy_lift_8.yaml", "ring12"],
                    help="mission files, or ringN (N drones, cables 1.0 / 1.5 m alternating)")
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)
    missions = [m if m.startswith("ring") else str((ROOT / m).resolve()) for m in args.missions]
    base = _extract(args.baseline)
    res: dict = {"baseline": args.baseline, "load_before": os.getloadavg(), "rounds": []}
    for _ in range(args.repeat):
        res["rounds"].append({"current": run_tree(ROOT, missions),
                              "baseline": run_tree(base, missions)})
    res["load_after"] = os.getloadavg()
    print(f"{'mission':32s} {'base CPU s':>10s} {'now CPU s':>10s} {'ratio':>6s} "
          f"{'runs':>11s}  costs equal")
    for m in missions:
        b = min(r["baseline"][m]["cpu_s"] for r in res["rounds"])
        c = min(r["current"][m]["cpu_s"] for r in res["rounds"])
        rb, rc = res["rounds"][0]["baseline"][m], res["rounds"][0]["current"][m]
        same = all(abs(x - y) <= 1e-9 * abs(x) for x, y in zip(rb["costs_w"], rc["costs_w"]))
        print(f"{Path(m).name:32s} {b:10.2f} {c:10.2f} {b / c:6.1f} "
              f"{rb['ipopt_runs']:5d}/{rc['ipopt_runs']:<5d}  {same}")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "bench_clearance.json").write_text(json.dumps(res, indent=1), encoding="utf-8")
    print(f"load average {res['load_before']} -> {res['load_after']}; "
          f"wrote {OUT / 'bench_clearance.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
