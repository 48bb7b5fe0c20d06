"""Command-line entry point ``formation-opt`` (also ``python cli.py``).

Thin by design: parse arguments, call the package function, print. Exit status: 0 success,
1 a well-formed question whose answer is no, 2 bad input. A user error never shows a traceback.
Heavy libraries are imported inside the subcommands, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import os
import sys

os.environ.setdefault("MPLBACKEND", "Agg")


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="minimum-power formations for every waypoint of a mission",
                       description="Solve the corrected eq. 8.3 for every payload waypoint, verify "
                                   "each formation against the physics and write the results.")
    p.add_argument("mission", nargs="?", default=None,
                   help="mission YAML (default: the bundled seed chapter 8 point-mass example)")
    p.add_argument("-o", "--outdir", default="out", help="output folder (default: ./out)")
    p.add_argument("--starts", type=int, default=None,
                   help="random starts on the first waypoint and on warm-start failure "
                        "(default max(16, 4 n))")
    p.add_argument("--refresh", type=int, default=1,
                   help="fresh random starts each warm start is compared with (default 1)")
    p.add_argument("--seed", type=int, default=0, help="random seed for the multistart (default 0)")
    p.add_argument("--audit", type=int, default=0, metavar="N",
                   help="also solve each waypoint from N cold random starts and report whether "
                        "the mission's answer matches the best of them")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.add_argument("--no-trajectory", action="store_true",
                   help="only formations: skip the reference trajectories between waypoints")
    p.add_argument("--quiet", action="store_true", help="no progress bar or terminal summary")
    p.set_defaults(func=_run("formation_opt._cli", "run_solve"))


def _add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="estimate the attachment vectors r_i from hover logs",
                       description="Least-squares payload calibration (seed eqs. 8.4-8.11) from a "
                                   "CSV log of quasi-static hovers.")
    p.add_argument("log", help="CSV log: long format t, drone, x, y, z, x_ref, y_ref, z_ref")
    p.add_argument("--system", required=True, help="system YAML (drones, cables, gains)")
    p.add_argument("-o", "--output", default="payload.yaml", help="payload YAML to write")
    p.set_defaults(func=_run("calibration._cli", "run_calibrate"))


def _add_simulate_log(sub) -> None:
    p = sub.add_parser("simulate-log", help="write a realistic synthetic calibration log",
                       description="Simulate hover flights of a system with a known payload and "
                                   "write a CSV log for planning a calibration flight or testing.")
    p.add_argument("system", help="system YAML with the true payload.attachments")
    p.add_argument("-o", "--output", default="hover_log.csv", help="CSV log to write")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.set_defaults(func=_run("calibration._cli", "run_simulate_log"))


def _add_certify(sub) -> None:
    p = sub.add_parser("certify", help="check condition 7.16 and the Theorem 4 delay LMI",
                       description="Certify controller gains against a communication delay.")
    p.add_argument("system", help="system YAML (drones and controller)")
    p.add_argument("--delay", type=float, default=None, help="delay in s (default: the file's)")
    p.add_argument("--alpha", type=float, default=1.0, help="decay rate (default 1.0)")
    p.add_argument("--unit-mass", action="store_true",
                   help="the seed's matrices without masses (default: physical, divided by m_i)")
    p.add_argument("--json", default=None, help="write the JSON result here")
    p.add_argument("--report", default=None, help="write the Markdown report here")
    p.set_defaults(func=_run("lmi._cli", "run_certify"))


def _run(module: str, name: str):
    """Import the subcommand lazily (casadi and cvxpy take a while to import)."""
    def call(args: argparse.Namespace) -> int:
        import importlib
        return getattr(importlib.import_module(module), name)(args)
    return call


def build_parser() -> argparse.ArgumentParser:
    from formation_opt import __version__

    parser = argparse.ArgumentParser(prog="formation-opt", description=__doc__.split("\n")[0])
    parser.add_argument("--version", action="version", version=f"formation-opt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in (_add_solve, _add_calibrate, _add_simulate_log, _add_certify):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from formation_opt import InputError

    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except InputError as exc:
        print(f"formation-opt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
