"""Command-line entry point ``formation-opt`` (also ``python cli.py``).

Thin by design: parse arguments, call the package function, print. Exit status: 0 success,
1 a well-formed question whose answer is no, 2 bad input. A user error never shows a traceback.
Heavy libraries are imported inside the subcommands, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys


def _add_solve(sub) -> None:
    p = sub.add_parser("solve", help="minimum-power formations for every waypoint of a mission",
                       description="Solve the corrected eq. 8.3 for every payload waypoint, verify "
                                   "each formation against the physics and write the results.")
    p.add_argument("mission", nargs="?", default=None,
                   help="mission YAML (default: the bundled point-mass example of the thesis' chapter 8)")
    p.add_argument("-o", "--outdir", default="out", help="output folder (default: ./out)")
    p.add_argument("--starts", type=int, default=None,
                   help="random starts on the first waypoint and on warm-start failure "
                        "(default max(16, 4 n))")
    p.add_argument("--refresh", type=int, default=1,
                   help="fresh random starts each warm start is compared with (default 1)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of every random choice: multistart, audit, trajectory continuation "
                        "(default 0; the same seed reproduces the result files bit for bit)")
    p.add_argument("--audit", type=int, default=0, metavar="N",
                   help="also solve each waypoint from N cold random starts and report whether "
                        "the mission's answer matches the best of them")
    p.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="wall-time budget of each formation solve, seconds (default none): no "
                        "new IPOPT run starts past it and each run stops at it; a solve stopped "
                        "by it says so, and one with nothing verified is not_converged")
    p.add_argument("--workers", type=int, default=1,
                   help="processes solving the starts of a multistart (0: every core; default 1); "
                        "the same answers for any number, worth it for large teams")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.add_argument("--no-trajectory", action="store_true",
                   help="only formations: skip the reference trajectories between waypoints")
    p.add_argument("--export", default=None, metavar="FORMAT[,FORMAT]",
                   help="also export the verified trajectory: ros2bag, px4, crazyswarm "
                        "(see `formation-opt export`)")
    p.add_argument("--simulate", action="store_true",
                   help="also fly the result in the closed-loop simulator (OUTDIR/sim) and add "
                        "its verdict to summary.json (exit 1 when a limit breaks)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or terminal summary")
    p.set_defaults(func=_run("formation_opt._cli", "run_solve"))


def _add_calibrate(sub) -> None:
    p = sub.add_parser("calibrate", help="estimate the attachment vectors r_i from hover logs",
                       description="Least-squares payload calibration (thesis eqs. 8.4-8.11) from a "
                                   "CSV log of quasi-static hovers.")
    p.add_argument("log", help="CSV log: long format t, drone, x, y, z, x_ref, y_ref, z_ref "
                               "(or wide, see --format)")
    p.add_argument("--system", required=True, help="system YAML (drones, cables, gains)")
    p.add_argument("-o", "--output", default="payload.yaml", help="payload YAML to write")
    p.add_argument("--report", default=None,
                   help="JSON diagnostics, a file other than OUTPUT (default: OUTPUT stem + "
                        ".report.json; 'none' to skip)")
    p.add_argument("--format", choices=("auto", "long", "wide"), default="auto",
                   help="log layout; wide = t, <drone>_x, ..., <drone>_z_ref (default: auto)")
    p.add_argument("--robust", choices=("huber", "soft_l1", "cauchy", "none"), default="huber",
                   help="outlier-robust IRLS loss (cauchy: strongest), or plain weighted least "
                        "squares (default huber)")
    p.add_argument("--trim-s", type=float, default=None,
                   help="time dropped at the start of each quiet run in s (default 1.0)")
    p.add_argument("--frame", choices=("attachment", "up", "user"), default="attachment",
                   help="write attachments in the eq. 8.7 attachment frame (default), in that "
                        "frame turned to have z up in the hovers, or rotated into the system "
                        "file's payload frame")
    p.add_argument("--mass-from-log", action="store_true",
                   help="write the mass estimated from the cable forces instead of the configured one")
    p.add_argument("--max-speed", type=float, default=None,
                   help="steady-state speed threshold in m/s (default: 5 x the noise level)")
    p.add_argument("--max-accel", type=float, default=None,
                   help="steady-state acceleration threshold in m/s^2 (default: from the noise)")
    p.add_argument("--min-window-s", type=float, default=None,
                   help="shortest accepted hover window in s (default 1.0)")
    p.add_argument("--settle-s", type=float, default=None,
                   help="time dropped after each reference change in s (default 0.5)")
    p.add_argument("--smooth-s", type=float, default=0.5,
                   help="moving average inside each hover window before the geometry (default 0.5 s)")
    p.add_argument("--max-bad-fraction", type=float, default=0.2,
                   help="refuse logs with more NaN/inf rows than this fraction (default 0.2)")
    p.add_argument("--bootstrap", type=int, default=200,
                   help="bootstrap replicates over hover windows (default 200; 0: none)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--quiet", action="store_true", help="no terminal summary")
    p.set_defaults(func=_run("calibration._cli", "run_calibrate"))


def _add_simulate_log(sub) -> None:
    p = sub.add_parser("simulate-log", help="write a realistic synthetic calibration log",
                       description="Simulate hover flights of a system with a known payload and "
                                   "write a CSV log for planning a calibration flight or testing.")
    p.add_argument("system", help="system YAML with the true payload.attachments")
    p.add_argument("-o", "--output", default="hover_log.csv", help="CSV log to write")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--orientations", default=None, metavar="R,P,Y;...",
                   help="payload roll,pitch,yaw in deg per hover, ';'-separated (default: level, "
                        "+-TILT about x, +-TILT about y: well conditioned)")
    p.add_argument("--tilt-deg", type=float, default=12.0,
                   help="tilt of the default orientations (default 12)")
    p.add_argument("--position", default="0,0,1", metavar="X,Y,Z",
                   help="payload COM position during the hovers in m (default 0,0,1)")
    p.add_argument("--noise-m", type=float, default=1e-3,
                   help="position noise standard deviation in m (default 0.001)")
    p.add_argument("--hover-s", type=float, default=8.0,
                   help="duration of each hover incl. the transient, s (default 8)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="log rate (default 100 Hz)")
    p.add_argument("--outliers", type=float, default=0.0,
                   help="fraction of drone samples replaced by 3-15 cm spikes (default 0)")
    p.add_argument("--format", choices=("long", "wide"), default="long",
                   help="log layout (default long)")
    p.add_argument("--quiet", action="store_true", help="no terminal summary")
    p.set_defaults(func=_run("calibration._cli", "run_simulate_log"))


def _add_certify(sub) -> None:
    p = sub.add_parser("certify", help="check condition 7.16 and the Theorem 4 delay LMI",
                       description="Certify controller gains against a communication delay.")
    p.add_argument("system", help="system YAML (drones and controller)")
    p.add_argument("--delay", type=float, default=None, help="delay in s (default: the file's)")
    p.add_argument("--alpha", type=float, default=1.0, help="decay rate (default 1.0)")
    p.add_argument("--ki", type=float, default=None,
                   help="controller.model integral: K_I = ki K_p, as `simulate --ki` (default 1)")
    p.add_argument("--unit-mass", action="store_true",
                   help="the thesis' matrices without masses (default: physical, divided by m_i)")
    p.add_argument("--json", default=None, help="write the JSON result here")
    p.add_argument("--report", default=None, help="write the Markdown report here")
    p.add_argument("--verify-p", default=None, metavar="FILE",
                   help="verify-only: also check this 6n x 6n P (text/CSV, state order of eq. 7.22)")
    p.add_argument("--verify-q", default=None, metavar="FILE",
                   help="the Q for --verify-p (default: identity)")
    p.add_argument("--no-sweep", action="store_true",
                   help="skip the delay-margin / decay-rate sweeps and the plot")
    p.add_argument("--method", default="theorem4", metavar="M",
                   help="LMI: theorem4 (default), jensen, wirtinger or bessel-legendre[:N]")
    p.add_argument("--no-whole-system", action="store_true",
                   help="skip the whole-system analysis (drones + cables + payload per waypoint)")
    p.add_argument("--formations", default=None, metavar="OUTDIR",
                   help="analyse the formations a solve wrote (OUTDIR or OUTDIR/formations.csv; "
                        "re-verified) instead of solving the waypoints again (random seed 0)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or terminal summary")
    p.set_defaults(func=_run("formation_opt.analysis._cli", "run_certify"))


def _add_tune(sub) -> None:
    p = sub.add_parser("tune", help="search gains for the whole system's exact decay rate",
                       description="Tune the controller gains (condition 7.16 and a verified "
                                   "certificate kept) for the whole system.")
    p.add_argument("system", help="system YAML (drones, payload, controller, mission)")
    p.add_argument("--delay", type=float, default=None, help="delay in s (default: the file's)")
    p.add_argument("--objective", choices=("decay", "delay_margin"), default="decay")
    p.add_argument("--alpha", type=float, default=1.0, help="decay rate of the certificate")
    p.add_argument("--ki", type=float, default=None,
                   help="controller.model integral: K_I = ki K_p, as `simulate --ki` (default 1)")
    p.add_argument("--scale-range", type=float, nargs=2, default=(0.25, 4.0), metavar=("LO", "HI"),
                   help="bounds of the gain factors (default 0.25 4)")
    p.add_argument("--max-evals", type=int, default=400, help="objective evaluations (default 400)")
    p.add_argument("--family", choices=("all", "stabilising", "coupling"), default="all",
                   help="gains searched: all (default), stabilising (K_p, K_d only), "
                        "coupling (K_p_ij, K_d_ij only); the others keep the file's values")
    p.add_argument("--formations", default=None, metavar="OUTDIR",
                   help="linearise about the formations a solve wrote (OUTDIR or "
                        "OUTDIR/formations.csv; re-verified) instead of solving again (random seed 0)")
    p.add_argument("--out", default=None, help="write the controller section YAML here")
    p.add_argument("--report", default=None, help="write a Markdown report here")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_run("formation_opt.analysis._cli", "run_tune"))


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export a solved trajectory to ROS 2, PX4 or Crazyswarm2",
                       description="Convert OUTDIR's verified trajectory (written by solve) for a "
                                   "flight stack: a ROS 2 bag (MCAP), PX4 TrajectorySetpoint CSVs "
                                   "in local NED, or firmware-sized Crazyswarm2 uploads with a "
                                   "flight script.")
    p.add_argument("outdir", help="folder written by `formation-opt solve`")
    p.add_argument("--format", required=True, metavar="FORMAT[,FORMAT]",
                   help="ros2bag, px4 and/or crazyswarm, comma-separated")
    p.add_argument("--mission", default=None,
                   help="mission YAML whose export: section to use (default: the one in "
                        "summary.json, when it still exists)")
    p.add_argument("--origin", action="append", default=None, metavar="NAME=X,Y,Z",
                   help="PX4: drone NAME's local origin in world (ENU) coordinates, m "
                        "(repeatable; overrides export.px4.origins)")
    p.add_argument("--quiet", action="store_true", help="no terminal report")
    p.set_defaults(func=_run("formation_opt.export._cli", "run_export"))


def _add_simulate(sub) -> None:
    p = sub.add_parser("simulate", help="fly a solved mission in a closed-loop MuJoCo simulation",
                       description="Closed-loop simulation (MuJoCo): drones under the chapter-7 "
                                   "outer loop, cables as length-limited tendons, a rigid payload. "
                                   "Exit 0 within the mission's limits, 1 a limit broken, 2 bad input.")
    p.add_argument("mission", help="mission YAML (the one that was solved)")
    p.add_argument("outdir", help="output folder of `formation-opt solve` (trajectory.csv, "
                                  "payload_trajectory.csv, formations.csv)")
    p.add_argument("-o", "--simdir", default="sim", help="folder for the results (default: ./sim)")
    p.add_argument("--controller", choices=("none", "velocity", "velocity_acceleration"),
                   default=None, help="feed-forward of the simulated controller (default: the "
                                      "mission's controller.feedforward)")
    p.add_argument("--delay", type=float, default=None,
                   help="communication delay in s for every drone (default: the mission's)")
    p.add_argument("--hold-s", type=float, default=2.0,
                   help="extra time holding the last reference (default 2 s)")
    p.add_argument("--waypoint", type=int, default=None, metavar="K",
                   help="hold waypoint K's references from formations.csv instead of flying "
                        "trajectory.csv (for --hold-s seconds)")
    p.add_argument("--noise-m", type=float, default=0.0,
                   help="position measurement noise, standard deviation in m (default 0)")
    p.add_argument("--perturb-m", type=float, default=0.0,
                   help="initial displacement of each drone in m (default 0)")
    p.add_argument("--seed", type=int, default=0, help="seed of the noise and perturbation")
    p.add_argument("--wind-n", default=None, metavar="FX,FY,FZ",
                   help="constant force on the payload in N (world frame)")
    p.add_argument("--rate-hz", type=float, default=500.0, help="control rate (default 500 Hz)")
    p.add_argument("--substeps", type=int, default=2,
                   help="MuJoCo steps per control step (default 2)")
    p.add_argument("--thrust-lag-s", type=float, default=0.0,
                   help="first-order lag of the thrust in s (default 0: none)")
    p.add_argument("--ki", type=float, default=1.0,
                   help="for controller model 'integral': K_I = ki K_p, 1/s (default 1)")
    p.add_argument("--log-hz", type=float, default=100.0, help="sim.csv rate (default 100 Hz)")
    p.add_argument("--animate", action="store_true", help="also write sim.gif")
    p.add_argument("--no-plot", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no terminal summary")
    p.set_defaults(func=_run("formation_opt.simulation._cli", "run_simulate"))


def _add_sweep(sub) -> None:
    p = sub.add_parser("sweep", help="design studies: grids, Monte Carlo, drone failure (N-1)",
                       description="Run (or resume) a design study described in STUDY.yaml, "
                                   "locally or on a Dask cluster; results as Parquet.")
    p.add_argument("study", help="study YAML (see docs/studies.md)")
    p.add_argument("-o", "--outdir", default="study", help="study folder (default: ./study)")
    p.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="run on a Dask cluster: scheduler address, e.g. tcp://HOST:8786")
    p.add_argument("--scheduler-file", default=None, metavar="FILE",
                   help="run on a Dask cluster through its scheduler file")
    p.add_argument("--fresh", action="store_true",
                   help="discard finished parts in OUTDIR instead of resuming")
    p.add_argument("--no-plot", action="store_true", help="skip the figure")
    p.add_argument("--quiet", action="store_true", help="no progress or summary")
    p.set_defaults(func=_run("formation_opt.study._cli", "run_sweep"))


def _add_compare(sub) -> None:
    p = sub.add_parser("compare", help="power of the optimised formation against other ones, "
                                       "each at its own equilibrium",
                       description="Fly each reference set to rest (forward statics) and compare "
                                   "hover power, payload error and distances (thesis Table 8.1).")
    p.add_argument("mission", help="mission YAML")
    p.add_argument("--references", nargs="+", default=None, metavar="FILE",
                   help="reference sets: formations.csv files or YAML 'references: {drone: [x,y,z]}'")
    p.add_argument("--thesis-table-8-1", action="store_true",
                   help="also the thesis' three arbitrary triangles (3 drones)")
    p.add_argument("--place", action="store_true",
                   help="translate each given reference set so that its payload settles at the "
                        "waypoint")
    p.add_argument("--waypoint", type=int, default=0, help="waypoint index (default 0)")
    p.add_argument("--json", default=None, help="write the comparison as JSON here")
    p.add_argument("--quiet", action="store_true", help="no table")
    p.set_defaults(func=_run("formation_opt.study._cli", "run_compare"))


def _run(module: str, name: str):
    """Import the subcommand lazily (casadi and cvxpy take a while to import)."""
    def call(args: argparse.Namespace) -> int:
        import importlib
        return getattr(importlib.import_module(module), name)(args)
    return call


def _examples_epilog() -> str:
    """Where the bundled examples are (the README's ``data/NAME.yaml`` work from any folder)."""
    import textwrap
    from importlib.resources import files

    folder = files("formation_opt").joinpath("data")
    names = sorted(p.name for p in folder.iterdir() if p.name.endswith((".yaml", ".csv")))
    how = ("A missing data/NAME or NAME names the bundled file from any folder (formation-opt "
           "solve data/crazyflie_3.yaml); an existing file of that name always wins.")
    return "\n".join([f"bundled examples, in {folder}:",
                      textwrap.fill(", ".join(names), 90, initial_indent="  ",
                                    subsequent_indent="  "),
                      textwrap.fill(how, 90, initial_indent="  ", subsequent_indent="  ")])


def build_parser() -> argparse.ArgumentParser:
    from formation_opt import __version__

    parser = argparse.ArgumentParser(prog="formation-opt", description=__doc__.split("\n")[0],
                                     epilog=_examples_epilog(),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"formation-opt {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in (_add_solve, _add_calibrate, _add_simulate_log, _add_certify, _add_sweep,
                _add_compare, _add_simulate, _add_export, _add_tune):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading

    from formation_opt import InputError
    from formation_opt.core import Terminated, handle_sigterm

    args = build_parser().parse_args(argv)
    main_thread = threading.current_thread() is threading.main_thread()
    old_term = signal.getsignal(signal.SIGTERM) if main_thread else None
    try:
        handle_sigterm()   # SIGTERM (timeout, SLURM) stops the run cleanly, as Ctrl-C does
        return int(args.func(args))
    except Terminated:
        print("terminated", file=sys.stderr)
        return 143
    except InputError as exc:
        print(f"formation-opt {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # an output that cannot be written, a file that vanished mid-run
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"formation-opt {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
