"""The linear delay system of seed chapter 7, eqs. 7.22-7.25.

State per drone ``[qt_i - q*_i; d/dt qt_i]`` (position error about the equilibrium, then
velocity), stacked over drones: index ``6 i + k`` is drone i's position axis k and
``6 i + 3 + k`` its velocity axis k, so the state has 6n entries.

Velocity row of drone i (eq. 7.24 / 7.25)::

    d/dt v_i = M_i^{-1} [ -(K_p_i + sum_j K_p_ij) x_i - (K_d_i + sum_j K_d_ij) v_i
                          + sum_j K_p_ij x_j(t - h) + sum_j K_d_ij v_j(t - h) ]

with ``M_i = m_i I`` in the physical convention (the default) and ``M_i = I`` in the seed's
unit-mass convention (the matrices exactly as printed). The single worst-case delay is
``h = max_i T_i`` (as in the seed).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from formation_opt.core import InputError
from formation_opt.model import (
    CERTIFY_DRONE_KEYS,
    Controller,
    System,
    stiffness_matrix,
    system_from_dict,
)

PHYSICAL = "physical"
UNIT_MASS = "unit_mass"


@dataclass(frozen=True, eq=False)
class Gains:
    """The model's controller gains (control law 7.8) with the drone masses.

    A thin view: the gains *are* the model's :class:`formation_opt.model.Controller` (one set
    of shape rules, those of the system file); this adds the masses and names the delay system
    needs. Build it with :func:`gains_from_system` or, from arrays, :func:`make_gains`.

    Attributes
    ----------
    controller : formation_opt.model.Controller
        ``kp``, ``kd`` (n, 3, 3), ``kp_coupling``, ``kd_coupling`` (n, n, 3, 3), ``delay_s``
        (n,), ``graph`` (n, n).
    masses_kg : ndarray, shape (n,)
        Drone masses (used only by the physical convention).
    names : tuple of str
    """

    controller: Controller
    masses_kg: np.ndarray
    names: tuple[str, ...] = ()

    @property
    def n(self) -> int:
        return int(self.controller.kp.shape[0])

    @property
    def kp(self) -> np.ndarray:
        return self.controller.kp

    @property
    def kd(self) -> np.ndarray:
        return self.controller.kd

    @property
    def kp_coupling(self) -> np.ndarray:
        return self.controller.kp_coupling

    @property
    def kd_coupling(self) -> np.ndarray:
        return self.controller.kd_coupling

    @property
    def delay_s(self) -> np.ndarray:
        return self.controller.delay_s

    def with_delays(self, delay_s) -> Gains:
        """The same gains with every drone's delay replaced (a scalar or one per drone)."""
        d = np.array(np.broadcast_to(np.asarray(delay_s, float), (self.n,)))
        d.setflags(write=False)
        return Gains(replace(self.controller, delay_s=d), self.masses_kg, self.names)


@dataclass(frozen=True, eq=False)
class DelaySystem:
    """``x' = A1 x + A2 x(t - h)``.

    Attributes
    ----------
    A1, A2 : ndarray, shape (d, d)
    delay_s : float
        ``h``, the single (worst-case) delay.
    convention : str
        ``"physical"`` or ``"unit_mass"`` (or ``"custom"`` for user matrices).
    """

    A1: np.ndarray
    A2: np.ndarray
    delay_s: float
    convention: str = "custom"

    @property
    def dim(self) -> int:
        return int(self.A1.shape[0])


def _listed(x):
    return x.tolist() if isinstance(x, np.ndarray) else x


