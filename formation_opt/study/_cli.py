"""``formation-opt sweep`` and ``formation-opt compare``: the work behind the subcommands."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ..core import (
    InputError,
    atomic_write_json,
    cap_workers,
    check_distinct_outputs,
    check_writable_dir,
    folder_lock,
)
from ..model import example_path

STUDY_FILES = ("results.parquet", "summary.json", "study.png", "study.json")


def run_sweep(args: argparse.Namespace) -> int:
    """Run or resume a study. Exit 0 when every task ran, 2 on bad input.

    Every argument is checked before anything is created: a bad ``--workers``, a missing
    scheduler file, a bad study file or an unreachable scheduler leave no OUTDIR behind.
    """
    from ._backend import DaskBackend, LocalBackend, check_scheduler_file
    from ._run import run_study
    from ._spec import load_study

    if args.scheduler and args.scheduler_file:
        raise InputError("give --scheduler or --scheduler-file, not both", key="--scheduler")
    dask = bool(args.scheduler or args.scheduler_file)
    if dask:
        if args.scheduler_file:
            check_scheduler_file(args.scheduler_file)
        if args.workers is not None:
            raise InputError("--workers is for local processes; a Dask cluster has its own "
                             "workers", key="--workers")
        local = None
    else:
        local = LocalBackend(args.workers)           # (checks the count)
    args.study = example_path(args.study, quiet=args.quiet, command="sweep")
    spec = load_study(args.study)
    out = Path(args.outdir)
    if out.exists() and not out.is_dir():
        raise InputError("expected a folder, but a file of that name exists", source=str(out),
                         key="-o/--outdir")
    check_distinct_outputs([(out / f, "-o/--outdir") for f in STUDY_FILES],  # (creates nothing)
                           inputs=[(args.study, "the study file"),
                                   (spec.mission_source, "the mission file")])
    if dask:     # (connecting is the last check: an unreachable scheduler is refused here)
        backend = DaskBackend(scheduler=args.scheduler, scheduler_file=args.scheduler_file)
    else:
        backend = local
        backend.workers, lowered = cap_workers(backend.workers, "--workers")
        if lowered and not args.quiet:
            print(f"sweep: {lowered}", file=sys.stderr)
    with backend:        # (closes a client it connected, after the study has described it)
        if not args.quiet:
            print(f"{spec.kind} study of {spec.mission_source}: {spec.n_cases} cases x "
                  f"{len(spec.waypoints)} waypoint(s) on {backend.describe()}", file=sys.stderr)
        outdir = check_writable_dir(out, "-o/--outdir")
        with folder_lock(outdir, "-o/--outdir", "sweep"):  # one study run per folder at a time
            res = run_study(spec, outdir, backend, fresh=args.fresh, progress=not args.quiet,
                            plot=not args.no_plot)
    if not args.quiet:
        print(res.message)
        print(f"results: {outdir / 'results.parquet'}  summary: {outdir / 'summary.json'}")
    return 0 if res.success else 1


def _fmt(x: float, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}{unit}"


def run_compare(args: argparse.Namespace) -> int:
    """Power of the optimised formation against given ones, each at its own rest state."""
    from ..model import check_statically_determinate, load_system
    from ._compare import compare, read_references

    args.mission = example_path(args.mission, quiet=args.quiet, command="compare")
    system = load_system(args.mission, require_mission=True)
    check_statically_determinate(system)     # (every row is a forward-statics rest state)
    if not (args.references or args.thesis_table_8_1):
        raise InputError("nothing to compare with: give --references FILE... or "
                         "--thesis-table-8-1", key="--references")
    if args.json:
        check_distinct_outputs([(args.json, "--json")],
                               inputs=[(args.mission, "the mission file")]
                               + [(r, "a --references file") for r in args.references or []])
    if not 0 <= args.waypoint < len(system.waypoints):   # before the files are read for it
        raise InputError(f"expected a waypoint index in 0..{len(system.waypoints) - 1} "
                         f"({len(system.waypoints)} waypoints in {args.mission}), got "
                         f"{args.waypoint}", key="--waypoint")
    refs = {}
    for path in args.references or []:
        name = Path(path).stem
        while name in refs:
            name += "'"
        refs[name] = read_references(path, system, args.waypoint)
    c = compare(system, waypoint=args.waypoint, references=refs, thesis=args.thesis_table_8_1,
                place_given=args.place)
    if args.json:
        atomic_write_json(args.json, c.to_dict())
    if not args.quiet:
        print(f"waypoint {c.waypoint}: every formation evaluated at its own rest state")
        if c.placement:
            print(f"({c.placement})")
        head = f"{'formation':24s} {'power W':>9s} {'payload err':>12s} {'min dist':>9s} " \
               f"{'safe':>5s} {'thrust':>7s} {'thesis':>7s}"
        print(head)
        for f in c.formations:
            print(f"{f.name:24s} {_fmt(f.power_w):>9s} {_fmt(f.payload_error_m, ' mm', 1e3, 2):>12s} "
                  f"{_fmt(f.min_distance_m, ' m'):>9s} {'ok' if f.safe_distance_ok else 'NO':>5s} "
                  f"{_fmt(f.max_thrust_fraction, '%', 100, 0):>7s} "
                  f"{_fmt(f.thesis_index, '', 1, 2) if f.thesis_index else '-':>7s}")
        print(c.message)
    return 0 if c.success else 1
