"""A smooth, consistent drone motion through the dynamic formations, and the settling tail.

The minimum-power formation is flat along its internal forces and changes its active set along
a segment, so formations solved one by one do not lie on a smooth path (kinks where a safe
distance starts to bind; noise along the flat directions), and the drones' accelerations taken
from any spline through them are noisy. Differential flatness gives a smooth path instead
(docs/model.md, "In motion"): the payload's planned pose fixes the wrench the cables must
supply; only the internal forces (the null space of the grasp matrix) are free, and these are
chosen as a low-degree polynomial in the path parameter ``s`` fitted to the solved formations
(subject to the safe distance: sequential linearisation, each step an exact
inequality-constrained least squares). Every point of the path is then an exact dynamic
balance with taut cables. :func:`smooth_static_path` is the same at rest, for quasi-static
segments whose formations kink (:mod:`._kinks`).
"""

from __future__ import annotations

import itertools

import numpy as np
from scipy.interpolate import make_interp_spline

from ..model import System
from ._polynomial import REST_ORDER, PosePath, compose_law, hermite_pieces, law_derivatives
from ._smooth_rows import PathRows

SMOOTH_DEGREES = (3, 5, 7, 9)   # degrees in s tried for the internal forces, smoothest first
NEAR_M = 0.005                 # m; samples this close to the safe distance are constrained
PLAN_MARGIN_M = 0.0            # m; the smooth motion keeps every pair this far beyond d_s (the
                               # controller's lag eats up to ~1 mm of it in flight)
RCOND = 1e-8                   # relative singular-value cut of the fits (fewer formations than
                               # coefficients: the rest stays zero, not round-off noise)
SMOOTH_ENOUGH = 1.25           # a constrained fit this much rougher than the smoothest is fine
ACCEPT_M = 1e-6                # m; a fit this close to the margin needs no constraint
DENSE_PER_SEGMENT = 240         # dense samples in tau of the smooth motion (quintic spline)


def _grasp(system: System):
    """Body-frame grasp matrix ``G_b`` (6, 3n) (force rows; moment rows ``[r_i]x``), its
    pseudo-inverse and an orthonormal basis of its null space (the internal forces)."""
    n = system.n
    r = system.payload.attachments_m
    G = np.zeros((6, 3 * n))
    for i in range(n):
        G[:3, 3 * i:3 * i + 3] = np.eye(3)
        x, y, z = r[i]
        G[3:, 3 * i:3 * i + 3] = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    _, S, Vt = np.linalg.svd(G)
    rank = int((S > 1e-9 * S[0]).sum())
    return G, np.linalg.pinv(G, rcond=1e-9), Vt[rank:].T


def smooth_motion(system: System, pose: PosePath, shape: str, tau: np.ndarray,
                  forces_n: np.ndarray, wrench, tol_m: float):
    """A consistent, smooth drone motion close to the solved formations (flatness).

    The cable forces in the payload frame are ``F_b = G_b^+ W_b(tau) + N_b lambda(s(tau))``:
    the first term carries the planned wrench exactly, the internal forces ``lambda`` are a
    least-squares fit, to those of the solved formations, of a polynomial in ``s`` (ends fixed
    to the waypoint formations) plus a linear function of the payload's inertial wrench
    ``W_b - W_b,static`` (the optimum's response to the motion; smooth in ``tau`` and zero at
    the waypoints). The drones hang on their taut cables along the forces,
    ``q_i = p_i + l_i F_i / |F_i|``. Smooth in ``s``, the motion is at rest at the waypoints
    to the order of the timing law. The smoothest degree whose path stays within ``tol_m`` of
    the safe distance is kept.

    Parameters
    ----------
    tau : ndarray, shape (M,)
        Where the formations were solved (0 and 1 included).
    forces_n : ndarray, shape (M, n, 3)
        Their cable forces on the payload (world frame).
    wrench : callable
        ``wrench(law) -> (N, 6)``: the payload's body-frame wrench ``[R^T m_L (a_L + g z);
        M_b]`` for a timing law evaluation ``law`` (4, N).

    Returns
    -------
    (pos_spl, force_spl, degree) or None when no degree keeps the constraints.
        Quintic splines in ``tau``.
    """
    fine = np.linspace(0.0, 1.0, DENSE_PER_SEGMENT + 1)
    return _smooth(system, pose, law_derivatives(shape, tau), law_derivatives(shape, fine), fine,
                   forces_n, wrench, tol_m, REST_ORDER[shape] >= 4)