def make_gains(kp, kd, kp_coupling=None, kd_coupling=None, delay_s=0.0, masses_kg=None,
               graph=None, names=None) -> Gains:
    """:class:`Gains` from arrays, read with the system file's rules (a convenience for tests).

    The values go through :func:`formation_opt.model.system_from_dict` as a ``controller:``
    section, so every shape rule and check is the model's: ``kp``/``kd`` a scalar, a 3-vector
    (diagonal) or a 3x3 matrix shared by every drone, or one per drone (an n x 3 x 3 array, or
    an n x 3 array of diagonals when n != 3); ``kp_coupling``/``kd_coupling`` one scalar,
    3-vector or 3x3 matrix for every neighbour pair, scaled per pair by ``graph``.

    Parameters
    ----------
    kp, kd : array_like
    kp_coupling, kd_coupling : array_like, optional (default 0)
    delay_s : float or array_like, shape (n,)
    masses_kg : float or array_like, shape (n,), default 1
    graph : array_like, shape (n, n), optional
        Symmetric non-negative neighbour weights (default all-to-all).
    names : sequence of str, optional

    Raises
    ------
    InputError
        A value the system file would refuse (with the key of ``controller``).
    """
    n = None
    for cand in (kp, kd):
        a = np.asarray(cand, float)
        if a.ndim == 3 or (a.ndim == 2 and a.shape != (3, 3)):
            n = a.shape[0]
            break
    for cand in (masses_kg, delay_s, graph, names):
        if n is None and cand is not None and np.ndim(cand) >= 1:
            n = len(cand)
    if n is None:
        raise ValueError("n unknown: give per-drone gains, masses, delays, a graph or names")
    masses = np.broadcast_to(np.asarray(1.0 if masses_kg is None else masses_kg, float), (n,))
    names = list(names) if names is not None else [f"uav{i + 1}" for i in range(n)]
    ctrl = {"model": "pd", "kp": _listed(np.asarray(kp, float)),
            "kd": _listed(np.asarray(kd, float)),
            "kp_coupling": _listed(np.asarray(0.0 if kp_coupling is None else kp_coupling, float)),
            "kd_coupling": _listed(np.asarray(0.0 if kd_coupling is None else kd_coupling, float)),
            "delay": _listed(np.asarray(delay_s, float))}
    if graph is not None:
        ctrl["graph"] = _listed(np.asarray(graph, float))
    data = {"drones": [{"name": nm, "mass": float(m)} for nm, m in zip(names, masses)],
            "controller": ctrl}
    system = system_from_dict(data, "<make_gains>", require_payload=False,
                              require_drone=CERTIFY_DRONE_KEYS)
    return gains_from_system(system)


def gains_from_system(system: System, delay_s: float | None = None) -> Gains:
    """The :class:`Gains` of a loaded :class:`formation_opt.System` (its own Controller).

    Parameters
    ----------
    system : formation_opt.System
    delay_s : float, optional
        Overrides every drone's delay (``--delay``); must be finite and >= 0.

    Raises
    ------
    InputError
        The file has no controller section, a drone has no mass, or the delay is negative /
        not finite.
    """
    if not getattr(system, "has_controller", True):
        raise InputError("missing (required: controller gains kp, kd, kp_coupling, kd_coupling, delay)",
                         source=system.source, key="controller")
    masses = np.array(system.masses_kg, float)
    for i in np.flatnonzero(~np.isfinite(masses)):
        raise InputError("missing (required: the delay system's velocity rows are divided by the "
                         "drone's mass)", source=system.source, key=f"drones[{i}].mass")
    gains = Gains(system.controller, masses, tuple(system.names))
    if delay_s is not None:
        if not np.isfinite(delay_s) or delay_s < 0:
            raise InputError(f"expected a finite delay >= 0 in seconds, got {delay_s!r}", key="--delay")
        gains = gains.with_delays(float(delay_s))
    return gains


