"""The whole closed loop: drones, taut cables and the rigid payload, linearised about a formation.

Generalised coordinates ``y = [q_1; ...; q_n; q_L; theta]`` (drone positions, payload position,
payload rotation vector with ``R_L = exp([theta]x) R_L0``; ``theta`` is dropped for a point-mass
payload, all attachments at the centre of mass). Each taut inextensible cable is the holonomic
constraint ``phi_i(y) = |c_i|^2 - l_i^2 = 0``, ``c_i = q_i - p_i``, ``p_i = q_L + R_L r_i``, and
the equations of motion are ``M y'' = F + C(y)^T lambda`` with ``C = d phi / d y``,
``M = diag(m_i I, m_L I, R_L0 J R_L0^T)``, the drone forces of the chapter-7 outer loop
``u_i - m_i g z`` and the payload's weight. The cable tension is ``T_i = -2 l_i lambda_i``.

Control law (per drone, ``E_i = q_ref_i - q_i``, ``D_i = -q_i'``)::

    u_i = m_i g z + K_p_i E_i + K_d_i D_i
          + sum_j [K_p_ij (E_i - E_j(t - T_i)) + K_d_ij (D_i - D_j(t - T_i))]

so drone i's row receives its neighbours' signals with its own delay ``T_i``: a multi-delay
system with one delay per distinct ``T_i``.

Linearisation on the constraint manifold: ``y = y0 + N z`` with N an orthonormal basis of the
null space of ``C(y0)`` (independent coordinates, ``3n + 6 - n``). Projecting the equations on
the tangent space and expanding to first order (with ``F0 = -C^T lambda0`` at equilibrium the
manifold's curvature contributes ``sum_i lambda0_i N^T H_i N``, ``H_i`` the Hessian of
``phi_i``)::

    M_r z'' + D_r z' + K_r z = sum_tau (K_tau z(t - tau) + D_tau z'(t - tau)),
    M_r = N^T M N,  K_r = N^T K_c N + sum_i T_i / (2 l_i) N^T H_i N,  D_r = N^T D_c N,

``K_c``, ``D_c`` the undelayed gains on the drone rows and ``K_tau``, ``D_tau`` the coupling gains
of the drones whose delay is tau.

Integral action (``controller.model: integral``, the simulator's law): drone i's force also
gets ``K_I,i Z_i`` with ``Z_i' = E_i = -(q_i - q_i0)`` at fixed references (``K_I,i = ki K_p,i``,
``ki`` the simulator's ``--ki``). With ``integral_gains`` the state becomes
``x = [Z; z; z']`` (3n more entries)::

    Z' = -N_q z,   M_r z'' = ... + N_q^T K_I Z,

``N_q`` the drone rows of N; the integrators use each drone's own error, never a delayed one.
A single drone holding a point mass gives the pendulum
``omega^2 = g / l`` in the limit of stiff gains (the tests check this and a finite-difference
linearisation of an independent stiff-spring model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from formation_opt.model import skew

DEFAULT_INERTIA_NOTE = ("payload inertia not given: assumed the payload's mass lumped equally at "
                        "the cable attachment points, J = (m_L / n) sum_i (|r_i|^2 I - r_i r_i^T)")


def lumped_inertia(mass_kg: float, attachments_m: np.ndarray) -> np.ndarray:
    """``J = (m_L / n) sum_i (|r_i|^2 I - r_i r_i^T)`` (+1e-9 m_L I, never singular), body frame."""
    r = np.asarray(attachments_m, float)
    J = sum(float(ri @ ri) * np.eye(3) - np.outer(ri, ri) for ri in r) * (mass_kg / len(r))
    return J + 1e-9 * mass_kg * np.eye(3)


@dataclass(frozen=True, eq=False)
class WholeSystem:
    """The linearised whole system ``x' = A0 x + sum_k A_k x(t - tau_k)``, ``x = [z; z']``.

    Attributes
    ----------
    A0 : ndarray, shape (2m, 2m)
    As : list of ndarray, shape (2m, 2m)
    taus : list of float
        Distinct positive delays.
    basis : ndarray, shape (3n + 3 (+3), m)
        N, the independent coordinates' directions in y.
    rigid : bool
        Payload rotation included.
    equilibrium_residual_n : float
        ``|F0 + C^T lambda0|`` of the payload rows (N): the formation's force balance.
    n_integrators : int
        With integral action, the integrator states that act on the motion (the first states,
        ``W = Q^T Z``: min(3n, m) for a team whose drone rows of ``basis`` have full rank; the
        rest of ``Z``, taken up by the cable tensions, is left out), else 0.
    """

    A0: np.ndarray
    As: list
    taus: list
    basis: np.ndarray
    rigid: bool
    equilibrium_residual_n: float
    n_integrators: int = 0

    @property
    def dim(self) -> int:
        return int(self.A0.shape[0])


def _jacobians(q, qL, rho, rigid):
    """Constraint gradients ``C`` (n, ny) and Hessians ``H_i`` (ny, ny) at y0."""
    n = len(q)
    ny = 3 * n + (6 if rigid else 3)
    C = np.zeros((n, ny))
    Hs = []
    L = 3 * n
    for i in range(n):
        c = q[i] - qL - (rho[i] if rigid else 0.0)
        Jc = np.zeros((3, ny))
        Jc[:, 3 * i:3 * i + 3] = np.eye(3)
        Jc[:, L:L + 3] = -np.eye(3)
        if rigid:
            Jc[:, L + 3:L + 6] = skew(rho[i])
        C[i] = 2.0 * c @ Jc
        H = 2.0 * Jc.T @ Jc
        if rigid:
            r = rho[i]
            H[L + 3:, L + 3:] += -(np.outer(r, c) + np.outer(c, r)) + 2.0 * float(c @ r) * np.eye(3)
        Hs.append(H)
    return C, Hs


def linearise(masses_kg, cable_lengths_m, payload_mass_kg, attachments_m, positions_m,
              payload_position_m, payload_rotation, tensions_n, kp, kd, kp_coupling, kd_coupling,
              delays_s, *, inertia=None, gravity: float = 9.81, rigid: bool | None = None,
              integral_gains=None) -> WholeSystem:
    """Linearise the whole closed loop about one formation (module docstring).

    Parameters
    ----------
    masses_kg, cable_lengths_m : array_like, shape (n,)
    payload_mass_kg : float
    attachments_m : array_like, shape (n, 3)
        ``r_i`` in the payload frame.
    positions_m : array_like, shape (n, 3)
        Drone positions of the formation.
    payload_position_m : array_like, shape (3,)
    payload_rotation : array_like, shape (3, 3)
    tensions_n : array_like, shape (n,)
    kp, kd : array_like, shape (n, 3, 3)
    kp_coupling, kd_coupling : array_like, shape (n, n, 3, 3)
    delays_s : array_like, shape (n,)
        ``T_i``.
    inertia : array_like, shape (3, 3), optional
        Payload inertia about its centre of mass, payload frame (default
        :func:`lumped_inertia`, an assumption the caller reports).
    gravity : float
    rigid : bool, optional
        Include the payload rotation (default: when some attachment is off the centre of mass).
    integral_gains : array_like, shape (n, 3, 3), optional
        ``K_I,i`` of an integral loop (module docstring; :func:`integral_gains`): the state
        gets the 3n integrators first. None (default): the PD law 7.8.
    """
    m = np.asarray(masses_kg, float)
    ls = np.asarray(cable_lengths_m, float)
    r = np.asarray(attachments_m, float)
    q = np.asarray(positions_m, float)
    qL = np.asarray(payload_position_m, float)
    R0 = np.asarray(payload_rotation, float)
    T = np.asarray(tensions_n, float)
    kp, kd = np.asarray(kp, float), np.asarray(kd, float)
    kpc, kdc = np.asarray(kp_coupling, float), np.asarray(kd_coupling, float)
    tau = np.asarray(delays_s, float)
    n = len(m)
    if rigid is None:
        rigid = bool(np.abs(r).max() > 1e-9)
    rho = r @ R0.T
    ny = 3 * n + (6 if rigid else 3)
    L = 3 * n
    M = np.zeros((ny, ny))
    for i in range(n):
        M[3 * i:3 * i + 3, 3 * i:3 * i + 3] = m[i] * np.eye(3)
    M[L:L + 3, L:L + 3] = payload_mass_kg * np.eye(3)
    if rigid:
        J = lumped_inertia(payload_mass_kg, r) if inertia is None else np.asarray(inertia, float)
        M[L + 3:, L + 3:] = R0 @ J @ R0.T
    C, Hs = _jacobians(q, qL, rho, rigid)
    lam = -T / (2.0 * ls)
    F0 = np.zeros(ny)
    F0[L + 2] = -payload_mass_kg * gravity
    resid = float(np.linalg.norm((F0 + C.T @ lam)[L:]))
    Kc = np.zeros((ny, ny))
    Dc = np.zeros((ny, ny))
    groups: dict = {}
    for i in range(n):
        s = slice(3 * i, 3 * i + 3)
        Kc[s, s] = kp[i] + kpc[i].sum(axis=0)
        Dc[s, s] = kd[i] + kdc[i].sum(axis=0)
        key = float(tau[i])
        Kt, Dt = groups.setdefault(key, (np.zeros((ny, ny)), np.zeros((ny, ny))))
        for j in range(n):
            if j != i:
                Kt[s, 3 * j:3 * j + 3] += kpc[i, j]
                Dt[s, 3 * j:3 * j + 3] += kdc[i, j]
    N = sla.null_space(C)
    k = N.shape[1]
    Mr = N.T @ M @ N
    Kr = N.T @ Kc @ N + sum((T[i] / (2.0 * ls[i])) * (N.T @ Hs[i] @ N) for i in range(n))
    Dr = N.T @ Dc @ N
    Minv = np.linalg.inv(Mr)
    A0 = np.zeros((2 * k, 2 * k))
    A0[:k, k:] = np.eye(k)
    A0[k:, :k] = -Minv @ Kr
    A0[k:, k:] = -Minv @ Dr
    As, taus = [], []
    for key, (Kt, Dt) in sorted(groups.items()):
        A = np.zeros((2 * k, 2 * k))
        A[k:, :k] = Minv @ (N.T @ Kt @ N)
        A[k:, k:] = Minv @ (N.T @ Dt @ N)
        if not np.any(A):
            continue
        if key <= 0:
            A0 = A0 + A
        else:
            As.append(A)
            taus.append(key)
    if integral_gains is None:
        return WholeSystem(A0, As, taus, N, rigid, resid)
    KI = np.zeros((L, L))
    for i, Ki in enumerate(np.asarray(integral_gains, float)):
        KI[3 * i:3 * i + 3, 3 * i:3 * i + 3] = Ki
    Nq = N[:L]
    # The integrators Z (3n) act on the motion only through N_q^T K_I Z: the part of Z in the
    # null space of N_q^T K_I (integrator forces the cable tensions take up, n - 3 of them for
    # a point mass, n - 6 for a rigid payload) never moves anything and would be an exact
    # eigenvalue 0. The minimal realisation keeps W = Q^T Z, Q an orthonormal basis of the
    # range of K_I^T N_q: W' = -Q^T N_q z and N_q^T K_I Z = (N_q^T K_I Q) W exactly.
    Q = sla.orth(KI.T @ Nq)
    r_int = Q.shape[1]
    if r_int == 0:                                    # (no integral action at all)
        return WholeSystem(A0, As, taus, N, rigid, resid)
    big = np.zeros((r_int + 2 * k, r_int + 2 * k))
    big[:r_int, r_int:r_int + k] = -Q.T @ Nq          # W' = -Q^T (drone rows of N z)
    big[r_int:, r_int:] = A0
    big[r_int + k:, :r_int] = Minv @ (Nq.T @ KI @ Q)  # + N_q^T K_I Q W on the drone rows
    pad = [np.pad(A, ((r_int, 0), (r_int, 0))) for A in As]
    return WholeSystem(big, pad, taus, N, rigid, resid, r_int)


def integral_gains(controller, ki_per_s: float | None) -> np.ndarray | None:
    """``K_I,i = ki K_p,i`` (n, 3, 3) for ``controller.model: integral`` (the simulator's law,
    ``ki`` its ``--ki``), None for a PD controller (or ``ki`` None)."""
    if getattr(controller, "model", "pd") != "integral" or ki_per_s is None:
        return None
    return float(ki_per_s) * np.asarray(controller.kp, float)
