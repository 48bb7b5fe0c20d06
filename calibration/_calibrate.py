"""The calibration pipeline: log -> steady samples -> geometry -> estimate -> diagnostics."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from formation_opt.core import InputError, Status, deprecated_alias

from ._estimate import ROBUST, Estimate, compare_frames, solve_attachments
from ._geometry import CalibrationError, cable_geometry, taut_mask
from ._log import HoverLog, read_log
from ._steady import SteadySelection, select_steady, smooth_in_windows

FRAME_TEXT = ("attachment frame of thesis eq. 8.7: x along p1 - p2 (attachment of drone 1 minus that "
              "of drone 2), z along x cross (p3 - p2), y = z cross x; r_i start at the payload COM")


@dataclass(frozen=True, eq=False)
class CalibrationResult:
    """Everything :func:`calibrate` found.

    Attributes
    ----------
    success : bool
        Every component of every ``r_i`` was estimated (``status.success``).
    status : Status
        ``OPTIMAL`` (the weighted least squares is fully determined); ``UNOBSERVABLE`` (the COM
        along gravity is not determined by the hovers: ``estimate`` holds the observable part;
        or the attachment frame is undefined: no estimate); ``INSUFFICIENT_DATA`` (nothing
        steady, no frames with taut cables, or cable forces that do not hold the payload up:
        no estimate).
    message : str
        What was found, or why there is no (complete) answer and what to fly instead.
    estimate : Estimate or None
        ``r_i`` and diagnostics in the attachment frame (None when nothing was estimated).
    selection : SteadySelection
    log : HoverLog
    names : tuple of str
    configured_mass_kg : float or None
    user_frame : dict or None
        :func:`~calibration._estimate.compare_frames` against the system file's attachments.
    n_slack_dropped : int
        Steady frames dropped because a cable was (nearly) slack.
    z_down : bool
        The attachment frame's z axis points down in the hovers (drones 1-2-3 counter-clockwise
        seen from above); ``--frame up`` then turns it 180 deg about x.
    warnings : list of str
    """

    success: bool
    status: Status
    message: str
    estimate: Estimate | None
    selection: SteadySelection
    log: HoverLog
    names: tuple
    configured_mass_kg: float | None
    user_frame: dict | None = None
    n_slack_dropped: int = 0
    z_down: bool = False
    warnings: list = field(default_factory=list)

    complete = deprecated_alias("success", "complete")
    slack_dropped = deprecated_alias("n_slack_dropped", "slack_dropped")


def check_system(system) -> None:
    """Refuse systems the calibration cannot use (InputError naming the key)."""
    if system.n < 3:
        raise InputError(f"calibration needs at least 3 drones to define a payload orientation, "
                         f"the file has {system.n}", source=system.source, key="drones")
    if not system.has_controller:
        raise InputError("missing: calibration needs the controller gains (eq. 8.2 turns the "
                         "tracking offsets into cable forces)", source=system.source, key="controller")
    for i in np.flatnonzero(~np.isfinite(system.cable_lengths_m)):
        raise InputError("missing (required: eq. 8.6 puts the attachment point one cable length "
                         "from the drone)", source=system.source, key=f"drones[{i}].cable_length")
    if system.controller.model != "pd":
        raise InputError("model 'integral' drives q to q_ref, so the log carries no cable-force "
                         "information (eq. 8.2); calibrate with a 'pd' outer loop",
                         source=system.source, key="controller.model")


def calibrate(log: HoverLog | str, system, *, fmt: str = "auto", robust: str = "huber",
              smooth_s: float = 0.5, rcond: float = 1e-2, min_tilt_deg: float = 2.0,
              n_boot: int = 200, seed: int = 0, max_bad_fraction: float = 0.2,
              min_samples: int = 20, **steady) -> CalibrationResult:
    """Estimate the payload attachment vectors from a hover log.

    Parameters
    ----------
    log : HoverLog or path
        A validated log, or a CSV file (read with :func:`read_log`).
    system : formation_opt.System
        Drones, cables and gains (``pd``); ``payload.mass`` / ``attachments`` are optional and
        only compared against.
    fmt : {"auto", "long", "wide"}
    robust : {"none", "huber", "soft_l1", "cauchy"}
    smooth_s : float
        Moving-average length (s) applied inside each hover window before the geometry.
    rcond, min_tilt_deg, n_boot, seed
        See :func:`~calibration._estimate.solve_attachments`.
    max_bad_fraction : float
        Refuse logs with more NaN / inf rows than this fraction.
    min_samples : int
        Fewest steady frames accepted.
    **steady
        Options of :func:`~calibration._steady.select_steady`.

    Returns
    -------
    CalibrationResult
        A well-formed "no" is a status, not an exception: ``INSUFFICIENT_DATA`` (too few
        steady samples with taut cables) and ``UNOBSERVABLE`` (degenerate attachment geometry,
        or a COM along gravity that the hovers do not determine) have ``success`` False and
        the explanation in ``message``.

    Raises
    ------
    InputError
        Bad log or system (exit 2).
    """
    check_system(system)
    if not (math.isfinite(smooth_s) and smooth_s >= 0):
        raise InputError(f"expected a finite time >= 0 s, got {smooth_s!r}", key="--smooth-s")
    if robust not in ROBUST:
        raise InputError(f"expected one of {', '.join(ROBUST)}, got {robust!r}", key="--robust")
    if not isinstance(log, HoverLog):
        log = read_log(log, system.names, fmt=fmt, max_bad_fraction=max_bad_fraction)
    elif tuple(log.names) != tuple(system.names):
        raise InputError(f"log drones {list(log.names)} differ from the system's {system.names}",
                         source=log.source)
    sel = select_steady(log, **steady)
    names = tuple(system.names)
    pay = system.payload
    cfg_mass = pay.mass_kg if pay.mass_kg > 0 else None
    try:
        return _estimate(log, system, sel, cfg_mass, robust=robust, smooth_s=smooth_s,
                         rcond=rcond, min_tilt_deg=min_tilt_deg, n_boot=n_boot, seed=seed,
                         min_samples=min_samples)
    except CalibrationError as exc:
        return CalibrationResult(False, exc.status, str(exc), None, sel, log, names, cfg_mass)


def _estimate(log: HoverLog, system, sel: SteadySelection, cfg_mass: float | None, *,
              robust: str, smooth_s: float, rcond: float, min_tilt_deg: float, n_boot: int,
              seed: int, min_samples: int) -> CalibrationResult:
    """Geometry and estimate from the selected frames; a "no" raises CalibrationError."""
    if sel.kept < min_samples:
        raise CalibrationError(_no_steady_text(sel, min_samples), Status.INSUFFICIENT_DATA)
    m = sel.mask
    wid = sel.window_id[m]
    # half-width in samples; never more than the log (a longer average is the window mean)
    half = int(min(round(0.5 * smooth_s / sel.period_s), sel.total)) if smooth_s > 0 else 0
    q = smooth_in_windows(log.positions_m[m], wid, half)
    geo = cable_geometry(system, q, log.references_m[m])
    weight = float(np.median(geo.forces_n[:, :, 2].sum(axis=1)))
    if weight <= 0:
        raise CalibrationError("the summed cable forces do not hold the payload up (median "
                               f"{weight:.3f} N): check the controller gains' signs and the log's "
                               "x/x_ref columns (docs/model.md)", Status.INSUFFICIENT_DATA)
    taut = taut_mask(geo, weight)
    slack = int((~taut).sum())
    if taut.sum() < min_samples:
        raise CalibrationError(f"only {int(taut.sum())} steady frames have all cables taut (every "
                               "tension at least 10 % of an equal share, pulling upwards); the "
                               "calibration needs taut cables throughout (thesis §8.1.2 step 1)",
                               Status.INSUFFICIENT_DATA)
    if slack:
        geo = cable_geometry(system, q[taut], log.references_m[m][taut])
        wid = wid[taut]
    est = solve_attachments(geo, window_id=wid, robust=robust, rcond=rcond,
                            min_tilt_deg=min_tilt_deg, n_boot=n_boot, seed=seed,
                            gravity=system.gravity, correlation=2 * half + 1)
    pay = system.payload
    user = compare_frames(est.attachments_m, pay.attachments_m) if pay.attachments_given else None
    z_down = bool(np.mean(geo.rotations[:, 2, 2]) < 0)
    warnings = _warnings(est, sel, log, cfg_mass, user, slack, z_down, gravity=system.gravity)
    if est.observable:
        status = Status.OPTIMAL
        msg = (f"every r_i estimated from {est.n_samples} steady samples in {est.n_windows} "
               f"hover window(s); condition number {est.condition_number:.3g}")
    else:
        status = Status.UNOBSERVABLE
        msg = (f"incomplete: the COM along gravity is not observable from these hovers (tilt "
               f"spread {est.tilt_spread_deg:.2f} deg, condition number "
               f"{est.condition_number:.3g}); the observable part is estimated. "
               + recommendation(est.unobservable_direction))
    return CalibrationResult(status.success, status, msg, estimate=est, selection=sel, log=log,
                             names=tuple(system.names), configured_mass_kg=cfg_mass,
                             user_frame=user, n_slack_dropped=slack, z_down=z_down,
                             warnings=warnings)


def _no_steady_text(sel: SteadySelection, need: int) -> str:
    worst = sorted(((v, k) for k, v in sel.dropped.items() if v), reverse=True)
    why = ", ".join(f"{k} {100 * v / max(sel.total, 1):.0f} %" for v, k in worst) or "none"
    vt = float(np.max(sel.speed_threshold)) * 1e3
    at = float(np.max(sel.accel_threshold)) * 1e3
    return (f"no usable steady state: {sel.kept} of {sel.total} frames are quasi-static (need "
            f"{need}); dropped: {why}. Thresholds: speed <= {vt:.2f} mm/s, acceleration <= "
            f"{at:.1f} mm/s^2 (from the estimated noise {float(np.max(sel.noise_m)) * 1e3:.2f} mm). "
            "Hold constant references for several seconds per hover until the payload stops "
            "swinging (eqs. 8.4-8.11 ignore velocity and acceleration), or relax --max-speed / "
            "--max-accel / --min-window-s")


def recommendation(direction: np.ndarray | None = None) -> str:
    """What to fly when the COM along gravity is unobservable."""
    extra = ""
    if direction is not None:
        extra = (f" (the COM along the attachment-frame axis "
                 f"[{', '.join(f'{x:.3f}' for x in direction)}] is not determined)")
    return ("fly at least two more hovers with the payload tilted >= 10 deg, one about its x axis "
            "and one about its y axis (e.g. `formation-opt simulate-log` default orientations: "
            "level, +-12 deg roll, +-12 deg pitch)" + extra)


def _warnings(est: Estimate, sel, log, cfg_mass, user, slack, z_down, *, gravity: float
              ) -> list[str]:
    out = []
    if not est.observable:
        out.append(f"COM along gravity unobservable: tilt spread {est.tilt_spread_deg:.2f} deg, "
                   f"condition number {est.condition_number:.3g}; the written attachments put the "
                   "COM at the attachment centroid's height along that axis. "
                   + recommendation(est.unobservable_direction))
    if cfg_mass is not None and abs(est.mass_kg - cfg_mass) > 0.1 * cfg_mass:
        out.append(f"estimated payload mass {est.mass_kg:.4f} kg differs from the configured "
                   f"{cfg_mass:.4f} kg by {100 * (est.mass_kg / cfg_mass - 1):+.1f} %: check the "
                   "controller gains (kp, kp_coupling) and cable lengths, which scale the forces")
    W = est.mass_kg * gravity                  # the system file's g (docs/model.md)
    if est.residual_rms["net_horizontal_force_n"] > 0.05 * max(W, 1e-9):
        out.append(f"net horizontal cable force {est.residual_rms['net_horizontal_force_n']:.3f} N "
                   "RMS (> 5 % of the weight): not a static balance (wind, drag, wrong gains?)")
    if est.n_windows < 4:
        out.append(f"only {est.n_windows} hover window(s): no bootstrap; the least-squares "
                   "standard errors assume independent samples and may be optimistic")
    if z_down:
        out.append("the attachment frame's z axis points down in these hovers (drones 1-2-3 "
                   "counter-clockwise seen from above): a mission's rpy_deg [0, 0, 0] in this frame "
                   "means upside down; write --frame up (turned 180 deg about x) or --frame user")
    if user is not None and user["shape_rms_m"] > 0.01:
        out.append(f"the estimated attachment geometry differs from the system file's by "
                   f"{user['shape_rms_m'] * 1e3:.1f} mm RMS (after the best rotation)")
    if slack:
        out.append(f"{slack} steady frame(s) dropped with a slack or downward cable")
    if not 1e-4 <= sel.period_s <= 1.0:
        out.append(f"median sampling period {sel.period_s:.3g} s: is t in seconds? (the steady-state "
                   "thresholds are in m/s and m/s^2)")
    if log.aligned:
        out.append("drones had different time stamps: each put on a common grid (nearest sample)")
    if est.n_downweighted > 0.1 * est.n_samples:
        out.append(f"{est.n_downweighted} of {est.n_samples} samples down-weighted as outliers")
    return out
