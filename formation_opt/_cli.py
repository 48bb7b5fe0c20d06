"""``formation-opt solve``: the work behind the subcommand (cli.py only parses and calls).

The run writes OUTDIR as one locked, atomic, manifest-tracked set (``OutputSet``, see
``docs/reliability.md``): a second run into the same folder is refused, nothing in OUTDIR
changes until every file is written, and only files an earlier run wrote (and nobody changed
since) are removed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from contextlib import ExitStack
from pathlib import Path

from .core import (
    InputError,
    OutputSet,
    Progress,
    atomic_write_json,
    atomic_write_text,
    cap_workers,
    note,
)
from .formation import (
    FormationSolver,
    SolverOptions,
    margin_line,
    margin_summary,
    solve_mission,
    stage_formations_figure,
    terminal_summary,
    with_formations,
    write_outputs,
)
from .model import example_path, load_system
from .trajectory import parse_options as parse_trajectory_options
from .trajectory import planned_files, planned_solves, write_trajectories

DEFAULT_MISSION_NAME = "point_mass_ch8.yaml"
FORMATION_FILES = ("formations.csv", "summary.json", "formations.png")
# bounded counts (docs/reliability.md): beyond these a run takes days, not minutes
MAX_STARTS = 10_000
MAX_AUDIT = 10_000
MAX_REFRESH = 1_000
MAX_SEED = 2 ** 32 - 1
MAX_WORKERS = 1_024


def default_mission() -> Path:
    """The bundled default example (the seed's chapter 8 point-mass experiment)."""
    from . import data_path

    return Path(str(data_path(DEFAULT_MISSION_NAME)))


def check_count(value, key: str, lo: int, hi: int) -> int:
    """An integer option within ``[lo, hi]`` (InputError naming the option otherwise)."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(f"expected an integer in [{lo}, {hi:,}], got {value!r}", key=key)
    return value


def run_solve(args: argparse.Namespace) -> int:
    """Solve, verify and write every waypoint. Exit 0 all verified, 1 a waypoint infeasible."""
    path = (example_path(args.mission, quiet=args.quiet, command="solve") if args.mission
            else default_mission())
    starts = None if args.starts is None else check_count(args.starts, "--starts", 1, MAX_STARTS)
    audit = check_count(args.audit, "--audit", 0, MAX_AUDIT)
    refresh = check_count(args.refresh, "--refresh", 0, MAX_REFRESH)
    seed = check_count(args.seed, "--seed", 0, MAX_SEED)
    workers, lowered = cap_workers(check_count(args.workers, "--workers", 0, MAX_WORKERS),
                                   "--workers")
    limit = getattr(args, "time_limit", None)
    if limit is not None and not (math.isfinite(limit) and limit > 0):
        raise InputError(f"expected a positive number of seconds, got {limit!r}", key="--time-limit")
    quiet = bool(args.quiet)
    plot = not args.no_plot
    system = load_system(path, require_mission=True)
    topts = None if args.no_trajectory else parse_trajectory_options(system)  # refused early
    if topts is not None and topts.dynamic:        # ... and so is a missing payload.inertia
        from .trajectory import check_dynamic_inputs

        check_dynamic_inputs(system)
    export = _export_request(args, system)  # bad --export / export: refused before solving
    lift = _liftoff_request(args, system)   # bad liftoff: section refused before solving
    simulate = bool(getattr(args, "simulate", False))
    if simulate:
        from .model import check_payload_inertia

        if args.no_trajectory:
            raise InputError("nothing to simulate without a trajectory", key="--simulate")
        check_payload_inertia(system, "the simulation (--simulate)", always=True)
    with OutputSet(args.outdir, "-o/--outdir", command="solve",
                   inputs=[(path, "the mission file")]) as out, ExitStack() as stack:
        if topts is not None:
            out.check_targets(list(FORMATION_FILES) + planned_files(system, topts)
                              + (["liftoff.json"] if lift is not None else []))
        else:
            out.check_targets(FORMATION_FILES)
        if out.recovered and not quiet:
            note(f"solve: {out.outdir}: {out.recovered}")
        if lowered and not quiet:
            note(f"solve: {lowered}")
        options = SolverOptions(starts=starts, refresh_starts=refresh, seed=seed, workers=workers,
                                time_limit_s=limit, progress=not quiet)
        solver = stack.enter_context(FormationSolver(system, options))  # (closes a pool)
        n_wp = len(system.waypoints)
        total = options.starts_for(system.n) + (n_wp - 1) * (1 + refresh) + audit * n_wp
        with Progress("solve: formations", total, enabled=not quiet) as prog:
            solver.on_solve, solver.on_plan = prog.update, prog.extend
            mission = solve_mission(system, solver=solver, audit_starts=audit)
        if plot:   # drawn on the other core while the trajectory is computed
            stage_formations_figure(system, mission, out)
        extra: dict = {}
        traj_report = None
        if mission.success and topts is not None:
            est = planned_solves(topts, n_wp - 1)
            with Progress("solve: trajectory", est, enabled=not quiet) as prog:
                solver.on_solve, solver.on_plan = prog.update, prog.extend
                traj_report = write_trajectories(system, mission, out, solver=solver, plot=plot)
            if traj_report.replaced_waypoints:
                # the trajectory flies through formations that replaced the mission's at some
                # waypoints (another branch than the path arrives at): write those
                mission = with_formations(mission, traj_report.trajectory.waypoint_formations)
                if plot:
                    out.wait()     # the first formations.png is drawn before it is replaced
                    stage_formations_figure(system, mission, out)
        solver.on_solve = solver.on_plan = None
        if traj_report is not None:
            extra["trajectory"] = traj_report.to_dict()
        if lift is not None and traj_report is not None and traj_report.success:
            from .liftoff import add_to_outputs  # rewrites the staged flyable files

            extra["liftoff"] = add_to_outputs(system, mission, out.staging, lift)
            out.stage("liftoff.json")
        # (a rejected trajectory is not flown: its thrusts are not the mission's margins)
        margins = margin_summary(system, mission, traj_report.thrust_fraction
                                 if traj_report is not None and traj_report.success else None)
        extra["thrust_margins"] = margins
        flown = traj_report.waypoint_times_s if traj_report is not None and \
            len(traj_report.waypoint_times_s) == len(system.waypoints) else None
        write_outputs(system, mission, out, plot=plot, extra=extra, flown_times_s=flown,
                      figure_staged=plot)
        exported = None
        if export or simulate:
            out.wait()  # the figures are in place before anything reads the staging folder
        if export and traj_report is not None and traj_report.success:
            from .export import export_run

            exported = export_run(out.staging, export[0], options=export[1])
            for f in exported.files:  # written into the staging folder: part of this set
                out.stage(Path(f).relative_to(out.staging))
        sim = _simulate(system, out, traj_report, plot) if simulate else None
        # what publishing will remove is known once every file is staged: add it to summary.json
        removed, kept = out.plan()
        summary = json.loads(out.stage("summary.json").read_text(encoding="utf-8"))
        if traj_report is not None:
            traj_report.removed_files = [str(out.final(r)) for r in removed]
            summary["trajectory"]["removed_files"] = traj_report.removed_files
        summary["removed_files"] = [str(out.final(r)) for r in removed]
        summary["kept_files"] = [str(out.final(r)) for r in kept]
        if sim is not None:
            summary["simulation"] = sim
        atomic_write_json(out.stage("summary.json"), summary)
        res = out.publish(meta={"mission": system.source, "success": mission.success})
    if not quiet:
        print(terminal_summary(system, mission))
        if margin_line(margins):
            print(margin_line(margins))
        if traj_report is not None:
            if traj_report.success:      # a failure's message goes to stderr, once (below)
                print(f"trajectory: {traj_report.message}")
            for w in traj_report.warnings:
                print(f"warning: {w}")
        if "liftoff" in extra:
            from .liftoff import report_line

            print(report_line(extra["liftoff"]))
        if sim is not None:
            print(f"simulation: {sim['message']}")
        if exported is not None:
            from .export import report_lines

            print(report_lines(exported, out.outdir))
        elif export:
            print("export: skipped, the trajectory was not verified (nothing flyable to export)")
        for w in margins["warnings"]:
            print(f"warning: {w}")
        _print_files(out.outdir, res)
    if not mission.success:
        for line in failure_lines(system, mission):
            print(line, file=sys.stderr)
        return 1
    if traj_report is not None and not traj_report.success:
        print(f"trajectory: {traj_report.status.value}: {traj_report.message}", file=sys.stderr)
        return 1
    if "liftoff" in extra and not extra["liftoff"]["success"]:
        for kind in ("liftoff", "setdown"):
            if extra["liftoff"].get(kind) and not extra["liftoff"][kind]["success"]:
                print(f"{kind}: {extra['liftoff'][kind]['message']}", file=sys.stderr)
        return 1
    return 0


def _print_files(outdir: Path, res) -> None:
    def listing(paths) -> str:
        rel = sorted(str(Path(f).relative_to(outdir)) for f in paths)
        return ", ".join(rel[:10]) + (f", ... ({len(rel) - 10} more)" if len(rel) > 10 else "")

    print(f"wrote {len(res.files)} files to {outdir}/: {listing(res.files)}")
    if res.removed:
        print(f"removed {len(res.removed)} files an earlier run wrote: {listing(res.removed)}")
    if res.kept:
        print(f"kept {len(res.kept)} files an earlier run wrote that were changed since: "
              f"{listing(res.kept)}")


def _simulate(system, out: OutputSet, traj_report, plot: bool) -> dict:
    """``solve --simulate``: fly the staged, verified result into ``sim/`` of the same set.

    The simulation reads the staged files and writes into the staging folder, so its results
    are published (and later removed) together with the run they belong to.
    """
    if traj_report is None or not traj_report.success:
        why = "no trajectory was built" if traj_report is None else "the trajectory was rejected"
        return {"success": False, "status": "skipped", "message": f"not simulated: {why}"}
    from .simulation import SimOptions, simulate_outdir

    report, _ = simulate_outdir(system, out.staging, out.staging / "sim", SimOptions(), plot=plot,
                                publish=False)
    for rel in out.adopt("sim"):  # the simulation read the staging folder: name OUTDIR instead
        if rel.endswith(".json"):
            f = out.staging / rel
            text = f.read_text(encoding="utf-8")
            atomic_write_text(f, text.replace(str(out.staging), str(out.outdir)))
    s = report.summary
    return {"success": report.success, "status": report.status, "message": report.message,
            "folder": "sim", "engine": s["engine"],
            "payload_position_error_m": s["payload_position_error_m"],
            "payload_orientation_error_deg": s["payload_orientation_error_deg"],
            "min_distance_m": s["min_distance_m"], "safe_distance_m": s["safe_distance_m"],
            "max_thrust_n": s["max_thrust_n"], "n_slack_events": s["n_slack_events"]}


def _export_request(args: argparse.Namespace, system):
    """``--export`` formats and the mission's ``export:`` options, or None (validated early)."""
    from .export import check_export_names, parse_export, parse_formats

    opts = parse_export(system.extra.get("export"), system.source, system.names)
    if not getattr(args, "export", None):
        return None
    if args.no_trajectory:
        raise InputError("--export needs the trajectory (drop --no-trajectory)", key="--export")
    fmts = parse_formats(args.export, "--export")
    check_export_names(fmts, system.names, system.source)   # (before solving)
    return fmts, opts


def _liftoff_request(args: argparse.Namespace, system):
    """The mission's ``liftoff:`` options when enabled (validated early), else None."""
    from .liftoff import parse_liftoff

    opts = parse_liftoff(system.extra.get("liftoff"), system.source)
    if not opts.enabled or args.no_trajectory:
        return None
    from .model import check_payload_inertia

    # the lift-off is validated in the simulator, which needs a rigid payload's inertia
    check_payload_inertia(system, "the lift-off's validation (liftoff: enabled)", always=True)
    return opts


def failure_lines(system, mission) -> list[str]:
    """One line per distinct failure reason, naming every waypoint that has it."""
    groups: dict[tuple[str, str], list[int]] = {}
    for k in mission.failed:
        f = mission.formations[k]
        groups.setdefault((f.status.value, f.message), []).append(k)
    lines = []
    for (status, msg), ks in groups.items():
        ts = [system.waypoints[k].t_s for k in ks]
        if len(ks) == 1:
            where = f"waypoint {ks[0]} (t = {ts[0]:g} s)"
        else:
            shown = ", ".join(str(k) for k in ks[:12]) + (", ..." if len(ks) > 12 else "")
            where = f"{len(ks)} waypoints ({shown}; t = {min(ts):g} to {max(ts):g} s)"
        lines.append(f"{where}: {status}: {msg}")
    return lines