def smooth_static_path(system: System, pose: PosePath, s: np.ndarray, forces_n: np.ndarray,
                       tol_m: float):
    """The quasi-static counterpart of :func:`smooth_motion`: a smooth path in ``s``.

    The payload's weight at its pose along the path is carried exactly, ``F_b = G_b^+ W_b(s)
    + N_b lambda(s)`` with ``W_b = [R(s)^T m_L g z; 0]``, and the internal forces ``lambda``
    are the least-squares polynomial in ``s`` through those of the solved formations (ends
    fixed), kept ``tol_m`` from the safe distance at :data:`DENSE_PER_SEGMENT` + 1 points.
    Every point is a static balance with taut cables of exact length; unlike the formations
    solved one by one, the path has no kink where a safe distance starts to bind.

    Parameters
    ----------
    s : ndarray, shape (M,)
        Path parameters of the solved formations (0 and 1 included).
    forces_n : ndarray, shape (M, n, 3)
        Their cable forces on the payload (world frame).

    Returns
    -------
    (pos_spl, force_spl, degree) or None
        Quintic splines in ``s`` (not at rest: the pose moves at the ends of ``s``).
    """
    s = np.asarray(s, float)
    fine = np.linspace(0.0, 1.0, DENSE_PER_SEGMENT + 1)
    weight = system.payload.mass_kg * system.gravity * np.array([0.0, 0.0, 1.0])

    def wrench(lw):
        return np.concatenate([np.einsum("kba,b->ka", pose.rotation(lw[0]), weight),
                               np.zeros((lw.shape[1], 3))], axis=1)

    def at_rest(x):
        return np.vstack([x, np.zeros((3, len(x)))])

    return _smooth(system, pose, at_rest(s), at_rest(fine), fine, forces_n, wrench, tol_m, False)


