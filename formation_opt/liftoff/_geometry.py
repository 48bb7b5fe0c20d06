"""Pair distances of drone positions against their safe distances."""

from __future__ import annotations

import numpy as np

CHUNK_ROWS = 100_000    # samples x pairs per chunk of the distance check


def closest_pair(positions_m, t_s, safe_m):
    """The pair of drones that comes closest to (or deepest inside) its safe distance.

    Parameters
    ----------
    positions_m : ndarray, shape (N, n, 3)
    t_s : ndarray, shape (N,)
    safe_m : ndarray, shape (n, n)
        Safe distance per pair.

    Returns
    -------
    tuple
        ``(distance_m, safe_m, i, j, t_s)`` at the sample where ``distance - safe`` is least
        (one drone: ``(inf, 0, 0, 0, t_s[0])``).
    """
    X = np.asarray(positions_m, float)
    N, n = X.shape[:2]
    iu, ju = np.triu_indices(n, 1)
    if not len(iu):                                  # one drone: no pair
        return float("inf"), 0.0, 0, 0, float(t_s[0])
    ds = np.asarray(safe_m, float)[iu, ju]
    best = (np.inf, 0, 0)
    step = max(1, CHUNK_ROWS // max(len(iu), 1))
    for k0 in range(0, N, step):
        d = np.linalg.norm(X[k0:k0 + step, iu] - X[k0:k0 + step, ju], axis=2) - ds
        k, p = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[k, p] < best[0]:
            best = (float(d[k, p]), k0 + k, p)
    gap, k, p = best
    return gap + float(ds[p]), float(ds[p]), int(iu[p]), int(ju[p]), float(t_s[k])
