"""``formation-opt simulate``: the work behind the subcommand (cli.py only parses and calls)."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Mapping
from pathlib import Path

from ..core import InputError, OutputSet, check_writable_dir
from ..model import KeyContext, System, check_payload_inertia, example_path, load_system
from ._engine import SimOptions, control_steps, simulate
from ._output import ANIMATION, FIGURES, write_sim_outputs
from ._references import hold_references, load_references
from ._report import SimReport, evaluate

SIM_FILES = ("sim.csv", "sim_summary.json", *FIGURES, ANIMATION)

DEFAULT_DISTANCE_TOL_M = 0.005   # the trajectory section's default distance_tol


def parse_vector(text: str, option: str) -> tuple[float, float, float]:
    """``"FX,FY,FZ"`` as three finite numbers, or InputError naming ``option``."""
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        vals = ()
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"expected three numbers FX,FY,FZ, got {text!r}", key=option)
    return vals  # type: ignore[return-value]


def distance_tol(system: System) -> float:
    """The mission's ``trajectory.distance_tol`` (default 5 mm), the accepted shortfall below
    the safe distance: of ``simulate`` and of a failure study's rest check (one tolerance)."""
    traj = system.extra.get("trajectory") or {}
    if not isinstance(traj, Mapping) or "distance_tol" not in traj:
        return DEFAULT_DISTANCE_TOL_M
    ctx = KeyContext(system.source)
    tol = ctx.number(traj["distance_tol"], "trajectory.distance_tol", nonneg=True)
    if tol > 1.0:
        raise ctx.fail("trajectory.distance_tol", f"expected at most 1 m, got {tol}")
    return tol


def options_from_args(args: argparse.Namespace) -> SimOptions:
    wind = parse_vector(args.wind_n, "--wind-n") if args.wind_n else (0.0, 0.0, 0.0)
    opts = SimOptions(rate_hz=args.rate_hz, substeps=args.substeps, feedforward=args.controller,
                      delay_s=args.delay, hold_s=args.hold_s, noise_m=args.noise_m,
                      perturb_m=args.perturb_m, seed=args.seed, wind_n=wind,
                      thrust_lag_s=args.thrust_lag_s, ki_per_s=args.ki)
    opts.validate()
    if not (math.isfinite(args.log_hz) and args.log_hz > 0):
        raise InputError(f"expected a positive number, got {args.log_hz!r}", key="--log-hz")
    return opts


def simulate_outdir(system: System, outdir: str | Path, simdir: str | Path, options: SimOptions,
                    *, waypoint: int | None = None, log_hz: float = 100.0, plot: bool = True,
                    animate: bool = False, publish: bool = True) -> tuple[SimReport, list[Path]]:
    """Simulate a ``solve`` output folder and write SIMDIR; validates everything first.

    With ``publish`` (the default) SIMDIR is written as one locked, atomic set
    (:class:`~formation_opt.core.OutputSet`, scoped to the simulation's own files, so a SIMDIR
    that is also a solve's OUTDIR keeps the solve's files): a concurrent run into it is refused,
    an interrupted run leaves the previous simulation complete, and only simulation files an
    earlier run wrote (unchanged since) are removed. ``publish=False`` writes straight into
    ``simdir`` (``solve --simulate`` passes a folder inside its own staged set).
    """
    options.validate()
    check_payload_inertia(system, "the simulation", always=True)
    tol = distance_tol(system)
    refs = (load_references(system, outdir) if waypoint is None
            else hold_references(system, outdir, waypoint))
    control_steps(system, refs, options)          # refused before SIMDIR is created
    if not publish:
        simdir = check_writable_dir(simdir, "-o/--simdir")
        run = simulate(system, refs, options, ground_z_m=refs.ground_z_m)
        report = evaluate(system, refs, run, options, distance_tol_m=tol)
        return report, write_sim_outputs(system, run, report, simdir, rate_hz=options.rate_hz,
                                         log_hz=log_hz, plot=plot, animate=animate)
    inputs = [(system.source, "the mission file")] + [
        (Path(outdir) / name, f"the solve output {name}")
        for name in ("trajectory.csv", "formations.csv", "payload_trajectory.csv", "summary.json")
        + (("liftoff.json",) if (Path(outdir) / "liftoff.json").is_file() else ())]
    with OutputSet(simdir, "-o/--simdir", command="simulate", scope=lambda rel: rel in SIM_FILES,
                   inputs=inputs) as out:
        out.check_targets(SIM_FILES)
        run = simulate(system, refs, options, ground_z_m=refs.ground_z_m)
        report = evaluate(system, refs, run, options, distance_tol_m=tol)
        write_sim_outputs(system, run, report, out.staging, rate_hz=options.rate_hz,
                          log_hz=log_hz, plot=plot, animate=animate)
        out.adopt(".")
        res = out.publish(meta={"mission": system.source, "success": report.success})
    return report, list(res.files)


def run_simulate(args: argparse.Namespace) -> int:
    """Exit 0 within the mission's limits, 1 a limit broken (named), 2 bad input."""
    args.mission = example_path(args.mission, quiet=args.quiet, command="simulate")
    system = load_system(args.mission)
    opts = options_from_args(args)
    if args.waypoint is not None and args.waypoint < 0:
        raise InputError(f"expected a waypoint index >= 0, got {args.waypoint}", key="--waypoint")
    report, files = simulate_outdir(system, args.outdir, args.simdir, opts, waypoint=args.waypoint,
                                    log_hz=args.log_hz, plot=not args.no_plot,
                                    animate=args.animate)
    if not args.quiet:
        print(terminal_summary(report))
        print(f"wrote {len(files)} files to {args.simdir}/: "
              + ", ".join(sorted(Path(f).name for f in files)))
    if not report.success:
        print(f"simulate: {report.status}: {report.message}", file=sys.stderr)
        return 1
    return 0


def terminal_summary(report: SimReport) -> str:
    s = report.summary
    e, a, f = s["payload_position_error_m"], s["payload_orientation_error_deg"], s["final"]
    lines = [
        f"simulation ({s['engine']['name']} {s['engine']['version']}, {s['controller']['model']}"
        f" / feed-forward {s['controller']['feedforward']}, {s['controller']['rate_hz']:g} Hz): "
        f"{s['duration_s']:.2f} s in {s['wall_time_s']:.2f} s "
        f"({s['real_time_factor'] or 0:.0f}x real time)",
        f"  payload error: max {1e3 * e['max']:.1f} mm at t = {e['t_max']:.2f} s, "
        f"RMS {1e3 * e['rms']:.1f} mm"
        + (f"; orientation max {a['max']:.2f} deg" if a["max"] is not None else ""),
        f"  min drone distance {s['min_distance_m']:.4f} m"
        + (f" (safe {s['safe_distance_m']:.4f} m)" if s["safe_distance_m"] is not None else "")
        + f", peak thrust {s['max_thrust_n']:.2f} N, slack events {s['n_slack_events']}",
        f"  settled: payload {1e3 * f['payload_position_error_m']:.3f} mm, drones max "
        f"{1e3 * f['max_drone_position_error_m']:.3f} mm from formations.csv"
        + (f", tensions within {f['max_tension_error_n']:.4f} N" if "max_tension_error_n" in f else ""),
        f"  {report.status}: {report.message}".replace("; warning: ", "\n  warning: "),
    ]
    return "\n".join(lines)
