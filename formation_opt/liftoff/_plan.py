"""Planned lift-off / set-down: the drones' motion, and the references that fly it.

The plan is first a motion of the drones (positions, velocities, accelerations) and of the
cable forces on the payload; the references the drones are commanded then follow from the
controller law inverted along that motion (:func:`formation_opt.trajectory.reference_errors`,
docs/model.md "In motion"), so the drone itself, not only its reference, arrives at rest
where its cable is exactly taut: a ``pd`` loop without feed-forward lags its reference by
about ``kd/kp`` and would still be moving there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import InputError
from ..model import System, attachment_points, rpy_to_matrix, stiffness_matrix
from ._geometry import closest_pair

# min-snap rest-to-rest law s(tau) and its first two derivatives
_S = np.array([0, 0, 0, 0, 35, -84, 70, -20], float)
SETTLE_WARN_M = 0.005  # largest reference change blended out at the end
SETTLE_INTEGRAL_M = 5e-4  # model integral: rest until the references are this close to the end
SETTLE_MAX_S = 60.0    # ... for at most this long


def _law(tau: np.ndarray):
    tau = np.clip(tau, 0.0, 1.0)
    c = _S
    d1 = np.polynomial.polynomial.polyder(c)
    d2 = np.polynomial.polynomial.polyder(d1)
    pv = np.polynomial.polynomial.polyval
    return pv(tau, c), pv(tau, d1), pv(tau, d2)


@dataclass(frozen=True, eq=False)
class LiftPlan:
    """References of a lift-off or set-down, sampled.

    Attributes
    ----------
    t_s : ndarray, shape (N,)
    position_m, velocity_mps, accel_mps2 : ndarray, shape (N, n, 3)
        The references the drones are commanded.
    ground_payload_m : ndarray, shape (3,)
        Payload centre of mass resting on the floor.
    ground_quat : ndarray, shape (4,)
        Its orientation on the floor (the formation's yaw, level), ``[w, x, y, z]``.
    start_drones_m : ndarray, shape (n, 3)
        Where the flight starts (lift-off: the drones on the floor).
    taut_at_s : ndarray, shape (n,)
        Per drone, the planned time its cable comes exactly taut (lift-off) or starts to go
        slack (set-down).
    lift_s : tuple of float
        Start and end of the rigid lift (or lowering).
    kind : str
        "liftoff" or "setdown".
    drones_m : ndarray, shape (N, n, 3)
        The planned drone motion (equal to ``position_m`` when not ``inverted``).
    forces_n : ndarray, shape (N, n, 3)
        The planned cable forces on the payload ``f_i`` (zero while slack).
    turn_s : ndarray, shape (n, 2)
        Per drone, the start and end of its tightening (set-down: slackening) move.
    inverted : bool
        The references come from the controller law inverted along ``drones_m``.
    spread_m : float
        Largest horizontal distance of a floor spot from below the drone's taut place (zero
        unless the spots were spread for the safe distances).
    stages_s : tuple of float
        Further times at which every drone is at rest (the end of the first rise stage).
    spread_note : str
        Why the floor spots were not spread when they had to be (the program's status).
    sideways_n : float
        Largest horizontal resultant of the planned cable forces while the payload is in the
        air (zero for a level formation; a tilted one's cables, turned level with the payload
        on the floor, do not balance its weight on the way).
    """

    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray
    ground_payload_m: np.ndarray
    ground_quat: np.ndarray
    start_drones_m: np.ndarray
    taut_at_s: np.ndarray
    lift_s: tuple
    kind: str
    drones_m: np.ndarray | None = None
    forces_n: np.ndarray | None = None
    turn_s: np.ndarray | None = None
    inverted: bool = False
    sideways_n: float = 0.0
    spread_m: float = 0.0
    stages_s: tuple = ()
    spread_note: str = ""


def _ground_pose(system: System, payload_m, rotation, ground_z_m: float, contact_m: float):
    """The payload set on the floor: level, same yaw, lowest contact sphere on the floor."""
    R = np.asarray(rotation, float)
    yaw = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
    Rg = rpy_to_matrix([0.0, 0.0, yaw])
    r = np.asarray(system.payload.attachments_m, float)
    lowest = min(0.0, float((r @ Rg.T)[:, 2].min()))
    pg = np.array([payload_m[0], payload_m[1], ground_z_m + contact_m - lowest], float)
    half = np.radians(yaw) / 2
    return pg, Rg, np.array([np.cos(half), 0.0, 0.0, np.sin(half)])


def _fly(system: System, t, q, qd, qdd, f, invert: bool, ki_per_s: float = 1.0):
    """References ``(position, velocity, acceleration)`` that fly the motion ``q`` with forces ``f``.

    ``invert``: the controller law inverted along the motion (the drone follows ``q``;
    ``model: integral`` with its integrators, :func:`._integral.integral_errors`); otherwise
    the static eq. 8.2 offsets of ``f`` only (the reference follows ``q``, the drone lags it
    while it moves; zero for ``model: integral``).
    """
    from ..trajectory import reference_errors
    from ._integral import integral_errors

    N, n = q.shape[:2]
    ff = system.controller.feedforward or "none"
    if system.controller.model == "integral":
        E = integral_errors(system, t, qd, qdd, f, ff, ki_per_s) if invert else np.zeros_like(q)
    elif invert:
        E = reference_errors(system, t, qd, qdd, f, ff)
    else:
        L = stiffness_matrix(system.controller)
        E = np.linalg.solve(L, f.reshape(N, -1).T).T.reshape(N, n, 3)
    h = t[1] - t[0]
    # second order at the ends too (one-sided first order made the references move at
    # t = 0, 0.03 m/s on a soft integral loop, where the motion and E' are at rest)
    Ed = np.gradient(E, h, axis=0, edge_order=2)
    Edd = np.gradient(Ed, h, axis=0, edge_order=2)
    return q + E, qd + Ed, qdd + Edd


def _rest(t, h, settle_s, pos, vel, acc, force):
    """The motion with a rest of ``settle_s`` appended (positions and forces held)."""
    k_tail = int(round(settle_s / h))
    if not k_tail:
        return t, pos, vel, acc, force

    def rest(a, zero=False):
        return np.concatenate([a, np.repeat(np.zeros_like(a[-1:]) if zero else a[-1:], k_tail,
                                            axis=0)])

    return (np.concatenate([t, t[-1] + h * np.arange(1, k_tail + 1)]), rest(pos),
            rest(vel, True), rest(acc, True), rest(force))


def _rebalanced(f, cables, arms, force, moment):
    """Cable forces along ``cables`` nearest to ``f`` (least squares in the tensions) whose
    resultant is ``force`` and whose moment about the centre of mass (``arms``: attachments
    relative to it) is ``moment``; ``f`` unchanged when no tensions do it (fewer than six
    independent cables) or when that needs a negative tension."""
    u = cables / np.linalg.norm(cables, axis=1, keepdims=True)
    T0 = np.einsum("ij,ij->i", f, u)
    A = np.vstack([u.T, np.cross(arms, u).T])                       # (6, n)
    b = np.concatenate([force, moment])
    dT = np.linalg.lstsq(A, b - A @ T0, rcond=None)[0]             # least-norm correction
    T = T0 + dT
    exact = np.linalg.norm(A @ T - b) <= 1e-9 * max(1.0, float(np.linalg.norm(b)))
    return u * T[:, None] if exact and np.all(T >= 0) else f


def _turned(s, phi):
    """Rotation matrices ``exp(s phi)``, shape (len(s), 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.asarray(s, float)[:, None] * phi[None, :]).as_matrix()


def _motion(q_taut, q_wp, rise_s, tighten_s, pre_s, lift_s, h, rigid, start, mid, below,
            order):
    """The planned drone motion: rise (one stage, or two through ``mid``), tighten in
    ``order`` (``order[k]``: the k-th drone to tighten), pre-tension, lift.

    ``rigid``: None (the lift moves each drone on a straight line: a translation of the
    formation) or ``(payload on the floor, payload in the air, rotation vector phi)``: the
    formation moves as one rigid body, turning by ``exp(s phi)`` about the payload's centre
    of mass while it translates, so every cable keeps its length.

    Returns ``t, pos, vel, acc`` (N, n, 3) and the times ``(taut_at (n,), t_pre0, t_lift0,
    total)``.
    """
    n = len(q_taut)
    t_tight0 = rise_s if mid is None else 2 * rise_s
    rank = np.empty(n, int)
    rank[np.asarray(order)] = np.arange(n)
    taut_at = t_tight0 + tighten_s * (rank + 1)
    t_pre0 = t_tight0 + tighten_s * n
    t_lift0 = t_pre0 + pre_s
    total = t_lift0 + lift_s
    t = np.arange(0.0, total + 0.5 * h, h)
    pos = np.empty((len(t), n, 3))
    vel = np.zeros_like(pos)
    acc = np.zeros_like(pos)
    for i in range(n):
        rise = [(0.0, rise_s, start[i], below[i])] if mid is None else \
            [(0.0, rise_s, start[i], mid[i]), (rise_s, rise_s, mid[i], below[i])]
        moves = [*rise,
                 (taut_at[i] - tighten_s, tighten_s, below[i], q_taut[i]),
                 (t_lift0, lift_s, q_taut[i], q_wp[i])]
        pos[:, i] = start[i]
        for t0, T, a, b in moves:
            tau = (t - t0) / T
            s, ds, dds = _law(tau)
            active = t >= t0
            pos[active, i] = a + s[active, None] * (b - a)
            inside = (tau > 0) & (tau < 1)
            vel[inside, i] = (ds[inside, None] / T) * (b - a)
            acc[inside, i] = (dds[inside, None] / T ** 2) * (b - a)
    if rigid is not None:
        p0, p1, phi = rigid
        k = t >= t_lift0
        s, ds, dds = _law((t[k] - t_lift0) / lift_s)
        y = np.einsum("kab,ib->kia", _turned(s, phi), q_taut - p0)     # arms, turned
        w = np.cross(phi[None, None, :], y)                              # d y / d s
        dp = (p1 - p0)[None, None, :]
        pos[k] = p0 + s[:, None, None] * dp + y
        vel[k] = (ds / lift_s)[:, None, None] * (dp + w)
        acc[k] = ((dds / lift_s ** 2)[:, None, None] * (dp + w)
                  + (ds / lift_s)[:, None, None] ** 2 * np.cross(phi[None, None, :], w))
    return t, pos, vel, acc, (taut_at, t_pre0, t_lift0, total)


def _safe_rise(q_taut, p_g, L, slack_m, safe, ground_z_m, start):
    """Floor spots, rise and tightening order that keep the pairs apart, or None.

    The rise ends a common drop ``delta`` straight below the taut places (pair distances
    there are the formation's), ``delta`` the largest any cable needs to be ``slack_m``
    short of taut; the drones tighten from the highest taut place down; the floor spots are
    spread (:func:`._spots.spread_spots`) when they are closer than the safe distance.
    """
    from ._spots import spread_spots

    c = q_taut - p_g
    cz = c[:, 2]
    disc = cz ** 2 - (L ** 2 - (L - slack_m) ** 2)
    if np.any(disc <= 0):
        return None
    delta = float(np.max(cz - np.sqrt(disc)))
    below = q_taut - np.array([0.0, 0.0, delta])
    if np.any(below[:, 2] <= ground_z_m + 0.05):
        return None
    order = np.argsort(-q_taut[:, 2], kind="stable")
    found = spread_spots(start[:, :2], below, p_g, L, slack_m, safe, ground_z_m)
    if found is None:
        return None
    g, z_star = found
    start = np.column_stack([g, np.full(len(g), ground_z_m)])
    return start, np.column_stack([g, z_star]), below, order


def plan_liftoff(system: System, drones_m, references_m, payload_m, rotation, *,
                 ground_z_m: float = 0.0, contact_m: float = 0.01, slack_m: float = 0.03,
                 rise_s: float = 3.0, tighten_s: float = 1.5, lift_s: float = 4.0,
                 pretension_s: float = 3.0, settle_s: float = 2.0, rate_hz: float = 100.0,
                 invert: bool = True, tensions_n=None, ki_per_s: float = 1.0,
                 spread: bool = True, distance_tol_m: float = 0.005,
                 _reverse: bool = False) -> LiftPlan:
    """Lift-off references ending at the first formation.

    Parameters
    ----------
    system : System
    drones_m, references_m : array_like, shape (n, 3)
        The first waypoint's formation: predicted drone positions and references.
    payload_m, rotation : array_like
        The first waypoint's payload pose.
    ground_z_m, contact_m : float
        Floor height; radius of the payload's contact spheres.
    slack_m : float
        How far below taut the rise stops.
    rise_s, tighten_s, lift_s : float
        Durations of the rise, of each drone's tightening, and of the lift.
    pretension_s : float
        Time to pre-tension the cables on the floor before the lift (the drones stay put
        while the cable forces grow to the formation's; an ``integral`` loop's integrators
        take up the load here).
    settle_s : float
        Rest at the end, while the references settle to the end's eq. 8.2 offsets (what is
        left after it, at most :data:`SETTLE_WARN_M`, is blended out over it). An inverted
        ``integral`` loop rests longer when its references are not yet within
        :data:`SETTLE_INTEGRAL_M` of the end (at most :data:`SETTLE_MAX_S`).
    rate_hz : float
        Sample rate of the plan (the step is at most the smallest controller delay).
    invert : bool
        Invert the controller law along the planned motion (default). False: the references
        are the planned motion plus the static eq. 8.2 offsets (the drones lag them).
    tensions_n : array_like, shape (n,), optional
        The formation's cable tensions. ``model: integral`` (whose references do not hold
        the forces): required with ``invert``; ``pd``: the forces come from eq. 8.2.
    ki_per_s : float
        ``model: integral``: the integral gain ratio ``K_I = ki K_p`` (the simulator's).
    spread : bool
        When the rise or the tightening brings two drones closer than their safe distance
        (less ``distance_tol_m``): spread the floor spots (:func:`._spots.spread_spots`),
        rise in two stages of ``rise_s`` each (straight up, then all together) to a common
        drop below the taut places, and tighten from the highest place down
        (:func:`_safe_rise`). Default True; the plan stays as it is when that is not found
        or does not keep the pairs apart either.
    distance_tol_m : float
        Accepted shortfall of a safe distance (as in the validation).

    Returns
    -------
    LiftPlan
    """
    for name, v in (("slack_m", slack_m), ("rise_s", rise_s), ("tighten_s", tighten_s),
                    ("lift_s", lift_s), ("pretension_s", pretension_s), ("settle_s", settle_s),
                    ("rate_hz", rate_hz)):
        if not np.isfinite(v) or v < 0 or (v == 0 and name not in ("pretension_s", "settle_s")):
            raise InputError(f"expected a positive number, got {v!r}", key=f"liftoff.{name}")
    if system.controller.model == "integral" and invert and \
            not (np.isfinite(ki_per_s) and ki_per_s > 0):
        raise InputError(f"expected a positive integral gain ratio ki (K_I = ki K_p), got "
                         f"{ki_per_s!r}: without integral action the 'integral' loop's "
                         "references cannot hold the cable forces (use controller.model: pd)",
                         key="ki_per_s")
    q_wp = np.asarray(drones_m, float)
    ref_wp = np.asarray(references_m, float)
    n = system.n
    L = system.cable_lengths_m
    pg, Rg, quat_g = _ground_pose(system, np.asarray(payload_m, float), rotation, ground_z_m,
                                  contact_m)
    p_wp = attachment_points(system, payload_m, rotation)
    c = q_wp - p_wp                                      # cable vectors of the formation
    Rrel = Rg @ np.asarray(rotation, float).T
    p_g = attachment_points(system, pg, Rg)
    q_taut = p_g + c @ Rrel.T                            # taut, payload on the floor
    if np.any(q_taut[:, 2] <= ground_z_m + 0.05):
        raise InputError("the first formation's cables are too flat to lift the payload off "
                         "the floor", key="liftoff")
    start = q_taut.copy()
    start[:, 2] = ground_z_m
    horiz = np.linalg.norm(q_taut[:, :2] - p_g[:, :2], axis=1)
    z_just = p_g[:, 2] + np.sqrt(np.maximum((L - slack_m) ** 2 - horiz ** 2, 0.0))
    below = q_taut.copy()
    below[:, 2] = np.minimum(z_just, q_taut[:, 2] - 1e-3)
    # the formation's cable forces on the payload: eq. 8.2, or (integral) the tensions along
    # the cables
    if system.controller.model == "integral":
        if tensions_n is None:
            if invert:
                raise InputError("model 'integral': the lift-off needs the formation's cable "
                                 "tensions (tensions_n) to invert the controller law",
                                 key="liftoff")
            f_wp = np.zeros((n, 3))
        else:
            T = np.asarray(tensions_n, float).reshape(n)
            f_wp = c * (T / np.linalg.norm(c, axis=1))[:, None]
    else:
        f_wp = (stiffness_matrix(system.controller) @ (ref_wp - q_wp).ravel()).reshape(n, 3)
    f_g = f_wp @ Rrel.T
    rigid = None
    if not np.allclose(Rrel, np.eye(3), rtol=0.0, atol=1e-12):
        # a tilted formation turned level with the payload on the floor: its forces, turned
        # with it, lean with it (their resultant tilted by the same angle) and would push the
        # payload sideways; rebalance the tensions along the turned cables
        f_g = _rebalanced(f_g, q_taut - p_g, p_g - pg, f_wp.sum(axis=0),
                          np.cross(p_wp - np.asarray(payload_m, float), f_wp).sum(axis=0))
        # ... and lifted as one rigid body, turning to the formation's attitude on the way
        from scipy.spatial.transform import Rotation

        rigid = (pg, np.asarray(payload_m, float), Rotation.from_matrix(Rrel.T).as_rotvec())
    # pre-tension on the floor first, the drones staying put while the cable forces grow to
    # the formation's (balanced horizontal pulls: no sliding on the floor; the vertical ones
    # take the weight off the floor; an integral loop's integrators charge). Without it the
    # drones would rise before their cables carry the payload. Integral loop flown without
    # inversion (references = motion): no pause, the integrators take the load during the lift.
    pre = 0.0 if system.controller.model == "integral" and not invert else pretension_s
    from ..trajectory import largest_step_s  # (the dynamic references' grid rule)

    h = largest_step_s(system.controller, 1.0 / rate_hz)
    geo = (q_taut, q_wp, rise_s, tighten_s, pre, lift_s, h, rigid)
    t, pos, vel, acc, times = _motion(*geo, start, None, below, np.arange(n))
    mid, spread_m, spread_note = None, 0.0, ""
    safe = np.asarray(system.constraints.safe_distance_m, float)
    if spread and n > 1:
        # drones stacked above nearly the same floor spot start and rise straight up inside
        # each other's safe distance, and come closer when the lower one of a pair tightens
        # first: spread the floor spots (_spots), rise in two stages to a common drop below
        # the formation, tighten from the top down (a pair then never comes closer than in
        # the formation: the one that moves up first is the upper one)
        before = times[1]
        d0, ds0 = closest_pair(pos[t < before], t[t < before], safe)[:2]
        if d0 < ds0 - distance_tol_m:
            from ._spots import LAST_STATUS

            LAST_STATUS["message"] = ""
            safe_plan = _safe_rise(q_taut, p_g, L, slack_m, safe, ground_z_m, start)
            if safe_plan is None:
                spread_note = LAST_STATUS["message"] or "the rise's end is too close to the floor"
            else:
                start2, mid2, below2, order = safe_plan
                cand = _motion(*geo, start2, mid2, below2, order)
                before2 = cand[4][1]
                k2 = cand[0] < before2
                d1, ds1 = closest_pair(cand[1][k2], cand[0][k2], safe)[:2]
                if d1 >= ds1 - distance_tol_m:
                    t, pos, vel, acc, times = cand
                    start, mid, below = start2, mid2, below2
                    spread_m = float(np.linalg.norm(start[:, :2] - q_taut[:, :2], axis=1).max())
                else:
                    spread_note = (f"the spread spots' rise still brings a pair to {d1:.3f} m "
                                   f"(safe {ds1:g} m)")
    taut_at, t_pre0, t_lift0, total = times[0], times[1], times[2], times[3]
    # cable forces: zero while slack, growing during the pre-tension (or, integral loop not
    # inverted, at the start of the lift), then the formation's scaled by the payload's
    # vertical acceleration
    s_pre = _law((t - t_pre0) / pre)[0] if pre > 0 else (t >= t_lift0).astype(float)
    s_lift, _, dds_lift = _law((t - t_lift0) / lift_s)
    a_z = dds_lift / lift_s ** 2 * (q_wp - q_taut)[:, 2].mean()
    grow = s_pre if pre > 0 else s_lift
    if rigid is None:
        force = grow[:, None, None] * (f_g + s_lift[:, None, None] * (f_wp - f_g))
    else:   # tensions interpolated along the turning cables
        a_z = dds_lift / lift_s ** 2 * (rigid[1] - rigid[0])[2]
        level = f_g + s_lift[:, None, None] * (f_wp @ Rrel.T - f_g)
        force = grow[:, None, None] * np.einsum("kab,kib->kia", _turned(s_lift, rigid[2]), level)
    force *= (1.0 + a_z / system.gravity)[:, None, None]
    airborne = t > t_lift0
    sideways = float(np.linalg.norm(force[airborne].sum(axis=1)[:, :2], axis=1).max()) \
        if airborne.any() else 0.0
    kind = "liftoff"
    turn = np.stack([taut_at - tighten_s, taut_at], axis=1)
    lift = (t_lift0, total)
    stages = () if mid is None else (rise_s,)
    if _reverse:    # set-down: the same motion played backwards
        pos, vel, acc, force = pos[::-1].copy(), -vel[::-1], acc[::-1].copy(), force[::-1].copy()
        taut_at = total - taut_at
        turn = total - turn[:, ::-1]
        lift = (0.0, total - t_lift0)
        stages = tuple(total - x for x in stages)
        kind = "setdown"
    # rest at the end while the references settle (the inversion's delayed terms and
    # filters converge to eq. 8.2 geometrically, not at once; an integral loop's references
    # converge to the motion at its slowest rate: it rests until they are within
    # SETTLE_INTEGRAL_M, at least settle_s)
    integral = system.controller.model == "integral"
    while True:
        t_all, pos_all, vel_all, acc_all, f_all = _rest(t, h, settle_s, pos, vel, acc, force)
        rp, rv, ra = _fly(system, t_all, pos_all, vel_all, acc_all, f_all, invert, ki_per_s)
        if not (integral and invert and settle_s < SETTLE_MAX_S):
            break
        left = float(np.abs(rp[-1] - pos_all[-1]).max())
        if left <= SETTLE_INTEGRAL_M:
            break
        from ._integral import decay_rate_per_s

        rate = decay_rate_per_s(system, system.controller.feedforward or "none", ki_per_s)
        settle_s = min(SETTLE_MAX_S, settle_s + h * np.ceil(
            (np.log(left / SETTLE_INTEGRAL_M) / rate + 0.25) / h))
    t, pos, force = t_all, pos_all, f_all
    if int(round(settle_s / h)) and invert:
        # the exact end: the static offsets of the end's forces (integral: none, the
        # integrators carry them); blend out what is left
        E_end = np.zeros((n, 3)) if integral else np.linalg.solve(
            stiffness_matrix(system.controller), force[-1].ravel()).reshape(n, 3)
        miss = pos[-1] + E_end - rp[-1]
        if np.abs(miss).max() > SETTLE_WARN_M:
            raise InputError(f"the references do not settle within {settle_s:g} s (left "
                             f"{1e3 * np.abs(miss).max():.2f} mm): raise liftoff.settle_s",
                             key="liftoff.settle_s")
        tau = (t - (t[-1] - settle_s)) / settle_s
        s, ds, dds = _law(tau)
        rp = rp + s[:, None, None] * miss
        rv = rv + (ds / settle_s)[:, None, None] * miss
        ra = ra + (dds / settle_s ** 2)[:, None, None] * miss
    return LiftPlan(t, rp, rv, ra, pg, quat_g, pos[0].copy(), taut_at, lift, kind,
                    drones_m=pos, forces_n=force, turn_s=turn, inverted=invert,
                    sideways_n=sideways, spread_m=spread_m, stages_s=stages,
                    spread_note=spread_note)


def plan_setdown(system: System, drones_m, references_m, payload_m, rotation, **kw) -> LiftPlan:
    """Set-down references from the last formation: the lift-off's motion played backwards.

    The lowering comes first, then the drones slacken one after the other in reverse order,
    then they descend to the floor. The references are computed forward in time from the
    reversed motion (the controller's response is not time-reversible).
    """
    return plan_liftoff(system, drones_m, references_m, payload_m, rotation, _reverse=True, **kw)
