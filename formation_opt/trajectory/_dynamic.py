"""Dynamic formations along the planned path and the references that fly them.

With ``trajectory.dynamic: true`` (docs/model.md, "In motion") the quasi-static continuation
of :mod:`._build` is followed, once the segment durations are final, by:

1. **dynamic formations**: at points equally spaced in normalised time ``tau``
   (``intermediate + 2``; bisected where the spline between two of them leaves the safe
   distance by :data:`DISTANCE_REFINE_M` or the cable lengths by half ``cable_tol``) the payload's acceleration
   ``a_L = (p_1 - p_0) s''`` and inertial moment ``M_b = J W' + W x J W`` (body rate
   ``W = axis * angle * s'``) follow from the timing law; the minimum-power formation carrying
   that wrench is solved, warm started from the nearest quasi-static continuation formation.
   Equal steps in ``tau``, not in ``s``: near a waypoint ``s ~ tau^4`` while the acceleration
   grows like ``tau^2``, so the dynamic formation is not smooth in ``s`` but is in ``tau``. The
   drones' own accelerations enter the thrust ``m_i (g z + q_i'') + f_i``; they come from a
   quintic spline of the formation path in ``tau`` (``q_i'' = q_i,tautau / T^2``), and the solve
   is repeated with them until the drone positions change by less than :data:`CONVERGED_M` (at
   most :data:`ITERATIONS` solves per point). The waypoints are at rest (``s' = s'' = 0``) and
   keep their static formations.
2. **references**: the planned drone motion and cable forces on a mission grid (step at most
   :data:`MAX_STEP_S` and at most the smallest delay) go through
   :func:`~._references.reference_errors` (the controller law inverted, with the delayed
   neighbour terms), and each segment's reference is refitted with the same degree-7 pieces.
   Where the drones' motion is smooth through the waypoints (:func:`_steps_allowed` false:
   the default ``min_pop`` law, or no feed-forward) the references of all segments and the
   settling tail are smoothed and fitted as one series in mission time
   (:func:`._dynamic_fit._joined`), so the pieces are C3 across the waypoints; fitted per
   segment, their acceleration had stepped by up to 1 m/s^2 at every waypoint (and the
   positions by 55 um, the offsets being smoothed up to each segment's ends). Otherwise each
   segment is fitted on its own (:func:`._dynamic_fit._per_segment`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_interp_spline

from ..core import InputError
from ..formation import FormationResult, FormationSolver, Motion, inertial_moment, payload_inertia
from ..model import E_Z, System, stiffness_matrix
from ._dynamic_fit import _joined, _lsq_spline, _per_segment
from ._kinks import formation_forces, point_errors
from ._polynomial import REST_ORDER, PosePath, compose_law, law_derivatives, spline_in_s
from ._references import feedforward_of, largest_step_s, reference_errors
from ._smooth import settle_pieces, smooth_motion

ITERATIONS = 1          # formation solves per point (more update the drone accelerations)
CONVERGED_M = 1e-6      # stop iterating when no drone moved more than this
MAX_STEP_S = 0.005      # grid step of the reference computation
SMOOTHING_S = 0.01      # s; Gaussian smoothing of the offsets without acceleration feed-forward
                        # (the delays repeat every jump every T_i; the pieces are C3)
REFINE_DEPTH = 3        # bisections where the spline between formations leaves the constraints
DISTANCE_REFINE_M = 5e-4  # ... by more than this below the safe distance (or half distance_tol)
SETTLE_MAX_S = 8.0      # s; longest settling after the last waypoint
SETTLE_TOL_M = 2e-5     # settled: reference within this of eq. 8.2 (m) and moving slower (m/s)
MIN_POINTS = 6          # fewest dynamic formations per segment (half the continuation's
                        # intermediate points: the smooth motion needs only a low-degree fit)
ACCEL_DEGREE = 7        # polynomial (in tau) through the formation path for the drone accelerations


@dataclass(frozen=True, eq=False)
class DynamicSettings:
    """How the dynamic step runs.

    Attributes
    ----------
    inertia_kgm2 : ndarray, shape (3, 3), or None
        Payload inertia about its centre of mass, payload frame (None: a point mass, or a
        payload that does not rotate).
    feedforward : {"none", "velocity", "velocity_acceleration"}
        What the ``pd`` controller adds to its reference (ignored for ``model: integral``).
    iterations : int
    converged_m : float
    step_s : float
    """

    inertia_kgm2: np.ndarray | None
    feedforward: str
    iterations: int = ITERATIONS
    converged_m: float = CONVERGED_M
    step_s: float = MAX_STEP_S
    relaxation: float = 0.5
    smoothing_s: float = SMOOTHING_S
    smooth: bool = True
    settle_max_s: float = SETTLE_MAX_S
    settle_tol_m: float = SETTLE_TOL_M


def dynamic_settings(system: System, inertia=None, feedforward: str | None = None,
                     **kw) -> DynamicSettings:
    """Settings from the arguments, else from ``payload.inertia`` and ``controller.feedforward``."""
    return DynamicSettings(payload_inertia(system, inertia), feedforward_of(system, feedforward), **kw)


def _rigid(system: System) -> bool:
    return bool(np.any(system.payload.attachments_m))


def check_inertia(system: System, settings: DynamicSettings, rotations) -> None:
    """Refuse a rigid payload that rotates along the mission when its inertia is unknown."""
    if settings.inertia_kgm2 is not None or not _rigid(system):
        return
    R = np.asarray(rotations, float)
    if len(R) > 1 and np.abs(R[1:] - R[:1]).max() > 1e-12:
        raise InputError("missing: a rigid payload (non-zero attachments) that changes its "
                         "orientation along the mission needs its inertia for dynamic "
                         "formations (kg m^2 about the centre of mass, payload frame: 3 "
                         "principal values or a 3x3 matrix)", source=system.source,
                         key="payload.inertia")


def check_dynamic_inputs(system: System, inertia=None, feedforward: str | None = None) -> None:
    """Refuse, before anything is solved, what ``trajectory.dynamic`` cannot work with: a bad
    ``controller.feedforward`` or ``payload.inertia``, or a rotating rigid payload without an
    inertia (InputError naming the key)."""
    settings = dynamic_settings(system, inertia, feedforward)
    check_inertia(system, settings, [w.rotation for w in system.waypoints])


def payload_motion(system: System, pose: PosePath, law: np.ndarray, T: float,
                   inertia) -> tuple[np.ndarray, np.ndarray]:
    """Payload acceleration (world) and inertial moment ``M_b`` (payload frame), each (N, 3).

    Parameters
    ----------
    law : ndarray, shape (4, N)
        ``s`` and its ``tau``-derivatives (:func:`law_derivatives`).
    T : float
        Segment duration (s).
    """
    sd, sdd = law[1] / T, law[2] / T ** 2
    a = sdd[:, None] * (pose.p1 - pose.p0)[None, :]
    if not _rigid(system) or inertia is None:
        return a, np.zeros_like(a)
    W = sd[:, None] * (pose.rotvec)[None, :]
    Wd = sdd[:, None] * (pose.rotvec)[None, :]
    return a, inertial_moment(inertia, W, Wd)


@dataclass(eq=False)
class DynamicSegment:
    """One segment's dynamic formations and the splines in ``tau`` through them.

    Attributes
    ----------
    tau : ndarray, shape (M,)
        Normalised times of the formations (0 and 1 included).
    s : ndarray, shape (M,)
    formations : list of FormationResult
        Verified dynamic formations (the waypoints' static ones at both ends).
    pos_spl, force_spl : scipy BSpline
        ``q_i(tau)`` and the cable forces on the payload ``f_i(tau)``, each (n, 3).
    iterations : int
        Solves per point that were needed.
    change_m : float
        Largest drone displacement of the last iteration.
    accel_mismatch_mps2 : float
        Largest difference between the drone accelerations the last solves carried and those of
        the final formation path.
    failed_s : list of float
    """

    tau: np.ndarray
    s: np.ndarray
    formations: list[FormationResult]
    pos_spl: object
    force_spl: object
    iterations: int
    change_m: float
    accel_mismatch_mps2: float
    failed_s: list[float] = field(default_factory=list)
    solves: int = 0

    def evaluate(self, system: System, pose: PosePath, tau: np.ndarray, law: np.ndarray,
                 T: float, inertia) -> dict[str, np.ndarray]:
        """Planned drones and cable forces at ``tau`` (N,) (``law`` its timing law, (4, N)):
        ``q``, ``qd``, ``qdd``, ``f`` (N, n, 3) and the payload balance residuals ``force_err``
        (N,) and ``moment_err`` (N,)."""
        g = [self.pos_spl(tau, j) for j in range(3)]
        f = self.force_spl(tau)
        aL, Mb = payload_motion(system, pose, law, T, inertia)
        force_err = np.linalg.norm(f.sum(axis=1) - system.payload.mass_kg
                                   * (system.gravity * E_Z[None, :] + aL), axis=1)
        R = pose.rotation(law[0])
        arm = np.einsum("kab,ib->kia", R, system.payload.attachments_m)
        moment_err = np.linalg.norm(np.cross(arm, f).sum(axis=1) - np.einsum("kab,kb->ka", R, Mb),
                                    axis=1)
        return {"q": g[0], "qd": g[1] / T, "qdd": g[2] / T ** 2, "f": f,
                "force_err": force_err, "moment_err": moment_err}


def dynamic_segment(solver: FormationSolver, fit, shape: str, settings: DynamicSettings,
                    rng: np.random.Generator, min_points: int = 12,
                    opts_tol: tuple[float, float] = (0.005, 0.01)) -> DynamicSegment:
    """Dynamic formations of one (final-duration) segment.

    ``opts_tol``: the dense check's ``(distance_tol, cable_tol)``; intervals where the spline
    between formations comes closer than ``min(distance_tol / 2, DISTANCE_REFINE_M)`` below the
    safe distance or leaves a cable length by ``cable_tol / 2`` are bisected
    (:data:`REFINE_DEPTH` times).
    """
    system = solver.system
    path = fit.path
    T = float(fit.T)
    tau = np.linspace(0.0, 1.0, min_points)
    law = law_derivatives(shape, tau)
    s = law[0]
    aL, Mb = payload_motion(system, path.pose, law, T, settings.inertia_kgm2)
    near = np.abs(np.asarray(path.s)[None, :] - s[:, None]).argmin(axis=1)
    forms = [path.formations[j] for j in near]
    forms[0], forms[-1] = path.formations[0], path.formations[-1]
    failed: set[int] = set()
    failed_s: list[float] = []
    change, solves, it = 0.0, 0, 0

    # least-squares polynomial in tau (degree <= ACCEL_DEGREE) through the formation path: the
    # second derivative of an interpolating spline amplifies point-to-point differences of the
    # flat power optimum (by ~4 / (h T)^2) and the iteration would not converge
    D2 = _second_derivative_matrix(tau)

    def accels(fs: list[FormationResult]) -> np.ndarray:
        a = np.einsum("kl,lia->kia", D2, np.stack([f.positions_m for f in fs])) / T ** 2
        a[0], a[-1] = 0.0, 0.0                   # the waypoints are at rest
        return a

    # first guess: the quasi-static continuation's accelerations (smooth in s, composed in tau)
    acc = compose_law(spline_in_s(path.s, np.stack([f.positions_m for f in path.formations])),
                      law)[2] / T ** 2
    acc[0], acc[-1] = 0.0, 0.0
    D2q = D2 if _steps_allowed(system, settings, shape) else None
    D2f = D2 if REST_ORDER[shape] < 4 else None
    if not (np.any(aL) or np.any(Mb)):          # the payload holds its pose: nothing moves
        # the drones blend between the two (equal up to solver noise) waypoint formations
        # along the law, at rest at both ends; the continuation's noise stays out
        fine = np.linspace(0.0, 1.0, 101)
        sf = law_derivatives(shape, fine)[0][:, None, None]
        q0, q1 = forms[0].positions_m, forms[-1].positions_m
        f0, f1 = formation_forces(system, forms[0]), formation_forces(system, forms[-1])
        return DynamicSegment(tau, s, forms, make_interp_spline(fine, q0 + (q1 - q0) * sf, k=5),
                              make_interp_spline(fine, f0 + (f1 - f0) * sf, k=5), 0, 0.0, 0.0)
    for it in range(1, settings.iterations + 1):  # noqa: B007 (it is reported)
        new = [forms[0]]
        for k in range(1, len(s) - 1):
            solves += 1
            r = solver.solve(path.pose.position(s[k]), path.pose.rotation(s[k])[0], warm=forms[k],
                             rng=rng, previous_positions_m=forms[k].positions_m, refresh=0,
                             motion=Motion(aL[k], Mb[k], acc[k]))
            if not r.success:
                failed.add(k)
                r = forms[k]
            new.append(r)
        new.append(forms[-1])
        change = max(float(np.abs(a.positions_m - b.positions_m).max()) for a, b in zip(new, forms))
        forms = new
        acc_new = accels(forms)
        mismatch = float(np.abs(acc_new - acc).max())
        acc = acc + settings.relaxation * (acc_new - acc)
        if change < settings.converged_m:
            break
    def wrench(lw):
        a, mb = payload_motion(system, path.pose, lw, T, settings.inertia_kgm2)
        fw = system.payload.mass_kg * (a + system.gravity * E_Z[None, :])
        return np.concatenate([np.einsum("kba,kb->ka", path.pose.rotation(lw[0]), fw), mb],
                              axis=1)

    use_smooth = settings.smooth and _steps_fit(system, settings, shape)
    smooth = None
    for depth in range(REFINE_DEPTH + 1):
        if use_smooth:
            # the smooth motion keeps the constraints itself: the formations solved so far are
            # its data, and refining them (below) is needed only when it fails
            smooth = smooth_motion(system, path.pose, shape, tau,
                                   np.stack([formation_forces(system, fr) for fr in forms]), wrench,
                                   min(0.5 * opts_tol[0], DISTANCE_REFINE_M))
            if smooth is not None:
                break
        if depth == REFINE_DEPTH:
            break
        # refine: where the spline between two formations leaves the safe distance or the
        # cable lengths (the active set changes along the path), solve a formation in between
        bad = _bad_intervals(system, path.pose, shape, tau, forms, opts_tol)
        if not bad:
            if not use_smooth:
                break
            use_smooth = False            # nothing to refine: the spline through them it is
            continue
        for k in sorted(bad, reverse=True):
            tm = 0.5 * (tau[k] + tau[k + 1])
            lm = law_derivatives(shape, [tm])
            a1, m1 = payload_motion(system, path.pose, lm, T, settings.inertia_kgm2)
            am = 0.5 * (acc[k] + acc[k + 1])
            solves += 1
            sm = float(lm[0, 0])
            r = solver.solve(path.pose.position(sm), path.pose.rotation(sm)[0], warm=forms[k],
                             rng=rng, previous_positions_m=forms[k].positions_m, refresh=0,
                             motion=Motion(a1[0], m1[0], am))
            if not r.success:
                failed.add(-1)
                failed_s.append(sm)
                continue
            tau = np.insert(tau, k + 1, tm)
            forms.insert(k + 1, r)
            acc = np.insert(acc, k + 1, am, axis=0)
    f = np.stack([formation_forces(system, fr) for fr in forms])
    s = law_derivatives(shape, tau)[0]
    D2 = _second_derivative_matrix(tau)
    D2q = D2 if _steps_allowed(solver.system, settings, shape) else None
    D2f = D2 if REST_ORDER[shape] < 4 else None
    if smooth is not None:
        pos_spl, force_spl, _deg = smooth
    else:
        pos_spl = _rest_spline(tau, np.stack([fr.positions_m for fr in forms]), D2q)
        force_spl = _rest_spline(tau, f, D2f)
    return DynamicSegment(tau, s, forms, pos_spl, force_spl, it, change, mismatch,
                          sorted(failed_s + [float(s[k]) for k in failed if k >= 0]), solves)


def dynamic_points(intermediate: int) -> int:
    """Dynamic formations per segment, ends included, for ``intermediate`` continuation ones
    (before refinement)."""
    return max(MIN_POINTS, intermediate // 2 + 2)


def _steps_fit(system: System, settings: DynamicSettings, shape: str) -> bool:
    """Can the controller fly the smooth motion's start, whose drone accelerations jump with
    a law that does not zero the snap at the waypoints? Not without feed-forward."""
    return REST_ORDER[shape] >= 4 or system.controller.model == "integral" or \
        settings.feedforward != "none"


def _steps_allowed(system: System, settings: DynamicSettings, shape: str) -> bool:
    """May a drone's acceleration jump at a waypoint (as the payload's snap demands)?

    With acceleration feed-forward (or integral action) the jump goes to ``a_ref``; with
    velocity feed-forward to a step of ``v_ref``, a kink of the reference that the pieces
    represent at the waypoint (the delays repeat it, decaying, every ``T_i``: smoothed, see
    :data:`SMOOTHING_S`). Without feed-forward it would need a step of ``q_ref`` itself, so
    there the drones start and stop with zero acceleration. With a law whose snap vanishes at
    the waypoints (``min_crackle``, ``min_pop``) the drones' accelerations vanish there too.
    """
    if REST_ORDER[shape] >= 4:
        return False
    return system.controller.model == "integral" or settings.feedforward != "none"


def _second_derivative_matrix(tau: np.ndarray) -> np.ndarray:
    """Values at ``tau`` -> second ``tau``-derivative of their least-squares polynomial
    (degree <= :data:`ACCEL_DEGREE`), shape (M, M)."""
    P = np.polynomial.polynomial
    deg = min(ACCEL_DEGREE, len(tau) - 1)
    x = 2.0 * tau - 1.0
    V2 = 4.0 * np.stack([P.polyval(x, P.polyder(np.eye(deg + 1)[j], 2)) for j in range(deg + 1)],
                        axis=1)
    return V2 @ np.linalg.pinv(P.polyvander(x, deg))


def _rest_spline(tau: np.ndarray, y: np.ndarray, D2: np.ndarray | None):
    """Quintic spline in ``tau`` through ``y`` (M, ...) that starts and ends at rest.

    Zero first derivative at both waypoints (the timing law's first and third derivatives
    vanish there); the second derivative is the least-squares polynomial's (``D2``) or zero
    (``D2`` None). It does not vanish: a drone's position follows the cable tilt, i.e. the
    payload's acceleration, so its acceleration follows the payload's snap, which the
    ``min_snap`` law does not zero at a waypoint (docs/model.md, "In motion").
    """
    if len(tau) < 6:
        return make_interp_spline(tau, y, k=min(3, len(tau) - 1))
    zero = np.zeros(y.shape[1:])
    a0 = zero if D2 is None else np.tensordot(D2[0], y, axes=(0, 0))
    a1 = zero if D2 is None else np.tensordot(D2[-1], y, axes=(0, 0))
    return make_interp_spline(tau, y, k=5, bc_type=([(1, zero), (2, a0)], [(1, zero), (2, a1)]))


def _bad_intervals(system: System, pose: PosePath, shape: str, tau: np.ndarray,
                   forms: list[FormationResult], tols: tuple[float, float]) -> list[int]:
    """Intervals ``[tau_k, tau_k+1]`` where the spline through ``forms`` comes closer than
    ``d_s - distance_tol / 2`` or leaves the cable length by more than ``cable_tol / 2``."""
    spl = _rest_spline(tau, np.stack([fr.positions_m for fr in forms]),
                       _second_derivative_matrix(tau))
    fine = np.linspace(0.0, 1.0, 16 * len(tau) + 1)
    short, cerr = point_errors(system, pose, law_derivatives(shape, fine)[0], spl(fine))
    badpt = (short > min(0.5 * tols[0], DISTANCE_REFINE_M)) | (cerr > 0.5 * tols[1])
    k = np.clip(np.searchsorted(tau, fine[badpt], side="right") - 1, 0, len(tau) - 2)
    return sorted(set(int(x) for x in k if tau[x + 1] - tau[x] > 1e-3))


def _grid(fits, step_s: float):
    """Mission grid: per segment ``ceil(T / step)`` equal steps; every waypoint appears twice
    (the end of one segment and the start of the next: left and right limits, since the drones'
    accelerations may jump there)."""
    ts, segs, taus = [], [], []
    for k, f in enumerate(fits):
        m = max(2, math.ceil(f.T / step_s - 1e-9))
        tau = np.linspace(0.0, 1.0, m + 1)
        ts.append(f.t_start + f.T * tau)
        segs.append(np.full(len(tau), k))
        taus.append(tau)
    return np.concatenate(ts), np.concatenate(segs), np.concatenate(taus)


def apply_dynamic(system: System, solver: FormationSolver, fits: list, opts,
                  settings: DynamicSettings, fit_fn, yaws: list, min_pieces: int) -> dict:
    """Replace each segment's references by the dynamic ones (in place); returns the summary.

    ``fit_fn(system, path, yaw, t_start, T, opts, min_pieces=..., derivs=...)`` is
    :func:`._build.fit_segment` (its ``derivs`` hook takes the reference's ``tau``-derivatives).
    """
    shape = opts.shape
    dyn = []
    for k, f in enumerate(fits):
        dyn.append(dynamic_segment(solver, f, shape, settings, np.random.default_rng(2000 + k),
                                   min_points=dynamic_points(opts.intermediate),
                                   opts_tol=(opts.distance_tol, opts.cable_tol)))
    step = largest_step_s(system.controller, settings.step_s)
    t, seg, tau = _grid(fits, step)
    N, n = len(t), system.n
    q, qd, qdd, fc = (np.zeros((N, n, 3)) for _ in range(4))
    worst_f = worst_m = 0.0
    for k, (f, d) in enumerate(zip(fits, dyn)):
        m = seg == k
        ev = d.evaluate(system, f.path.pose, tau[m], law_derivatives(shape, tau[m]), f.T,
                        settings.inertia_kgm2)
        q[m], qd[m], qdd[m], fc[m] = ev["q"], ev["qd"], ev["qdd"], ev["f"]
        worst_f = max(worst_f, float(ev["force_err"].max()))
        worst_m = max(worst_m, float(ev["moment_err"].max()))
    # settling after the last waypoint: the drones hold the last formation while the
    # reference follows the inverted law to rest (the controller's transient decays)
    n_tail = 0 if system.controller.model == "integral" or settings.settle_max_s <= 0 else \
        math.ceil(settings.settle_max_s / step)
    if n_tail:
        t = np.concatenate([t, t[-1] + step * np.arange(1, n_tail + 1)])
        q = np.concatenate([q, np.repeat(q[-1:], n_tail, axis=0)])
        fc = np.concatenate([fc, np.repeat(fc[-1:], n_tail, axis=0)])
        qd = np.concatenate([qd, np.zeros((n_tail, n, 3))])
        qdd = np.concatenate([qdd, np.zeros((n_tail, n, 3))])
    E = reference_errors(system, t, qd, qdd, fc, settings.feedforward)
    smooth = settings.smoothing_s > 0 and system.controller.model != "integral" and \
        settings.feedforward != "velocity_acceleration"
    k_end = 0
    if n_tail:
        Es = _static_E(system, fc[-1:])[0]
        dev = np.abs(E[N:] - Es[None]).max(axis=(1, 2))
        rate = np.abs(np.diff(E[N - 1:], axis=0)).max(axis=(1, 2)) / step
        bad = np.flatnonzero((dev > settings.settle_tol_m) | (rate > settings.settle_tol_m))
        if bad.size and dev[0] > 0:
            k_end = min(n_tail, int(bad[-1]) + 2)
            k_end = min(n_tail, max(k_end, math.ceil(0.2 / step)))
            E[N + k_end - 1] = Es          # at rest on the eq. 8.2 reference
    if not _steps_allowed(system, settings, shape):
        # one reference through every waypoint: smoothed and fitted across them, so the
        # pieces on both sides of a waypoint take the same value and derivatives (C3)
        settle = _joined(system, fits, yaws, shape, settings, t, seg, tau, q, E, N, k_end,
                         step, smooth, fit_fn, opts, min_pieces)
    else:
        settle = None
        if k_end:
            tt = np.concatenate([[0.0], step * np.arange(1, k_end + 1)])
            settle = settle_pieces(tt, q[N - 1] + E[N - 1:N + k_end], fits[-1], yaws[-1],
                                   shape, system.n, _lsq_spline)
        _per_segment(system, fits, yaws, shape, settings, seg, tau, q[:N], E[:N], smooth,
                     fit_fn, opts, min_pieces)
    for f, d in zip(fits, dyn):
        f.dynamic = d
    E, fc = E[:N], fc[:N]
    fits[-1].settle = settle
    ff = "integral" if system.controller.model == "integral" else settings.feedforward
    return {"feedforward": ff, "solves": sum(d.solves for d in dyn),
            "iterations_max": max(d.iterations for d in dyn),
            "converged_change_m": max(d.change_m for d in dyn),
            "accel_mismatch_mps2": max(d.accel_mismatch_mps2 for d in dyn),
            "failed": sum(len(d.failed_s) for d in dyn), "grid_step_s": step,
            "settle_s": 0.0 if settle is None else float(settle.x[-1]),
            "max_force_residual_n": worst_f, "max_moment_residual_nm": worst_m,
            "max_reference_shift_m": float(np.abs(E - _static_E(system, fc)).max()),
            "inertia_kgm2": None if settings.inertia_kgm2 is None else settings.inertia_kgm2.tolist()}



def _static_E(system: System, f: np.ndarray) -> np.ndarray:
    """Eq. 8.2 offsets ``q_ref - q`` of the same cable forces (the quasi-static reference)."""
    if system.controller.model == "integral":
        return np.zeros_like(f)
    Linv = np.linalg.inv(stiffness_matrix(system.controller))
    return (f.reshape(len(f), -1) @ Linv.T).reshape(f.shape)

