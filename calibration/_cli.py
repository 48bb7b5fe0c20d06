"""``formation-opt calibrate`` and ``formation-opt simulate-log`` (called from cli.py).

Exit status: 0 success; 1 a well-formed "no" (no usable steady state, degenerate geometry, an
incomplete calibration whose COM along gravity is unobservable -- its files are still written,
flagged); 2 bad input (raised as InputError, printed by cli.py).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from formation_opt.core import InputError, atomic_write_csv, check_distinct_outputs, set_lock
from formation_opt.model import CALIBRATE_DRONE_KEYS, example_path, load_system, read_yaml

from ._calibrate import calibrate
from ._geometry import CalibrationError
from ._log import log_to_frame
from ._output import write_outputs
from ._simulate import default_orientations, predicted_conditioning, simulate_log

MAX_BOOTSTRAP = 100_000
MAX_SIM_FRAMES = 2_000_000
MAX_POSITION_M = 1.0e4


def _opt(args, name, default):
    v = getattr(args, name, default)
    return default if v is None else v


def _number(args, name: str, default, lo=None, hi=None, *, lo_open=False, hi_open=False,
            unit: str = "", integer: bool = False):
    """A numeric option, required finite and within ``[lo, hi]`` (open ends as flagged)."""
    v = _opt(args, name, default)
    if v is None:
        return None
    key = "--" + name.replace("_", "-")
    if hi is None:
        rng = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
    else:
        rng = (f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
               if lo is not None else f"{'<' if hi_open else '<='} {hi:g}")
    what = f"a finite {'integer' if integer else 'number'} {rng}{(' ' + unit) if unit else ''}"
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if not ok:
        raise InputError(f"expected {what}, got {v!r}", key=key)
    return v


def run_calibrate(args: argparse.Namespace) -> int:
    """Run the calibration; returns the exit status (InputError propagates: exit 2).

    Every option and every output path is checked before the log is read: numbers must be
    finite and in range, ``-o`` and ``--report`` must be writable files (not folders), differ
    from each other and from the inputs.
    """
    quiet = _opt(args, "quiet", False)
    steady = {}
    for name, lo, lo_open in (("max_speed", 0, True), ("max_accel", 0, True),
                              ("min_window_s", 0, True), ("settle_s", 0, False),
                              ("trim_s", 0, False)):
        v = _number(args, name, None, lo, None, lo_open=lo_open,
                    unit="m/s" if name == "max_speed" else "m/s^2" if name == "max_accel" else "s")
        if v is not None:
            steady[name] = float(v)
    bad = _number(args, "max_bad_fraction", 0.2, 0, 1, hi_open=True)
    smooth = _number(args, "smooth_s", 0.5, 0, None, unit="s")
    n_boot = _number(args, "bootstrap", 200, 0, MAX_BOOTSTRAP, integer=True)
    seed = _number(args, "seed", 0, 0, None, integer=True)
    args.system, args.log = (example_path(p, quiet=quiet, command="calibrate")
                             for p in (args.system, args.log))
    system = load_system(args.system, require_payload=False, require_drone=CALIBRATE_DRONE_KEYS)
    raw = read_yaml(args.system)
    report = _opt(args, "report", None)
    if report is None:
        output = check_distinct_outputs([(args.output, "-o")])[0]  # a file name, first
        report = output.with_name(output.stem + ".report.json")
    elif str(report).lower() == "none":
        report = None
    output, report = check_distinct_outputs(
        [(args.output, "-o"), (report, "--report")],
        inputs=[(args.log, "the log"), (args.system, "the system file")])
    frame = _opt(args, "frame", "attachment")
    if frame == "user" and not system.payload.attachments_given:
        raise InputError("--frame user needs payload.attachments in the system file to define "
                         "that frame", source=system.source, key="payload.attachments")
    result = calibrate(args.log, system, fmt=_opt(args, "format", "auto"),
                       robust=_opt(args, "robust", "huber"), smooth_s=float(smooth),
                       n_boot=int(n_boot), seed=int(seed), max_bad_fraction=float(bad),
                       **steady)
    if result.estimate is None:  # a well-formed "no" with nothing to write
        print(f"formation-opt calibrate: no result ({result.status.value}): {result.message}",
              file=sys.stderr)
        return 1
    if frame == "user" and result.user_frame is None:
        raise InputError("--frame user: the system file's attachments are coincident or collinear, "
                         "so they define no payload frame to rotate into", source=system.source,
                         key="payload.attachments")
    with set_lock([output, report], "-o", "calibrate"):  # one writer of this pair at a time
        out_path, rep_path = write_outputs(result, output, report, raw, system.source,
                                           frame=frame,
                                           mass_from_log=_opt(args, "mass_from_log", False),
                                           log_name=str(args.log))
    if not quiet:
        print(_summary(result, out_path, rep_path, frame))
    else:
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0 if result.success else 1


def _summary(result, out_path, rep_path, frame) -> str:
    est = result.estimate
    sel = result.selection
    lines = [f"calibrate: {sel.describe()}"
             + (f", {result.n_slack_dropped} slack" if result.n_slack_dropped else "")
             + (f", {result.log.rows_dropped} NaN/inf rows" if result.log.rows_dropped else ""),
             f"  robust: {est.robust}; samples used {est.n_samples}, "
             f"{est.n_downweighted} down-weighted",
             "  r_i in the eq. 8.7 attachment frame (mm, +- 95 % CI):"]
    # an axis along the unobservable direction has no interval: say so instead of a number
    d = est.unobservable_direction
    blind = [False] * 3 if d is None else [abs(float(x)) > 0.9 for x in np.asarray(d, float)]
    for nm, r, ci in zip(result.names, est.attachments_m, est.ci95_m):
        cis = " ".join("not observable" if blind[k] else f"{ci[k] * 1e3:.2f}" for k in range(3))
        lines.append(f"    {nm:>10s}: [{r[0] * 1e3:9.2f} {r[1] * 1e3:9.2f} {r[2] * 1e3:9.2f}]"
                     f"  +- [{cis}]")
    if d is not None and not any(blind):
        lines.append(f"  not observable along {np.round(np.asarray(d, float), 3).tolist()} "
                     "(attachment frame): the intervals above do not cover that direction")
    c = est.com_from_centroid_m * 1e3
    lines.append(f"  COM - attachment centroid: [{c[0]:.2f} {c[1]:.2f} {c[2]:.2f}] mm")
    cm = result.configured_mass_kg
    lines.append(f"  mass from cable forces: {est.mass_kg:.4f} +- {1.96 * est.mass_std_kg:.4f} kg"
                 + (f" (configured {cm:.4f} kg)" if cm is not None else ""))
    lines.append(f"  residual RMS: shape {est.residual_rms['shape_m'] * 1e3:.2f} mm, moment "
                 f"{est.residual_rms['moment_nm'] * 1e3:.2f} mN m; condition number "
                 f"{est.condition_number:.3g}; tilt spread {est.tilt_spread_deg:.1f} deg; "
                 f"observable: {'yes' if est.observable else 'NO'}")
    if result.user_frame is not None:
        u = result.user_frame
        err = ", ".join(f"{e * 1e3:.1f}" for e in u["attachment_error_m"])
        lines.append(f"  vs system file (rotated by rpy {np.round(u['rpy_deg'], 2).tolist()} deg): "
                     f"|r_i error| = [{err}] mm")
    for w in result.warnings:
        lines.append(f"  warning: {w}")
    lines.append(f"  wrote {out_path} (attachments in the {frame} frame)"
                 + (f" and {rep_path}" if rep_path else ""))
    return "\n".join(lines)


def _vectors(text: str, key: str, width: int = 3, bound: float | None = None,
             unit: str = "") -> list[list[float]]:
    try:
        rows = [[float(x) for x in part.replace(",", " ").split()] for part in text.split(";")
                if part.strip()]
    except ValueError:
        raise InputError(f"expected numbers like '0,0,0;12,0,0', got {text!r}", key=key) from None
    if not rows or any(len(r) != width for r in rows) or not np.all(np.isfinite(rows)):
        raise InputError(f"expected groups of {width} finite numbers separated by ';', got {text!r}",
                         key=key)
    if bound is not None and np.max(np.abs(rows)) > bound:
        raise InputError(f"expected values in [-{bound:g}, {bound:g}]{(' ' + unit) if unit else ''}, "
                         f"got {text!r}", key=key)
    return rows


def run_simulate_log(args: argparse.Namespace) -> int:
    """Write a synthetic log; returns the exit status.

    Every number is checked first (finite, in range; the log at most
    :data:`MAX_SIM_FRAMES` frames), then the output path (a writable file, not the system file).
    """
    tilt = _number(args, "tilt_deg", 12.0, 0, 90, hi_open=True, unit="deg")
    noise = _number(args, "noise_m", 1e-3, 0, 1, unit="m")
    rate = _number(args, "rate_hz", 100.0, 1, 10_000, unit="Hz")
    hover = _number(args, "hover_s", 8.0, 3, None, unit="s (1 s ramp + settling + a steady window)")
    outl = _number(args, "outliers", 0.0, 0, 0.5, hi_open=True)
    seed = _number(args, "seed", 0, 0, None, integer=True)
    ors = _opt(args, "orientations", None)
    ors = default_orientations(tilt) if ors is None else _vectors(ors, "--orientations",
                                                                  bound=360, unit="deg")
    pos = _vectors(_opt(args, "position", "0,0,1"), "--position", bound=MAX_POSITION_M,
                   unit="m")
    if len(pos) != 1:
        raise InputError(f"expected one position X,Y,Z, got {len(pos)}", key="--position")
    pos = pos[0]
    frames = int(round(hover * rate)) * len(ors)
    if frames > MAX_SIM_FRAMES:
        raise InputError(f"the log would hold {frames} frames ({len(ors)} hovers x {hover:g} s x "
                         f"{rate:g} Hz; limit {MAX_SIM_FRAMES}): lower --hover-s or --rate-hz",
                         key="--hover-s/--rate-hz")
    args.system = example_path(args.system, quiet=_opt(args, "quiet", False), command="simulate-log")
    system = load_system(args.system, require_payload=True, require_drone=CALIBRATE_DRONE_KEYS)
    if not system.payload.attachments_given:
        raise InputError("missing: simulate-log needs the true attachment vectors",
                         source=system.source, key="payload.attachments")
    if system.n < 3:
        raise InputError("simulate-log needs at least 3 drones", source=system.source, key="drones")
    (output,) = check_distinct_outputs([(args.output, "-o")],
                                       inputs=[(args.system, "the system file")])
    try:
        sim = simulate_log(system, orientations_deg=ors, position_m=pos, hover_s=float(hover),
                           rate_hz=float(rate), noise_m=float(noise), outliers=float(outl),
                           seed=int(seed))
        pred = predicted_conditioning(system, ors, position_m=pos)
    except CalibrationError as exc:
        print(f"formation-opt simulate-log: no result: {exc}", file=sys.stderr)
        return 1
    df = log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], system.names,
                      fmt=_opt(args, "format", "long"))
    try:
        atomic_write_csv(output, df, float_format="%.6f")
    except OSError as exc:
        raise InputError(f"cannot write: {exc.strerror or exc}", source=str(output),
                         key="-o") from None
    if not _opt(args, "quiet", False):
        print(f"simulate-log: wrote {output}: {len(df)} rows, {len(ors)} hovers x {hover:g} s at "
              f"{rate:g} Hz, noise {noise * 1e3:g} mm, outliers {100 * outl:g} %")
        print(f"  predicted identifiability: condition number {pred['condition_number']:.3g}, "
              f"tilt spread {pred['tilt_spread_deg']:.1f} deg, observable: "
              f"{'yes' if pred['observable'] else 'NO'}")
        if not pred["observable"]:
            from ._calibrate import recommendation
            print(f"  warning: a calibration from these orientations cannot observe the COM "
                  f"along gravity; {recommendation()}")
    return 0
