"""Forward statics: the rest state a team settles at for given references.

The formation solver answers the inverse question (which references give a wanted payload pose).
Here the references are given (an optimised formation, a hand-picked one, or nominal references
flown by a team whose cable lengths, masses, attachment points or gains are a little off) and the
equilibrium is computed: drone and payload positions, the payload orientation, tensions (slack
cables allowed, with zero tension) and hover power.

Equations (``docs/model.md``), with the controller's weight feed-forward using the *nominal* drone
masses ``m0_i`` while the true masses are ``m_i``::

    pd:        -(L (q - q_ref))_i + (m0_i - m_i) g z - T_i c_i / l_i = 0      (3 per drone)
    integral:   q_i - q_ref_i = 0                                          (integral action)
    payload:    sum_i T_i c_i / l_i - m_L g z = 0
    moment:     sum_i (R r_i) x (T_i c_i / l_i) = 0                         (rigid payload only)
    cable i:    (|c_i|^2 - l_i^2) / (2 l_i) = 0 when taut,  T_i = 0 when slack

They are solved by a damped Newton method, vectorised over a batch of cases (Monte Carlo studies
evaluate thousands at once), with an active set for slack cables: a taut cable whose tension comes
out negative is released, a slack cable that would be stretched is made taut, until both hold.
The payload orientation is ``R = R0 exp([phi]x)`` with the body rotation vector ``phi`` as
unknown. Newton's Jacobian is taken by forward differences of the residual, which the batch
evaluates in one call; convergence is judged on the residual itself (1e-9 N / 1e-9 m), not on
the step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import InputError, Status
from ._physics import E_Z, stiffness_matrix
from ._system import System

RESIDUAL_TOL = 1e-9      # N for forces, N m for moments, m for positions and cable lengths
MAX_NEWTON = 60
MAX_ACTIVE_SET = 8
CHUNK_ROWS = 16384  # cases x unknowns per Newton batch (the Jacobian batch is that x unknowns)


@dataclass(frozen=True)
class StaticsParams:
    """Per-case physical parameters (the truth), broadcast over a batch of ``B`` cases.

    Every field is optional; ``None`` means the system's nominal value. The controller always uses
    the nominal drone masses for its weight feed-forward and the given (or nominal) stiffness.

    Attributes
    ----------
    cable_lengths_m : array, shape (B, n) or (n,)
    drone_masses_kg : array, shape (B, n) or (n,)
    payload_mass_kg : array, shape (B,) or scalar
    attachments_m : array, shape (B, n, 3) or (n, 3)
        ``r_i`` in the payload frame.
    stiffness : array, shape (B, 3n, 3n) or (3n, 3n)
        The eq. 8.2 matrix ``L`` of the gains actually flown.
    """

    cable_lengths_m: np.ndarray | None = None
    drone_masses_kg: np.ndarray | None = None
    payload_mass_kg: np.ndarray | float | None = None
    attachments_m: np.ndarray | None = None
    stiffness: np.ndarray | None = None


@dataclass(frozen=True)
class Equilibria:
    """Rest states of a batch of ``B`` cases (one case: ``B = 1``, see :meth:`case`).

    Attributes
    ----------
    success : ndarray of bool, shape (B,)
    status : ndarray of str, shape (B,)
        ``Status`` values: ``optimal`` (converged, residual within 1e-9), ``not_converged``.
    message : str
        A one-line summary of the batch.
    positions_m : ndarray, shape (B, n, 3)
    payload_position_m : ndarray, shape (B, 3)
    payload_rotation : ndarray, shape (B, 3, 3)
    tensions_n : ndarray, shape (B, n)
    slack : ndarray of bool, shape (B, n)
    thrusts_n : ndarray, shape (B, n, 3)
        The thrust each drone produces at rest, ``m_i g z + T_i c_i / l_i``.
    power_w : ndarray, shape (B, n)
        ``xi_i ||mu_i||^1.5``.
    residual : ndarray, shape (B,)
        Largest absolute residual of the equations at the answer.
    n_iterations : int
        Newton iterations of the slowest case.
    """

    success: np.ndarray
    status: np.ndarray
    message: str
    positions_m: np.ndarray
    payload_position_m: np.ndarray
    payload_rotation: np.ndarray
    tensions_n: np.ndarray
    slack: np.ndarray
    thrusts_n: np.ndarray
    power_w: np.ndarray
    residual: np.ndarray
    n_iterations: int

    def case(self, k: int = 0) -> dict:
        """Case ``k`` as a plain dict (arrays of one case)."""
        return {f: getattr(self, f)[k] for f in ("success", "status", "positions_m",
                                                 "payload_position_m", "payload_rotation",
                                                 "tensions_n", "slack", "thrusts_n", "power_w",
                                                 "residual")}


def _broadcast(value, nominal: np.ndarray, batch: int, name: str) -> np.ndarray:
    nominal = np.asarray(nominal, float)
    arr = nominal if value is None else np.asarray(value, float)
    if arr.shape == nominal.shape:
        arr = np.broadcast_to(arr, (batch,) + nominal.shape)
    if arr.shape != (batch,) + nominal.shape:
        raise InputError(f"expected shape {nominal.shape} or {(batch,) + nominal.shape}, "
                         f"got {arr.shape}", key=name)
    if not np.all(np.isfinite(arr)):
        raise InputError("expected finite numbers", key=name)
    return arr


class _Case:
    """Parameters of a batch, in the shapes the residual wants."""

    def __init__(self, system: System, refs: np.ndarray, params: StaticsParams):
        n, B = system.n, refs.shape[0]
        self.n, self.B, self.g = n, B, system.gravity
        self.integral = system.controller.model == "integral"
        self.refs = refs
        self.l = _broadcast(params.cable_lengths_m, system.cable_lengths_m, B, "cable_lengths_m")
        self.m = _broadcast(params.drone_masses_kg, system.masses_kg, B, "drone_masses_kg")
        self.mL = _broadcast(params.payload_mass_kg, np.asarray(system.payload.mass_kg), B,
                             "payload_mass_kg")
        self.r = _broadcast(params.attachments_m, system.payload.attachments_m, B, "attachments_m")
        self.L = _broadcast(params.stiffness, stiffness_matrix(system.controller), B, "stiffness")
        for name, arr in (("cable_lengths_m", self.l), ("drone_masses_kg", self.m),
                          ("payload_mass_kg", self.mL)):
            if np.any(arr <= 0):
                raise InputError(f"expected positive values, got min {arr.min():.4g}", key=name)
        self.m0 = system.masses_kg
        self.xi = system.power_coeffs
        self.rigid = bool(np.any(np.abs(self.r) > 0))
        self.dim = 4 * n + (6 if self.rigid else 3)

    def take(self, idx: np.ndarray) -> _Case:
        out = object.__new__(_Case)
        out.__dict__.update(self.__dict__)
        for k in ("refs", "l", "m", "mL", "r", "L"):
            setattr(out, k, getattr(self, k)[idx])
        out.B = len(idx)
        return out

    def unpack(self, X: np.ndarray):
        n = self.n
        q = X[:, :3 * n].reshape(-1, n, 3)
        qL = X[:, 3 * n:3 * n + 3]
        phi = X[:, 3 * n + 3:3 * n + 6] if self.rigid else None
        T = X[:, -n:]
        return q, qL, phi, T

    def geometry(self, X: np.ndarray, R0: np.ndarray):
        q, qL, phi, T = self.unpack(X)
        if phi is None:
            R = R0
        else:
            # imported here so that import formation_opt.model stays light
            from scipy.spatial.transform import Rotation

            R = R0 @ Rotation.from_rotvec(phi).as_matrix()
        p = qL[:, None, :] + np.einsum("bij,bkj->bki", R, self.r)
        return q, qL, R, T, p, q - p

    def residual(self, X: np.ndarray, R0: np.ndarray, slack: np.ndarray) -> np.ndarray:
        """Residuals, shape (B, dim); ``X`` and ``R0`` batched like the parameters."""
        n, g = self.n, self.g
        q, qL, R, T, p, c = self.geometry(X, R0)
        f = T[:, :, None] * c / self.l[:, :, None]                       # cable force on payload
        if self.integral:
            r_drone = (q - self.refs).reshape(-1, 3 * n)
        else:
            spring = np.einsum("bij,bj->bi", self.L, (q - self.refs).reshape(-1, 3 * n))
            weight = ((self.m0[None, :] - self.m) * g)[:, :, None] * E_Z
            r_drone = -spring + (weight - f).reshape(-1, 3 * n)
        parts = [r_drone, f.sum(axis=1) - self.mL[:, None] * g * E_Z]
        if self.rigid:
            arm = np.einsum("bij,bkj->bki", R, self.r)
            parts.append(np.cross(arm, f).sum(axis=1))
        cab = (np.einsum("bki,bki->bk", c, c) - self.l ** 2) / (2 * self.l)
        parts.append(np.where(slack, T, cab))
        return np.concatenate(parts, axis=1)


def _initial_guess(case: _Case, R0: np.ndarray) -> np.ndarray:
    n = case.n
    share = (case.mL * case.g / n)[:, None] * np.ones((1, n))
    q = case.refs.copy()
    if not case.integral:   # sag by the vertical spring: k_z dz = T
        kz = np.einsum("bii->bi", case.L)[:, 2::3]
        q[:, :, 2] -= share / kz
    arm = np.einsum("bij,bkj->bki", R0, case.r)
    qL = (q - arm).mean(axis=1) - np.stack([np.zeros(case.B), np.zeros(case.B),
                                            case.l.mean(axis=1)], axis=1)
    parts = [q.reshape(case.B, -1), qL]
    if case.rigid:
        parts.append(np.zeros((case.B, 3)))
    parts.append(share)
    return np.concatenate(parts, axis=1)


def _newton(case: _Case, X: np.ndarray, R0: np.ndarray, slack: np.ndarray):
    """Damped Newton on the whole batch; returns X, max-abs residual, iterations."""
    B, N = X.shape
    F = case.residual(X, R0, slack)
    norm = np.abs(F).max(axis=1)
    big = case.take(np.repeat(np.arange(B), N))
    R0_big = np.repeat(R0, N, axis=0)
    slack_big = np.repeat(slack, N, axis=0)
    it = 0
    while it < MAX_NEWTON:
        active = norm > RESIDUAL_TOL
        if not active.any():
            break
        it += 1
        h = 1e-7 * np.maximum(1.0, np.abs(X))                       # (B, N)
        Xp = np.repeat(X, N, axis=0)
        Xp[np.arange(B * N), np.tile(np.arange(N), B)] += h.reshape(-1)
        Fp = big.residual(Xp, R0_big, slack_big).reshape(B, N, N)    # [b, column k, row]
        J = np.transpose((Fp - F[:, None, :]) / h[:, :, None], (0, 2, 1))
        try:
            step = np.linalg.solve(J, -F[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            step = np.stack([np.linalg.lstsq(J[b], -F[b], rcond=None)[0] for b in range(B)])
        step[~active] = 0.0
        alpha = np.ones(B)
        for _ in range(12):                                          # backtracking per case
            Xn = X + alpha[:, None] * step
            Fn = case.residual(Xn, R0, slack)
            nn = np.abs(Fn).max(axis=1)
            bad = active & ~(nn < norm) & (alpha > 1e-3)
            if not bad.any():
                break
            alpha[bad] *= 0.5
        ok = ~active | (nn < norm) | (alpha <= 1e-3)
        X = np.where(ok[:, None], Xn, X)
        F = np.where(ok[:, None], Fn, F)
        norm = np.where(ok, nn, norm)
    return X, norm, it


def check_statically_determinate(system: System) -> None:
    """Refuse ``model: integral`` teams whose rest state this model cannot determine.

    Integral action holds every drone on its reference, so the payload hangs from fixed points:
    its pose has 6 degrees of freedom (3 for a point mass), and with more taut cables than that
    the tensions are statically indeterminate (they depend on the cables' elasticity, which the
    rigid-cable model leaves out): Newton's Jacobian is singular and no rest state is found (a
    30-drone ring: every formation "did not settle", a failure study reported shifts of 282 km).

    Raises
    ------
    InputError
        With the key ``controller.model``.
    """
    dof = 3 if system.payload.is_point_mass else 6
    if system.controller.model == "integral" and system.n > dof:
        raise InputError(
            f"forward statics (compare, Monte Carlo and drone-failure studies) cannot settle "
            f"{system.n} drones with model 'integral': they hold their references, and more than "
            f"{dof} taut cables to a {'point-mass' if dof == 3 else 'rigid'} payload are "
            f"statically indeterminate (the tensions depend on cable elasticity, which the model "
            f"leaves out); give the drones' gains with model 'pd', or use at most {dof} drones",
            source=system.source, key="controller.model")


def forward_statics(system: System, references_m, params: StaticsParams | None = None, *,
                    initial_rotation=None, initial_guess: dict | None = None) -> Equilibria:
    """The equilibrium reached when drones fly to ``references_m``.

    Parameters
    ----------
    system : System
        Nominal system: controller gains and model (``pd`` or ``integral``), the nominal masses
        used for the weight feed-forward, and the defaults of every parameter.
    references_m : array_like, shape (n, 3) or (B, n, 3)
        Commanded references per case.
    params : StaticsParams, optional
        The true parameters per case (perturbed cable lengths, masses, attachments, gains).
    initial_rotation : array_like, shape (3, 3) or (B, 3, 3), optional
        Payload orientation to start from (default: level).
    initial_guess : dict, optional
        ``positions_m`` (n, 3), ``payload_position_m`` (3,), ``tensions_n`` (n,): a known nearby
        rest state (for example the planned formation); broadcast over the batch.

    Returns
    -------
    Equilibria
        Every case is checked on the residual of the equations, not on Newton's steps.
    """
    if not isinstance(system, System):
        raise InputError(f"expected a System, got {type(system).__name__}", key="system")
    refs = np.asarray(references_m, float)
    if refs.ndim == 2:
        refs = refs[None]
    if refs.ndim != 3 or refs.shape[1:] != (system.n, 3):
        raise InputError(f"expected references of shape ({system.n}, 3) or (B, {system.n}, 3), "
                         f"got {np.shape(references_m)}", key="references_m")
    if not np.all(np.isfinite(refs)):
        raise InputError("expected finite references", key="references_m")
    check_statically_determinate(system)
    params = params or StaticsParams()
    ndims = {"cable_lengths_m": 1, "drone_masses_kg": 1, "payload_mass_kg": 0, "attachments_m": 2,
             "stiffness": 2}
    sizes = {refs.shape[0]} | {np.shape(getattr(params, k))[0] for k, d in ndims.items()
                               if getattr(params, k) is not None and np.ndim(getattr(params, k)) > d}
    if len(sizes - {1}) > 1:
        raise InputError(f"batch sizes disagree: {sorted(sizes)}", key="params")
    refs = np.broadcast_to(refs, (max(sizes),) + refs.shape[1:]).copy()
    case = _Case(system, refs, params)
    B, n = case.B, case.n
    R0 = np.eye(3) if initial_rotation is None else np.asarray(initial_rotation, float)
    R0 = np.broadcast_to(R0, (B, 3, 3)).copy()
    X = _initial_guess(case, R0)
    if initial_guess is not None:
        X[:, :3 * n] = np.asarray(initial_guess["positions_m"], float).reshape(1, -1)
        X[:, 3 * n:3 * n + 3] = np.asarray(initial_guess["payload_position_m"], float)
        X[:, -n:] = np.asarray(initial_guess["tensions_n"], float)
    chunk = max(16, CHUNK_ROWS // case.dim)
    parts = [_solve_chunk(case.take(np.arange(a, min(a + chunk, B))), R0[a:a + chunk],
                          X[a:a + chunk]) for a in range(0, B, chunk)]
    out = {k: np.concatenate([pt[k] for pt in parts]) for k in parts[0] if k != "iterations"}
    iters = max(pt["iterations"] for pt in parts)
    ok, norm = out["success"], out["residual"]
    status = np.where(ok, Status.OPTIMAL.value, Status.NOT_CONVERGED.value)
    msg = (f"{int(ok.sum())} of {B} cases at rest (residual <= {RESIDUAL_TOL:g})"
           if B > 1 else ("at rest" if ok[0] else f"not converged (residual {norm[0]:.3g})"))
    return Equilibria(status=status, message=msg, n_iterations=iters, **out)


def _solve_chunk(case: _Case, R0: np.ndarray, X: np.ndarray) -> dict:
    """Newton plus the slack active set on one chunk of the batch."""
    n = case.n
    slack = np.zeros((case.B, n), bool)
    iters = 0
    for _ in range(MAX_ACTIVE_SET):
        X, norm, it = _newton(case, X, R0, slack)
        iters = max(iters, it)
        q, qL, R, T, p, c = case.geometry(X, R0)
        stretch = np.linalg.norm(c, axis=2) - case.l
        release = ~slack & (T < -1e-9)
        tighten = slack & (stretch > 1e-9)
        if not (release | tighten).any():
            break
        slack = (slack | release) & ~tighten
        X[:, -n:] = np.where(slack, 0.0, np.maximum(X[:, -n:], 0.0))
    q, qL, R, T, p, c = case.geometry(X, R0)
    f = T[:, :, None] * c / case.l[:, :, None]
    thrust = (case.m * case.g)[:, :, None] * E_Z + f
    power = case.xi[None, :] * np.linalg.norm(thrust, axis=2) ** 1.5
    ok = (norm <= RESIDUAL_TOL) & np.isfinite(norm) & np.all(T >= -1e-9, axis=1)
    ok &= np.all(np.linalg.norm(c, axis=2) <= case.l + 1e-9, axis=1)
    return {"success": ok, "positions_m": q, "payload_position_m": qL, "payload_rotation": R,
            "tensions_n": T, "slack": slack, "thrusts_n": thrust, "power_w": power,
            "residual": norm, "iterations": iters}
