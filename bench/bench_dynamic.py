"""Benchmark: quasi-static against dynamic references, flown in closed loop, in the same run.

Two parts:

1. **Closed loop** on data/rigid_plate_4.yaml at its planned speed, for each controller
   feed-forward (none, velocity, velocity_acceleration): today's quasi-static references and the
   dynamic ones (``trajectory.dynamic: true``) are flown on the product's MuJoCo simulator
   (``formation_opt.simulation``, default) or, with ``--engine rk4``, through the test-grade
   closed-loop model of ``tests/closed_loop_model.py`` (point-mass drones under the chapter-7
   law with the mission's gains, couplings and delays, stiff pull-only cables, rigid payload;
   fixed-step RK4; A TEST-GRADE INTEGRATOR that shares no code with the planner or MuJoCo).
   The plate's inertia is ``payload.inertia`` when the system file has it, else a uniform
   0.8 m x 0.6 m plate of the payload's mass. Errors are over the flight and a 2 s tail
   holding the last reference (both, and each part, are reported).
2. **Export time**: the 50-waypoint mission of bench/bench_trajectory.py exported with and
   without the dynamic step (same formations), as a ratio.

Usage::

    python bench/bench_dynamic.py [--feedforward none velocity velocity_acceleration]
                                  [--waypoints 50] [--skip-time] [--skip-sim] [--json FILE]
                                  [--time-feedforward velocity_acceleration]
                                  [--engine mujoco|rk4] [--skip-heavy] [--skip-plate]
                                  [--heavy-max-speed 1.0]

3. (MuJoCo) data/heavy_lift_8.yaml with ``trajectory.max_speed`` (default 1 m/s), both
   references, each feed-forward.

The dynamic references use the ``min_pop`` timing law (the default with ``dynamic: true``),
the quasi-static ones ``min_snap`` (the default without).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

import formation_opt as fo  # noqa: E402
from formation_opt.trajectory._dynamic import dynamic_settings  # noqa: E402
from formation_opt.trajectory._output import sample, write_trajectories  # noqa: E402

SETTLE_S = 2.0
TAIL_S = 2.0


def plate_inertia(system) -> np.ndarray:
    J = getattr(system.payload, "inertia_kgm2", None)
    if J is not None:
        return np.asarray(J, float)
    m = system.payload.mass_kg
    a, b = 0.8, 0.6                                   # the plate's size (data file comment)
    return np.diag([m * b * b / 12, m * a * a / 12, m * (a * a + b * b) / 12])


def fly(system, mission, solver, dynamic: bool, ff: str, J, outdir: Path) -> dict:
    from closed_loop_model import params_from_system, pose_errors, simulate

    sysd = fo.system_from_dict({**fo.read_yaml(ROOT / "data" / "rigid_plate_4.yaml"),
                                "trajectory": {"dynamic": dynamic}}, source="rigid_plate_4")
    rep = write_trajectories(sysd, mission, outdir, solver=solver, plot=False,
                             dynamic=dynamic_settings(sysd, inertia=J, feedforward=ff))
    traj = rep.trajectory

    def reference(t):
        t = np.asarray(t, float)
        tt = np.clip(t - traj.t0, 0.0, traj.duration)
        moving = ((t >= traj.t0) & (t <= traj.t0 + traj.duration))[:, None, None]
        return tuple(traj.references(tt, m)[..., :3]
                     * (1.0 if m == 0 else moving) for m in range(3))

    f0 = mission.formations[0]
    st = {"x": f0.positions_m, "p": f0.position_m, "quat": fo.matrix_to_quat(f0.rotation)}
    t_sim = time.perf_counter()
    sim = simulate(params_from_system(sysd, J), reference, traj.t0 - SETTLE_S,
                   traj.t0 + traj.duration + TAIL_S, st, feedforward=ff, dt=1e-3, record_every=5)
    t_sim = time.perf_counter() - t_sim
    keep = sim["t"] >= traj.t0
    simk = {k: v[keep] for k, v in sim.items()}
    tg = np.linspace(traj.t0, traj.t0 + traj.duration + TAIL_S,
                     int((traj.duration + TAIL_S) * 200) + 1)
    smp = sample(traj, tg)
    pe, oe = pose_errors(simk, tg, smp["pos"], smp["quat"])
    flight = simk["t"] <= traj.t0 + traj.duration + 1e-9
    tail = {"tail_pos_max_mm": 1e3 * float(pe[~flight].max()),
            "tail_orient_max_deg": float(oe[~flight].max()),
            "flight_pos_max_mm": 1e3 * float(pe[flight].max()),
            "flight_orient_max_deg": float(oe[flight].max())}
    x = simk["x"]
    n = system.n
    dmin = min(float(np.linalg.norm(x[:, i] - x[:, j], axis=1).min())
               for i in range(n) for j in range(i + 1, n))
    return {"status": rep.status, "pos_max_mm": 1e3 * float(pe.max()),
            "pos_rms_mm": 1e3 * float(np.sqrt(np.mean(pe ** 2))), "orient_max_deg": float(oe.max()),
            "min_distance_m": dmin, "min_tension_n": float(simk["T"].min()),
            "sim_wall_s": t_sim, "dynamic": rep.dynamic, **tail}


def fly_mujoco(system, mission, solver, dynamic: bool, ff: str, J, outdir: Path,
               name: str = "rigid_plate_4", trajectory: dict | None = None) -> dict:
    """The same flight on the product's MuJoCo simulator (formation_opt.simulation).

    ``trajectory``: extra keys of the mission's ``trajectory:`` section (e.g. ``max_speed``);
    the timing law is each setting's default (``min_snap`` quasi-static, ``min_pop`` dynamic).
    """
    from formation_opt.formation import write_outputs
    from formation_opt.simulation import SimOptions, evaluate, load_references, simulate

    raw = fo.read_yaml(ROOT / "data" / f"{name}.yaml")
    raw["trajectory"] = {**(trajectory or {}), "dynamic": dynamic}
    sysd = fo.system_from_dict(raw, source=name)
    rep = write_trajectories(sysd, mission, outdir, solver=solver, plot=False,
                             dynamic=dynamic_settings(sysd, inertia=J, feedforward=ff))
    write_outputs(sysd, mission, outdir, plot=False)
    opts = SimOptions(feedforward=ff, hold_s=TAIL_S)
    t_sim = time.perf_counter()
    refs = load_references(sysd, outdir)
    run = simulate(sysd, refs, opts)
    t_sim = time.perf_counter() - t_sim
    sr = evaluate(sysd, refs, run, opts)
    sm = sr.summary
    return {"status": rep.status, "sim_status": sr.status, "shape": rep.shape,
            "max_thrust_n": sm["max_thrust_n"], "thrust_limit_n": float(sysd.max_thrusts_n.min()),
            "safe_distance_m": sm["safe_distance_m"],
            "settle_s": (rep.dynamic or {}).get("settle_s"),
            "pos_max_mm": 1e3 * sm["payload_position_error_m"]["max"],
            "pos_rms_mm": 1e3 * sm["payload_position_error_m"]["rms"],
            "orient_max_deg": sm["payload_orientation_error_deg"]["max"],
            "min_distance_m": sm["min_distance_m"], "min_tension_n": float("nan"),
            "flight_pos_max_mm": float("nan"), "tail_pos_max_mm": float("nan"),
            "n_slack_events": sm.get("n_slack_events"), "engine": sm.get("engine"),
            "sim_wall_s": t_sim, "dynamic": rep.dynamic}


def export_time(n_waypoints: int, feedforward: str) -> dict:
    from bench_trajectory import make_mission

    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        # warm-up (imports, figure machinery) outside the timed exports, both kinds
        for dyn in (False, True):
            system = make_mission(3, trajectory={"dynamic": dyn})
            solver = fo.FormationSolver(system)
            write_trajectories(system, fo.solve_mission(system, solver=solver),
                               Path(tmp) / f"warm{dyn}", solver=solver,
                               dynamic=dynamic_settings(system, inertia=plate_inertia(system),
                                                        feedforward=feedforward) if dyn else None)
        for dyn in (False, True):
            system = make_mission(n_waypoints, trajectory={"dynamic": dyn})
            solver = fo.FormationSolver(system)
            mission = fo.solve_mission(system, solver=solver)
            t0, c0 = time.perf_counter(), time.process_time()
            rep = write_trajectories(system, mission, Path(tmp) / str(dyn), solver=solver,
                                     dynamic=dynamic_settings(system, inertia=plate_inertia(system),
                                                              feedforward=feedforward)
                                     if dyn else None)
            out["dynamic" if dyn else "quasi_static"] = {
                "export_s": time.perf_counter() - t0, "export_cpu_s": time.process_time() - c0,
                "status": rep.status,
                "timings_s": rep.timings_s, "min_distance_m": rep.min_distance_m,
                "n_violations": rep.n_violations}
    out["ratio"] = out["dynamic"]["export_s"] / out["quasi_static"]["export_s"]
    out["ratio_cpu"] = out["dynamic"]["export_cpu_s"] / out["quasi_static"]["export_cpu_s"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feedforward", nargs="+",
                    default=["none", "velocity", "velocity_acceleration"])
    ap.add_argument("--waypoints", type=int, default=50)
    ap.add_argument("--skip-time", action="store_true")
    ap.add_argument("--skip-sim", action="store_true")
    ap.add_argument("--skip-heavy", action="store_true", help="skip the heavy_lift_8 flights")
    ap.add_argument("--skip-plate", action="store_true", help="skip the rigid_plate_4 flights")
    ap.add_argument("--heavy-max-speed", type=float, default=1.0,
                    help="trajectory.max_speed of the heavy_lift_8 flights (m/s)")
    ap.add_argument("--engine", choices=("rk4", "mujoco"), default="mujoco",
                    help="closed loop: the product's MuJoCo simulator (formation_opt.simulation, "
                         "default) or the test-grade RK4 model of tests/closed_loop_model.py")
    ap.add_argument("--time-feedforward", default="velocity_acceleration",
                    help="controller feed-forward of the timed dynamic export")
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "out" / "bench_dynamic.json")
    args = ap.parse_args(argv)
    result: dict = {"integrator": "test-grade RK4 (tests/closed_loop_model.py), not MuJoCo"
                    if args.engine == "rk4" else "MuJoCo (formation_opt.simulation)"}
    ok = True
    if not args.skip_sim and not args.skip_plate:
        system = fo.load_system(ROOT / "data" / "rigid_plate_4.yaml")
        J = plate_inertia(system)
        solver = fo.FormationSolver(system)
        mission = fo.solve_mission(system, solver=solver)
        print(f"closed loop, rigid_plate_4 at its planned speed, inertia diag "
              f"{np.round(np.diag(J), 4).tolist()} kg m^2; {result['integrator']}")
        print(f"{'feedforward':22s} {'references':12s} {'pos max/rms mm':>16s} {'orient max deg':>15s}"
              f" {'min dist m':>11s} {'min T N':>8s}  {'flight / tail pos max mm':>25s}")
        result["closed_loop"] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for ff in args.feedforward:
                row = {}
                for dyn in (False, True):
                    flyer = fly_mujoco if args.engine == "mujoco" else fly
                    r = flyer(system, mission, solver, dyn, ff, J, Path(tmp) / f"{ff}_{dyn}")
                    row["dynamic" if dyn else "quasi_static"] = r
                    print(f"{ff:22s} {'dynamic' if dyn else 'quasi-static':12s} "
                          f"{r['pos_max_mm']:8.2f}/{r['pos_rms_mm']:6.2f} {r['orient_max_deg']:15.3f}"
                          f" {r['min_distance_m']:11.4f} {r['min_tension_n']:8.3f}  "
                          f"{r['flight_pos_max_mm']:12.2f} / {r['tail_pos_max_mm']:8.2f}")
                d, q = row["dynamic"], row["quasi_static"]
                row["ratio_pos_max"] = d["pos_max_mm"] / q["pos_max_mm"]
                ok &= d["pos_max_mm"] <= 10.0 and d["orient_max_deg"] <= 0.5
                if args.engine == "mujoco":
                    ok &= d["sim_status"] == "within_limits"
                result["closed_loop"][ff] = row
    if not args.skip_sim and args.engine == "mujoco" and not args.skip_heavy:
        name, extra = "heavy_lift_8", {"max_speed": args.heavy_max_speed}
        system = fo.load_system(ROOT / "data" / f"{name}.yaml")
        J = np.asarray(system.payload.inertia_kgm2, float)
        print(f"closed loop, {name} with trajectory.max_speed {args.heavy_max_speed} m/s")
        result["heavy_lift_8"] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for ff in args.feedforward:
                row = {}
                for dyn in (False, True):
                    raw = fo.read_yaml(ROOT / "data" / f"{name}.yaml")
                    raw["trajectory"] = {**extra, "dynamic": dyn}
                    sysd = fo.system_from_dict(raw, source=name)
                    solver = fo.FormationSolver(sysd)
                    mission = fo.solve_mission(sysd, solver=solver)
                    r = fly_mujoco(sysd, mission, solver, dyn, ff, J, Path(tmp) / f"h{ff}_{dyn}",
                                   name=name, trajectory=extra)
                    row["dynamic" if dyn else "quasi_static"] = r
                    print(f"{ff:22s} {'dynamic' if dyn else 'quasi-static':12s} "
                          f"{r['pos_max_mm']:8.2f}/{r['pos_rms_mm']:6.2f} {r['orient_max_deg']:15.3f}"
                          f" {r['min_distance_m']:11.4f}  peak thrust {r['max_thrust_n']:.2f} N"
                          f"  {r['sim_status']}")
                d = row["dynamic"]
                ok &= d["pos_max_mm"] <= 10.0 and d["orient_max_deg"] <= 0.5 and \
                    d["sim_status"] == "within_limits"
                result["heavy_lift_8"][ff] = row
    if not args.skip_time:
        tr = export_time(args.waypoints, args.time_feedforward)
        result["export_time"] = tr
        print(f"export ({args.time_feedforward}), {args.waypoints} waypoints: quasi-static {tr['quasi_static']['export_s']:.2f} s"
              f" ({tr['quasi_static']['status']}), dynamic {tr['dynamic']['export_s']:.2f} s "
              f"({tr['dynamic']['status']}, dynamic step {tr['dynamic']['timings_s'].get('dynamic', 0):.2f} s)"
              f": ratio {tr['ratio']:.2f} (CPU {tr['quasi_static']['export_cpu_s']:.2f} / "
              f"{tr['dynamic']['export_cpu_s']:.2f} s: {tr['ratio_cpu']:.2f}; target <= 2)")
        ok &= tr["ratio"] <= 2.0
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2, default=str))
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
