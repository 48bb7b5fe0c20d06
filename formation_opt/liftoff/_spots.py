"""Floor spots and a two-stage rise that keep every pair of drones at its safe distance.

The default lift-off starts each drone on the floor straight below its place in the first
formation and rises straight up. Drones stacked above nearly the same floor spot (two layers
of a large team) then start and rise inside each other's safe distance: on a 20-drone ring,
``d2`` and ``d20`` sat 0.373 m apart against 0.7 m.

:func:`spread_spots` chooses instead, by a small nonlinear program (scipy SLSQP), floor spots
``g_i`` and heights ``z*_i``, as close as possible to the default, such that

- on the floor every pair is at least its safe distance (plus ``margin_m``) apart;
- stage A, each drone straight up from ``g_i`` to ``(g_i, z*_i)``: the pair's horizontal
  distance, at least the safe distance, stays as it is;
- stage B, all drones together on straight lines with the same timing law to the end of the
  rise ``b_i`` (``slack_m`` short of taut): the relative position of a pair runs along the
  segment between its two ends, sampled at :data:`N_SAMPLES` points, each at least the safe
  distance (plus the margin) from the origin;
- every cable stays slack: the drone is at most ``l_i - slack_m`` from its attachment on the
  floor and at ``(g_i, z*_i)``, hence on all of stage B (the distance is convex along a
  segment and ``b_i`` is ``slack_m`` short of taut).

Only pairs that can conflict are constrained. Each spot may move at most ``travel`` per
horizontal coordinate from its default ``g0_i`` (a bound of the program, ``travel`` = the
largest safe distance + the margin), and ``g0_i`` is also the horizontal place of the rise's
end ``b_i`` (straight below the taut place), so drone ``i`` stays within that box around
``g0_i`` horizontally on the floor, in stage A and in stage B (a segment between two points
of the box; in general the box grown by ``|g0_i - b_i|``). A pair whose defaults are farther
apart than ``2 travel + safe + margin`` in x or in y can therefore never come closer than its safe distance and gets no rows (on the
40-drone test ring of the tests' large teams, 528 of the 780 pairs remain). The result is
checked again, every pair, on a fine sampling; ``None`` when the program finds no such spots
(the reason, with SLSQP's status, in :data:`LAST_STATUS`).

Shown to work up to 20 drones (the 20-drone ring: spots spread by up to 0.49 m, 0.3 s CPU);
on the 40-drone ring SLSQP stops with status 8 (positive directional derivative in the line
search) after 27 iterations, 13 s CPU (21 s with every pair constrained), and the lift-off
fails on the safe distance with that status in its message.
"""

from __future__ import annotations

import numpy as np

N_SAMPLES = 9          # points of each pair's stage-B segment in the program (fine check: 201)
HEIGHT_WEIGHT = 0.1    # weight of the height drop (b_z - z*)^2 against the spot moves
END_DIP_M = 0.002     # accepted dip below a pair's end distance where its segment meets b
LAST_STATUS = {"message": ""}   # why the last spread_spots returned None (for the message)


def _check(g, zs, b, a, L, slack, safe, ground, margin_m, s_grid):
    n = len(g)
    iu, ju = np.triu_indices(n, 1)
    ds = safe[iu, ju]
    floor = np.linalg.norm(g[iu] - g[ju], axis=1)
    top = np.column_stack([g, zs])
    P = (1 - s_grid)[:, None, None] * (top[iu] - top[ju])[None] + \
        s_grid[:, None, None] * (b[iu] - b[ju])[None]
    seg = np.linalg.norm(P, axis=2).min(axis=0)
    seg_need = np.minimum(ds + margin_m, np.linalg.norm(b[iu] - b[ju], axis=1)) - END_DIP_M
    reach_floor = np.linalg.norm(np.column_stack([g, np.full(n, ground)]) - a, axis=1)
    reach_top = np.linalg.norm(top - a, axis=1)
    return (np.all(floor >= ds + margin_m) and np.all(seg >= seg_need)
            and np.all(reach_floor <= L - slack + 1e-9) and np.all(reach_top <= L - slack + 1e-9)
            and np.all(zs >= ground) and np.all(zs <= b[:, 2] + 1e-9))


