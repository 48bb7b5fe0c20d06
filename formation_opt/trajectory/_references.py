"""References that make the chapter-7 outer loop fly a planned motion (docs/model.md, "In motion").

Drone i's controller (law 7.8, signs fixed) commands the thrust

    u_i = m_i g z + K_p_i E_i + K_d_i D_i + sum_j [K_p_ij (E_i - E_j(t - T_i)) + K_d_ij (D_i - D_j(t - T_i))]
          (+ m_i a_ref_i with acceleration feed-forward),

``E_i = q_ref_i - q_i``, ``D_i = -q_i'`` (feed-forward ``none``) or ``D_i = v_ref_i - q_i' = E_i'``
(``velocity``, ``velocity_acceleration``; the reference's velocity and acceleration are the
derivatives of the one polynomial the drone flies). Requiring ``u_i = mu_i = m_i (g z + q_i'') +
f_i`` along the planned ``q_i(t)`` with cable forces ``f_i(t)`` gives, with
``A_P,i = K_p_i + sum_j K_p_ij`` and ``A_D,i = K_d_i + sum_j K_d_ij``:

- ``none``:  ``A_P,i E_i - sum_j K_p_ij E_j(t - T_i) = m_i q_i'' + f_i + A_D,i q_i' - sum_j K_d_ij q_j'(t - T_i)``,
  a delay-difference recursion (algebraic at each time);
- ``velocity``:  ``A_D,i E_i' + A_P,i E_i - sum_j [K_p_ij E_j + K_d_ij E_j'](t - T_i) = m_i q_i'' + f_i``;
- ``velocity_acceleration``:  ``m_i E_i'' + A_D,i E_i' + A_P,i E_i - sum_j [...](t - T_i) = f_i``;

the last two are linear delay differential equations started from rest (``E = E_0``, the eq.
8.2 offsets, before the first motion). They are integrated exactly for inputs linear between
grid points (first-order hold through a matrix exponential). Neighbour terms with a delay below
:data:`DELAY_EPS_S` are taken as instantaneous (solved together). For ``model: integral`` the
reference is the planned position (``E = 0``). At rest every variant reduces to eq. 8.2.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..core import InputError
from ..model import Controller, System

FEEDFORWARDS = ("none", "velocity", "velocity_acceleration")
DELAY_EPS_S = 1e-4     # neighbour delays below this are taken as instantaneous


def feedforward_of(system: System, feedforward: str | None = None) -> str:
    """The controller's feed-forward: ``feedforward`` or ``controller.feedforward`` (default none)."""
    ff = feedforward if feedforward is not None else getattr(system.controller, "feedforward", None)
    ff = "none" if ff is None else ff
    if ff not in FEEDFORWARDS:
        raise InputError(f"expected one of {', '.join(FEEDFORWARDS)}, got {ff!r}",
                         source=system.source, key="controller.feedforward")
    return ff


def largest_step_s(controller: Controller, default_s: float) -> float:
    """Grid step that keeps every delayed neighbour term explicit (``h <= min T_i``)."""
    d = np.asarray(controller.delay_s, float)
    d = d[d >= DELAY_EPS_S]
    return float(min(default_s, d.min())) if d.size else float(default_s)


def controller_matrices(system: System):
    """The controller law's gain matrices: ``A_P``, ``A_D`` (3n, 3n) with the instantaneous
    neighbour terms, the delayed ones ``C_p``, ``C_d`` (n, 3, 3n), and which drones' neighbour
    terms are delayed (delay of at least :data:`DELAY_EPS_S`), shape (n,)."""
    c = system.controller
    n = system.n
    delayed = np.asarray(c.delay_s, float) >= DELAY_EPS_S
    AP = np.zeros((3 * n, 3 * n))
    AD = np.zeros((3 * n, 3 * n))
    Cp = np.zeros((n, 3, 3 * n))
    Cd = np.zeros((n, 3, 3 * n))
    for i in range(n):
        sl = slice(3 * i, 3 * i + 3)
        AP[sl, sl] = c.kp[i] + c.kp_coupling[i].sum(axis=0)
        AD[sl, sl] = c.kd[i] + c.kd_coupling[i].sum(axis=0)
        for j in range(n):
            if j == i:
                continue
            sj = slice(3 * j, 3 * j + 3)
            if delayed[i]:
                Cp[i, :, sj] = c.kp_coupling[i, j]
                Cd[i, :, sj] = c.kd_coupling[i, j]
            else:
                AP[sl, sj] -= c.kp_coupling[i, j]
                AD[sl, sj] -= c.kd_coupling[i, j]
    return AP, AD, Cp, Cd, delayed


