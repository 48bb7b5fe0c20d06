"""Piece fitting of the dynamic references (:func:`._dynamic.apply_dynamic`).

The reference samples on the mission grid (the controller law inverted) become each segment's
degree-7 pieces: fitted per segment (:func:`_per_segment`, where a drone's acceleration may step
at a waypoint) or, where the drones' motion is smooth through the waypoints, as one series in
mission time across all segments and the settling tail (:func:`_joined`, C3 at the waypoints).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline, make_lsq_spline

from ._polynomial import compose_law, law_derivatives
from ._smooth import settle_pieces

KNOT_S = 0.2            # s; knot spacing of the least-squares spline through the references


def _per_segment(system, fits, yaws, shape, settings, seg, tau, q, E, smooth, fit_fn, opts,
                 min_pieces) -> None:
    """Each segment's reference smoothed and fitted on its own (where a drone's acceleration
    may step at a waypoint, :func:`._dynamic._steps_allowed`): the waypoints' positions exactly."""
    ref = q + E
    for k, f in enumerate(fits):
        m = seg == k
        tk = tau[m]
        if smooth:
            from scipy.ndimage import gaussian_filter1d  # lazy: 50 ms of import for one path

            h = f.T * (tk[1] - tk[0])
            ref[m] = q[m] + gaussian_filter1d(E[m], settings.smoothing_s / h, axis=0,
                                              mode="nearest")
        spl = _lsq_spline(tk, ref[m], f.T)
        old = f

        def derivs(tt, spl=spl, old=old, ends=(ref[m][0], ref[m][-1])):
            yaw = compose_law(old.ref_spl, law_derivatives(shape, tt))[..., 3:]
            pos = np.stack([spl(tt, j) for j in range(4)])
            pos[0][tt <= 0.0], pos[0][tt >= 1.0] = ends    # the waypoints exactly
            return np.concatenate([pos, yaw], axis=-1)

        new = fit_fn(system, f.path, yaws[k], f.t_start, f.T0, opts, min_pieces=min_pieces,
                     derivs=derivs)
        f.poly, f.fit_error = new.poly, new.fit_error


def _joined(system, fits, yaws, shape, settings, t, seg, tau, q, E, N, k_end, step, smooth,
            fit_fn, opts, min_pieces):
    """The references of every segment and the settling tail as one series in mission time:
    the grid's duplicate waypoint samples dropped (the drones' motion is smooth there), the
    offsets smoothed along the whole series, one least-squares quintic spline with a knot at
    every waypoint (C4 there). Each segment's pieces take its values and derivatives; at the
    waypoints the positions are the smoothed samples, the same on both sides. Returns the
    settling pieces (or None)."""
    first = np.concatenate([[True], seg[1:] != seg[:-1]])
    keep = np.flatnonzero(~first | (np.arange(len(seg)) == 0))
    idx = np.concatenate([keep, np.arange(N, N + k_end)])
    tg, Eg = t[idx], E[idx].copy()
    qg = np.concatenate([q[keep], np.repeat(q[N - 1:N], k_end, axis=0)])
    if smooth:
        from scipy.ndimage import gaussian_filter1d  # lazy: 50 ms of import for one path

        Eg = gaussian_filter1d(Eg, settings.smoothing_s / step, axis=0, mode="nearest")
    ref = qg + Eg
    bounds = [f.t_start for f in fits] + [fits[-1].t_start + fits[-1].T]
    knots = [np.linspace(a, b, max(1, round((b - a) / KNOT_S)) + 1)[:-1]
             for a, b in zip(bounds[:-1], bounds[1:])]
    if k_end:
        knots.append(np.linspace(bounds[-1], tg[-1], max(1, round((tg[-1] - bounds[-1]) / KNOT_S))
                                 + 1)[:-1])
    spl = _lsq_spline_knots(tg, ref, np.concatenate(knots)[1:])
    at = {round(b, 9): ref[int(np.argmin(np.abs(tg - b)))] for b in bounds}   # waypoints

    def value(tm, j):
        v = spl(tm, j)
        if j == 0:
            for b, r in at.items():
                v[np.abs(tm - b) <= 1e-9] = r
        return v

    for k, f in enumerate(fits):
        old = f

        def derivs(tt, old=old):
            yaw = compose_law(old.ref_spl, law_derivatives(shape, tt))[..., 3:]
            tm = np.where(tt <= 0.0, old.t_start, np.where(tt >= 1.0, old.t_start + old.T,
                                                           old.t_start + old.T * tt))
            pos = np.stack([value(tm, j) * old.T ** j for j in range(4)])
            return np.concatenate([pos, yaw], axis=-1)

        new = fit_fn(system, f.path, yaws[k], f.t_start, f.T0, opts, min_pieces=min_pieces,
                     derivs=derivs)
        f.poly, f.fit_error = new.poly, new.fit_error
    if not k_end:
        return None
    tt = np.concatenate([[0.0], step * np.arange(1, k_end + 1)])
    t_last = bounds[-1]
    return settle_pieces(tt, ref[len(keep) - 1:], fits[-1], yaws[-1], shape, system.n,
                         lambda _t, _y, _T: (lambda x, j=0: value(t_last + x, j)))


def _lsq_spline(tau: np.ndarray, y: np.ndarray, T: float):
    """Least-squares quintic spline in ``tau`` through the reference samples ``y`` (N, ...),
    knots every :data:`KNOT_S` seconds: the pieces take its derivatives up to the jerk at their
    knots, and those of an interpolating spline through thousands of samples amplify the
    grid-level roughness of the inverted law (first-order hold) without bound."""
    m = max(1, round(T / KNOT_S))
    return _lsq_spline_knots(tau, y, np.linspace(tau[0], tau[-1], m + 1)[1:-1])


def _lsq_spline_knots(tau: np.ndarray, y: np.ndarray, inner: np.ndarray, k: int = 5):
    """Least-squares spline of degree ``k`` through ``y`` with the interior knots ``inner``;
    an interpolating one when there are too few samples for them."""
    if len(tau) < 2 * (len(inner) + k + 1):
        return make_interp_spline(tau, y, k=min(k, len(tau) - 1))
    knots = np.concatenate([[tau[0]] * (k + 1), inner, [tau[-1]] * (k + 1)])
    return make_lsq_spline(tau, y, knots, k=k)
