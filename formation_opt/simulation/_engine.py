"""The closed loop: MuJoCo integrates the bodies and cables, this module flies the drones.

Each control step (period ``1 / rate_hz``) every drone applies the chapter-7 outer loop (law
7.8, world frame, z up)::

    u_i = m_i g z + K_p_i E_i + K_d_i D_i
          + sum_j [K_p_ij (E_i - E_j(t - T_i)) + K_d_ij (D_i - D_j(t - T_i))]   (+ m_i a_ref_i)

with ``E_i = q_ref_i - q_i`` and ``D_i = -q_i'`` (feed-forward ``none``) or ``v_ref_i - q_i'``
(``velocity``; ``velocity_acceleration`` also adds ``m_i a_ref_i``). Drone i sees its
neighbours' transmitted ``E_j, D_j`` delayed by its own ``T_i`` (a history buffer at the
control rate, the delay rounded to whole control steps; before the start the initial values
are held). ``model: integral`` adds ``K_I_i int E_i dt`` with ``K_I_i = ki K_p_i``. The command
is saturated in norm at ``max_thrust`` and optionally passed through a first-order lag before
it is applied as an external force at the drone's centre of mass.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..core import InputError
from ..model import FEEDFORWARD, System
from ._mjcf import build_mjcf
from ._references import References

MAX_DRONE_STEPS = 10_000_000   # control steps x drones kept in memory (about 2 GB of arrays)


@dataclass(frozen=True)
class SimOptions:
    """Options of :func:`simulate` (the CLI's flags).

    Attributes
    ----------
    rate_hz : float
        Control rate (default 500 Hz).
    substeps : int
        Physics steps per control step (default 2: a 1 ms MuJoCo step at 500 Hz).
    feedforward : str or None
        ``none | velocity | velocity_acceleration``; None: the mission's
        ``controller.feedforward``.
    delay_s : float or None
        One delay for every drone; None: the mission's ``T_i``.
    hold_s : float
        Extra time after the last reference, holding it (default 2 s).
    noise_m : float
        Standard deviation of white noise on each measured drone position (m).
    perturb_m : float
        Each drone starts this far from its formation position, in a random direction (kept
        within its cable's reach).
    seed : int
        Seeds the noise and the perturbation.
    wind_n : tuple of 3 floats
        Constant force on the payload's centre of mass (N, world frame).
    thrust_lag_s : float
        Time constant of a first-order lag between the commanded and the applied thrust
        (0: none).
    ki_per_s : float
        Integral gain ratio for ``model: integral`` (``K_I = ki K_p``).
    slack_tension_n : float
        A cable whose tension is below this is counted as slack.
    slack_min_s : float
        A slack interval shorter than this is a blip, counted but not judged (a cable
        snapping taut again; the start is pre-stretched, see :func:`pretension`).
    """

    rate_hz: float = 500.0
    substeps: int = 2
    feedforward: str | None = None
    delay_s: float | None = None
    hold_s: float = 2.0
    noise_m: float = 0.0
    perturb_m: float = 0.0
    seed: int = 0
    wind_n: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thrust_lag_s: float = 0.0
    ki_per_s: float = 1.0
    slack_tension_n: float = 1e-3
    slack_min_s: float = 0.005

    def validate(self) -> None:
        """Raise :class:`InputError` naming the option for a value out of range."""
        def finite(name, v, lo=None, hi=None, strict=False):
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"expected a finite number, got {v!r}", key=name)
            if lo is not None and (v <= lo if strict else v < lo):
                raise InputError(f"expected {'>' if strict else '>='} {lo:g}, got {v:g}", key=name)
            if hi is not None and v > hi:
                raise InputError(f"expected <= {hi:g}, got {v:g}", key=name)
        finite("--rate-hz", self.rate_hz, 10.0, 20000.0)
        if not isinstance(self.substeps, int) or not 1 <= self.substeps <= 100:
            raise InputError(f"expected an integer 1..100, got {self.substeps!r}", key="--substeps")
        if self.feedforward is not None and self.feedforward not in FEEDFORWARD:
            raise InputError(f"expected one of {', '.join(FEEDFORWARD)}, got {self.feedforward!r}",
                             key="--controller")
        if self.delay_s is not None:
            finite("--delay", self.delay_s, 0.0, 10.0)
        finite("--hold-s", self.hold_s, 0.0, 3600.0)
        finite("--noise-m", self.noise_m, 0.0, 1.0)
        finite("--perturb-m", self.perturb_m, 0.0, 10.0)
        finite("--thrust-lag-s", self.thrust_lag_s, 0.0, 10.0)
        finite("--ki", self.ki_per_s, 0.0, 1000.0)
        finite("slack_tension_n", self.slack_tension_n, 0.0)
        finite("slack_min_s", self.slack_min_s, 0.0)
        if len(self.wind_n) != 3:
            raise InputError(f"expected three numbers FX,FY,FZ, got {self.wind_n!r}", key="--wind-n")
        for w in self.wind_n:
            finite("--wind-n", w, -1e5, 1e5)


@dataclass(frozen=True, eq=False)
class SimRun:
    """Raw time series of one simulation, sampled at the control rate.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
    drones_m, drones_mps : ndarray, shape (K, n, 3)
        Drone positions and velocities (true, not the noisy measurement).
    thrust_n : ndarray, shape (K, n, 3)
        Thrust applied to each drone during the step that starts at ``t``.
    thrust_cmd_norm_n : ndarray, shape (K, n)
        Norm of the commanded thrust before saturation.
    tension_n : ndarray, shape (K, n)
        Cable tensions (from the tendon-limit constraint forces).
    cable_length_m : ndarray, shape (K, n)
        Distance drone to attachment point.
    payload_m : ndarray, shape (K, 3)
    payload_quat : ndarray, shape (K, 4)
        Payload pose ``[w, x, y, z]``.
    ref_m : ndarray, shape (K, n, 3)
        The commanded references.
    completed : bool
        False when the integration blew up (NaN or a MuJoCo instability warning); the series
        stop at ``t_s[-1]``.
    """

    t_s: np.ndarray
    drones_m: np.ndarray
    drones_mps: np.ndarray
    thrust_n: np.ndarray
    thrust_cmd_norm_n: np.ndarray
    tension_n: np.ndarray
    cable_length_m: np.ndarray
    payload_m: np.ndarray
    payload_quat: np.ndarray
    ref_m: np.ndarray
    completed: bool
    feedforward: str
    delay_steps: np.ndarray
    wall_time_s: float
    engine_version: str


def _gain_matrices(system: System):
    """Block matrices of law 7.8: ``u = G [E; D] - N [E_delayed; D_delayed]`` (flattened)."""
    c = system.controller
    n = system.n
    G = np.zeros((3 * n, 6 * n))
    N = np.zeros((3 * n, 6 * n))
    for i in range(n):
        r = slice(3 * i, 3 * i + 3)
        G[r, 3 * i:3 * i + 3] = c.kp[i] + c.kp_coupling[i].sum(axis=0)
        G[r, 3 * n + 3 * i:3 * n + 3 * i + 3] = c.kd[i] + c.kd_coupling[i].sum(axis=0)
        for j in range(n):
            if j != i:
                N[r, 3 * j:3 * j + 3] = c.kp_coupling[i, j]
                N[r, 3 * n + 3 * j:3 * n + 3 * j + 3] = c.kd_coupling[i, j]
    return G, N


def initial_drones(system: System, refs: References, perturb_m: float,
                   rng: np.random.Generator) -> np.ndarray:
    """Formation start positions, each moved about ``perturb_m`` in a random direction.

    The moved drone is put back on the sphere of its cable's length about its attachment
    point, so every cable starts taut (a perturbed formation, not a dropped payload).
    """
    from ..model import attachment_points, quat_to_matrix

    q = np.array(refs.start_drones_m, float)
    if perturb_m > 0:
        d = rng.normal(size=q.shape)
        q = q + perturb_m * d / np.linalg.norm(d, axis=1, keepdims=True)
        p = attachment_points(system, refs.start_payload_m, quat_to_matrix(refs.start_payload_quat))
        c = q - p
        L = np.linalg.norm(c, axis=1)
        q = p + c * (system.cable_lengths_m / L)[:, None]
    return q


def pretension(model, data, tension_n: np.ndarray, n_iter: int = 3) -> np.ndarray:
    """Stretch each cable to the length at which MuJoCo's soft limit carries ``tension_n``.

    MuJoCo's tendon limit is a soft constraint: at rest (zero velocity, the loads balanced)
    its row's force is ``f = K imp s / R`` for a stretch ``s`` past the limit (from the
    reference acceleration ``a_ref = -B v - K imp r``, ``r = -s``, and ``f = (A + R)^-1
    (a_ref - a_0)`` with ``a_0 = -A f``), so a cable that starts exactly at its length
    carries nothing: its row is inactive for the first physics step, the payload falls for
    that step, and the limit then engages with a jolt (about twice the static tension). Each
    drone is moved out along its cable by ``s_i = R_i T_i / (K_i imp_i)`` (about 0.1-1 um
    under the bundled loads), read from MuJoCo's own ``efc_KBIP`` and ``efc_R``; three
    passes settle the dependence of ``imp`` and ``R`` on the configuration.

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        The model of :func:`build_mjcf` after ``mj_forward`` (drones ``drone<i>``, sites
        ``drone<i>`` and ``att<i>``, tendons ``cable<i>``); changed in place.
    tension_n : ndarray, shape (n,)
        The cables' tensions at the start (0: leave that cable alone).

    Returns
    -------
    ndarray, shape (n,)
        The stretches applied (m).
    """
    import mujoco

    n = len(tension_n)
    stretch = np.zeros(n)
    pull = np.asarray(tension_n, float) > 0
    if not pull.any():
        return stretch
    tid = np.array([model.tendon(f"cable{i}").id for i in range(n)])
    ten_of = np.full(model.ntendon, -1)
    ten_of[tid] = np.arange(n)
    qadr = np.array([model.jnt_qposadr[model.body_jntadr[model.body(f"drone{i}").id]]
                     for i in range(n)])
    ds = np.array([model.site(f"drone{i}").id for i in range(n)])
    at = np.array([model.site(f"att{i}").id for i in range(n)])
    c = data.site_xpos[ds] - data.site_xpos[at]
    u = c / np.linalg.norm(c, axis=1, keepdims=True)       # outward along each cable
    base = data.qpos[qadr[:, None] + np.arange(3)].copy() - (data.ten_length[tid]
                                                            - model.tendon_range[tid, 1])[:, None] * u
    LIMIT_TENDON = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)
    stretch[pull] = 1e-9                                    # enough to make the rows active
    for _ in range(n_iter):
        data.qpos[qadr[:, None] + np.arange(3)] = base + stretch[:, None] * u
        mujoco.mj_forward(model, data)
        rows = np.flatnonzero(data.efc_type == LIMIT_TENDON)
        cab = ten_of[data.efc_id[rows]]
        K, imp = data.efc_KBIP[rows, 0], data.efc_KBIP[rows, 2]
        new = np.zeros(n)
        new[cab] = data.efc_R[rows] * tension_n[cab] / (K * imp)
        stretch = np.where(pull, np.maximum(new, 1e-9), 0.0)
    data.qpos[qadr[:, None] + np.arange(3)] = base + stretch[:, None] * u
    mujoco.mj_forward(model, data)
    return stretch


def control_steps(system: System, refs: References, options: SimOptions) -> int:
    """Number of control steps of the flight; InputError (``--rate-hz``) above the memory cap."""
    span = refs.t_s[-1] + options.hold_s - refs.t_s[0]
    K = int(round(span * options.rate_hz)) + 1
    if K * system.n > MAX_DRONE_STEPS:
        raise InputError(f"{K:,} control steps x {system.n} drones exceed the cap of "
                         f"{MAX_DRONE_STEPS:,} drone-steps; lower --rate-hz to at most "
                         f"{int(MAX_DRONE_STEPS / system.n / max(span, 1e-9))} or simulate a "
                         "shorter flight", key="--rate-hz")
    return K


def simulate(system: System, refs: References, options: SimOptions = SimOptions(),
             *, initial_drones_m: np.ndarray | None = None,
             initial_payload_m: np.ndarray | None = None,
             initial_payload_quat: np.ndarray | None = None,
             ground_z_m: float | None = None) -> SimRun:
    """Fly ``refs`` in closed loop on MuJoCo.

    Parameters
    ----------
    system : System
        Drones, cables, payload (its inertia is required for a rigid payload), controller.
    refs : References
        What the drones are commanded, and where the flight starts.
    options : SimOptions
    initial_drones_m : ndarray, shape (n, 3), optional
        Overrides the start (default: the first formation, perturbed by ``perturb_m``).
    initial_payload_m, initial_payload_quat : ndarray, optional
        Override the payload's start pose.
    ground_z_m : float, optional
        A floor at this height the payload can rest on (see :func:`build_mjcf`).

    Returns
    -------
    SimRun
    """
    import mujoco

    from ..model import check_payload_inertia

    options.validate()
    check_payload_inertia(system, "the simulation", always=True)
    if tuple(refs.names) != tuple(system.names):
        raise InputError(f"references for drones {', '.join(refs.names)}, mission drones "
                         f"{', '.join(system.names)}", source=refs.source)
    n = system.n
    dt = 1.0 / options.rate_hz
    K = control_steps(system, refs, options)
    t = refs.t_s[0] + dt * np.arange(K)
    qref, vref, aref = refs.drones_at(t)
    ff = options.feedforward or system.controller.feedforward
    rng = np.random.default_rng(options.seed)
    noise = rng.normal(0.0, options.noise_m, (K, n, 3)) if options.noise_m > 0 else None

    q0 = initial_drones(system, refs, options.perturb_m, rng) if initial_drones_m is None \
        else np.asarray(initial_drones_m, float)
    p0 = refs.start_payload_m if initial_payload_m is None else np.asarray(initial_payload_m, float)
    quat0 = refs.start_payload_quat if initial_payload_quat is None else np.asarray(initial_payload_quat, float)
    xml = build_mjcf(system, q0, p0, quat0, timestep_s=dt / options.substeps,
                     ground_z_m=ground_z_m)
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hover3 = system.masses_kg[:, None] * system.gravity * np.array([0.0, 0.0, 1.0])
    pretension(model, data, np.linalg.norm(np.asarray(refs.start_thrust_n, float) - hover3, axis=1))

    bid = np.array([model.body(f"drone{i}").id for i in range(n)])
    pay = model.body("payload").id
    qadr = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in bid])
    vadr = np.array([model.jnt_dofadr[model.body_jntadr[b]] for b in bid])
    pq = model.jnt_qposadr[model.body_jntadr[pay]]
    # the drones' free joints are consecutive: strided views instead of copies per step
    assert np.all(np.diff(qadr) == 7) and np.all(np.diff(vadr) == 6) and np.all(np.diff(bid) == 1)
    q_view = data.qpos[qadr[0]:qadr[0] + 7 * n].reshape(n, 7)[:, :3]
    v_view = data.qvel[vadr[0]:vadr[0] + 6 * n].reshape(n, 6)[:, :3]
    p_view = data.qpos[pq:pq + 7]
    f_view = data.xfrc_applied[bid[0]:bid[0] + n, :3]
    tid = np.array([model.tendon(f"cable{i}").id for i in range(n)])
    ten_of = np.full(model.ntendon, -1)
    ten_of[tid] = np.arange(n)
    LIMIT_TENDON = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_TENDON)

    G, N = _gain_matrices(system)
    delay = system.controller.delay_s if options.delay_s is None else np.full(n, options.delay_s)
    dsteps = np.rint(np.asarray(delay) * options.rate_hz).astype(int)
    groups = []
    for d in np.unique(dsteps):
        rows = np.repeat(dsteps == d, 3)
        groups.append((int(d), np.where(rows[:, None], N, 0.0)))
    m = system.masses_kg
    hover = (m[:, None] * system.gravity * np.array([0.0, 0.0, 1.0])).ravel()
    umax = system.max_thrusts_n
    use_v = ff in ("velocity", "velocity_acceleration")
    use_a = ff == "velocity_acceleration"
    integral = system.controller.model == "integral"
    KI = options.ki_per_s * system.controller.kp
    if integral:   # start at the first formation's equilibrium: K_I I_0 = mu_i - m_i g z
        f0 = np.asarray(refs.start_thrust_n, float) - hover.reshape(n, 3)
        I = np.linalg.solve(KI, f0[:, :, None])[:, :, 0] if options.ki_per_s > 0 else np.zeros((n, 3))
    lag = 0.0 if options.thrust_lag_s <= 0 else 1.0 - math.exp(-dt / options.thrust_lag_s)
    data.xfrc_applied[pay, :3] = options.wind_n

    # Law 7.8 is linear in the state: with X = [E; D] = X_ref - [q_meas; v] the command is
    # u_k = U_k - G S_k + sum_d N_d S_(k-d), S = [q; v] the true state; everything known
    # beforehand (hover, the reference terms, their delayed copies, the acceleration
    # feed-forward, the noise) is U, computed for all steps at once. Delayed terms before the
    # start hold the initial values (index clipped at 0), as a history buffer would.
    Xref = np.concatenate([qref.reshape(K, -1), (vref if use_v else np.zeros_like(vref))
                           .reshape(K, -1)], axis=1)
    if noise is not None:                      # measured positions q + noise
        Xref[:, :3 * n] -= noise.reshape(K, -1)
    U = hover[None, :] + Xref @ G.T
    kidx = np.arange(K)
    for d, Nd in groups:
        U -= Xref[np.maximum(kidx - d, 0)] @ Nd.T
    if use_a:
        U += (m[None, :, None] * aref).reshape(K, -1)
    Ng = [(d, Nd) for d, Nd in groups if np.any(Nd)]
    Gm = -G

    S = np.empty((K, 6 * n))                   # true state per step: drones' q then v
    out_q = S[:, :3 * n].reshape(K, n, 3)
    out_v = S[:, 3 * n:].reshape(K, n, 3)
    out_u = np.empty((K, n, 3))
    out_un = np.empty((K, n))
    out_T = np.zeros((K, n))
    out_L = np.empty((K, n))
    out_pose = np.empty((K, 7))
    u_app = None
    completed = True
    qpos = data.qpos
    sub = options.substeps
    badqacc = mujoco.mjtWarning.mjWARN_BADQACC
    # without a floor every constraint row is a cable's length limit, its id the tendon's
    only_cables = ground_z_m is None and np.array_equal(tid, np.arange(n))
    ten_sl = slice(int(tid[0]), int(tid[0]) + n) if np.array_equal(np.diff(tid), np.ones(n - 1)) \
        else tid
    ten_length = data.ten_length
    CHECK = 50          # blow-up check every CHECK steps (NaN, MuJoCo's bad-acceleration warning)
    kk = K
    wall0 = time.perf_counter()
    for k in range(K):
        out_q[k] = q_view
        out_v[k] = v_view
        out_pose[k] = p_view
        out_L[k] = ten_length[ten_sl]
        if k and data.nefc:
            if only_cables:
                out_T[k - 1, data.efc_id] = data.efc_force
            else:
                mask = data.efc_type == LIMIT_TENDON
                out_T[k - 1, ten_of[data.efc_id[mask]]] = data.efc_force[mask]
        u = U[k] + Gm @ S[k]
        for d, Nd in Ng:
            u += Nd @ S[k - d if k >= d else 0]
        u = u.reshape(n, 3)
        if integral:
            u = u + np.einsum("iab,ib->ia", KI, I)
            I = I + (qref[k] - out_q[k] - (0.0 if noise is None else noise[k])) * dt
        un = np.sqrt(np.einsum("ij,ij->i", u, u))
        out_un[k] = un
        if (un > umax).any():
            over = un > umax
            u[over] *= (umax[over] / un[over])[:, None]
        if lag != 0.0 and u_app is not None:
            u = u_app + lag * (u - u_app)
        u_app = u
        out_u[k] = u
        f_view[:] = u
        mujoco.mj_step(model, data, nstep=sub)
        if k % CHECK == CHECK - 1 or k == K - 1:
            if not np.isfinite(qpos).all() or data.warning[badqacc].number:
                completed = False
                good = np.isfinite(out_q[:k + 1]).all(axis=(1, 2)) & np.isfinite(out_pose[:k + 1]).all(axis=1)
                kk = max(1, int(np.argmin(good)) if not good.all() else k)   # drop the last step
                break
    if completed and data.nefc:
        mask = data.efc_type == LIMIT_TENDON
        out_T[K - 1, ten_of[data.efc_id[mask]]] = data.efc_force[mask]
    wall = time.perf_counter() - wall0
    return SimRun(t_s=t[:kk], drones_m=out_q[:kk], drones_mps=out_v[:kk], thrust_n=out_u[:kk],
                  thrust_cmd_norm_n=out_un[:kk], tension_n=out_T[:kk], cable_length_m=out_L[:kk],
                  payload_m=out_pose[:kk, :3], payload_quat=out_pose[:kk, 3:], ref_m=qref[:kk],
                  completed=completed, feedforward=ff, delay_steps=dsteps, wall_time_s=wall,
                  engine_version=mujoco.__version__)