def _delay_lookup(t: np.ndarray, delays: np.ndarray):
    """Per time and drone row: index and weight of ``t - T_i`` on the grid (rest before ``t[0]``)."""
    N = len(t)
    tq = t[:, None] - delays[None, :]
    idx = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, max(N - 2, 0))
    h = np.diff(t)[idx] if N > 1 else np.ones_like(tq)
    fr = np.clip((tq - t[idx]) / np.where(h > 0, h, 1.0), 0.0, 1.0)
    fr[tq <= t[0]] = 0.0
    return idx, fr


def _delayed(X: np.ndarray, idx_k: np.ndarray, fr_k: np.ndarray) -> np.ndarray:
    """Row i: the stacked vector X at time ``t_k - T_i``, shape (n, 3n)."""
    return (1.0 - fr_k)[:, None] * X[idx_k] + fr_k[:, None] * X[np.minimum(idx_k + 1, len(X) - 1)]


def _foh(A: np.ndarray, B: np.ndarray, h: float):
    """Exact step of ``x' = A x + B w`` for ``w`` linear over ``[0, h]``:
    ``x(h) = Phi x(0) + G1 w(0) + G2 (w(h) - w(0))``."""
    nx, nw = B.shape
    M = np.zeros((nx + 2 * nw, nx + 2 * nw))
    M[:nx, :nx] = A * h
    M[:nx, nx:nx + nw] = B * h
    M[nx:nx + nw, nx + nw:] = np.eye(nw)
    F = expm(M)
    return F[:nx, :nx], F[:nx, nx:nx + nw], F[:nx, nx + nw:]