def _smooth(system: System, pose: PosePath, law_k: np.ndarray, law: np.ndarray,
            fine: np.ndarray, forces_n: np.ndarray, wrench, tol_m: float, rest: bool):
    """:func:`smooth_motion` given the law at the formations (4, M) and at the dense points
    ``fine`` (4, N); splines in ``fine``, with zero first and second derivatives at both ends
    when ``rest``."""
    G, Gp, Nb = _grasp(system)
    n = system.n
    sk, s = law_k[0], law[0]
    Rk = pose.rotation(sk)
    Fb = np.einsum("kba,kib->kia", Rk, forces_n).reshape(len(sk), -1)
    lam = Fb @ Nb                                                      # (M, 3n - r)
    W = wrench(law)
    R = pose.rotation(s)
    p = pose.position(s)[:, None, :] + np.einsum("kab,ib->kia", R, system.payload.attachments_m)
    l = system.cable_lengths_m
    P = np.polynomial.legendre
    rows = PathRows(system)       # safe distances, then cable clearances
    lf0 = lam[0][None, :] * (1 - s)[:, None] + lam[-1][None, :] * s[:, None]
    base = lam[0][None, :] * (1 - sk)[:, None] + lam[-1][None, :] * sk[:, None]
    WG = W @ Gp.T
    # the inertial part of the wrench (zero at rest, smooth in tau like the payload's motion):
    # internal forces that follow it keep the drones' cable directions near the optimum's
    still = law.copy()
    still[1:] = 0.0
    Wd = W - wrench(still)
    still_k = law_k.copy()
    still_k[1:] = 0.0
    Wdk = wrench(law_k) - wrench(still_k)
    scale = np.abs(Wd).max(axis=0)
    # components that are round-off only (a rotation about one axis, a point mass) would
    # become noise once normalised: keep those above a thousandth of the largest
    use = scale > max(1e-6 * float(np.abs(W).max()), 1e-3 * float(scale.max()))
    Wd, Wdk = Wd[:, use] / scale[use], Wdk[:, use] / scale[use]

    def motion(c, Vf):
        lf = lf0 + (Vf @ c.reshape(Vf.shape[1], -1) if Vf.shape[1] else 0.0)
        F = np.einsum("kab,kib->kia", R, (WG + lf @ Nb.T).reshape(len(s), n, 3))
        Tn = np.linalg.norm(F, axis=-1)
        return p + l[None, :, None] * F / np.maximum(Tn, 1e-12)[..., None], F, Tn

    def margins(q):
        return rows.margins(p, q).ravel() if len(rows) else np.zeros(1)

    def accel(q):                       # largest drone acceleration in tau units
        return float(np.abs(np.diff(q, 2, axis=0)).max()) / (fine[1] - fine[0]) ** 2

    cands = []
    for deg in SMOOTH_DEGREES:
        # (no inertial wrench, at rest or for a point mass: the second variant is the first)
        for inertial in (False, True) if Wdk.shape[1] else (False,):
            m = max(0, min(deg - 1, len(sk) - 2 - (Wdk.shape[1] if inertial else 0)))
            V = (sk * (1 - sk))[:, None] * P.legvander(2 * sk - 1, m - 1) if m else np.zeros((len(sk), 0))
            Vf = (s * (1 - s))[:, None] * P.legvander(2 * s - 1, m - 1) if m else np.zeros((len(s), 0))
            if inertial:
                V, Vf = np.hstack([V, Wdk]), np.hstack([Vf, Wd])
            if not V.shape[1]:
                continue
            c = np.linalg.lstsq(V[1:-1], (lam - base)[1:-1], rcond=RCOND)[0].ravel()
            q, F, Tn = motion(c, Vf)
            if Tn.min() <= 0:
                continue
            cands.append((-float(margins(q).min()), accel(q), deg, c, V, Vf, q, F))
    if not cands:
        return None
    ok = [c for c in cands if c[0] <= ACCEPT_M - PLAN_MARGIN_M]
    if ok:
        short, _, deg, c, V, Vf, q, F = min(ok, key=lambda c: c[1])
    else:
        # keep the safe distance: least squares to the solved internal forces subject to
        # every pair's distance at the dense samples (sequential linearisation, each step an
        # inequality-constrained linear least squares, see :func:`_lsi`)
        # (the candidate bases smoothest first; the first whose result stays about as smooth
        # as the smoothest unconstrained fit is taken, else the smoothest result)
        best = None
        order = sorted(cands, key=lambda c: c[1])
        smooth_enough = SMOOTH_ENOUGH * order[0][1]
        for _, _, deg_c, c, V, Vf, _, _ in order:
            x = _keep_distance(c, V[1:-1], (lam - base)[1:-1], Vf, R, Nb, l, rows, p,
                               lambda x, Vf=Vf: motion(x, Vf), tol_m)
            if x is None:
                continue
            q, F, Tn = motion(x, Vf)
            short = -float(margins(q).min())
            if Tn.min() <= 0 or short > tol_m:
                continue
            a = accel(q)
            if best is None or a < best[0]:
                best = (a, q, F, deg_c, short)
            if a <= smooth_enough:
                break
        if best is None:
            return None
        _, q, F, deg, _ = best
    if rest:                            # at rest to the snap: drones and forces start flat
        z = np.zeros((n, 3))
        bc = ([(1, z), (2, z)], [(1, z), (2, z)])
        return (make_interp_spline(fine, q, k=5, bc_type=bc),
                make_interp_spline(fine, F, k=5, bc_type=bc), deg)
    return make_interp_spline(fine, q, k=5), make_interp_spline(fine, F, k=5), deg


