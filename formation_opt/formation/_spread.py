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

Cost. About a thousand evaluations per start; each skips the pairs that are far from their
kept distance (:class:`_NearPairs`, a two-level Verlet list: exactly zero terms); with fewer
numpy calls a start is about 3 times cheaper for 100-200 drones on a ring, 1.3-2 times for fewer
or spaced drones. Every floating-point operation that reaches the result is the plain
all-pairs formula's, so the starts are bit for bit those of the all-pairs code. This matters more than it seems: the iteration amplifies rounding (a relative
change of 1e-15 in the initial slopes moves a start of 16 drones by up to 1e-2 m, of 100 drones
by metres, and so the downstream formation), so a reordered sum or a compiled evaluation
(tried: CasADi SX functions, 3-5 times faster up to 30 drones) gives other starts, and other
local optima, than today's; see ``docs/performance.md``, "Spread starts: a near-pair list".
"""

from __future__ import annotations

from functools import partial

import numpy as np

from ..model import System, attachment_points

SPREAD_MARGIN = 1.05
SPREAD_PAIR_FACTOR = 2.0  # pairs closer than this times d_ij in a spread start get a row
_RHO = (10.0, 100.0, 1e3, 1e4)
SPREAD_SKIN_M = 0.1   # skin of the near-pair list (_NearPairs)


def _lbfgs(fg, x0: np.ndarray, maxiter: int, memory: int = 8, gtol: float = 1e-7,
           ftol: float = 1e-7) -> np.ndarray:
    x = x0.copy()
    f, g = fg(x)
    S: list[np.ndarray] = []
    Y: list[np.ndarray] = []
    YS: list[float] = []                  # y . s of each stored pair, computed once
    for _ in range(maxiter):
        d = -g
        alphas = []
        for s, y, ys in zip(reversed(S), reversed(Y), reversed(YS)):
            a = s.dot(d) / ys
            alphas.append(a)
            d -= a * y
        d *= (YS[-1] / Y[-1].dot(Y[-1])) if S else 0.1 / max(np.max(np.abs(g)), 1e-12)
        for s, y, ys, a in zip(S, Y, YS, reversed(alphas)):
            d += (a - y.dot(d) / ys) * s
        gd = float(np.dot(g, d))
        if gd >= 0:                       # not a descent direction: restart from the gradient
            S.clear()
            Y.clear()
            YS.clear()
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
        ys = float(s.dot(y))
        if ys > 1e-14:
            S.append(s)
            Y.append(y)
            YS.append(ys)
            if len(S) > memory:
                S.pop(0)
                Y.pop(0)
                YS.pop(0)
        small = abs(f - fn) <= ftol * max(1.0, abs(f))
        x, f, g = xn, fn, gn
        if small or np.abs(g).max() < gtol:
            break
    return x


class _NearPairs:
    """The pairs that can have a positive violation near the current drone positions.

    A pair farther apart than ``D + 2 skin`` at reference positions stays farther apart than
    ``D`` while no drone has moved ``skin`` from them, so its penalty term and its gradient
    are exactly zero: only the others are evaluated (a Verlet list). Two levels: the *fine*
    list (skin ``skin_m``) is rebuilt from the *coarse* one (skin ``COARSE * skin_m``) when a
    drone has moved ``skin_m`` from the fine reference; the coarse list from all pairs when a
    drone has moved ``(COARSE - 1) skin_m`` from the coarse reference (then every pair closer
    than ``D + 2 skin_m`` now is in it). Both lists keep the order of the pairs, so every sum
    over pairs adds the same nonzero terms in the same order as over all pairs.
    """

    COARSE = 4.0

    def __init__(self, iu, ju, D, skin_m: float):
        self.iu, self.ju, self.D = iu, ju, D
        self._fine = ((D + 2.0 * skin_m) ** 2, (0.99 * skin_m) ** 2)
        self._coarse = ((D + 2.0 * self.COARSE * skin_m) ** 2,
                        (0.99 * (self.COARSE - 1.0) * skin_m) ** 2)
        self._ref_f = self._ref_c = None
        self.n_rebuilds = [0, 0]    # fine, coarse

    @staticmethod
    def _moved2(q, ref) -> float:
        dq = q - ref
        return float(np.einsum("ij,ij->i", dq, dq).max())

    def update(self, q: np.ndarray) -> None:
        """Make ``i, j, Dk, k`` (the near pairs, their indices in all pairs) valid at ``q``."""
        if self._ref_f is not None and self._moved2(q, self._ref_f) < self._fine[1]:
            return
        if self._ref_c is None or self._moved2(q, self._ref_c) >= self._coarse[1]:
            dq = q[self.iu] - q[self.ju]
            self._kc = np.flatnonzero(np.einsum("ij,ij->i", dq, dq) < self._coarse[0])
            self._ref_c = q.copy()
            self.n_rebuilds[1] += 1
        kc = self._kc
        dq = q[self.iu[kc]] - q[self.ju[kc]]
        k = kc[np.einsum("ij,ij->i", dq, dq) < self._fine[0][kc]]
        self._ref_f = q.copy()
        self.n_rebuilds[0] += 1
        n3 = np.arange(3)
        self.k, self.i, self.j, self.Dk = k, self.iu[k], self.ju[k], self.D[k]
        # flat (drone, coordinate) indices: one bincount sums all three coordinates, in the
        # same order (pair by pair) as one bincount per coordinate
        self.i3 = (3 * self.i[:, None] + n3).ravel()
        self.j3 = (3 * self.j[:, None] + n3).ravel()


class _Penalty:
    """The penalty surrogate of the module docstring at one payload pose, with its gradient.

    ``fg(z, rho)`` -> ``(f, grad)`` over the slopes ``z = h.ravel()`` (shape (2 n,)); pairs
    far from violating their kept distance ``D = margin d_ij`` are skipped (:class:`_NearPairs`:
    their terms are exactly zero), every other operation is the plain all-pairs formula's.
    """

    def __init__(self, system: System, position_m, rotation, pairs, margin: float = SPREAD_MARGIN,
                 skin_m: float = SPREAD_SKIN_M):
        self.n = system.n
        self.p = attachment_points(system, position_m, rotation)
        arm = self.p[:, :2] - np.asarray(position_m, float)[None, :2]
        self.perp = np.column_stack([-arm[:, 1], arm[:, 0]])
        self.arm0, self.arm1 = arm[:, 0].copy(), arm[:, 1].copy()
        self.L2 = system.cable_lengths_m[:, None]
        self._u = np.empty((self.n, 3))
        if pairs:
            iu, ju = np.array(sorted(pairs), dtype=int).T
        else:
            iu = ju = np.zeros(0, int)
        D = margin * system.constraints.safe_distance_m[iu, ju]
        self.near = _NearPairs(iu, ju, D, skin_m)
        self._viol = np.zeros(len(iu))

    def positions(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(cos tilt (n,), drone positions q (n, 3))`` of the slopes ``z``."""
        h = z.reshape(self.n, 2)
        s = 1.0 / np.sqrt(1.0 + np.sum(h * h, axis=1))
        return s, self.p + self.L2 * np.column_stack([h * s[:, None], s])

    def fg(self, z: np.ndarray, rho: float) -> tuple[float, np.ndarray]:
        n, L, near, viol_all, u = self.n, self.L2, self.near, self._viol, self._u
        h = z.reshape(n, 2)
        hh = h * h
        s = 1.0 / np.sqrt(1.0 + hh.sum(axis=1))
        sc = s[:, None]
        np.multiply(h, sc, out=u[:, :2])
        u[:, 2] = s
        q = self.p + L * u
        f = float(hh.sum())
        gh = 2.0 * h
        near.update(q)
        dq = q[near.i] - q[near.j]
        dist = np.sqrt(np.einsum("ij,ij->i", dq, dq)) + 1e-12
        viol = np.maximum(near.Dk - dist, 0.0)
        viol_all[near.k] = viol          # the others are exactly 0 (_NearPairs); the sum of
        f += rho * float(viol_all.dot(viol_all))   # squares runs over all pairs, as ever
        viol_all[near.k] = 0.0
        gp = ((-2.0 * rho * viol / dist)[:, None] * dq).ravel()
        gu = (np.bincount(near.i3, gp, 3 * n) - np.bincount(near.j3, gp, 3 * n)).reshape(n, 3)
        gu *= L
        gu2 = gu[:, :2]
        # through u(h): d(h s)/dh = s I - s^3 h h^T, d(s)/dh = -s^3 h^T
        hg = np.einsum("ij,ij->i", h, gu2)
        gh += sc * gu2 - (s ** 3 * (hg + gu[:, 2]))[:, None] * h
        fh = h.sum(axis=0)                                  # horizontal force / w
        tz = float((self.arm0 * h[:, 1] - self.arm1 * h[:, 0]).sum())   # torsion / w
        f += rho * (float(fh.dot(fh)) + tz * tz)
        gh += 2.0 * rho * fh[None, :]
        gh += 2.0 * rho * tz * self.perp
        return f, gh.ravel()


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
    pen = _Penalty(system, position_m, rotation, pairs, margin)
    z = np.asarray(slopes0, float).reshape(-1).copy()
    for rho in _RHO:
        z = _lbfgs(partial(pen.fg, rho=rho), z, maxiter)
    s, q = pen.positions(z)
    w = max(system.payload.mass_kg * system.gravity / system.n, 1e-3)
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
