"""``formation-opt calibrate`` and ``formation-opt simulate-log`` (called from cli.py).

Exit status: 0 success; 1 a well-formed "no" (no usable steady state, degenerate geometry, an
incomplete calibration whose COM along gravity is unobservable -- its files are still written,
flagged); 2 bad input (raised as InputError, printed by cli.py).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from formation_opt import InputError, load_system, read_yaml
from formation_opt._io import atomic_write_csv

from ._calibrate import calibrate
from ._geometry import CalibrationError
from ._log import log_to_frame
from ._output import write_outputs
from ._simulate import default_orientations, predicted_conditioning, simulate_log


def _opt(args, name, default):
    v = getattr(args, name, default)
    return default if v is None else v


def _same_file(a: str | Path, b: str | Path) -> bool:
    try:
        return Path(a).resolve() == Path(b).resolve()
    except OSError:  # pragma: no cover
        return False


def run_calibrate(args: argparse.Namespace) -> int:
    """Run the calibration; returns the exit status (InputError propagates: exit 2)."""
    quiet = _opt(args, "quiet", False)
    system = load_system(args.system, require_payload=False)
    raw = read_yaml(args.system)
    output = Path(args.output)
    report = _opt(args, "report", None)
    if report is None:
        report = output.with_name(output.stem + ".report.json")
    elif str(report).lower() == "none":
        report = None
    for out in [output] + ([report] if report is not None else []):
        for inp, what in ((args.log, "the log"), (args.system, "the system file")):
            if _same_file(out, inp):
                raise InputError(f"output would overwrite {what}", source=str(out), key="-o/--report")
    frame = _opt(args, "frame", "attachment")
    if frame == "user" and not system.payload.attachments_given:
        raise InputError("--frame user needs payload.attachments in the system file to define "
                         "that frame", source=system.source, key="payload.attachments")
    steady = {k: getattr(args, k) for k in ("max_speed", "max_accel", "min_window_s", "settle_s", "trim_s")
              if getattr(args, k, None) is not None}
    for k, v in steady.items():
        if not (v > 0 or (k in ("settle_s", "trim_s") and v == 0)):
            raise InputError(f"expected a positive number, got {v}", key=f"--{k.replace('_', '-')}")
    bad = _opt(args, "max_bad_fraction", 0.2)
    if not 0 <= bad < 1:
        raise InputError(f"expected a fraction in [0, 1), got {bad}", key="--max-bad-fraction")
    if _opt(args, "smooth_s", 0.5) < 0:
        raise InputError("expected a non-negative time in s", key="--smooth-s")
    if _opt(args, "bootstrap", 200) < 0:
        raise InputError("expected a non-negative number of replicates", key="--bootstrap")
    try:
        result = calibrate(args.log, system, fmt=_opt(args, "format", "auto"),
                           robust=_opt(args, "robust", "huber"),
                           smooth_s=_opt(args, "smooth_s", 0.5),
                           n_boot=_opt(args, "bootstrap", 200), seed=_opt(args, "seed", 0),
                           max_bad_fraction=bad, **steady)
    except CalibrationError as exc:
        print(f"formation-opt calibrate: no result: {exc}", file=sys.stderr)
        return 1
    if frame == "user" and result.user_frame is None:
        raise InputError("--frame user: the system file's attachments are coincident or collinear, "
                         "so they define no payload frame to rotate into", source=system.source,
                         key="payload.attachments")
    out_path, rep_path = write_outputs(result, output, report, raw, system.source, frame=frame,
                                       mass_from_log=_opt(args, "mass_from_log", False),
                                       log_name=str(args.log))
    if not quiet:
        print(_summary(result, out_path, rep_path, frame))
    else:
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0 if result.complete else 1


def _summary(result, out_path, rep_path, frame) -> str:
    est = result.estimate
    sel = result.selection
    lines = [f"calibrate: {sel.describe()}"
             + (f", {result.slack_dropped} slack" if result.slack_dropped else "")
             + (f", {result.log.rows_dropped} NaN/inf rows" if result.log.rows_dropped else ""),
             f"  robust: {est.robust}; samples used {est.n_samples}, "
             f"{est.downweighted} down-weighted",
             "  r_i in the eq. 8.7 attachment frame (mm, +- 95 % CI):"]
    for nm, r, ci in zip(result.names, est.attachments_m, est.ci95_m):
        lines.append(f"    {nm:>10s}: [{r[0] * 1e3:9.2f} {r[1] * 1e3:9.2f} {r[2] * 1e3:9.2f}]"
                     f"  +- [{ci[0] * 1e3:.2f} {ci[1] * 1e3:.2f} {ci[2] * 1e3:.2f}]")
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


def _vectors(text: str, key: str, width: int = 3) -> list[list[float]]:
    try:
        rows = [[float(x) for x in part.replace(",", " ").split()] for part in text.split(";")
                if part.strip()]
    except ValueError:
        raise InputError(f"expected numbers like '0,0,0;12,0,0', got {text!r}", key=key) from None
    if not rows or any(len(r) != width for r in rows) or not np.all(np.isfinite(rows)):
        raise InputError(f"expected groups of {width} finite numbers separated by ';', got {text!r}",
                         key=key)
    return rows


def run_simulate_log(args: argparse.Namespace) -> int:
    """Write a synthetic log; returns the exit status."""
    system = load_system(args.system, require_payload=True)
    if not system.payload.attachments_given:
        raise InputError("missing: simulate-log needs the true attachment vectors",
                         source=system.source, key="payload.attachments")
    if system.n < 3:
        raise InputError("simulate-log needs at least 3 drones", source=system.source, key="drones")
    tilt = _opt(args, "tilt_deg", 12.0)
    ors = _opt(args, "orientations", None)
    ors = default_orientations(tilt) if ors is None else _vectors(ors, "--orientations")
    pos = _vectors(_opt(args, "position", "0,0,1"), "--position")[0]
    noise = _opt(args, "noise_m", 1e-3)
    rate = _opt(args, "rate_hz", 100.0)
    hover = _opt(args, "hover_s", 8.0)
    outl = _opt(args, "outliers", 0.0)
    checks = [(noise >= 0, "--noise-m", "a non-negative number"), (rate > 0, "--rate-hz", "> 0"),
              (hover >= 3.0, "--hover-s", ">= 3 s (1 s ramp + settling + a steady window)"),
              (0 <= outl < 0.5, "--outliers", "a fraction in [0, 0.5)")]
    for ok, key, what in checks:
        if not ok:
            raise InputError(f"expected {what}", key=key)
    output = Path(args.output)
    if _same_file(output, args.system):
        raise InputError("output would overwrite the system file", source=str(output), key="-o")
    try:
        sim = simulate_log(system, orientations_deg=ors, position_m=pos, hover_s=hover,
                           rate_hz=rate, noise_m=noise, outliers=outl, seed=_opt(args, "seed", 0))
        pred = predicted_conditioning(system, ors, position_m=pos)
    except CalibrationError as exc:
        print(f"formation-opt simulate-log: no result: {exc}", file=sys.stderr)
        return 1
    df = log_to_frame(sim["t_s"], sim["positions_m"], sim["references_m"], system.names,
                      fmt=_opt(args, "format", "long"))
    atomic_write_csv(output, df, float_format="%.6f")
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
