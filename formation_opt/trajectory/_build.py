"""Reference trajectories between formations: options, continuation, fitting and time stretching.

Between waypoints k and k+1 the payload pose follows one rest-to-rest timing law ``s(tau)``
(:func:`~formation_opt.trajectory._polynomial.timing_law`, ``tau = (t - t_k) / T_k``): position
``q_L(s) = q_L,k + s (q_L,k+1 - q_L,k)``, orientation ``slerp(Q_k, Q_k+1, s)``. Straight
interpolation of two formations is not a valid formation in between (cable lengths, safe
distance), so verified formations are solved along the path by continuation (warm started at
``intermediate`` interior values of ``s``; refined where a formation jumps), and each drone's
reference ``r_i(s)`` is interpolated through them (a quintic spline in ``s``; :mod:`._continuation`,
and a smooth balanced path where they kink, :mod:`._kinks`). The reference in
time, ``r_i(s(tau))``, is then approximated by degree-7 Hermite pieces (value, velocity,
acceleration and jerk matched at the piece knots, so C3 and exactly at rest at every waypoint
for ``min_snap``; ``scipy.interpolate.BPoly.from_derivatives``, held as ``PPoly``). A segment is stretched (``T_k`` increased; later waypoints shift) when the
reference would exceed ``max_speed`` or ``max_accel``, or a drone's quasi-static thrust plus
``m_i a_i`` would exceed its thrust limit, unless the formation jumps to another branch along
it (the path is broken whatever the duration: it keeps its planned time). The dense check of
the result is in :mod:`formation_opt.trajectory._output`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import PPoly
from scipy.optimize import brentq

from ..formation import FormationSolver, MissionResult
from ..model import System, matrix_to_rpy
from ._continuation import SegmentPath, continue_segment, hold_path
from ._kinks import smooth_kinked_path, spline_problem
from ._options import TrajectoryOptions, check_sample_budget
from ._polynomial import (
    compose_law,
    hermite_pieces,
    join,
    law_derivatives,
    powers,
    spline_in_s,
    to_seconds,
)

STRETCH_MARGIN = 1.002   # stretched segments get this much slack over the binding limit


# --------------------------------------------------------------------------- fitting
@dataclass(eq=False)
class SegmentFit:
    """One segment's reference polynomials in normalised time and its final duration.

    Attributes
    ----------
    path : SegmentPath
    t_start : float
        Start time after stretching of the earlier segments (s).
    T0, T : float
        Duration from the waypoint times and after stretching (s).
    poly : scipy.interpolate.PPoly
        Degree-7 pieces in ``tau in [0, 1]``, coefficients of shape (8, P, n, 4) (axes x, y,
        z, yaw per drone); ``poly.x`` are the piece boundaries in ``tau``.
    ref_spl, off_spl, mu_spl : scipy BSpline
        ``r_i(s)`` (n, 4), ``q_i(s) - r_i(s)`` (n, 3) and quasi-static ``mu_i(s)`` (n, 3).
    fit_error : float
        Largest distance between the pieces and ``r_i(s(tau))`` (m).
    limit : str or None
        Which limit stretched the segment.
    """

    path: SegmentPath
    t_start: float
    T0: float
    T: float
    poly: PPoly
    ref_spl: Any
    off_spl: Any
    mu_spl: Any
    fit_error: float
    limit: str | None = None
    dynamic: Any = None          # DynamicSegment when trajectory.dynamic (see _dynamic)
    settle: Any = None           # last segment, dynamic: settling pieces after the waypoint

    def eval_norm(self, tau: np.ndarray, m: int) -> np.ndarray:
        """``m``-th derivative in ``tau`` of the pieces, shape (N, n, 4)."""
        return self.poly(np.clip(np.asarray(tau, float), 0.0, 1.0), m)

    def in_seconds(self) -> PPoly:
        """The pieces in seconds from the segment start, coefficients (8, P, n, 4)."""
        return to_seconds(self.poly, self.T)


def fit_segment(system: System, path: SegmentPath, yaw: np.ndarray, t_start: float, T0: float,
                opts: TrajectoryOptions, *, min_pieces: int = 1, derivs=None) -> SegmentFit:
    """Interpolate the continuation formations in ``s`` and fit degree-7 pieces in ``tau``.

    Parameters
    ----------
    system : System
    path : SegmentPath
    yaw : ndarray, shape (M, n)
        Drone yaw (rad) at ``path.fit_s``.
    t_start, T0 : float
        Segment start time and duration from the waypoint times (s).
    opts : TrajectoryOptions
    min_pieces : int
        At least this many pieces (the one-piece trap: a file needs two rows).
    derivs : callable, optional
        ``derivs(tau) -> (4, N, n, 4)``: the reference's value and ``tau``-derivatives to fit
        instead of ``r_i(s(tau))`` (the dynamic references, :mod:`._dynamic`).

    Returns
    -------
    SegmentFit
        Not yet stretched (``T = T0``).
    """
    ref, pos, mu = path.fit_samples()                                  # (M, n, 3) each
    ref_spl = spline_in_s(path.fit_s, np.concatenate([ref, yaw[:, :, None]], axis=2))
    off_spl = spline_in_s(path.fit_s, pos - ref)
    mu_spl = spline_in_s(path.fit_s, mu)
    per = 40                      # fit-error grid points per piece
    # the dynamic references carry the controller's faster transients: up to 16 pieces
    choices = [opts.pieces_per_segment] if opts.pieces_per_segment else \
        range(1, 9 if derivs is None else 17)
    best = None
    for P in choices:
        P = max(P, min_pieces)
        tau = np.linspace(0.0, 1.0, P * per + 1)
        g = (compose_law(ref_spl, law_derivatives(opts.shape, tau)) if derivs is None
             else derivs(tau))                                             # (4, N, n, 4)
        knots_idx = np.arange(0, P * per + 1, per)
        poly = hermite_pieces(g, knots_idx, tau)
        # drop round-off coefficients (relative to the piece's values; a coefficient of power
        # k matters as c_k h^k over a piece of width h), so constant axes are written exactly
        h = np.diff(poly.x).reshape(1, -1, 1, 1) ** powers(poly).reshape(-1, 1, 1, 1)
        scaled = np.abs(poly.c * h)
        poly.c[scaled < 1e-12 * max(1.0, float(scaled[-1].max()))] = 0.0
        fit = SegmentFit(path, t_start, T0, T0, poly, ref_spl, off_spl, mu_spl, 0.0)
        err = np.linalg.norm(fit.eval_norm(tau, 0)[..., :3] - g[0][..., :3], axis=-1).max()
        yerr = np.abs(fit.eval_norm(tau, 0)[..., 3] - g[0][..., 3]).max()
        fit.fit_error = float(err)
        best = fit
        if err <= opts.fit_tol and yerr <= opts.fit_tol:
            break
    return best


# --------------------------------------------------------------------------- stretching
def required_duration(system: System, fit: SegmentFit, opts: TrajectoryOptions,
                      grid: int = 513) -> tuple[float, str | None]:
    """Smallest duration meeting the speed, acceleration and thrust limits.

    Speed scales as ``1/T`` and acceleration as ``1/T^2`` along a fixed path, so the first two
    are closed form; ``max ||mu_i + m_i a_i / T^2||`` is convex in ``1/T^2`` and continuous, so
    its crossing of the thrust limit is found with Brent's method (``scipy.optimize.brentq``).

    Returns
    -------
    T : float
        ``>= fit.T0``.
    limit : str or None
        "max_speed", "max_accel" or "max_thrust" when ``T > T0``.
    """
    tau = np.linspace(0.0, 1.0, grid)
    law = law_derivatives(opts.shape, tau)
    v = fit.eval_norm(tau, 1)[..., :3]
    a_ref = fit.eval_norm(tau, 2)[..., :3]
    need = {"none": fit.T0}
    if opts.max_speed is not None:
        need["max_speed"] = float(np.linalg.norm(v, axis=-1).max()) / opts.max_speed
    if opts.max_accel is not None:
        need["max_accel"] = math.sqrt(float(np.linalg.norm(a_ref, axis=-1).max()) / opts.max_accel)
    A = a_ref + compose_law(fit.off_spl, law)[2]                          # drone accel * T^2
    mu = fit.mu_spl(law[0])
    m = system.masses_kg[None, :, None]
    fmax = opts.max_thrust_n[None, :]

    def excess(x: float) -> float:
        return float((np.linalg.norm(mu + m * A * x, axis=-1) - fmax).max())

    x0 = 1.0 / fit.T0 ** 2
    if excess(x0) > 0 and excess(0.0) <= 0:
        x = brentq(excess, 0.0, x0, xtol=1e-14 * x0, rtol=1e-14)
        if x > 0:                  # else no finite duration helps: the dense check flags it
            need["max_thrust"] = 1.0 / math.sqrt(x)
    limit = max(need, key=need.get)
    if limit == "none" or need[limit] <= fit.T0 * (1 + 1e-9):
        return fit.T0, None
    return need[limit] * STRETCH_MARGIN, limit


# --------------------------------------------------------------------------- assembly
@dataclass(eq=False)
class Trajectory:
    """References for every drone along the whole mission.

    Attributes
    ----------
    segments : list of SegmentFit
    references : scipy.interpolate.PPoly
        Every drone's reference in seconds from ``t0``; ``references(t, nu)`` has shape
        (N, n, 4) (axes x, y, z, yaw); :attr:`drones` splits it per drone.
    t0 : float
        Mission time of the first waypoint (s).
    stretched : list of dict
    warnings : list of str
    hold : bool
        One-waypoint mission: the formation is held.
    timings : dict
        Seconds spent in "continuation" and "fitting" (and "smoothing", "dynamic").
    smoothed : list of dict
        Quasi-static segments whose spline through the formations left the constraints
        (:func:`._kinks.smooth_kinked_path`).
    replaced_waypoints : list of dict
        Waypoints whose mission formation was on another branch than the one the continuation
        arrived at, and was replaced by it: ``waypoint``, ``cost_w`` (the arrival's),
        ``mission_cost_w``.
    waypoint_formations : list of FormationResult
        The formations the trajectory flies through at the waypoints (the mission's, except
        the replaced ones).
    """

    system: System
    options: TrajectoryOptions
    segments: list[SegmentFit]
    references: PPoly
    t0: float
    stretched: list[dict]
    warnings: list[str]
    hold: bool
    timings: dict
    dynamic: dict = field(default_factory=dict)   # summary of the dynamic step (empty: off)
    smoothed: list[dict] = field(default_factory=list)
    replaced_waypoints: list[dict] = field(default_factory=list)
    waypoint_formations: list = field(default_factory=list)

    @property
    def drones(self) -> list[PPoly]:
        """Per drone, the pieces with axes (x, y, z, yaw), coefficients (8, P, 4)."""
        c, x = self.references.c, self.references.x
        return [PPoly(c[:, :, i], x) for i in range(c.shape[2])]

    @property
    def duration(self) -> float:
        return float(self.references.x[-1])

    @property
    def waypoint_times(self) -> np.ndarray:
        """Mission time of every waypoint after stretching, shape (N,)."""
        if self.hold:
            return np.array([self.t0])
        return np.array([self.t0] + [f.t_start + f.T for f in self.segments])


def _jump_names(system: System, path: SegmentPath) -> str:
    """Names of the drones whose cables jump at the path's branch switches (in order)."""
    idx = sorted({i for sw in path.switches for i in sw["drones"]})
    return ", ".join(system.names[i] for i in idx)


def _yaw_samples(paths: list[SegmentPath], opts: TrajectoryOptions, n: int) -> list[np.ndarray]:
    if opts.yaw_rad is not None:
        return [np.tile(opts.yaw_rad, (len(p.fit_s), 1)) for p in paths]
    yaws = []
    for p in paths:
        yaws.append(np.radians(matrix_to_rpy(p.pose.rotation(p.fit_s))[:, 2]))
    flat = np.unwrap(np.concatenate(yaws))
    out, k = [], 0
    for y in yaws:
        out.append(np.tile(flat[k:k + len(y)][:, None], (1, n)))
        k += len(y)
    return out


def build_trajectory(system: System, mission: MissionResult, solver: FormationSolver,
                     opts: TrajectoryOptions, *, progress: bool = False,
                     dynamic=None) -> Trajectory:
    """Continuation, fitting and stretching for a solved mission (every formation verified).

    With ``opts.dynamic`` the formations along the path are then re-solved for the motion and
    the references invert the controller law (:func:`._dynamic.apply_dynamic`, settings
    ``dynamic`` or :func:`._dynamic.dynamic_settings` of the system).

    Raises
    ------
    ValueError
        When a waypoint formation failed (the caller reports it instead of building).
    InputError
        When stretching makes the mission longer than the dense-sample cap allows
        (:func:`~formation_opt.trajectory._options.check_sample_budget`, key ``trajectory.rate_hz``).
    """
    if not mission.success:
        raise ValueError("the mission has failed waypoints")
    forms = mission.formations
    replaced: list[dict] = []
    t_cont = time.perf_counter()
    hold = len(forms) == 1
    if hold:
        paths = [hold_path(forms[0])]
        durations = [opts.hold_s]
    else:
        bar = None
        if progress and len(forms) > 3:
            from tqdm import tqdm
            bar = tqdm(total=len(forms) - 1, desc="continuation", unit="seg", leave=False)
        paths = []
        forms = list(forms)
        for k in range(len(forms) - 1):
            paths.append(continue_segment(solver, k, forms[k], forms[k + 1], opts.intermediate))
            arrival = paths[-1].arrival
            if arrival is not None:        # the next segment starts where this one arrived
                replaced.append({"waypoint": k + 1, "cost_w": float(arrival.cost_w),
                                 "mission_cost_w": float(forms[k + 1].cost_w)})
                forms[k + 1] = arrival
            if bar is not None:
                bar.update(1)
        if bar is not None:
            bar.close()
        durations = list(np.diff(mission.times_s))
    t_smooth = time.perf_counter()
    smoothed = []
    if not hold and not opts.dynamic:     # the dynamic step has its own smooth motion
        for p in paths:
            info = smooth_kinked_path(system, p, opts.distance_tol, opts.cable_tol)
            if info is not None:
                smoothed.append(info)
    t_fit = time.perf_counter()
    yaws = _yaw_samples(paths, opts, system.n)
    min_pieces = 2 if len(paths) == 1 else 1       # the one-piece trap: files need two rows
    fits: list[SegmentFit] = []
    stretched: list[dict] = []
    # a segment whose formation jumps to another branch is broken whatever its duration: its
    # speed, acceleration and thrust come from the jump, and stretching for them made a 6 s
    # segment of a 50-drone ring 304 s long (past the dense-sample cap: a rate_hz error)
    jumped = {p.index for p in paths if p.switches}
    for k, (p, T0) in enumerate(zip(paths, durations)):
        fit = fit_segment(system, p, yaws[k], float(mission.times_s[0]), float(T0), opts,
                          min_pieces=min_pieces)
        if not hold and p.index not in jumped:
            T, limit = required_duration(system, fit, opts)
            if limit is not None:
                fit.T, fit.limit = T, limit
                stretched.append({"segment": k, "from_waypoint": k, "to_waypoint": k + 1,
                                  "original_duration_s": float(T0), "new_duration_s": float(T),
                                  "limit": limit})
        fits.append(fit)
    if stretched:                    # refuse before sampling a mission stretched past the cap
        check_sample_budget(system.source, sum(f.T for f in fits), opts, system.n,
                            planned_s=float(sum(durations)),
                            limits=", ".join(sorted({s["limit"] for s in stretched})))
    for k in range(1, len(fits)):    # start times after stretching
        fits[k].t_start = fits[k - 1].t_start + fits[k - 1].T
    t_dyn = time.perf_counter()
    dyn_info: dict = {}
    # a branch switch or a failed formation along the quasi-static path fails the dense check
    # whatever the dynamic step does, and it would spend minutes on it (12 min at 20 drones)
    broken = [p.index for p in paths if p.switches or p.failed_s]
    if opts.dynamic and not hold and not broken:
        from ._dynamic import apply_dynamic, dynamic_settings
        dyn_info = apply_dynamic(system, solver, fits, opts,
                                 dynamic if dynamic is not None else dynamic_settings(system),
                                 fit_segment, yaws, min_pieces)
    t_dyn_end = time.perf_counter()
    settle = getattr(fits[-1], "settle", None)
    references = join([f.in_seconds() for f in fits] + ([settle] if settle is not None else []))
    warnings: list[str] = []
    tol_mm = opts.fit_tol * 1000
    for f in fits:                   # on a broken segment the jump, not the pieces, is the cause
        if f.path.index in jumped and f.fit_error > opts.fit_tol:
            warnings.append(f"segment {f.path.index}: polynomial fit error "
                            f"{f.fit_error * 1000:.2g} mm exceeds fit_tol ({tol_mm:.2g} mm) "
                            f"because the formation jumps to another branch "
                            f"({_jump_names(system, f.path)}); more pieces will not help")
    whole = [f.fit_error if f.path.index not in jumped else 0.0 for f in fits]
    if max(whole) > opts.fit_tol:
        k = int(np.argmax(whole))
        warnings.append(f"segment {k}: polynomial fit error {whole[k] * 1000:.2g} mm exceeds "
                        f"fit_tol ({tol_mm:.2g} mm); raise pieces_per_segment")
    if opts.dynamic and not hold and broken:
        warnings.append(f"dynamic formations skipped: the quasi-static path already breaks "
                        f"(a branch switch or a failed formation in segment"
                        f"{'s' if len(broken) > 1 else ''} {', '.join(map(str, broken))}); "
                        f"the references are quasi-static and will not pass the dense check")
    for r in replaced:
        d = r["cost_w"] / r["mission_cost_w"] - 1.0
        warnings.append(f"waypoint {r['waypoint']}: the mission's formation ({r['mission_cost_w']:.2f} W) "
                        f"is on another branch than the one the path arrives at; the trajectory "
                        f"flies through the arrival's formation instead ({r['cost_w']:.2f} W, "
                        f"{d * 100:+.2f} %), which replaces it in solve's outputs (in Python: "
                        f"fo.with_formations(mission, report.trajectory.waypoint_formations))")
    for info in smoothed:        # branch switches and failed formations have their own reports
        if info.get("cause") in ("altitude", "no_smooth_path", "bounds"):
            warnings.append(f"segment {info['segment']}: the spline through the formations "
                            f"{spline_problem(info)} and was kept: {info['reason']}")
    for p, T0 in zip(paths, durations):
        if p.switches:
            warnings.append(_switch_warning(system, p))
        if p.switches and not hold:
            warnings.append(f"segment {p.index}: not stretched (it keeps its planned "
                            f"{float(T0):.3g} s): the path is broken by the branch switch, so no "
                            f"stretching for max_speed, max_accel or max_thrust was tried")
    timings = {"continuation": t_smooth - t_cont,
               "fitting": time.perf_counter() - t_fit - (t_dyn_end - t_dyn)}
    if smoothed:
        timings["smoothing"] = t_fit - t_smooth
    else:                            # the spline check alone: part of the fitting
        timings["fitting"] += t_fit - t_smooth
    if dyn_info:
        timings["dynamic"] = t_dyn_end - t_dyn
        if dyn_info["failed"]:
            warnings.append(f"{dyn_info['failed']} dynamic formations failed (flagged as "
                            "'formation' violations)")
    return Trajectory(system, opts, fits, references, float(mission.times_s[0]), stretched,
                      warnings, hold, timings, dyn_info, smoothed, replaced, list(forms))



def _switch_warning(system: System, path: SegmentPath, shown: int = 4) -> str:
    """One warning for all of a segment's branch switches: the first ``shown`` intervals of the
    path parameter ``s`` and every drone involved, once each."""
    sw = path.switches
    where = ", ".join(f"{w['s'][0]:.3g}-{w['s'][1]:.3g}" for w in sw[:shown])
    if len(sw) > shown:
        where += f", ... ({len(sw)} in all)"
    times = "once" if len(sw) == 1 else f"{len(sw)} times"
    return (f"segment {path.index}: the formation changes branch {times}, at s = {where} "
            f"({_jump_names(system, path)})")
