"""The spread start's penalty with its near-pair list (formation/_spread.py), against code written here.

* the penalty and its gradient against the formula evaluated with plain Python loops over all
  pairs, and against central finite differences, along a path that rebuilds the near-pair list;
* the near-pair list never leaves out a pair that is closer than its kept distance
  (brute force over all pairs, random walk with small and large steps);
* ``spread_start`` against a reference written here: the all-pairs penalty and the L-BFGS
  of the former ``_spread.py``. The spread start amplifies rounding enormously (a relative
  change of 1e-15 in the initial slopes moves a start of 16 drones by up to 1e-2 m, of 100
  drones by metres), so "the same start" means the same floating-point operations; the near
  pairs only drop terms that are exactly zero.
"""

import math

import numpy as np
import pytest

import formation_opt as fo
from conftest import ring_team_data
from formation_opt.formation._pairs import pattern_start, reach_pairs
from formation_opt.formation._spread import (
    _RHO,
    SPREAD_MARGIN,
    _NearPairs,
    _Penalty,
    outward_slopes,
    spread_start,
)


def ring_team(n: int, tilted_lengths: bool = True) -> fo.System:
    data = ring_team_data(n, lengths_m=None if tilted_lengths else np.ones(n))
    return fo.system_from_dict(data, source="<test ring>")


def penalty_by_hand(system, pos, R, z, rho) -> float:
    """The penalty of the module docstring, term by term with Python floats."""
    n = system.n
    p = fo.attachment_points(system, pos, R)
    L = system.cable_lengths_m
    h = z.reshape(n, 2)
    q = []
    for i in range(n):
        c = 1.0 / math.sqrt(1.0 + h[i, 0] ** 2 + h[i, 1] ** 2)
        q.append([p[i, 0] + L[i] * h[i, 0] * c, p[i, 1] + L[i] * h[i, 1] * c, p[i, 2] + L[i] * c])
    f = sum(h[i, 0] ** 2 + h[i, 1] ** 2 for i in range(n))
    for i, j in reach_pairs(system):
        dist = math.dist(q[i], q[j]) + 1e-12   # (the 1e-12 keeps the gradient finite)
        gap = SPREAD_MARGIN * system.constraints.safe_distance_m[i, j] - dist
        f += rho * max(gap, 0.0) ** 2
    fx, fy = sum(h[:, 0]), sum(h[:, 1])
    tz = sum((p[i, 0] - pos[0]) * h[i, 1] - (p[i, 1] - pos[1]) * h[i, 0] for i in range(n))
    return f + rho * (fx * fx + fy * fy + tz * tz)


POSE = (np.array([0.3, -0.2, 1.0]), fo.rpy_to_matrix([8.0, -5.0, 30.0]))


def test_penalty_and_gradient_match_the_formula_and_finite_differences():
    s = ring_team(14)
    pos, R = POSE
    pen = _Penalty(s, pos, R, reach_pairs(s))
    rng = np.random.default_rng(3)
    z0 = outward_slopes(s, pos, R).ravel()
    n_checked = 0
    # small steps (near list kept) and large ones (rebuilt), with pairs in violation
    for step in (0.0, 0.01, 0.01, 0.3, 0.02, 0.6):
        z = z0 + rng.normal(0.0, step + 1e-9, z0.shape)
        for rho in (10.0, 1e4):
            f, g = pen.fg(z, rho)
            assert f == pytest.approx(penalty_by_hand(s, pos, R, z, rho), rel=1e-12)
            e = 1e-6
            fd = np.array([(penalty_by_hand(s, pos, R, z + e * u, rho)
                            - penalty_by_hand(s, pos, R, z - e * u, rho)) / (2 * e)
                           for u in np.eye(z.size)])
            assert np.max(np.abs(fd - g)) <= 1e-6 * max(1.0, np.max(np.abs(g)))
            n_checked += 1
    assert pen.near.n_rebuilds[0] >= 2          # the path did rebuild the list
    assert n_checked == 12


def test_near_pairs_keep_every_pair_closer_than_its_distance():
    rng = np.random.default_rng(11)
    n = 30
    q = rng.uniform(-1.5, 1.5, (n, 3))
    iu, ju = np.triu_indices(n, 1)
    D = rng.uniform(0.5, 0.8, iu.size)
    near = _NearPairs(iu, ju, D, skin_m=0.1)
    for step in rng.choice([0.005, 0.03, 0.2], 300):
        q = q + rng.normal(0.0, step, q.shape)
        near.update(q)
        close = np.flatnonzero(np.linalg.norm(q[iu] - q[ju], axis=1) < D)
        assert set(close.tolist()) <= set(near.k.tolist())
        assert np.array_equal(near.i, iu[near.k]) and np.all(np.diff(near.k) > 0)
    assert near.n_rebuilds[0] > near.n_rebuilds[1] > 1   # both levels were exercised


