"""Benchmark: the spread start of a large team (``formation/_spread.py``), former code against today's.

The former ``_spread.py`` is read from git (``--baseline-rev``, default the commit before the
near-pair list) and run in the same process, alternately with today's, from the same initial
slopes ``_starts.py`` uses: the staggered pattern (``pattern``), the mild outward splay
(``outward``) and one random start (``random``: the splay plus ``N(0, 0.3)`` slopes, seed 0).
Teams are ``bench_formation.make_system(n)`` (ring, and the ``"spaced"`` layout) at a level
payload, pairs ``reach_pairs``. Reported: the CPU time of one ``spread_start`` call
(``time.process_time``, the minimum of ``--repeat`` alternating runs), the ratio former/today,
and the largest difference of the drone positions between the two starts (m).

    python bench/bench_spread.py                      # ~1 min
    python bench/bench_spread.py --sizes 16 30 --spaced

Writes ``bench/out/spread.json`` (untracked) and prints a table.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # as the other benchmarks (bench_scale.py)

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))
from bench_formation import make_system  # noqa: E402

import formation_opt as fo  # noqa: E402
from formation_opt.formation import _spread as today  # noqa: E402
from formation_opt.formation._pairs import pattern_start, reach_pairs  # noqa: E402

BASELINE_REV = "b8a924e"   # main before the near-pair list of the spread start


def former_module(rev: str) -> types.ModuleType:
    """``formation_opt/formation/_spread.py`` at git revision ``rev``, as a module."""
    src = subprocess.run(["git", "show", f"{rev}:formation_opt/formation/_spread.py"], cwd=ROOT,
                         check=True, capture_output=True, text=True).stdout
    mod = types.ModuleType("formation_opt.formation._spread_former")
    mod.__package__ = "formation_opt.formation"
    exec(compile(src, f"{rev}:_spread.py", "exec"), mod.__dict__)
    return mod


def initial_slopes(system) -> dict:
    """The slopes ``_starts.py`` starts the spreads from (level payload at the origin)."""
    n, z, R = system.n, np.zeros(3), np.eye(3)
    p = fo.attachment_points(system, z, R)
    c = pattern_start(system, z, R)[:3 * n].reshape(-1, 3) - p
    out = today.outward_slopes(system, z, R)
    return {"pattern": c[:, :2] / np.maximum(c[:, 2:3], 1e-3), "outward": out,
            "random": out + np.random.default_rng(0).normal(0.0, 0.3, (n, 2))}


def cpu(fn, *args) -> tuple[float, np.ndarray]:
    t = time.process_time()
    x = fn(*args)
    return time.process_time() - t, x


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 30, 50, 100, 200])
    ap.add_argument("--spaced", type=int, nargs="*", default=[100, 200],
                    help="sizes of the 'spaced' layout")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline-rev", default=BASELINE_REV)
    ap.add_argument("--json", default=str(ROOT / "bench" / "out" / "spread.json"))
    a = ap.parse_args(argv)
    former = former_module(a.baseline_rev)
    cases = [(n, "ring") for n in a.sizes] + [(n, "spaced") for n in a.spaced]
    print(f"load average {os.getloadavg()[0]:.2f}; former = {a.baseline_rev}", flush=True)
    print(f"{'n':>4} {'layout':>6} {'start':>8} {'pairs':>6} | {'former ms':>9} {'today ms':>9}"
          f" {'ratio':>6} | {'max |dq| m':>10}", flush=True)
    rows = []
    for n, layout in cases:
        s = make_system(n, layout=layout)
        pairs = reach_pairs(s)
        z, R = np.zeros(3), np.eye(3)
        for name, h0 in initial_slopes(s).items():
            t_old, t_new = [], []
            for _ in range(max(1, a.repeat)):
                t, x_old = cpu(former.spread_start, s, z, R, h0, pairs)
                t_old.append(t)
                t, x_new = cpu(today.spread_start, s, z, R, h0, pairs)
                t_new.append(t)
            dq = float(np.max(np.abs(x_old[:3 * n] - x_new[:3 * n])))
            r = {"n": n, "layout": layout, "start": name, "pairs": len(pairs),
                 "former_s": min(t_old), "today_s": min(t_new), "max_dq_m": dq}
            rows.append(r)
            print(f"{n:>4} {layout:>6} {name:>8} {len(pairs):>6} | {1e3 * r['former_s']:>9.1f} "
                  f"{1e3 * r['today_s']:>9.1f} {r['former_s'] / r['today_s']:>6.2f} | {dq:>10.1e}",
                  flush=True)
    tot_old = sum(r["former_s"] for r in rows)
    tot_new = sum(r["today_s"] for r in rows)
    print(f"total: former {tot_old:.3f} s, today {tot_new:.3f} s, ratio {tot_old / tot_new:.2f}; "
          f"largest |dq| {max(r['max_dq_m'] for r in rows):.1e} m; load average "
          f"{os.getloadavg()[0]:.2f}", flush=True)
    out = Path(a.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"baseline_rev": a.baseline_rev, "rows": rows}, indent=1))
    print("wrote", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