def _split(L: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A coupled matrix ``L`` (3n x 3n) as its per-drone blocks ``D`` and the rest ``-C``."""
    D = np.zeros_like(L)
    for i in range(n):
        D[3 * i:3 * i + 3, 3 * i:3 * i + 3] = L[3 * i:3 * i + 3, 3 * i:3 * i + 3]
    return D, D - L


def delay_matrices(gains: Gains, unit_mass: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Matrices ``A1`` (eqs. 7.23-7.24) and ``A2`` (eq. 7.25), from the model's stiffness.

    With ``L_p`` = :func:`formation_opt.model.stiffness_matrix` of the controller (the eq. 8.2
    matrix, ``(L_p x)_i = K_p_i x_i + sum_j K_p_ij (x_i - x_j)``) and ``L_d`` the same matrix
    of the damping gains, each split into its per-drone blocks ``D`` and the coupling ``-C``
    (``L = D - C``), the velocity rows are ``v' = M^-1 (-D_p x - D_d v + C_p x(t-h) + C_d
    v(t-h))``. At zero delay ``A1 + A2`` has the velocity-position block ``-M^-1 L_p``.

    Parameters
    ----------
    gains : Gains
    unit_mass : bool
        True: the seed's matrices as printed (no masses). False: velocity rows of drone i
        divided by ``m_i`` (physical).

    Returns
    -------
    A1, A2 : ndarray, shape (6n, 6n)
    """
    n = gains.n
    c = gains.controller
    Dp, Cp = _split(stiffness_matrix(c), n)
    Dd, Cd = _split(stiffness_matrix(replace(c, kp=c.kd, kp_coupling=c.kd_coupling)), n)
    minv = np.ones(n) if unit_mass else 1.0 / np.asarray(gains.masses_kg, float)
    Minv = np.repeat(minv, 3)[:, None]
    pos = (np.arange(n)[:, None] * 6 + np.arange(3)[None, :]).ravel()   # state index of x_i
    vel = pos + 3                                                       # and of v_i
    A1 = np.zeros((6 * n, 6 * n))
    A2 = np.zeros((6 * n, 6 * n))
    A1[pos, vel] = 1.0
    A1[np.ix_(vel, pos)] = -Minv * Dp
    A1[np.ix_(vel, vel)] = -Minv * Dd
    A2[np.ix_(vel, pos)] = Minv * Cp
    A2[np.ix_(vel, vel)] = Minv * Cd
    return A1, A2


def delay_system(gains: Gains, unit_mass: bool = False, delay_s: float | None = None) -> DelaySystem:
    """The :class:`DelaySystem` with the worst-case delay ``max_i T_i`` (or ``delay_s``)."""
    A1, A2 = delay_matrices(gains, unit_mass)
    h = float(np.max(gains.delay_s)) if delay_s is None else float(delay_s)
    return DelaySystem(A1, A2, h, UNIT_MASS if unit_mass else PHYSICAL)


def integral_delay_matrices(gains: Gains, integral_gains, unit_mass: bool = False
                            ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`delay_matrices` with the integrators of ``controller.model: integral``.

    State ``[Z; x]`` (3n + 6n): ``Z_i' = E_i = -x_i`` (the position error about the
    equilibrium, reference fixed) and ``K_I,i Z_i`` added to drone i's force, so its velocity
    rows get ``M_i^-1 K_I,i Z_i`` (the simulator's law, ``K_I,i = ki K_p,i``). The delayed
    matrix only gains zero rows and columns: the integrators use each drone's own error.

    Parameters
    ----------
    gains : Gains
    integral_gains : array_like, shape (n, 3, 3)
        ``K_I,i``.
    unit_mass : bool

    Returns
    -------
    A1, A2 : ndarray, shape (9n, 9n)
    """
    n = gains.n
    A1, A2 = delay_matrices(gains, unit_mass)
    minv = np.ones(n) if unit_mass else 1.0 / np.asarray(gains.masses_kg, float)
    KI = np.asarray(integral_gains, float)
    m = 3 * n
    B1 = np.zeros((m + 6 * n, m + 6 * n))
    B1[m:, m:] = A1
    for i in range(n):
        z = slice(3 * i, 3 * i + 3)
        pos = slice(m + 6 * i, m + 6 * i + 3)
        vel = slice(m + 6 * i + 3, m + 6 * i + 6)
        B1[z, pos] = -np.eye(3)
        B1[vel, z] = minv[i] * KI[i]
    return B1, np.pad(A2, ((m, 0), (m, 0)))