def spread_spots(g0, b, a, L, slack_m, safe_m, ground_z_m, margin_m: float = 0.02):
    """Floor spots and stage-A heights for a rise that keeps the safe distances.

    Parameters
    ----------
    g0 : ndarray, shape (n, 2)
        Default floor spots (below the taut places).
    b : ndarray, shape (n, 3)
        End of the rise, per drone (``slack_m`` short of taut).
    a : ndarray, shape (n, 3)
        Attachment points with the payload on the floor.
    L : ndarray, shape (n,)
        Cable lengths.
    slack_m : float
    safe_m : ndarray, shape (n, n)
        Safe distance per pair.
    ground_z_m : float
    margin_m : float
        Extra distance the program keeps (the sampled motion is checked against the safe
        distance itself).

    Returns
    -------
    tuple of ndarray or None
        ``(g, z_star)``, shapes (n, 2) and (n,), or None when none was found.
    """
    from scipy.optimize import minimize

    n = len(g0)
    iu, ju = np.triu_indices(n, 1)
    # only pairs that can conflict (module doc): each spot within `travel` of its default
    travel = float(np.max(safe_m)) + margin_m
    off = np.abs(g0 - b[:, :2]).max(axis=1)     # zero when b is straight above g0 (liftoff)
    cheb = np.abs(g0[iu] - g0[ju]).max(axis=1)
    near = cheb <= 2 * travel + off[iu] + off[ju] + safe_m[iu, ju] + margin_m
    iu, ju = iu[near], ju[near]
    ds2 = (safe_m[iu, ju] + margin_m) ** 2
    s = np.linspace(0.0, 1.0, N_SAMPLES + 1)[:-1]          # s = 1 is b, fixed
    Rm = L - slack_m
    db = b[iu] - b[ju]
    P = len(iu)
    # the segment ends at b, fixed: a pair that ends closer than safe + margin (the end of
    # the rise is a little below the formation) is held to that end's distance
    seg2 = np.minimum(ds2, np.sum(db ** 2, axis=1))

    def unpack(x):
        return x[:2 * n].reshape(n, 2), x[2 * n:]

    def obj(x):
        g, zs = unpack(x)
        return float(np.sum((g - g0) ** 2) + HEIGHT_WEIGHT * np.sum((b[:, 2] - zs) ** 2))

    def obj_jac(x):
        g, zs = unpack(x)
        return np.concatenate([(2 * (g - g0)).ravel(), -2 * HEIGHT_WEIGHT * (b[:, 2] - zs)])

    def cons(x):
        g, zs = unpack(x)
        dg = g[iu] - g[ju]
        floor = np.sum(dg ** 2, axis=1) - ds2
        top = np.column_stack([dg, zs[iu] - zs[ju]])
        Q = (1 - s)[:, None, None] * top[None] + s[:, None, None] * db[None]   # (S, P, 3)
        seg = (np.sum(Q ** 2, axis=2) - seg2[None]).ravel()
        h2 = np.sum((g - a[:, :2]) ** 2, axis=1)
        reach_floor = Rm ** 2 - h2 - (ground_z_m - a[:, 2]) ** 2
        reach_top = Rm ** 2 - h2 - (zs - a[:, 2]) ** 2
        return np.concatenate([floor, seg, reach_floor, reach_top, zs - ground_z_m,
                               b[:, 2] - zs])

    def cons_jac(x):
        g, zs = unpack(x)
        dg = g[iu] - g[ju]
        S = len(s)
        J = np.zeros((P + S * P + 4 * n, 3 * n))
        rows = np.arange(P)
        for k in range(2):
            J[rows, 2 * iu + k] = 2 * dg[:, k]
            J[rows, 2 * ju + k] = -2 * dg[:, k]
        top = np.column_stack([dg, zs[iu] - zs[ju]])
        for m, sm in enumerate(s):
            Q = (1 - sm) * top + sm * db
            r = P + m * P + rows
            for k in range(2):
                J[r, 2 * iu + k] = 2 * Q[:, k] * (1 - sm)
                J[r, 2 * ju + k] = -2 * Q[:, k] * (1 - sm)
            J[r, 2 * n + iu] = 2 * Q[:, 2] * (1 - sm)
            J[r, 2 * n + ju] = -2 * Q[:, 2] * (1 - sm)
        r0 = P + S * P
        idx = np.arange(n)
        for k in range(2):
            J[r0 + idx, 2 * idx + k] = -2 * (g[:, k] - a[:, k])
            J[r0 + n + idx, 2 * idx + k] = -2 * (g[:, k] - a[:, k])
        J[r0 + n + idx, 2 * n + idx] = -2 * (zs - a[:, 2])
        J[r0 + 2 * n + idx, 2 * n + idx] = 1.0
        J[r0 + 3 * n + idx, 2 * n + idx] = -1.0
        return J

    # start: the default spots, heights as high as the cable allows there
    h2 = np.sum((g0 - a[:, :2]) ** 2, axis=1)
    z0 = np.minimum(b[:, 2], a[:, 2] + np.sqrt(np.maximum(Rm ** 2 - h2, 0.0)))
    x0 = np.concatenate([g0.ravel(), np.maximum(z0, ground_z_m)])
    lo = np.concatenate([(g0 - travel).ravel(), np.full(n, -np.inf)])
    hi = np.concatenate([(g0 + travel).ravel(), np.full(n, np.inf)])
    res = minimize(obj, x0, jac=obj_jac, method="SLSQP", bounds=list(zip(lo, hi)),
                   constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                   options={"maxiter": 300, "ftol": 1e-10})
    g, zs = unpack(res.x)
    fine = np.linspace(0.0, 1.0, 201)
    LAST_STATUS["message"] = ""
    if not np.all(np.isfinite(res.x)) or not _check(
            g, zs, b, a, L, slack_m, safe_m, ground_z_m, 0.5 * margin_m, fine):
        LAST_STATUS["message"] = (f"SLSQP status {res.status} ({res.message}) after {res.nit} "
                                  f"iterations, {len(iu)} of {n * (n - 1) // 2} pairs "
                                  "constrained; the result missed a safe distance or a reach")
        return None
    return g.copy(), zs.copy()
