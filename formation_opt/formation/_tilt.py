"""Thrust against tilt: a pair of drones kept apart by its safe distance cannot both pull straight up.

At rest the cables carry the payload's weight, ``sum_i T_i u_i . z = m_L g``. A drone whose cable
is tilted by ``theta`` from the vertical pulls up with at most ``V_i(theta)``
(:func:`~formation_opt.formation._cause.max_support_n` with ``u . z = cos theta``), which
decreases with ``theta`` (it is ``c sqrt(a^2 c^2 + b) - a c^2`` with ``c = cos theta``,
``a = m_i g``, ``b = F_i^2 - a^2``). Two drones whose attachment points are close must tilt:
with tilts at most ``alpha``, ``beta`` their distance is at most
``sqrt((|w_h| + l_i sin alpha + l_j sin beta)^2 + Z^2)`` (``w = p_i - p_j``, horizontal part
``w_h``; ``Z`` the largest ``|w_z + l_i c_i - l_j c_j|`` over ``c_i in [cos alpha, 1]``,
``c_j in [cos beta, 1]``), which must reach ``d_ij``. So the pair pulls up with at most
``B_ij = max V_i(alpha) + V_j(beta)`` over the tilts that allow it, bounded from above on a grid
(both functions are monotone). For weights ``y_ij >= 0`` with ``sum_j y_ij <= 1`` at every drone,

    m_L g  <=  sum_i V_i(0) - sum_{i<j} y_ij (V_i(0) + V_j(0) - B_ij),

and the best weights are a fractional matching (a linear programme, scipy's HiGHS).
docs/model.md, "Feasibility pre-checks", has the derivation.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points
from ._verify import TOL_FORCE_N, TOL_LENGTH_M

_K = 96   # tilt grid over [0, 90] degrees


def vertical_support_n(m_g: np.ndarray, limit_n: np.ndarray, cos_tilt: np.ndarray) -> np.ndarray:
    """``V(theta)``: the most a drone pulls the payload up at tilt ``theta`` (``F >= m g``)."""
    c = np.clip(cos_tilt, 0.0, 1.0)
    b = np.maximum(limit_n ** 2 - m_g ** 2, 0.0)
    return c * np.sqrt(m_g ** 2 * c ** 2 + b) - m_g * c ** 2


def _pair_bounds(L_i, L_j, w, d, V_i, V_j, ang) -> float:
    """Upper bound on ``V_i(theta_i) + V_j(theta_j)`` over tilts keeping the pair ``d`` apart."""
    s, c = np.sin(ang), np.cos(ang)
    wh = float(np.hypot(w[0], w[1]))
    H = wh + L_i * s[1:, None] + L_j * s[None, 1:]          # tilt bounds alpha_{k+1}, beta_{l+1}
    zs = [np.abs(w[2] + L_i * ci - L_j * cj) for ci in (c[1:, None], 1.0) for cj in (c[None, 1:], 1.0)]
    Z = np.maximum(np.maximum(zs[0], zs[1]), np.maximum(zs[2], zs[3]))
    ok = H ** 2 + Z ** 2 >= d ** 2
    total = V_i[:-1, None] + V_j[None, :-1]                  # V at the cells' lower tilts
    best = float(np.max(np.where(ok, total, -np.inf)))
    # a drone tilted beyond 90 degrees pulls down or not at all (V = 0)
    return max(best, float(V_i[0]), float(V_j[0]))


def tilt_bound(system: System, rotation) -> tuple[float, float, float] | None:
    """``(most the cables can hold up, weight, all-vertical lift)`` at rest, in N; None when no
    pair has to tilt or a drone cannot hover on its own (the bound then says nothing new)."""
    s = system
    n = s.n
    mg = s.masses_kg * s.gravity
    F = s.usable_thrusts_n + TOL_FORCE_N
    if n < 2 or np.any(F < mg):
        return None
    L = s.cable_lengths_m + TOL_LENGTH_M
    p = attachment_points(s, np.zeros(3), rotation)
    # (a verified formation may miss safe distances and cable lengths by the tolerance)
    d = np.asarray(s.constraints.safe_distance_m, float) - 4 * TOL_LENGTH_M
    iu, ju = np.triu_indices(n, 1)
    w = p[iu] - p[ju]
    straight = np.linalg.norm(w + (L[iu] - L[ju])[:, None] * np.array([0.0, 0.0, 1.0]), axis=1)
    tilt = np.nonzero(straight < d[iu, ju])[0]
    if tilt.size == 0:
        return None
    need = s.payload.mass_kg * s.gravity
    V0 = vertical_support_n(mg, F, np.ones(n))
    # B_ij >= max(V_i(0), V_j(0)): a pair loses at most min(V_i(0), V_j(0)), and the weights
    # at a drone sum to <= 1, so the bound is at least sum V(0) - 1/2 sum over tilted drones
    tilted = np.zeros(n, bool)
    tilted[iu[tilt]] = tilted[ju[tilt]] = True
    if need <= V0.sum() - 0.5 * V0[tilted].sum():
        return None
    ang = np.linspace(0.0, np.pi / 2, _K + 1)
    V = vertical_support_n(mg[:, None], F[:, None], np.cos(ang)[None, :])     # (n, K + 1)
    loss = np.array([V0[iu[k]] + V0[ju[k]] - _pair_bounds(L[iu[k]], L[ju[k]], w[k], d[iu[k], ju[k]],
                                                          V[iu[k]], V[ju[k]], ang) for k in tilt])
    keep = loss > 0
    if not keep.any():
        return None
    y = _fractional_matching(n, iu[tilt][keep], ju[tilt][keep], loss[keep])
    return float(V0.sum() - y @ loss[keep]), need, float(V0.sum())


def _fractional_matching(n: int, i: np.ndarray, j: np.ndarray, loss: np.ndarray) -> np.ndarray:
    """Weights ``y >= 0`` with ``sum_j y_ij <= 1`` at every drone maximising ``y . loss``
    (HiGHS), made exactly feasible (clipped, scaled) so that the bound stays rigorous."""
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix

    m = len(loss)
    A = coo_matrix((np.ones(2 * m), (np.concatenate([i, j]), np.tile(np.arange(m), 2))),
                   shape=(n, m)).tocsr()
    res = linprog(-loss, A_ub=A, b_ub=np.ones(n), bounds=(0, 1), method="highs")
    y = np.clip(res.x, 0.0, 1.0) if res.status == 0 else np.zeros(m)
    worst = float((A @ y).max(initial=0.0))
    return y / max(1.0, worst)


_CACHE: dict = {}


def tilt_condition(system: System, rotation) -> str | None:
    """The sentence refusing a payload the tilted cables cannot hold, or None (at rest)."""
    key = tuple(np.asarray(rotation, float).ravel().tolist())
    hit = _CACHE.get(id(system))
    if hit is not None and hit[0] is system and hit[1] == key:
        return hit[2]
    msg = _message(system, tilt_bound(system, rotation))
    if len(_CACHE) > 64:
        _CACHE.clear()
    _CACHE[id(system)] = (system, key, msg)
    return msg


def _message(system: System, got) -> str | None:
    if got is None:
        return None
    held, need, straight = got
    if held >= need - system.n * TOL_FORCE_N:
        return None
    return (f"thrust and tilt: the safe distances keep cables of drones on nearby attachment "
            f"points tilted, so within their thrust limits the drones can hold at most "
            f"{held:.4g} N of the payload's {need:.4g} N weight (straight above it they could "
            f"hold {straight:.4g} N); raise max_thrust, lighten the payload, reduce "
            f"safe_distance or add drones (docs/model.md, \"Feasibility pre-checks\")")
