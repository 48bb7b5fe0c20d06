"""Lift-off and set-down of every bundled mission in MuJoCo with a floor.

Compares the planner's references from the inverted controller law (the default) with the
baseline a user would otherwise fly: references equal to the planned drone motion plus the
static eq. 8.2 offsets (``invert=False``, the drones lag them by about ``kd/kp``). Reports,
per mission and phase, the peak tension (every control step of the simulator's tension
series) over the formation's largest, the excess impulse, the payload's swing and tilt, and
whether any cable came taut before its turn. Writes ``bench/out/liftoff.json``.

    PYTHONPATH=$PWD python bench/bench_liftoff.py [--missions point_mass_ch8 ...]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

import formation_opt as fo
from formation_opt.liftoff import plan_liftoff, plan_setdown, to_pieces, validate
from formation_opt.liftoff._products import _sampled

DATA = Path(__file__).resolve().parent.parent / "formation_opt" / "data"
MISSIONS = ("point_mass_ch8", "rigid_plate_4", "heavy_lift_8", "crazyflie_3")
VARIANTS = ("inverted", "pieces", "baseline")


def run(name: str, variant: str) -> dict:
    """``inverted``: the plan's references; ``pieces``: the polynomial pieces that
    ``solve`` writes (what is flown); ``baseline``: ``invert=False``."""
    s = fo.load_system(DATA / f"{name}.yaml")
    solver = fo.FormationSolver(s, fo.SolverOptions(starts=4, seed=0))
    out = {}
    for kind, w, planner in (("liftoff", s.waypoints[0], plan_liftoff),
                             ("setdown", s.waypoints[-1], plan_setdown)):
        f = solver.solve(w.position_m, w.rotation)
        plan = planner(s, f.positions_m, f.references_m, w.position_m, w.rotation,
                       invert=variant != "baseline")
        if variant == "pieces":
            plan = _sampled(plan, to_pieces(plan, np.zeros(s.n)))
        t0 = time.perf_counter()
        r = validate(s, plan, f)
        out[kind] = {"success": r.success, "peak_ratio_of_max": r.peak_ratio_of_max,
                     "peak_tension_ratio_per_cable": r.peak_tension_ratio,
                     "peak_tension_n": max(r.peak_tension_n),
                     "formation_max_tension_n": max(r.formation_tension_n),
                     "excess_impulse_n_s": r.excess_impulse_n_s, "swing_m": r.swing_m,
                     "tilt_deg": r.tilt_deg, "order_ok": r.order_ok, "taut_s": r.taut_s,
                     "planned_taut_s": r.planned_taut_s, "final_error_m": r.final_error_m,
                     "wall_s": time.perf_counter() - t0, "message": r.message}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--missions", nargs="+", default=list(MISSIONS))
    args = ap.parse_args()
    res = {"load_average": os.getloadavg()[0], "missions": {}}
    for name in args.missions:
        res["missions"][name] = {v: run(name, v) for v in VARIANTS}
        for variant in VARIANTS:
            for kind, r in res["missions"][name][variant].items():
                print(f"{name:15s} {variant:8s} {kind:7s} peak {r['peak_ratio_of_max']:6.2f} x "
                      f"({r['peak_tension_n']:.3f} N / {r['formation_max_tension_n']:.3f} N), "
                      f"excess {r['excess_impulse_n_s']:.2e} N s, swing "
                      f"{1e3 * r['swing_m']:.2f} mm, tilt {r['tilt_deg']:.3f} deg, order "
                      f"{'ok' if r['order_ok'] else 'EARLY'}, {'pass' if r['success'] else 'FAIL'}")
    out = Path(__file__).resolve().parent / "out"
    out.mkdir(exist_ok=True)
    (out / "liftoff.json").write_text(json.dumps(res, indent=1))
    print(f"load average {res['load_average']:.2f}; wrote {out / 'liftoff.json'}")


if __name__ == "__main__":
    main()
