"""References that make a controller with integral action (``model: integral``) fly a motion.

The simulator's ``integral`` loop (docs/simulation.md) is law 7.8 plus ``K_I,i Z_i`` with
``Z_i = int E_i dt``, ``K_I,i = ki K_p,i`` and ``E_i = q_ref,i - q_i``:

    u_i = m_i g z + K_p_i E_i + K_d_i D_i + sum_j [K_p_ij (E_i - E_j(t - T_i)) + ...] + K_I,i Z_i
          (+ m_i a_ref,i with acceleration feed-forward).

Requiring ``u_i = m_i (g z + q_i'') + f_i`` along the planned motion ``q_i(t)`` with the cable
forces on the payload ``f_i(t)`` gives, with ``A_P``, ``A_D`` the gains including the
neighbour sums (as in :func:`formation_opt.trajectory.reference_errors`):

- ``none`` (``D = -q'``):  ``A_P E + K_I Z = m q'' + f + A_D q' - C_d q'(t - T) + C_p E(t - T)``;
- ``velocity`` (``D = E'``):  ``A_D E' + A_P E + K_I Z = m q'' + f + C [E, E'](t - T)``;
- ``velocity_acceleration``:  ``m E'' + A_D E' + A_P E + K_I Z = f + C [E, E'](t - T)``;

with ``Z' = E``: linear delay differential equations in ``Z``, started at rest with
``E = 0`` and ``K_I Z_0 = f(0)`` (the integrators carry the cable forces, as the simulator
starts them). They are integrated exactly for inputs linear between grid points (first-order
hold through a matrix exponential). The references ``q + E`` then lead the drones by what the
proportional term needs while the integrators catch up; at rest ``E`` decays to zero, at the
rate of the slowest eigenvalue of the loop (``ki`` without feed-forward).

Without this, the references equal to the motion make a soft loop lag a fast rise and then
overshoot its end: on a 20-drone ring with the default gains (kp = kd = 1, ki = 1) the
drones trailed the 3 s rise by up to 0.78 m and overshot its end by 4.5-8 cm, past the 3 cm of
slack, so every cable snapped taut at once.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from ..model import System


def _gains(system: System):
    """``A_P``, ``A_D`` (3n, 3n) with instantaneous neighbour terms, delayed ones ``C_p``,
    ``C_d`` (n, 3, 3n), and which drones' neighbour terms are delayed (the same matrices as the
    dynamic references' inversion)."""
    from ..trajectory import controller_matrices

    return controller_matrices(system)


def _at(X: np.ndarray, t: np.ndarray, tq: float) -> np.ndarray:
    """``X`` linearly interpolated at ``tq`` (rest, the first row, before ``t[0]``)."""
    if tq <= t[0]:
        return X[0]
    k = min(int(np.searchsorted(t, tq, side="right")) - 1, len(t) - 2)
    w = (tq - t[k]) / (t[k + 1] - t[k])
    return (1.0 - w) * X[k] + w * X[k + 1]