def _keep_distance(c, A, Y, Vf, R, Nb, l, rows, p, motion, tol_m, iterations=8):
    """Internal-force coefficients close (least squares ``||A X - Y||``) to ``c`` that keep
    every constraint of ``rows`` (a :class:`~._smooth_rows.PathRows`: safe distances and cable
    clearances; ``p`` (K, n, 3) the attachment points) at least ``PLAN_MARGIN_M`` beyond its
    required distance at the dense samples (where the coefficients can move them: not at the
    waypoints, whose formations are fixed).

    Sequential linearisation: the distances are linearised at the current coefficients (the
    exact Jacobian of ``q_i = p_i + l_i F_i / |F_i|``, which is linear in the coefficients
    through ``F``), and each step solves the linear least squares with those inequalities
    (:func:`_lsi_rows`, exact). Stops when the linearised step meets the distances. Returns
    the coefficients (``c``'s shape) or None.

    A distance row at sample ``k`` is ``Vf[k] (x) w`` (Kronecker product: the polynomial basis
    at ``s_k`` times the internal-force direction that moves the pair), and is kept in that
    factored form: the rows are never formed densely.
    """
    nl = Nb.shape[1]
    y = Y.ravel()
    P = len(rows)
    # start from the regularised fit (the candidates' minimum-norm lstsq keeps singular values
    # down to round-off: on a rank-deficient fit its coefficients can be huge)
    x = _lsi(A, y, np.zeros((0, c.size)), np.zeros(0), np.zeros_like(c))
    target = PLAN_MARGIN_M
    active = np.zeros(0, dtype=np.int64)      # rows (k * P + pair) active at the last step
    for _ in range(iterations):
        q, F, Tn = motion(x)
        if Tn.min() <= 0:
            return None
        g = rows.margins(p, q) - target                              # (K, P), >= 0 wanted
        near = np.argwhere(g < NEAR_M)
        k, pr = near[:, 0], near[:, 1]
        # d distance / d lambda: a sparse (C, 3n) row of body-frame force directions times N_b
        w = rows.force_rows(p, q, F, Tn, R, Nb, l, k, pr)            # (C, nl)
        V = Vf[k]                                                    # row = V (x) w
        size = np.abs(V).max(axis=1) * np.abs(w).max(axis=1)        # max |row|
        movable = size > 1e-9 * size.max() if len(size) else size > 0   # waypoints are fixed
        V, w, gk, key = V[movable], w[movable], g[k, pr][movable], (k * P + pr)[movable]
        if not len(gk) or gk.min() >= -ACCEPT_M:
            return x
        # linearised: g + J dx >= -ACCEPT_M / 2 (a sample that is short by less needs no move:
        # next to a waypoint, where J is tiny, it would need a large one)
        Jx = ((V @ x.reshape(V.shape[1], nl)) * w).sum(axis=1)
        out = _lsi_rows(A, y, V, w, Jx - gk - 0.5 * ACCEPT_M, np.zeros_like(x),
                        start=np.flatnonzero(np.isin(key, active)), group=key % P)
        if out is None:
            return None
        x_new, used = out
        active = key[used]
        if np.abs(x_new - x).max() < 1e-9 * (1.0 + np.abs(x).max()):
            return x_new
        x = x_new
    return x


LDP_TOL_M = 1e-10       # m; a row outside the working set broken by more than this joins it
LDP_DROP_ROUNDS = 50    # working-set rounds that drop the inactive rows


