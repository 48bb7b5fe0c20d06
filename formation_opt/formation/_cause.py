"""The cause a user can act on, leading the diagnosis of a failed solve.

When (nearly) every drone's thrust limit is binding at IPOPT's least-infeasible point, the
violated rows it lists (a cable too short by some centimetres, a pair too close) are symptoms:
the team cannot hold the payload up. :func:`thrust_cause` says so first, with the numbers; and
:func:`crowding_cause` points at the safe distances when the team fills most of the room the
packing bound allows.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points

NEARLY_ALL = 0.8   # the thrust limit binds for at least this fraction of the drones
CROWDED = 0.5      # the volume bound finds the room at least this full


def max_support_n(weights_n: np.ndarray, limits_n: np.ndarray, directions: np.ndarray,
                  axis: np.ndarray) -> np.ndarray:
    """The most each drone's cable can pull the payload along ``axis`` within its thrust limit.

    Drone ``i`` with thrust ``mu_i = w_i + T_i u_i`` (``w_i = m_i (g z + a_i)``, ``u_i`` its
    unit cable direction, ``T_i >= 0``) and ``||mu_i|| <= F_i`` pulls along ``e`` with
    ``T_i u_i . e``, at most ``T_max (u_i . e)^+`` with
    ``T_max = -w_i . u_i + sqrt((w_i . u_i)^2 + F_i^2 - ||w_i||^2)``.

    Parameters
    ----------
    weights_n : ndarray, shape (n, 3)
    limits_n : ndarray, shape (n,)
    directions : ndarray, shape (n, 3)
        Unit cable directions (attachment to drone).
    axis : ndarray, shape (3,)
        Unit vector.

    Returns
    -------
    ndarray, shape (n,)
        0 for a cable pointing away from ``axis``; ``-inf`` for a drone that cannot even carry
        its own ``w_i`` along its cable.
    """
    wu = np.einsum("ij,ij->i", weights_n, directions)
    disc = wu ** 2 + limits_n ** 2 - np.einsum("ij,ij->i", weights_n, weights_n)
    t_max = -wu + np.sqrt(np.maximum(disc, 0.0))
    ue = directions @ axis
    out = np.where(ue > 0, np.maximum(t_max, 0.0) * ue, 0.0)
    return np.where((disc < 0) | (t_max < 0), -np.inf, out)


def thrust_cause(system: System, x: np.ndarray, par: np.ndarray, viol) -> str | None:
    """The lead sentence when the team is at its thrust limit, else None.

    Parameters
    ----------
    system : System
    x : ndarray, shape (4 n,)
        The least-infeasible point ``[q (drone-major), T]``.
    par : ndarray
        The NLP parameter (``FormationProblem.parameter``).
    viol : list of (violation, group, drones)
        :func:`~formation_opt.formation._nlp.violations` at ``x``.

    Returns
    -------
    str or None
    """
    n = system.n
    at_limit = {d for _, g, ds in viol if g == "thrust_limit" for d in ds}
    if n == 0 or x is None or len(at_limit) < max(1, int(np.ceil(NEARLY_ALL * n))):
        return None
    g = system.gravity
    pos, R = par[:3], par[3:12].reshape(3, 3, order="F")
    a_L, acc = par[12:15], par[18:].reshape(n, 3)
    load = system.payload.mass_kg * (np.array([0.0, 0.0, g]) + a_L)   # what the cables carry
    need = float(np.linalg.norm(load))
    e = load / need if need > 0 else np.array([0.0, 0.0, 1.0])
    w = system.masses_kg[:, None] * (np.array([0.0, 0.0, g]) + acc)
    F = system.usable_thrusts_n
    c = x[:3 * n].reshape(n, 3) - attachment_points(system, pos, R)
    u = c / np.maximum(np.linalg.norm(c, axis=1, keepdims=True), 1e-12)
    held = float(max_support_n(w, F, u, e).sum())
    straight = float(max_support_n(w, F, np.tile(e, (n, 1)), e).sum())
    weight = "weight" if not np.any(a_L) else "weight and inertia"
    head = (f"the team is at its thrust limit ({len(at_limit)} of {n} drones at "
            f"max_thrust{' x thrust_margin' if system.constraints.thrust_margin < 1 else ''})")
    if straight < need:
        room = f"even straight above the payload they would lack {need - straight:.3g} N"
    else:
        room = (f"straight above the payload they would have only {straight - need:.3g} N "
                f"({100 * (straight - need) / need:.2g} % of its {need:.4g} N {weight}) to spare")
        if _must_tilt(system, pos, R):
            room += ", and keeping the safe distances tilts the cables, which costs lift"
    short = need - held
    if short > 1e-6 * need:
        room += (f"; as tilted as at the least-infeasible point they hold at most {held:.4g} N: "
                 f"{short:.3g} N of the payload's {weight} cannot be carried")
    return f"{head}: {room}; raise max_thrust, lighten the payload or add drones"


def _must_tilt(system: System, pos, R) -> bool:
    """Some pair would be closer than its safe distance with both cables vertical."""
    p = attachment_points(system, pos, R) + system.cable_lengths_m[:, None] * np.array([0, 0, 1.0])
    iu, ju = np.triu_indices(system.n, 1)
    gap = np.linalg.norm(p[iu] - p[ju], axis=1)
    return bool(np.any(gap < np.asarray(system.constraints.safe_distance_m)[iu, ju]))


def crowding_cause(system: System, x: np.ndarray, par: np.ndarray, viol) -> str | None:
    """The lead sentence when the least-infeasible point breaks cable lengths or safe distances
    and the volume bound (``_packing``) finds the room at least half full, else None.

    It proves nothing below 100 % (the bound would have refused the team before the solve).
    """
    from ._packing import packing_fill

    bad = [g for v, g, _ in viol if v > 0]
    if x is None or not bad or bad[0] not in ("safe_distance", "cable_length"):
        return None
    fill = packing_fill(system, par[:3], par[3:12].reshape(3, 3, order="F"))
    if fill < CROWDED:
        return None
    n = system.n
    q = x[:3 * n].reshape(n, 3)
    iu, ju = np.triu_indices(n, 1)
    dist = np.linalg.norm(q[iu] - q[ju], axis=1)
    d = np.asarray(system.constraints.safe_distance_m)[iu, ju]
    close = dist < d - 1e-6
    pairs = (f"; at the least-infeasible point {int(close.sum())} pairs are closer than their "
             f"safe distance (by up to {float(np.max(d[close] - dist[close])):.3g} m)"
             if close.any() else "")
    return (f"the team looks too crowded for its cables: the drones' safe-distance balls fill "
            f"{100 * fill:.0f} % of the room the volume bound allows (a proof only above 100 %)"
            f"{pairs}; reduce safe_distance, lengthen the cables or use fewer drones")
