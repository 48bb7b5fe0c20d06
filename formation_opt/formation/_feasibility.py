"""Cheap necessary conditions for a formation to exist, checked before any solve.

Each failed condition names the binding constraint, so an infeasible request (a payload too
heavy, cables too short for the safe distance, an altitude window the cables cannot reach, a
team too crowded for its cables (``_packing``), a payload the tilted cables cannot hold
(``_tilt``)) is diagnosed without running IPOPT.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points
from ._packing import packing_condition
from ._problem import FormationProblem
from ._tilt import tilt_condition


def necessary_conditions(system: System, position_m, rotation,
                         problem: FormationProblem | None = None, *, motion=None) -> list[str]:
    """Violated necessary conditions at a payload pose (empty when none is violated).

    Parameters
    ----------
    system : System
    position_m : array_like, shape (3,)
    rotation : array_like, shape (3, 3)
    problem : FormationProblem, optional
        When given, also checks the moment components that depend on the pose alone.
    motion : Motion, optional
        In motion those components must match the payload's inertial wrench instead.

    Returns
    -------
    list of str
        One sentence per violated condition, naming the binding constraint and the drones.
    """
    from ..core import InputError
    from ..model import System

    if not isinstance(system, System):
        raise InputError(f"expected a System, got {type(system).__name__}", key="system")
    pos = np.asarray(position_m, dtype=float)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)):
        raise InputError(f"expected a finite payload position of shape (3,), got shape "
                         f"{pos.shape}", key="position_m")
    Rm = np.asarray(rotation, dtype=float)
    if Rm.shape != (3, 3) or not np.all(np.isfinite(Rm)) \
            or np.abs(Rm.T @ Rm - np.eye(3)).max() > 1e-6 or abs(np.linalg.det(Rm) - 1) > 1e-6:
        raise InputError("expected a rotation matrix (3 x 3, orthonormal, det +1)",
                         key="rotation")
    s = system
    names = s.names
    out: list[str] = []
    total = (s.masses_kg.sum() + s.payload.mass_kg) * s.gravity
    lift = s.usable_thrusts_n.sum()
    if lift < total:
        within = (f" within thrust_margin {s.constraints.thrust_margin:g}"
                  if s.constraints.thrust_margin < 1 else "")
        out.append(f"thrust limits: the drones can lift at most {lift:.3f} N in total{within} but "
                   f"drones and payload weigh {total:.3f} N (payload too heavy by "
                   f"{(total - lift) / s.gravity:.3f} kg)")
    elif motion is None:
        tilted = tilt_condition(s, Rm)
        if tilted:
            out.append(tilted)
    # ||q_i - q_j|| <= ||p_i - p_j|| + l_i + l_j
    r = s.payload.attachments_m
    L = s.cable_lengths_m
    ds = s.constraints.safe_distance_m
    iu, ju = np.triu_indices(s.n, 1)             # one sentence for all pairs (aggregated)
    reach_ij = np.linalg.norm(r[iu] - r[ju], axis=1) + L[iu] + L[ju]
    short = [(names[i], names[j], float(rc), float(ds[i, j]))
             for i, j, rc in zip(iu.tolist(), ju.tolist(), reach_ij)
             if ds[i, j] > rc] if np.any(ds[iu, ju] > reach_ij) else []
    if len(short) == 1:
        a, b, reach, d = short[0]
        out.append(f"safe distance: {a} and {b} can be at most {reach:.3f} m apart on their "
                   f"cables, but the safe distance is {d:.3f} m (cables too short)")
    elif short:
        listed = ", ".join(f"{a}-{b} {reach:.3f} m" for a, b, reach, _ in short[:6])
        more = f" and {len(short) - 6} more" if len(short) > 6 else ""
        dmax = max(d for *_, d in short)
        out.append(f"safe distance: {len(short)} pairs cannot be as far apart as the safe "
                   f"distance (up to {dmax:.3f} m) on their cables; at most: {listed}{more} "
                   f"(cables too short)")
    if problem is not None and problem.pose_basis.shape[0]:
        # moment components no cable force can change (two drones, collinear attachments)
        a_L = np.zeros(3) if motion is None else motion.payload_accel_mps2
        m_b = np.zeros(3) if motion is None else motion.payload_moment_nm
        F_body = np.asarray(rotation, float).T @ (s.payload.mass_kg * (np.array([0.0, 0.0, s.gravity]) + a_L))
        resid = problem.pose_basis @ (np.cross(r[-1], F_body) - m_b)
        if np.linalg.norm(resid) > 1e-6 * max(1.0, s.payload.mass_kg * s.gravity):
            out.append(f"moment balance: with attachments on one line (or two drones) the "
                       f"payload's centre of mass must hang in the vertical plane through that "
                       f"line; at this orientation the weight leaves an unbalanced moment of "
                       f"{np.linalg.norm(resid):.3g} N m that no cable force can cancel (change the "
                       f"orientation, or add a drone off the line)")
    p = attachment_points(s, position_m, rotation)
    lo_reach = p[:, 2] - L
    hi_reach = p[:, 2] + L
    c = s.constraints
    if c.min_altitude_m is not None:
        for i in np.nonzero(hi_reach < c.min_altitude_m)[0]:
            out.append(f"min altitude: {names[i]} can rise at most to {hi_reach[i]:.3f} m on its "
                       f"cable, below min_altitude {c.min_altitude_m:.3f} m")
    if c.max_altitude_m is not None:
        for i in np.nonzero(lo_reach > c.max_altitude_m)[0]:
            out.append(f"max altitude: {names[i]} hangs at least at {lo_reach[i]:.3f} m on its "
                       f"cable, above max_altitude {c.max_altitude_m:.3f} m")
    if c.equal_altitude:
        lo, hi = lo_reach.max(), hi_reach.min()
        if c.min_altitude_m is not None:
            lo = max(lo, c.min_altitude_m)
        if c.max_altitude_m is not None:
            hi = min(hi, c.max_altitude_m)
        if lo > hi:
            i, j = int(np.argmax(lo_reach)), int(np.argmin(hi_reach))
            out.append(f"equal altitude: no common altitude is reachable ({names[j]} reaches at "
                       f"most {hi_reach[j]:.3f} m, {names[i]} at least {lo_reach[i]:.3f} m)")
    if not out:   # (the costliest check, and less specific than any of the above)
        packed = packing_condition(s, pos, Rm)
        if packed:
            out.append(packed)
    return out