def _lsi(A_small: np.ndarray, y: np.ndarray, C: np.ndarray, d: np.ndarray, x_ref: np.ndarray,
         ridge: float = 1e-6):
    """``min ||A x - y||^2 + rho^2 ||x - x_ref||^2`` subject to ``C x >= d``, with
    ``A = kron(A_small, I)`` (the same fit for every internal-force component) (Lawson & Hanson's
    LSI: reduced to a least distance problem, solved exactly by scipy's NNLS; see
    :func:`_ldp`).

    ``rho = ridge * sigma_max(A_small)``: the fit's matrix is rank deficient (more polynomial
    coefficients than the formations determine), and without the pull to ``x_ref`` the
    constraints would be met along its null space with unbounded coefficients. Returns None
    when the constraints are infeasible."""
    Rs_inv, x_ls = _fit(A_small, y, x_ref, ridge)
    nl = x_ref.size // Rs_inv.shape[0]
    h = d - C @ x_ls
    if not len(h) or h.max() <= 0.0:
        return x_ls
    # the rows in the least-distance variables z = kron(R_s, I)(x - x_ls): C kron(R_s, I)^-1
    G = np.einsum("ba,cbl->cal", Rs_inv, C.reshape(len(C), -1, nl)).reshape(len(C), -1)
    out = _ldp(lambda idx: G[idx], lambda z: G @ z, np.linalg.norm(G, axis=1), h, G.shape[1],
               np.zeros(0, dtype=np.int64))
    return None if out is None else x_ls + _solve_kron(Rs_inv, out[0], nl)


def _lsi_rows(A_small, y, V, W, d, x_ref, ridge: float = 1e-6, start=None, group=None):
    """:func:`_lsi` with the rows given as Kronecker products, ``C_c = V_c (x) W_c``
    (``V`` (C, k) the polynomial basis, ``W`` (C, nl) the internal-force direction), never
    formed for all rows. ``start``: row indices to begin the working set with (the last
    step's active rows). Returns ``(x, used)``, ``used`` the indices of the rows active at
    the solution (empty when the fit meets all rows), or None when infeasible."""
    Rs_inv, x_ls = _fit(A_small, y, x_ref, ridge)
    k, nl = Rs_inv.shape[0], W.shape[1]
    h = d - ((V @ x_ls.reshape(k, nl)) * W).sum(axis=1)
    if not len(h) or h.max() <= 0.0:
        return x_ls, np.zeros(0, dtype=np.int64)
    Vz = V @ Rs_inv                                   # G_c = (V_c R_s^-1) (x) W_c

    def rows(idx):
        return (Vz[idx][:, :, None] * W[idx][:, None, :]).reshape(len(idx), k * nl)

    def times(z):
        return ((Vz @ z.reshape(k, nl)) * W).sum(axis=1)

    norms = np.linalg.norm(Vz, axis=1) * np.linalg.norm(W, axis=1)
    out = _ldp(rows, times, norms, h, k * nl,
               np.zeros(0, dtype=np.int64) if start is None else start, group)
    if out is None:
        return None
    z, used = out
    return x_ls + _solve_kron(Rs_inv, z, nl), used


def _fit(A_small, y, x_ref, ridge):
    """``R_s^-1`` of the QR of ``[A_small; rho I]`` and the unconstrained regularised fit
    ``x_ls`` of :func:`_lsi` (the QR of ``[A; rho I]`` is ``kron`` of the small one's)."""
    from scipy.linalg import solve_triangular

    k = A_small.shape[1]
    nl = x_ref.size // k
    rho = ridge * max(float(np.linalg.norm(A_small, 2)), 1e-300)
    Qs, Rs = np.linalg.qr(np.vstack([A_small, rho * np.eye(k)]))
    rhs = Qs.T @ np.vstack([y.reshape(-1, nl), rho * x_ref.reshape(k, nl)])
    Rs_inv = solve_triangular(Rs, np.eye(k))
    return Rs_inv, (Rs_inv @ rhs).ravel()


def _solve_kron(Rs_inv, z, nl):
    """``kron(R_s, I)^-1 z``."""
    return (Rs_inv @ z.reshape(-1, nl)).ravel()