def integral_errors(system: System, t, velocities_mps, accels_mps2, forces_n,
                    feedforward: str = "none", ki_per_s: float = 1.0) -> np.ndarray:
    """``E_i(t) = q_ref,i - q_i`` that make the ``integral`` loop fly a planned motion.

    Parameters
    ----------
    system : System
    t : ndarray, shape (N,)
        Uniform increasing times, the step at most the smallest delay of at least
        :data:`~formation_opt.trajectory._references.DELAY_EPS_S`; the motion is at rest at and before ``t[0]``.
    velocities_mps, accels_mps2 : ndarray, shape (N, n, 3)
        Planned drone velocities and accelerations.
    forces_n : ndarray, shape (N, n, 3)
        Planned cable forces on the payload (the drone feels ``-f_i``).
    feedforward : {"none", "velocity", "velocity_acceleration"}
    ki_per_s : float
        ``K_I = ki K_p`` (the simulator's ``--ki``, default 1).

    Returns
    -------
    ndarray, shape (N, n, 3)
    """
    t = np.asarray(t, float)
    N, n = len(t), system.n
    m3 = np.repeat(system.masses_kg, 3)
    qd = np.asarray(velocities_mps, float).reshape(N, -1)
    qdd = np.asarray(accels_mps2, float).reshape(N, -1)
    f = np.asarray(forces_n, float).reshape(N, -1)
    AP, AD, Cp, Cd, delayed = _gains(system)
    KI = np.zeros((3 * n, 3 * n))
    for i in range(n):
        KI[3 * i:3 * i + 3, 3 * i:3 * i + 3] = ki_per_s * system.controller.kp[i]
    delays = np.where(delayed, np.asarray(system.controller.delay_s, float), 0.0)
    nz = 3 * n
    if feedforward == "none":
        rhs = m3 * qdd + f + qd @ AD.T
        for i in np.flatnonzero(delayed):        # - sum_j K_d_ij q_j'(t - T_i), from the plan
            qdel = np.array([_at(qd, t, tk - delays[i]) if tk - delays[i] > t[0]
                             else np.zeros(nz) for tk in t])
            rhs[:, 3 * i:3 * i + 3] -= qdel @ Cd[i].T
        APi = np.linalg.inv(AP)
        A, B = -APi @ KI, APi                   # x = Z
    elif feedforward == "velocity":
        rhs = m3 * qdd + f
        ADi = np.linalg.inv(AD)
        A = np.block([[np.zeros((nz, nz)), np.eye(nz)], [-ADi @ KI, -ADi @ AP]])
        B = np.vstack([np.zeros((nz, nz)), ADi])   # x = [Z, E]
    else:
        rhs = f.copy()
        Mi = np.diag(1.0 / m3)
        Z0 = np.zeros((nz, nz))
        A = np.block([[Z0, np.eye(nz), Z0], [Z0, Z0, np.eye(nz)],
                      [-Mi @ KI, -Mi @ AP, -Mi @ AD]])
        B = np.vstack([Z0, Z0, Mi])             # x = [Z, E, E']
    nx = A.shape[0]
    h = float(t[1] - t[0]) if N > 1 else 1.0
    M = np.zeros((nx + 2 * nz, nx + 2 * nz))
    M[:nx, :nx] = A * h
    M[:nx, nx:nx + nz] = B * h
    M[nx:nx + nz, nx + nz:] = np.eye(nz)
    F = expm(M)
    Phi, G1, G2 = F[:nx, :nx], F[:nx, nx:nx + nz], F[:nx, nx + nz:]
    E = np.zeros((N, nz))
    Ed = np.zeros((N, nz))
    x = np.zeros(nx)
    x[:nz] = np.linalg.solve(KI, f[0])          # at rest: E = 0, K_I Z_0 = f(0)
    any_delay = bool(delayed.any())

    def w_at(k: int) -> np.ndarray:
        w = rhs[k].copy()
        if any_delay:
            for i in np.flatnonzero(delayed):
                tq = t[k] - delays[i]
                if tq > t[0]:
                    w[3 * i:3 * i + 3] += Cp[i] @ _at(E, t, tq)
                    if feedforward != "none":
                        w[3 * i:3 * i + 3] += Cd[i] @ _at(Ed, t, tq)
        return w

    def out(k: int, x: np.ndarray, w: np.ndarray) -> None:
        if feedforward == "none":
            E[k] = B @ (w - KI @ x)
        else:
            E[k] = x[nz:2 * nz]
            Ed[k] = (A @ x + B @ w)[nz:2 * nz]

    w0 = w_at(0)
    out(0, x, w0)
    for k in range(N - 1):
        w1 = w_at(k + 1)                         # its delayed terms are at most one step back
        x = Phi @ x + G1 @ w0 + G2 @ (w1 - w0)
        out(k + 1, x, w1)
        w0 = w1
    return E.reshape(N, n, 3)


def decay_rate_per_s(system: System, feedforward: str = "none", ki_per_s: float = 1.0) -> float:
    """Slowest decay rate of the references at rest (the loop matrix's eigenvalue nearest to
    zero, delayed neighbour terms left out), 1/s: ``ki`` without feed-forward or couplings."""
    n = system.n
    AP, AD, _, _, _ = _gains(system)
    KI = np.zeros((3 * n, 3 * n))
    for i in range(n):
        KI[3 * i:3 * i + 3, 3 * i:3 * i + 3] = ki_per_s * system.controller.kp[i]
    nz = 3 * n
    if feedforward == "none":
        A = -np.linalg.solve(AP, KI)
    elif feedforward == "velocity":
        ADi = np.linalg.inv(AD)
        A = np.block([[np.zeros((nz, nz)), np.eye(nz)], [-ADi @ KI, -ADi @ AP]])
    else:
        Mi = np.diag(1.0 / np.repeat(system.masses_kg, 3))
        Z0 = np.zeros((nz, nz))
        A = np.block([[Z0, np.eye(nz), Z0], [Z0, Z0, np.eye(nz)],
                      [-Mi @ KI, -Mi @ AP, -Mi @ AD]])
    return float(max(1e-3, -np.linalg.eigvals(A).real.max()))


def loaded_decay_rate_per_s(system: System, formation, ki_per_s: float = 1.0) -> float:
    """Decay rate of the whole ``integral`` loop holding a formation, 1/s (negative: it grows).

    The whole system (drones, taut cables, payload) linearised about ``formation`` with the
    integrators (:func:`lmi.linearise` with ``integral_gains``, docs/lmi.md): ``Z_i' = E_i``
    at fixed references and ``K_I,i Z_i`` on drone ``i``'s force. At rest with fixed
    references the feed-forward terms vanish, so this holds for every feed-forward; delayed
    neighbour terms are taken without their delay. Returns ``-max Re(eig)`` over the
    eigenvalues off zero (zero ones are modes no drone acts on, e.g. the roll of a payload
    held at two points about the line through them).
    """
    from lmi import integral_gains, linearise

    c = system.controller
    ws = linearise(system.masses_kg, system.cable_lengths_m, system.payload.mass_kg,
                   system.payload.attachments_m, formation.positions_m, formation.position_m,
                   formation.rotation, formation.tensions_n, c.kp, c.kd, c.kp_coupling,
                   c.kd_coupling, np.zeros(system.n), inertia=system.payload.inertia_kgm2,
                   gravity=system.gravity, integral_gains=integral_gains(c, ki_per_s))
    A = ws.A0 + sum(ws.As)
    lam = np.linalg.eigvals(A)
    lam = lam[np.abs(lam) > 1e-6]     # neutral modes the loop does not act on (a bar's roll)
    return float(-lam.real.max()) if lam.size else float("inf")
