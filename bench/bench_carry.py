"""Cold solves of a large team at a tilted payload: spread starts carried with the payload
against spread starts computed at the pose (issue 13, 2026-12-17).

``FormationSolver._deterministic_spreads`` now computes the two deterministic spread starts
once, for the level payload, and carries them rigidly with the payload to its pose when the
payload is tilted at most ``CARRY_MAX_TILT_DEG`` (10; ``--carry-max-tilt-deg`` overrides it
here, 90 carries at every tilt) and every carried cable still points up; otherwise it falls
back to the pose's own spread starts. Before, a
solve at any payload rotation other than the cached one computed them at that rotation. For
each team size (``bench_formation.make_system`` ring, cable clearance off as in
``bench_scale.py``) and ``--cases`` seeded random attitudes within ``--tilt-deg`` degrees in
roll, pitch and yaw, both variants solve the same pose with the same seed and options,
interleaved case by case:

* **at pose**: the former behaviour (the spread starts computed at the pose's rotation);
* **carried**: the product's default (with ``--carry-max-tilt-deg``, if given).

Reported per size: the median CPU time of ``solve`` (start generation included: it is what
the change saves, with the active-set rows the computed starts add), the best verified cost
(``bench_formation.judge`` against all pairs) counted as carried lower / higher / equal
(relative 1e-7), and the relative differences.

    python bench/bench_carry.py --sizes 30 50 --cases 6 --tilt-deg 5 15     # ~1 min
    python bench/bench_carry.py --sizes 16 20 30 50 --tilt-deg 0.25 5 15 --carry-max-tilt-deg 90
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as bench_scale.py

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench_formation import judge, make_system  # noqa: E402
from bench_scale import POS, no_clearance  # noqa: E402

import formation_opt as fo  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
MODES = ("at_pose", "carried")


def _at_pose(self, position_m, rotation):
    """The former ``_deterministic_spreads``: the spread starts of the pose's own rotation."""
    n = self.system.n
    shift = np.concatenate([np.tile(np.asarray(position_m, float), n), np.zeros(n)])
    return [x + shift for x in self._spreads_at(np.asarray(rotation, float))]


def one_case(s: fo.System, R: np.ndarray, seed: int, starts: int) -> dict:
    out = {}
    for mode in MODES:
        sol = fo.FormationSolver(s, fo.SolverOptions(seed=seed, starts=starts))
        if mode == "at_pose":
            sol._deterministic_spreads = types.MethodType(_at_pose, sol)
        t = time.process_time()
        r = sol.solve(POS, R)
        cpu = time.process_time() - t
        ok, cost, _ = judge(s, POS, R, r.x) if r.x is not None else (False, np.inf, None)
        out[mode] = {"cpu_s": cpu, "cost_w": float(cost) if ok else float("inf"),
                     "rows": sol.n_safe_rows, "iterations": int(r.n_iterations)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[30, 50])
    ap.add_argument("--cases", type=int, default=6)
    ap.add_argument("--starts", type=int, default=2)
    ap.add_argument("--tilt-deg", type=float, nargs="+", default=[5.0, 15.0])
    ap.add_argument("--carry-max-tilt-deg", type=float, default=None,
                    help="override formation._starts.CARRY_MAX_TILT_DEG for the carried variant")
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "carry.json"))
    a = ap.parse_args(argv)
    if a.carry_max_tilt_deg is not None:
        from formation_opt.formation import _starts
        _starts.CARRY_MAX_TILT_DEG = a.carry_max_tilt_deg
    rows = []
    print(" n | tilt deg | at pose CPU s | carried CPU s | ratio | carried lower / higher / equal"
          " | mean rel | min | max", flush=True)
    for n in a.sizes:
        s = no_clearance(make_system(n))
        for tilt in a.tilt_deg:
            rr = np.random.default_rng(7)
            rots = [fo.rpy_to_matrix(rr.uniform(-tilt, tilt, 3)) for _ in range(a.cases)]
            cases = [{**one_case(s, R, c, a.starts),
                      "payload_tilt_deg": float(np.degrees(np.arccos(min(R[2, 2], 1.0))))}
                     for c, R in enumerate(rots)]
            t0 = np.median([c["at_pose"]["cpu_s"] for c in cases])
            t1 = np.median([c["carried"]["cpu_s"] for c in cases])
            c0 = np.array([c["at_pose"]["cost_w"] for c in cases])
            c1 = np.array([c["carried"]["cost_w"] for c in cases])
            d = c1 / c0 - 1.0
            row = {"n": n, "tilt_deg": tilt, "at_pose_cpu_s": float(t0), "carried_cpu_s": float(t1),
                   "lower": int(np.sum(d < -1e-7)), "higher": int(np.sum(d > 1e-7)),
                   "equal": int(np.sum(np.abs(d) <= 1e-7)), "rel_diff": d.tolist(),
                   "cases": cases}
            rows.append(row)
            print(f"{n:>2} | {tilt:8g} | {t0:13.3f} | {t1:13.3f} | {t0 / t1:5.2f} | "
                  f"{row['lower']} / {row['higher']} / {row['equal']} | {np.mean(d):+.1e} | "
                  f"{np.min(d):+.1e} | {np.max(d):+.1e}", flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"argv": sys.argv[1:], "load_average": os.getloadavg(),
                               "rows": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