def _ldp(rows, times, norms, h, nz, start, group=None):
    """The least distance problem ``min ||z|| s.t. G z >= h``, exactly, by NNLS on a working
    set of rows: ``rows(idx)`` gives ``G[idx]`` (len(idx), nz), ``times(z)`` all of ``G z``,
    ``norms`` (C,) the rows' norms.

    The NNLS (Lawson & Hanson: ``[G_S^T; h_S^T] u ~ e``) solves the rows in the working set
    ``S``; the solution of that relaxation is the solution of the whole problem when it
    meets every other row (to :data:`LDP_TOL_M`), and a relaxation that is infeasible proves
    the whole problem infeasible. Otherwise the rows inactive at ``z`` leave ``S`` (``z``
    still solves what is left), rows that ``z`` breaks join it (the farthest first, at most
    ``max(256, 2 nz)``; with ``group``, only those farther than their neighbours in the
    group) and it is solved again. ``z`` breaks the new set, so each relaxation's ``||z||``
    is strictly larger than the last: no set comes back and this ends (after
    :data:`LDP_DROP_ROUNDS` rounds rows only join, which ends too). ``S`` starts with
    ``start`` and the rows broken at ``z = 0``. Returns ``(z, used)`` with ``used`` the rows
    active at the solution, or None when infeasible.
    ``group`` (C,): a pair's rows share a group, in the order of their samples.
    """
    from scipy.optimize import nnls

    chunk = max(256, 2 * nz)
    inside = np.zeros(len(h), bool)
    inside[start] = True
    broken_by = h.copy()                               # h - G z at z = 0
    f = np.zeros(nz + 1)
    f[-1] = 1.0
    if group is not None:                              # the rows group by group, in order
        along = np.lexsort((np.arange(len(h)), group))
        first = np.r_[True, group[along][1:] != group[along][:-1]]
        last = np.r_[first[1:], True]
    for round_ in itertools.count():
        out = (broken_by > LDP_TOL_M) & ~inside
        far = broken_by / np.maximum(norms, 1e-300)  # distance to the row's half-space
        if group is not None:
            # a group's rows at neighbouring samples are nearly parallel: only the local
            # maxima of the distance along the group (one per bump) join
            v = far[along]
            peak = np.zeros(len(h), bool)
            peak[along] = ((first | (v >= np.r_[-np.inf, v[:-1]]))
                           & (last | (v > np.r_[v[1:], -np.inf])))
            if (out & peak).any():
                out &= peak
        cand = np.flatnonzero(out)
        cand = cand[np.argsort(-far[cand])][:chunk]   # the farthest first
        inside[cand] = True
        S = np.flatnonzero(inside)
        E = np.vstack([rows(S).T, h[S][None, :]])
        u, _ = nnls(E, f, maxiter=50 * E.shape[1])
        r = E @ u - f
        if abs(r[-1]) < 1e-12:
            return None
        z = -r[:nz] / r[-1]
        broken_by = h - times(z)
        if not ((broken_by > LDP_TOL_M) & ~inside).any():
            return z, S[u > 0]
        if round_ < LDP_DROP_ROUNDS:                   # (then S only grows: round-off
            inside[S[u <= 0]] = False                  # cannot make it cycle)


def settle_pieces(t: np.ndarray, ref: np.ndarray, last, yaw: np.ndarray, shape: str, n: int,
                  lsq_spline=None):
    """Degree-7 pieces in seconds (from the last waypoint) of the settling reference ``ref``
    (K, n, 3) at ``t`` (K,), yaw held at the last waypoint's; ends at rest. ``lsq_spline(t,
    y, T)`` smooths the samples (the dynamic step's least-squares spline)."""
    spl = lsq_spline(t, ref, t[-1] - t[0])
    per = max(1, round(0.25 / (t[1] - t[0])))            # pieces of about 0.25 s
    idx = np.unique(np.concatenate([np.arange(0, len(t), per), [len(t) - 1]]))
    y_end = compose_law(last.ref_spl, law_derivatives(shape, [1.0]))[0, 0, :, 3]
    g = np.zeros((4, len(t), n, 4))
    for j in range(4):
        g[j, :, :, :3] = spl(t, j)
    g[0, :, :, 3] = y_end
    g[1:, -1] = 0.0                                     # at rest at the end
    return hermite_pieces(g, idx, t)
