"""The spread start of a large team: cables tilted just enough to keep every pair apart.

Without safe distances the optimum of a symmetric team hangs every cable vertically (the
all-vertical lower bound). With them, the drones of a large team must spread over the cable
spheres: some cables stay nearly vertical, others splay outward, and neighbours stagger in
height. This module finds such an arrangement cheaply, as the start of IPOPT, by minimising a
surrogate of the power penalty of tilting:

    minimise   sum_i |h_i|^2  +  rho * sum_{pairs} max(0, k d_ij - |q_i - q_j|)^2
               + rho * (|sum_i h_i|^2 + (sum_i r_i x h_i)_z^2)

over the horizontal cable slopes ``h_i`` (``tan`` of the tilt times the tilt direction;
``u_i = (h_i, 1) / sqrt(1 + |h_i|^2)``, ``q_i = p_i + l_i u_i``) for a growing penalty weight
``rho`` (continuation). With equal vertical shares ``w`` of the payload weight each cable pulls
``w (h_i, 1)``, so the last two terms are the horizontal force balance and the torsion about
the vertical: the start nearly balances the payload before IPOPT sees it. ``k`` (1.05) keeps
a small margin. Only pairs that can come close at all (``reach``) enter the penalty.

The minimiser is a small L-BFGS with Armijo backtracking written with element-wise numpy
operations: scipy's L-BFGS-B calls a threaded BLAS for its tiny dense products, which under
load on a shared machine cost 25 times the evaluations themselves.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points

SPREAD_MARGIN = 1.05
SPREAD_PAIR_FACTOR = 2.0  # pairs closer than this times d_ij in a spread start get a row
_RHO = (10.0, 100.0, 1e3, 1e4)


def _lbfgs(fg, x0: np.ndarray, maxiter: int, memory: int = 8, gtol: float = 1e-7,
           ftol: float = 1e-7) -> np.ndarray:
    x = x0.copy()
    f, g = fg(x)
    S: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    for _ in range(maxiter):
        d = -g.copy()
        alphas = []
        for s, y in zip(reversed(S), reversed(Y)):
            a = np.dot(s, d) / np.dot(y, s)
            alphas.append(a)
            d -= a * y
        d *= (np.dot(S[-1], Y[-1]) / np.dot(Y[-1], Y[-1])) if S else 0.1 / max(np.max(np.abs(g)), 1e-12)
        for (s, y), a in zip(zip(S, Y), reversed(alphas)):
            d += (a - np.dot(y, d) / np.dot(y, s)) * s
        gd = float(np.dot(g, d))
        if gd >= 0:                       # not a descent direction: restart from the gradient
            S.clear()
            Y.clear()
            d = -g * 0.1 / max(np.max(np.abs(g)), 1e-12)
            gd = float(np.dot(g, d))
        t = 1.0
        while True:
            xn = x + t * d
            fn, gn = fg(xn)
            if fn <= f + 1e-4 * t * gd or t < 1e-8:
                break
            t *= 0.5
        s, y = xn - x, gn - g
        if np.dot(s, y) > 1e-14:
            S.append(s)
            Y.append(y)
            if len(S) > memory:
                S.pop(0)
                Y.pop(0)
        small = abs(f - fn) <= ftol * max(1.0, abs(f))
        x, f, g = xn, fn, gn
        if small or np.max(np.abs(g)) < gtol:
            break
    return x


def spread_start(system: System, position_m, rotation, slopes0, pairs, *,
                 margin: float = SPREAD_MARGIN, maxiter: int = 200) -> np.ndarray:
    """Spread start ``x = [q (3n), T (n)]`` from initial horizontal slopes ``slopes0``.

    Parameters
    ----------
    system : System
    position_m, rotation : payload pose
    slopes0 : ndarray, shape (n, 2)
        Initial ``h_i`` (``tan`` tilt times the unit tilt direction, world frame).
    pairs : collection of (i, j)
        The pairs in the penalty (those that can come close, ``_pairs.reach_pairs``).

    Returns
    -------
    ndarray, shape (4 n,)
        Drone positions on their cable spheres and tensions ``w / cos(tilt)``.
    """
    n = system.n
    p = attachment_points(system, position_m, rotation)
    L = system.cable_lengths_m
    w = max(system.payload.mass_kg * system.gravity / n, 1e-3)
    arm = p[:, :2] - np.asarray(position_m, float)[None, :2]
    if pairs:
        iu, ju = np.array(sorted(pairs), dtype=int).T
    else:
        iu = ju = np.zeros(0, int)
    D = margin * system.constraints.safe_distance_m[iu, ju]

    def geometry(h):
        s = 1.0 / np.sqrt(1.0 + np.sum(h * h, axis=1))
        u = np.column_stack([h * s[:, None], s])
        return s, u, p + L[:, None] * u

    def fg_for(rho):
        def fg(z):
            h = z.reshape(n, 2)
            s, u, q = geometry(h)
            f = float(np.sum(h * h))
            gh = 2.0 * h
            dq = q[iu] - q[ju]
            dist = np.sqrt(np.einsum("ij,ij->i", dq, dq)) + 1e-12
            viol = np.maximum(D - dist, 0.0)
            f += rho * float(np.dot(viol, viol))
            gp = (-2.0 * rho * viol / dist)[:, None] * dq
            gq = np.column_stack([np.bincount(iu, gp[:, k], n) - np.bincount(ju, gp[:, k], n)
                                  for k in range(3)])
            gu = gq * L[:, None]
            # through u(h): d(h s)/dh = s I - s^3 h h^T, d(s)/dh = -s^3 h^T
            hg = np.einsum("ij,ij->i", h, gu[:, :2])
            gh += s[:, None] * gu[:, :2] - (s ** 3 * (hg + gu[:, 2]))[:, None] * h
            fh = h.sum(axis=0)                                  # horizontal force / w
            tz = float(np.sum(arm[:, 0] * h[:, 1] - arm[:, 1] * h[:, 0]))  # torsion / w
            f += rho * (float(np.dot(fh, fh)) + tz * tz)
            gh += 2.0 * rho * fh[None, :]
            gh += 2.0 * rho * tz * np.column_stack([-arm[:, 1], arm[:, 0]])
            return f, gh.ravel()
        return fg

    z = np.asarray(slopes0, float).reshape(-1).copy()
    for rho in _RHO:
        z = _lbfgs(fg_for(rho), z, maxiter)
    s, u, q = geometry(z.reshape(n, 2))
    T = np.maximum(w / s, system.constraints.min_tension_n)
    return np.concatenate([q.ravel(), T])


def outward_slopes(system: System, position_m, rotation, tan_tilt: float = 0.3) -> np.ndarray:
    """Slopes of a mild outward splay along each attachment's azimuth, shape (n, 2)."""
    p = attachment_points(system, position_m, rotation)
    h = p[:, :2] - p[:, :2].mean(axis=0)
    r = np.linalg.norm(h, axis=1)
    n = system.n
    az = np.where(r > 1e-6, np.arctan2(h[:, 1], h[:, 0]), np.arange(n) * 2 * np.pi / n)
    return tan_tilt * np.column_stack([np.cos(az), np.sin(az)])
