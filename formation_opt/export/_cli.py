"""``formation-opt export``: the work behind the subcommand (cli.py only parses and calls).

The export is added to OUTDIR's output set (:class:`~formation_opt.core.OutputSet`): it takes
OUTDIR's lock (a ``solve`` publishing into the same folder cannot mix its files with the
export's), writes into a staging folder and publishes in one step, and records its files in
OUTDIR's manifest, so a later ``solve`` whose plan is not flyable removes them. Only the formats
exported now are replaced; the solve's files and other formats' exports are left as they are.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..core import OutputSet
from ..model import example_path
from . import (
    BAG_DIR,
    PX4_DIR,
    check_export_names,
    export_options_for,
    export_run,
    parse_formats,
    parse_origin_args,
    read_run,
    report_lines,
)
from ._crazyswarm2 import SCRIPT


def export_scope(formats) -> callable:
    """Which OUTDIR files (relative names) an export of ``formats`` owns."""
    def owned(rel: str) -> bool:
        return (("ros2bag" in formats and rel.startswith(f"{BAG_DIR}/"))
                or ("px4" in formats and rel.startswith(f"{PX4_DIR}/"))
                or ("crazyswarm" in formats and (
                    rel == SCRIPT or rel in ("crazyswarm/uploads.json", "crazyswarm/crazyflies.yaml")
                    or rel.startswith("crazyswarm/parts/"))))
    return owned


def run_export(args: argparse.Namespace) -> int:
    """Export OUTDIR's verified trajectory. Exit 0 written, 2 bad input (nothing to export)."""
    fmts = parse_formats(args.format)
    outdir = Path(args.outdir)
    run = read_run(outdir)                       # refused before anything is locked or written
    check_export_names(fmts, run.names, run.mission)
    opts = export_options_for(run, args.mission and example_path(args.mission, quiet=args.quiet,
                                                                 command="export"))
    origins = parse_origin_args(args.origin, run.names)
    inputs = [(outdir / n, f"the solve output {n}")
              for n in ("trajectory.csv", "summary.json", "payload_trajectory.csv")]
    with OutputSet(outdir, "OUTDIR", command="export", scope=export_scope(fmts),
                   inputs=inputs) as out:
        res = export_run(outdir, fmts, options=opts, origins=origins, dest=out.staging)
        rels = [Path(f).relative_to(out.staging) for f in res.files]
        for rel in rels:                         # written into the staging folder: this set
            out.stage(rel)
        out.publish()
    res.files = [str(outdir / rel) for rel in rels]
    if not args.quiet:
        print(report_lines(res, outdir))
    return 0
