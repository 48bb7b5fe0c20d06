"""The safe-distance rows of a large team's NLP, with their derivatives written out.

The active set of safe-distance pairs (``_pairs.py``) changes the NLP, and rebuilding it with
CasADi's automatic derivatives took 0.5-0.7 s at n = 100 (the Jacobian colouring and the
Hessian of the Lagrangian over every row), most of it for rows whose derivatives are trivial:

    g_k = (|q_i - q_j|^2 - d_k^2) / d_k,
    dg_k/dq_i = 2 (q_i - q_j) / d_k = -dg_k/dq_j,
    Hess(lam_k g_k) = (2 lam_k / d_k) [[I, -I], [-I, I]]   (blocks of drones i and j).

:func:`safe_distance_block` builds these as sparse SX matrices directly; ``build_nlp`` keeps the
derivatives of the other rows (which do not depend on the pair set) from its first build and
hands the assembled Jacobian and Hessian to ``nlpsol`` (its ``jac_g`` / ``hess_lag`` options),
so that a rebuild costs tens of milliseconds.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _sparse(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray, vals: ca.SX) -> ca.SX:
    """SX matrix with nonzeros ``vals[k]`` at ``(rows[k], cols[k])`` (no duplicates)."""
    order = np.lexsort((rows, cols))          # column-major: the order of CasADi's nonzeros
    sp = ca.Sparsity.triplet(nrow, ncol, rows[order].tolist(), cols[order].tolist())
    return ca.SX(sp, vals[order.tolist()])


def safe_distance_block(x: ca.SX, n: int, pairs, dist_m: np.ndarray):
    """Rows, Jacobian and Lagrangian Hessian of the safe distances of ``pairs``.

    Parameters
    ----------
    x : SX, shape (4 n, 1)
        The NLP variables ``[q (3 n, drone-major), T (n)]``.
    pairs : sequence of (i, j), i < j
    dist_m : ndarray, shape (m,)
        The safe distance ``d_k`` of each pair.

    Returns
    -------
    g : SX (m, 1)
    jac : SX (m, 4 n), sparse
    lam : SX (m, 1), the rows' multipliers (symbols)
    hess : SX (4 n, 4 n), upper triangle of ``sum_k lam_k Hess g_k``
    """
    m = len(pairs)
    I = np.array([p[0] for p in pairs], dtype=int)
    J = np.array([p[1] for p in pairs], dtype=int)
    D = np.asarray(dist_m, float)
    q = ca.reshape(x[:3 * n], 3, n)                  # column i is q_i
    dq = q[:, I.tolist()] - q[:, J.tolist()]         # (3, m)
    g = (ca.sum1(dq * dq).T - ca.DM(D ** 2)) / ca.DM(D)
    grad = ca.vec(dq * ca.repmat(ca.DM(2.0 / D).T, 3, 1))   # element a + 3 k: 2 dq_k[a] / d_k
    a = np.tile(np.arange(3), m)
    k = np.repeat(np.arange(m), 3)
    rows = np.concatenate([k, k])
    cols = np.concatenate([3 * I[k] + a, 3 * J[k] + a])
    jac = _sparse(m, 4 * n, rows, cols, ca.vertcat(grad, -grad))
    lam = ca.SX.sym("lam_safe", m)
    c = 2.0 * lam / ca.DM(D)
    inc = np.zeros((n, m))
    inc[I, np.arange(m)] = 1.0
    inc[J, np.arange(m)] = 1.0
    used = np.nonzero(inc.any(axis=1))[0]
    diag = ca.mtimes(ca.DM(inc[used]), c)             # sum of c_k over the pairs of drone i
    rows = np.concatenate([np.repeat(3 * used, 3) + np.tile(np.arange(3), len(used)),
                           3 * I[k] + a])
    cols = np.concatenate([np.repeat(3 * used, 3) + np.tile(np.arange(3), len(used)),
                           3 * J[k] + a])
    vals = ca.vertcat(ca.vec(ca.repmat(diag.T, 3, 1)), -ca.vec(ca.repmat(c.T, 3, 1)))
    hess = _sparse(4 * n, 4 * n, rows, cols, vals)
    return g, jac, lam, hess
