"""What the smooth path keeps apart: drones (safe distance) and cables (cable clearance).

Every constraint of the smooth path (:mod:`._smooth`) is a distance between two points that
move with the drones, at least a required distance:

- **safe distance**, drones i and j: ``|q_i - q_j| >= d_ij``;
- **cable against drone** (i's centre against cable j, i != j): ``|q_i - c_j| >= rho_i + c``
  with ``c_j = p_j + t (q_j - p_j)`` the closest point of cable j;
- **cable against cable**: ``|c_i - c_j| >= c`` with the closest points ``c_i = p_i + s (q_i -
  p_i)``, ``c_j = p_j + t (q_j - p_j)``,

with the pairs and conventions of the formations' clearance (``formation.checked_pairs``). The
attachment points ``p`` are fixed by the payload's planned pose, so each distance depends on two
drone positions only; its gradient is ``e`` (the unit vector between the two points) times the
closest point's weight on each drone (1 for a drone's centre, ``s`` or ``t`` for a cable's
point; the closest points' own motion does not change the distance to first order). The drones
hang on their cables along the forces, ``q_i = p_i + l_i F_i / |F_i|``, so
``dq_i/dF_i = (l_i / T_i) (I - u_i u_i^T)``: a row of the linearised constraint in the body-frame
cable forces, which :func:`force_rows` maps to the internal forces.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse

from ..formation import checked_pairs, point_segment_param, segment_segment_params
from ..model import System

EXACT_WITHIN_M = 0.05   # m; constraints whose lower bound is within this get exact distances


class PathRows:
    """The constraints of one system: safe-distance pairs, then cable-drone and cable-cable
    clearance pairs (when the system asks for a clearance or has rotor radii).

    Attributes
    ----------
    a, b : ndarray of int, shape (P,)
        The two drones of each constraint (for clearance pairs: drone or cable ``a``, cable
        ``b``).
    kind : ndarray of int, shape (P,)
        0 safe distance, 1 cable against drone, 2 cable against cable.
    required_m : ndarray, shape (P,)
    """

    def __init__(self, system: System):
        ds = system.constraints.safe_distance_m
        n = system.n
        i, j = np.triu_indices(n, 1)
        keep = ds[i, j] > 0
        a, b, kind, req = [i[keep]], [j[keep]], [np.zeros(keep.sum(), int)], [ds[i, j][keep]]
        c, rho = system.constraints.cable_clearance_m, system.rotor_radii_m
        if c > 0 or np.any(rho > 0):
            drone, cable = checked_pairs(system)
            for k, pairs in ((1, drone), (2, cable)):
                arr = np.array(pairs, dtype=int).reshape(-1, 2)
                a.append(arr[:, 0])
                b.append(arr[:, 1])
                kind.append(np.full(len(arr), k))
                req.append(rho[arr[:, 0]] + c if k == 1 else np.full(len(arr), c))
        self.a, self.b = np.concatenate(a), np.concatenate(b)
        self.kind, self.required_m = np.concatenate(kind), np.concatenate(req).astype(float)

    def __len__(self) -> int:
        return len(self.a)

    def _points(self, p, q, k, idx):
        """The two closest points of the constraints ``idx`` at samples ``k`` and the weights
        of drones ``a`` and ``b`` on them: ``(x_a, x_b, w_a, w_b)``."""
        a, b, kind = self.a[idx], self.b[idx], self.kind[idx]
        qa, qb, pa, pb = q[k, a], q[k, b], p[k, a], p[k, b]
        w_a, w_b = np.ones(len(idx)), np.ones(len(idx))
        x_a, x_b = qa.copy(), qb.copy()
        cd = kind == 1
        if cd.any():
            t = point_segment_param(qa[cd], pb[cd], qb[cd])
            x_b[cd] = pb[cd] + t[:, None] * (qb[cd] - pb[cd])
            w_b[cd] = t
        cc = kind == 2
        if cc.any():
            s, t = segment_segment_params(pa[cc], qa[cc], pb[cc], qb[cc])
            x_a[cc] = pa[cc] + s[:, None] * (qa[cc] - pa[cc])
            x_b[cc] = pb[cc] + t[:, None] * (qb[cc] - pb[cc])
            w_a[cc], w_b[cc] = s, t
        return x_a, x_b, w_a, w_b

    def margins(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Distance minus required distance of every constraint at every sample, (K, P);
        ``p``, ``q`` (K, n, 3) attachment points and drones.

        Exact where the distance can be within :data:`EXACT_WITHIN_M` of the requirement; a
        lower bound (the distance between the segments' midpoints less their half lengths)
        elsewhere, computed in chunks of samples to bound the memory of large teams."""
        K, P = len(q), len(self)
        out = np.empty((K, P))
        if not P:
            return out
        mid, half = 0.5 * (p + q), 0.5 * np.linalg.norm(q - p, axis=-1)      # (K, n, 3), (K, n)
        seg_a, seg_b = self.kind == 2, self.kind >= 1          # which end is a cable
        step = max(1, 200_000 // P)
        for k0 in range(0, K, step):
            ks = np.arange(k0, min(K, k0 + step))
            xa = np.where(seg_a[None, :, None], mid[ks][:, self.a], q[ks][:, self.a])
            xb = np.where(seg_b[None, :, None], mid[ks][:, self.b], q[ks][:, self.b])
            ra = np.where(seg_a[None, :], half[ks][:, self.a], 0.0)
            rb = np.where(seg_b[None, :], half[ks][:, self.b], 0.0)
            m = np.linalg.norm(xa - xb, axis=-1) - ra - rb - self.required_m[None, :]
            near = np.argwhere(m < EXACT_WITHIN_M)
            if len(near):
                k, idx = ks[near[:, 0]], near[:, 1]
                x_a, x_b, _, _ = self._points(p, q, k, idx)
                m[near[:, 0], idx] = np.linalg.norm(x_a - x_b, axis=-1) - self.required_m[idx]
            out[ks] = m
        return out

    def force_rows(self, p, q, F, Tn, R, Nb, l, k, idx) -> np.ndarray:
        """The linearised constraints ``idx`` at samples ``k`` in the internal forces:
        ``d distance / d lambda``, shape (C, nl), for the body-frame forces
        ``F_b = ... + N_b lambda`` (``R`` (K, 3, 3) the payload's rotations, ``F`` (K, n, 3)
        world-frame forces with norms ``Tn``, ``l`` (n,) cable lengths)."""
        n = len(l)
        x_a, x_b, w_a, w_b = self._points(p, q, k, idx)
        e = x_a - x_b
        e = e / np.maximum(np.linalg.norm(e, axis=-1), 1e-12)[:, None]
        data, cols = [], []
        for weight, drone in ((w_a, self.a[idx]), (-w_b, self.b[idx])):
            g = weight[:, None] * e
            ue = F[k, drone] / Tn[k, drone][:, None]
            proj = g - ue * (ue * g).sum(axis=1, keepdims=True)      # (I - u u^T) g
            body = np.einsum("cba,cb->ca", R[k], proj)                # R_k^T (I - u u^T) g
            data.append((l[drone] / Tn[k, drone])[:, None] * body)
            cols.append(3 * drone[:, None] + np.arange(3)[None, :])
        rows = np.repeat(np.arange(len(k)), 3)
        J = sparse.csr_array((np.concatenate([d.ravel() for d in data]),
                              (np.concatenate([rows, rows]),
                               np.concatenate([c.ravel() for c in cols]))),
                             shape=(len(k), 3 * n))
        return J @ Nb
