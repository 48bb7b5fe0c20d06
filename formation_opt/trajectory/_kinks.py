"""Quasi-static segments whose formations kink: a smooth balanced path through them instead.

The quasi-static references interpolate the continuation formations with a quintic spline in
``s`` (:func:`~formation_opt.trajectory._build.fit_segment`). Each formation is a verified
minimum, but the minimum is only piecewise smooth along the path: where a safe distance starts
to bind, the pair's distance stops falling with a kink, and on large teams (many pairs near
their distance, flat directions between them) the spline overshoots such kinks by more than the
dense check allows however densely it samples (a 20-drone ring: 14 mm inside the safe distance
with 10 intermediate formations, 4 mm with 30 or 60, and the time pieces then miss the spline by
up to 72 mm). :func:`smooth_kinked_path` checks the spline through the solved formations on a
dense grid and, where it leaves the safe distance or a cable length by half the dense check's
tolerance, replaces the samples the references are fitted to by
:func:`~formation_opt.trajectory._smooth.smooth_static_path`: the payload's weight carried
exactly at every point, the internal forces a low-degree polynomial in ``s`` fitted to the solved
formations and kept clear of the safe distance, the drones on their taut cables. Segments whose
spline passes keep it (bit for bit the former references).
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points, cable_forces, reference_offsets, thrust_vectors
from ._polynomial import spline_in_s
from ._smooth import DENSE_PER_SEGMENT, smooth_static_path
from ._smooth_rows import PathRows

CHECK_PER_INTERVAL = 24    # spline check points between two neighbouring formations
SMOOTH_TOL_M = 5e-4        # the smooth path keeps every pair within this of the safe distance


def point_errors(system: System, pose, s: np.ndarray, positions_m) -> tuple[np.ndarray, np.ndarray]:
    """Shortfall of the safe distances and cable clearances, and cable-length error (m), of
    drone positions along the pose path, per point.

    Parameters
    ----------
    pose : PosePath
    s : ndarray, shape (K,)
    positions_m : ndarray, shape (K, n, 3)

    Returns
    -------
    (shortfall_m, cable_error_m) : ndarray, shape (K,) each
        ``max(required - distance, 0)`` over the drone pairs (``d_s_ij - |q_i - q_j|``) and
        the cable clearances (:class:`~._smooth_rows.PathRows`), ``max_i | |q_i - p_i| - l_i |``.
    """
    q = np.asarray(positions_m, float)
    pos, R = np.atleast_2d(pose.position(s)), pose.rotation(s)
    p = pos[:, None, :] + np.einsum("kab,ib->kia", R, system.payload.attachments_m)
    rows = PathRows(system)
    short = np.zeros(len(q))
    if len(rows):
        short = np.maximum(short, -rows.margins(p, q).min(axis=1))
    cable = np.abs(np.linalg.norm(q - p, axis=-1) - system.cable_lengths_m[None, :]).max(axis=1)
    return short, cable


def path_errors(system: System, pose, s: np.ndarray, positions_m) -> tuple[float, float]:
    """The largest of :func:`point_errors` along the path: ``(shortfall_m, cable_error_m)``."""
    short, cable = point_errors(system, pose, s, positions_m)
    return float(short.max()), float(cable.max())


def formation_forces(system: System, f) -> np.ndarray:
    """The cable forces on the payload of a FormationResult ``f``, shape (n, 3)."""
    return cable_forces(system, f.positions_m, f.tensions_n,
                        attachment_points(system, f.position_m, f.rotation))


def spline_problem(info: dict) -> str:
    """What the spline through the formations did wrong, in words (from :func:`smooth_kinked_path`)."""
    parts = []
    if info["spline_shortfall_m"] > 0:
        parts.append(f"came {info['spline_shortfall_m'] * 1000:.3g} mm inside the safe distance "
                     "or cable clearance")
    if not parts or info["spline_cable_error_m"] > 0.5 * info["cable_tol_m"]:
        parts.append(f"left a cable length by {info['spline_cable_error_m'] * 1000:.3g} mm")
    return " and ".join(parts)


def _outside_bounds(system: System, q: np.ndarray, F: np.ndarray, tol_m: float) -> str | None:
    """Which bound the smooth path breaks, that the smoothing does not model: an altitude
    bound (by more than ``tol_m``) or ``min_tension`` (by more than 1e-6 N)."""
    c = system.constraints
    z = q[..., 2]
    if c.min_altitude_m is not None and z.min() < c.min_altitude_m - tol_m:
        return f"it goes below min_altitude ({z.min():.4g} m)"
    if c.max_altitude_m is not None and z.max() > c.max_altitude_m + tol_m:
        return f"it goes above max_altitude ({z.max():.4g} m)"
    tension = np.linalg.norm(F, axis=-1)
    if tension.min() < c.min_tension_n - 1e-6:
        return f"its least tension {tension.min():.4g} N is below min_tension"
    return None


def smooth_kinked_path(system: System, path, distance_tol_m: float, cable_tol_m: float) -> dict | None:
    """Give ``path`` (a SegmentPath) smooth samples when the spline through its formations
    leaves the safe distance by ``distance_tol_m / 2`` or a cable length by ``cable_tol_m / 2``.

    Sets ``path.samples`` (``s`` (K,), ``positions_m``, ``references_m`` (eq. 8.2) and
    ``thrusts_n`` (K, n, 3)) and returns what was done: ``segment``, ``spline_shortfall_m``,
    ``spline_cable_error_m``, ``smooth`` (whether the smooth path replaced the spline),
    ``degree`` (of the internal forces), ``shortfall_m`` (of the smooth path),
    ``max_deviation_m`` (from the solved formations at their ``s``), or ``cause``
    ("branch_switch", "formation_failed", "altitude", "no_smooth_path", "bounds") and
    ``reason`` when it did not; None when the spline passes. Not tried where the formation
    changes branch or a continuation solve failed (both reported on their own; no smooth path
    of the internal forces joins two branches), nor with ``equal_altitude`` (which it does not
    model); not kept when it leaves an altitude bound or falls below ``min_tension`` (neither
    modelled).
    """
    s = np.asarray(path.s, float)
    if len(s) < 3:
        return None
    q = np.stack([f.positions_m for f in path.formations])
    grid = np.unique(np.concatenate([np.linspace(a, b, CHECK_PER_INTERVAL + 1)
                                     for a, b in zip(s[:-1], s[1:])]))
    short, cable = path_errors(system, path.pose, grid, spline_in_s(s, q)(grid))
    if short <= 0.5 * distance_tol_m and cable <= 0.5 * cable_tol_m:
        return None
    short = short if short > 0.5 * distance_tol_m else 0.0   # (report what fired)
    info = {"segment": int(path.index), "spline_shortfall_m": short,
            "spline_cable_error_m": cable, "cable_tol_m": float(cable_tol_m), "smooth": False}
    if path.switches:
        return {**info, "cause": "branch_switch",
                "reason": "the formation changes branch along the segment"}
    if path.failed_s:
        return {**info, "cause": "formation_failed",
                "reason": "a formation along the segment failed"}
    if system.constraints.equal_altitude:
        return {**info, "cause": "altitude",
                "reason": "the system asks for equal altitudes, which the smooth path does not "
                          "model"}
    forces = np.stack([formation_forces(system, f) for f in path.formations])
    smooth = smooth_static_path(system, path.pose, s, forces, SMOOTH_TOL_M)
    if smooth is None:
        return {**info, "cause": "no_smooth_path",
                "reason": "no smooth path of the internal forces keeps the safe distance"}
    pos_spl, force_spl, degree = smooth
    fine = np.linspace(0.0, 1.0, DENSE_PER_SEGMENT + 1)
    qf, Ff = pos_spl(fine), force_spl(fine)
    broken = _outside_bounds(system, qf, Ff, distance_tol_m)
    if broken is not None:
        return {**info, "cause": "bounds", "reason": f"the smooth path breaks a bound: {broken}"}
    new_short, _ = path_errors(system, path.pose, fine, qf)
    path.samples = {
        "s": fine, "positions_m": qf,
        "references_m": np.stack([qk - reference_offsets(system.controller, Fk)
                                  for qk, Fk in zip(qf, Ff)]),
        "thrusts_n": np.stack([thrust_vectors(system, Fk) for Fk in Ff]),
    }
    info.update(smooth=True, degree=int(degree), shortfall_m=new_short,
                max_deviation_m=float(np.linalg.norm(pos_spl(s) - q, axis=-1).max()))
    return info