def reference_spread(system, pos, R, slopes0, pairs, maxiter=200) -> np.ndarray:
    """The all-pairs spread start: the penalty over every pair and the plain L-BFGS."""
    n = system.n
    p = fo.attachment_points(system, pos, R)
    L = system.cable_lengths_m
    arm = p[:, :2] - np.asarray(pos, float)[None, :2]
    iu, ju = np.array(sorted(pairs), dtype=int).T
    D = SPREAD_MARGIN * system.constraints.safe_distance_m[iu, ju]

    def fg(z, rho):
        h = z.reshape(n, 2)
        s = 1.0 / np.sqrt(1.0 + np.sum(h * h, axis=1))
        q = p + L[:, None] * np.column_stack([h * s[:, None], s])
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
        hg = np.einsum("ij,ij->i", h, gu[:, :2])
        gh += s[:, None] * gu[:, :2] - (s ** 3 * (hg + gu[:, 2]))[:, None] * h
        fh = h.sum(axis=0)
        tz = float(np.sum(arm[:, 0] * h[:, 1] - arm[:, 1] * h[:, 0]))
        f += rho * (float(np.dot(fh, fh)) + tz * tz)
        gh += 2.0 * rho * fh[None, :]
        gh += 2.0 * rho * tz * np.column_stack([-arm[:, 1], arm[:, 0]])
        return f, gh.ravel()

    def lbfgs(rho, x):
        f, g = fg(x, rho)
        S, Y = [], []
        for _ in range(maxiter):
            d = -g.copy()
            alphas = []
            for s, y in zip(reversed(S), reversed(Y)):
                a = np.dot(s, d) / np.dot(y, s)
                alphas.append(a)
                d -= a * y
            d *= (np.dot(S[-1], Y[-1]) / np.dot(Y[-1], Y[-1])) if S else \
                0.1 / max(np.max(np.abs(g)), 1e-12)
            for (s, y), a in zip(zip(S, Y), reversed(alphas)):
                d += (a - np.dot(y, d) / np.dot(y, s)) * s
            gd = float(np.dot(g, d))
            if gd >= 0:
                S, Y = [], []
                d = -g * 0.1 / max(np.max(np.abs(g)), 1e-12)
                gd = float(np.dot(g, d))
            t = 1.0
            while True:
                xn = x + t * d
                fn, gn = fg(xn, rho)
                if fn <= f + 1e-4 * t * gd or t < 1e-8:
                    break
                t *= 0.5
            s, y = xn - x, gn - g
            if np.dot(s, y) > 1e-14:
                S, Y = (S + [s])[-8:], (Y + [y])[-8:]
            small = abs(f - fn) <= 1e-7 * max(1.0, abs(f))
            x, f, g = xn, fn, gn
            if small or np.max(np.abs(g)) < 1e-7:
                break
        return x

    z = np.asarray(slopes0, float).ravel().copy()
    for rho in _RHO:
        z = lbfgs(rho, z)
    h = z.reshape(n, 2)
    c = 1.0 / np.sqrt(1.0 + np.sum(h * h, axis=1))
    return p + L[:, None] * np.column_stack([h * c[:, None], c])


@pytest.mark.parametrize("n", [16, 20])
def test_spread_start_is_the_all_pairs_start(n):
    s = ring_team(n)
    pos, R = POSE
    pairs = reach_pairs(s)
    p = fo.attachment_points(s, pos, R)
    c = pattern_start(s, pos, R)[:3 * n].reshape(-1, 3) - p
    for h0 in (c[:, :2] / np.maximum(c[:, 2:3], 1e-3), outward_slopes(s, pos, R)):
        q = spread_start(s, pos, R, h0, pairs)[:3 * n].reshape(n, 3)
        q_ref = reference_spread(s, pos, R, h0, pairs)
        assert np.max(np.abs(q - q_ref)) <= 1e-6
        # and it is a spread: on the cable spheres, no pair much closer than d (all pairs)
        assert np.allclose(np.linalg.norm(q - p, axis=1), s.cable_lengths_m, atol=1e-12)
        gaps = [np.linalg.norm(q[i] - q[j]) - s.constraints.safe_distance_m[i, j]
                for i in range(n) for j in range(i + 1, n)]
        assert min(gaps) > -0.05