def reference_errors(system: System, t, velocities_mps, accels_mps2, forces_n,
                     feedforward: str = "none") -> np.ndarray:
    """``E_i(t) = q_ref_i - q_i`` that make the controller fly a planned motion.

    Parameters
    ----------
    system : System
        Gains, couplings, delays and masses (``controller``, ``drones``).
    t : array_like, shape (N,)
        Non-decreasing times (a repeated time holds the left and the right limit of a jump in
        the drones' accelerations); the motion is at rest at and before ``t[0]``. Steps must not exceed
        the smallest delay of at least :data:`DELAY_EPS_S` (:func:`largest_step_s`).
    velocities_mps, accels_mps2 : array_like, shape (N, n, 3)
        Planned drone velocities ``q_i'`` and accelerations ``q_i''``.
    forces_n : array_like, shape (N, n, 3)
        Planned cable forces on the payload ``f_i = T_i c_i / l_i`` (the drone feels ``-f_i``).
    feedforward : {"none", "velocity", "velocity_acceleration"}

    Returns
    -------
    ndarray, shape (N, n, 3)
        The reference of drone i is ``q_i + E_i``; zero for ``model: integral``.
    """
    t = np.asarray(t, float)
    qd = np.asarray(velocities_mps, float)
    qdd = np.asarray(accels_mps2, float)
    f = np.asarray(forces_n, float)
    N, n = len(t), system.n
    if system.controller.model == "integral":
        return np.zeros((N, n, 3))
    if feedforward not in FEEDFORWARDS:
        raise ValueError(f"unknown feedforward {feedforward!r}")
    if N > 1 and np.diff(t).max() > largest_step_s(system.controller, np.inf) * (1 + 1e-9):
        raise ValueError("grid steps exceed the smallest delay")
    c = system.controller
    AP, AD, Cp, Cd, delayed = controller_matrices(system)
    L = AP.copy()
    for i in range(n):
        L[3 * i:3 * i + 3] -= Cp[i]
    E = np.zeros((N, 3 * n))
    E[0] = np.linalg.solve(L, f[0].reshape(-1))          # eq. 8.2 at rest (E = -qt)
    idx, fr = _delay_lookup(t, np.where(delayed, np.asarray(c.delay_s, float), 0.0))
    m3 = np.repeat(system.masses_kg, 3)

    if feedforward == "none":
        Vd = qd.reshape(N, -1)
        rhs = (m3 * qdd.reshape(N, -1) + f.reshape(N, -1) + Vd @ AD.T)
        # delayed velocity terms, from the plan: - sum_j K_d_ij q_j'(t - T_i)
        for i in np.flatnonzero(delayed):
            Vdel = (1 - fr[:, i])[:, None] * Vd[idx[:, i]] + fr[:, i][:, None] * Vd[np.minimum(idx[:, i] + 1, N - 1)]
            Vdel[t - c.delay_s[i] <= t[0]] = 0.0                            # rest before t[0]
            rhs[:, 3 * i:3 * i + 3] -= Vdel @ Cd[i].T
        Ainv = np.linalg.inv(AP)
        if not delayed.any():
            return (rhs @ Ainv.T).reshape(N, n, 3)
        for k in range(1, N):
            u = np.einsum("iab,ib->ia", Cp, _delayed(E, idx[k], fr[k])).reshape(-1)
            E[k] = Ainv @ (rhs[k] + u)
        return E.reshape(N, n, 3)

    EE = np.zeros((N, 6 * n))                               # [E, E'] (rest at t[0])
    EE[:, :3 * n] = E
    E, Ed = EE[:, :3 * n], EE[:, 3 * n:]                    # views: one delayed look-up for both
    CC = np.concatenate([Cp, Cd], axis=2)                   # (n, 3, 6n)
    if feedforward == "velocity":
        rhs = m3 * qdd.reshape(N, -1) + f.reshape(N, -1)
        ADi = np.linalg.inv(AD)
        A, B = -ADi @ AP, ADi
    else:
        rhs = f.reshape(N, -1)
        Mi = np.diag(1.0 / m3)
        A = np.block([[np.zeros((3 * n, 3 * n)), np.eye(3 * n)], [-Mi @ AP, -Mi @ AD]])
        B = np.vstack([np.zeros((3 * n, 3 * n)), Mi])

    def w_at(k: int) -> np.ndarray:
        return rhs[k] + np.einsum("iab,ib->ia", CC, _delayed(EE, idx[k], fr[k])).reshape(-1)

    def w_block(ks: np.ndarray) -> np.ndarray:
        """``w_at`` for several steps at once (their delayed values already computed)."""
        i0, f = idx[ks], fr[ks]
        X = (1.0 - f)[..., None] * EE[i0] + f[..., None] * EE[np.minimum(i0 + 1, N - 1)]
        return rhs[ks] + np.einsum("iab,kib->kia", CC, X).reshape(len(ks), -1)

    # the delayed terms of step k need [E, E'] up to need[k] (rows with delayed couplings):
    # steps whose needs are all computed are evaluated together
    need = (np.minimum(idx[:, delayed] + 1, N - 1).max(axis=1) if delayed.any()
            else np.zeros(N, int))
    need = np.maximum.accumulate(need)
    steps: dict[float, tuple] = {}
    hs = np.diff(t)
    x = E[0].copy() if feedforward == "velocity" else np.concatenate([E[0], Ed[0]])
    w0 = w_at(0)
    k0 = 0
    while k0 < N - 1:
        kend = int(np.searchsorted(need, k0, side="right")) - 1     # last step computable
        kend = min(N - 1, max(kend, k0 + 1))
        W = w_block(np.arange(k0 + 1, kend + 1))
        for j, k in enumerate(range(k0, kend)):
            key = round(float(hs[k]), 12)
            if key not in steps:
                steps[key] = _foh(A, B, float(hs[k]))
            Phi, G1, G2 = steps[key]
            w1 = W[j]
            x = Phi @ x + G1 @ w0 + G2 @ (w1 - w0)
            if feedforward == "velocity":
                E[k + 1] = x
                Ed[k + 1] = ADi @ (w1 - AP @ x)
            else:
                EE[k + 1] = x
            w0 = w1
        k0 = kend
    return E.reshape(N, n, 3)
