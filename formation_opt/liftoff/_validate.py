"""Lift-off / set-down in the closed-loop MuJoCo simulation with a floor."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core import Status
from ..model import System, quat_to_matrix
from ._geometry import closest_pair
from ._plan import LiftPlan

TAUT_N = 1e-3          # a cable carrying more than this is taut
TAUT_GAP_M = 5e-4      # ... and so is one within this of its length
OFF_GROUND_M = 1e-3    # the payload has left the floor when its contact is this high
DISTANCE_TOL_M = 0.005  # default accepted shortfall of a pair's safe distance (the default
                        # trajectory.distance_tol; solve passes the mission's)
PAYLOAD_TOL_M = 0.02    # accepted payload swing in the air and error at the end
BELOW_FLOOR_M = 0.01    # a reference lower than this below the floor fails the phase


@dataclass(eq=False)
class LiftReport:
    """Outcome of :func:`validate` (scipy.optimize style fixed fields).

    Attributes
    ----------
    success : bool
        The simulation completed, every cable came taut (went slack) in the planned order, the
        payload left (reached) the floor, the peak tension stayed below ``peak_limit``
        times the formation's, every pair kept its safe distance (``distance_ok``), and the
        payload's swing and final error stayed within :data:`PAYLOAD_TOL_M`.
    status : Status
    message : str
    taut_s : list of float
        Simulated time each cable first came taut (lift-off) or last was (set-down): carrying
        more than ``TAUT_N`` or within ``TAUT_GAP_M`` of its length.
    planned_taut_s : list of float
    liftoff_s : float
        When the payload left the floor (set-down: touched it).
    peak_tension_n, formation_tension_n : list of float
        Per cable: the largest simulated tension and the formation's.
    peak_tension_ratio : float
        Largest ``peak / formation`` over the cables.
    peak_ratio_of_max : float
        Largest simulated tension of any cable (every control step of the simulator's tension
        series, unfiltered) over the formation's largest tension: the accepted measure
        (``<= peak_limit``).
    max_tension_rate_n_per_s : float
        Largest tension rate (how sudden the cables come taut).
    swing_m : float
        Largest horizontal distance of the payload from its planned position once airborne.
    tilt_deg : float
        Largest tilt of the payload from level once airborne.
    final_error_m : float
        Payload position error at the end.
    peak_t_s : float
        When the peak tension occurred.
    excess_impulse_n_s : float
        Largest, over the cables, time integral of the tension above 1.5 x its formation
        tension (a snap shows here even when it lasts one step).
    order_ok : bool
        Lift-off: every cable came taut, none before its tightening move started. Set-down:
        every cable went slack, none while the payload was in the air.
    late_s : float
        Set-down: longest a cable stayed taut past the end of its slackening move.
    min_distance_m, safe_distance_m : float
        Closest approach of the planned drone positions (every sample of the motion the
        references fly, on the floor included), relative to the pair's safe distance
        (``constraints.safe_distance``), and that pair's safe distance.
    min_distance_pair : tuple of str
    min_distance_t_s : float
    sim_min_distance_m : float
        The same in the simulation (every control step, the pair of the least margin).
    sim_min_distance_pair : tuple of str
    sim_min_distance_t_s : float
    distance_ok : bool
        Both stay within ``distance_tol_m`` of the safe distances.
    tracking_m : float
        Largest distance of a simulated drone from its planned position while the payload
        is planned in the air (the lift or the lowering).
    reference_lead_m : float
        Largest distance of a reference from its drone's planned position.
    min_reference_z_m : float
        Lowest reference height; more than :data:`BELOW_FLOOR_M` below the floor fails the
        phase of a ``model: integral`` loop (reported only for ``pd``).
    distance_tol_m : float
        The accepted shortfall used.
    """

    success: bool
    status: Status
    message: str
    taut_s: list = field(default_factory=list)
    planned_taut_s: list = field(default_factory=list)
    liftoff_s: float = float("nan")
    peak_tension_n: list = field(default_factory=list)
    formation_tension_n: list = field(default_factory=list)
    peak_tension_ratio: float = float("nan")
    max_tension_rate_n_per_s: float = float("nan")
    swing_m: float = float("nan")
    tilt_deg: float = float("nan")
    final_error_m: float = float("nan")
    peak_ratio_of_max: float = float("nan")
    peak_t_s: float = float("nan")
    excess_impulse_n_s: float = float("nan")
    order_ok: bool = False
    late_s: float = 0.0
    min_distance_m: float = float("nan")
    safe_distance_m: float = float("nan")
    min_distance_pair: tuple = ()
    min_distance_t_s: float = float("nan")
    sim_min_distance_m: float = float("nan")
    sim_min_distance_pair: tuple = ()
    sim_min_distance_t_s: float = float("nan")
    distance_ok: bool = False
    tracking_m: float = float("nan")
    reference_lead_m: float = float("nan")
    min_reference_z_m: float = float("nan")
    distance_tol_m: float = DISTANCE_TOL_M


def references(system: System, plan: LiftPlan, air_payload_m, air_quat, air_drones_m,
               thrust_n, tension_n, preroll_s: float = 0.0):
    """The simulator's References for a plan (payload planned on the floor, then in the air).

    ``preroll_s``: the first reference is held this long before the plan starts.
    """
    from ..simulation import References

    t0, t1 = plan.lift_s
    on_floor = (plan.ground_payload_m, plan.ground_quat)
    air = (np.asarray(air_payload_m, float), np.asarray(air_quat, float))
    a, b = (on_floor, air) if plan.kind == "liftoff" else (air, on_floor)
    pt = np.array([plan.t_s[0], t0, t1, plan.t_s[-1]])
    pp = np.stack([a[0], a[0], b[0], b[0]])
    pq = np.stack([a[1], a[1], b[1], b[1]])
    hover = system.masses_kg[:, None] * system.gravity * np.array([0.0, 0.0, 1.0])
    start_thrust = hover if plan.kind == "liftoff" else np.asarray(thrust_n, float)
    ts, pos, vel, acc = plan.t_s, plan.position_m, plan.velocity_mps, plan.accel_mps2
    if preroll_s > 0:
        ts = np.concatenate([[ts[0] - preroll_s], ts])
        pos = np.concatenate([pos[:1], pos])
        vel = np.concatenate([np.zeros_like(vel[:1]), vel])
        acc = np.concatenate([np.zeros_like(acc[:1]), acc])
    return References(names=tuple(system.names), t_s=ts, position_m=pos,
                      velocity_mps=vel, accel_mps2=acc,
                      payload_t_s=pt, payload_position_m=pp, payload_quat=pq,
                      start_drones_m=plan.start_drones_m, final_drones_m=plan.position_m[-1],
                      start_payload_m=a[0], final_payload_m=b[0], start_payload_quat=a[1],
                      final_payload_quat=b[1], start_thrust_n=start_thrust,
                      final_tension_n=np.asarray(tension_n, float), source=f"<{plan.kind}>")


def validate(system: System, plan: LiftPlan, formation, *, hold_s: float = 3.0,
             rate_hz: float = 500.0, peak_limit: float = 1.5, ground_z_m: float = 0.0,
             preroll_s: float | None = None, distance_tol_m: float = DISTANCE_TOL_M) -> LiftReport:
    """Fly ``plan`` in MuJoCo with a floor and measure the lift-off (or set-down).

    Parameters
    ----------
    system : System
    plan : LiftPlan
    formation : FormationResult
        The first (lift-off) or last (set-down) formation.
    hold_s, rate_hz : float
        Time held at the end; control rate.
    peak_limit : float
        Largest accepted ratio of the peak tension to the formation's largest.
    distance_tol_m : float
        Accepted shortfall of a pair's safe distance, planned and simulated.
    preroll_s : float, optional
        The flight starts this long before the plan, holding its first reference, and is
        measured from the plan's start on. Default: 1 s for a set-down (it starts in the air
        with the cables exactly at their length: MuJoCo's soft cable limit engages during the
        first steps with a spike of its own, the simulator's start and not the manoeuvre;
        docs/simulation.md), 0 for a lift-off (slack cables on the floor, nothing to settle).

    Returns
    -------
    LiftReport
    """
    from ..model import matrix_to_quat
    from ..simulation import SimOptions, simulate

    air_q = matrix_to_quat(formation.rotation)
    if preroll_s is None:
        preroll_s = 1.0 if plan.kind == "setdown" else 0.0
    refs = references(system, plan, formation.position_m, air_q, formation.positions_m,
                      formation.thrusts_n, formation.tensions_n, preroll_s)
    p0, q0 = (plan.ground_payload_m, plan.ground_quat) if plan.kind == "liftoff" else \
        (formation.position_m, air_q)
    d0 = plan.start_drones_m if plan.kind == "liftoff" else formation.positions_m
    run = simulate(system, refs, SimOptions(rate_hz=rate_hz, hold_s=hold_s),
                   initial_drones_m=d0, initial_payload_m=p0, initial_payload_quat=q0,
                   ground_z_m=ground_z_m)
    w = run.t_s >= plan.t_s[0] - 0.5 / rate_hz                # from the plan's start on
    t, T, pay, pquat = run.t_s[w], run.tension_n[w], run.payload_m[w], run.payload_quat[w]
    # taut: carrying tension, or within TAUT_GAP_M of the cable's length (a cable brought
    # exactly taut at rest carries next to nothing until the pre-tension)
    gap = system.cable_lengths_m[None, :] - run.cable_length_m[w]
    taut = (T > TAUT_N) | (gap < TAUT_GAP_M)
    if plan.kind == "liftoff":
        t_taut = [float(t[np.argmax(taut[:, i])]) if taut[:, i].any() else float("nan")
                  for i in range(system.n)]
    else:
        t_taut = [float(t[len(t) - 1 - np.argmax(taut[::-1, i])]) if taut[:, i].any()
                  else float("nan") for i in range(system.n)]
    ground = plan.ground_payload_m[2]
    air = pay[:, 2] > ground + OFF_GROUND_M
    if plan.kind == "liftoff":
        k_off = int(np.argmax(air)) if air.any() else len(t) - 1
        sl = slice(k_off, len(t))
    else:
        k_off = int(np.argmax(~air)) if (~air).any() else len(t) - 1
        sl = slice(0, k_off + 1)
    t_off = float(t[k_off])
    plan_xy = plan.ground_payload_m[:2]
    swing = float(np.max(np.linalg.norm(pay[sl, :2] - plan_xy, axis=1)))
    zb = np.array([quat_to_matrix(qq)[:, 2] for qq in pquat[sl]])
    tilt = float(np.degrees(np.arccos(np.clip(zb[:, 2], -1, 1))).max()) \
        if not system.payload.is_point_mass else 0.0     # a point mass has no attitude
    # every sample of the simulator's tension series (the tendon-limit constraint force at
    # each control step, no filtering): a cable snapping taut shows as a one-step spike
    peak = T.max(axis=0)
    ten = np.asarray(formation.tensions_n, float)
    ratio = float(np.max(peak / np.maximum(ten, 1e-9)))
    ratio_max = float(peak.max() / max(float(ten.max()), 1e-9))
    k_peak = int(np.argmax(T.max(axis=1)))
    rate = float(np.max(np.abs(np.diff(T, axis=0))) * rate_hz) if len(t) > 1 else 0.0
    impulse = float(np.max(np.sum(np.maximum(T - ten[None, :] * 1.5, 0.0), axis=0)) / rate_hz)
    # no cable before its turn. Lift-off: taut not before its tightening move starts.
    # Set-down: slack not before the payload is on the floor (a cable slackening in the air
    # drops or tilts it) and slack at the end; a cable may go slack before its move (the
    # plan brings its tension to zero on the floor first) or stay taut into it (an integral
    # loop sheds its integrated force only as the drone moves away): reported as ``late_s``
    turn = plan.turn_s if plan.turn_s is not None else np.stack(
        [plan.taut_at_s - 1.0, plan.taut_at_s], axis=1)
    if plan.kind == "liftoff":
        early = [i for i in range(system.n)
                 if not np.isfinite(t_taut[i]) or t_taut[i] < turn[i, 0] - 1e-9]
        late = 0.0
    else:
        early = [i for i in range(system.n)
                 if not np.isfinite(t_taut[i]) or t_taut[i] < t_off - 1e-9 or taut[-1, i]]
        late = float(max(0.0, max(t_taut[i] - turn[i, 1] for i in range(system.n))))
    end = formation.position_m if plan.kind == "liftoff" else plan.ground_payload_m
    final_err = float(np.linalg.norm(pay[-1] - end))
    order_ok = not early
    # safe distances: the planned drone positions (every sample, the floor included) and the
    # simulated ones (every control step)
    safe = np.asarray(system.constraints.safe_distance_m, float)
    planned_q = plan.drones_m if plan.drones_m is not None else plan.position_m
    dmin, dsafe, i0, j0, t_d = closest_pair(planned_q, plan.t_s, safe)
    sdmin, sdsafe, si, sj, st_d = closest_pair(run.drones_m[w], t, safe)
    dist_ok = dmin >= dsafe - distance_tol_m and sdmin >= sdsafe - distance_tol_m
    pose_ok = swing <= PAYLOAD_TOL_M and final_err <= PAYLOAD_TOL_M
    # references below the floor (an integral loop's inverted references lead the drones)
    zref = plan.position_m[:, :, 2]
    k_low, i_low = np.unravel_index(int(np.argmin(zref)), zref.shape)
    z_low = float(zref[k_low, i_low])
    # judged for integral loops (their references lead soft loops by up to metres and wind
    # the integrators against the floor); pd references are reported only (rigid_plate_4's
    # set-down dips 17 mm below the floor with the drone 84 mm above it)
    floor_ok = z_low >= ground_z_m - BELOW_FLOOR_M or system.controller.model != "integral"
    ok = run.completed and order_ok and bool(air.any()) and ratio_max <= peak_limit and \
        dist_ok and pose_ok and floor_ok
    # how closely the simulated drones follow the planned motion while the payload is in the
    # air (planned: from the start of the lift to the end of the lowering)
    a0, a1 = plan.lift_s
    k_air = (t >= a0) & (t <= a1)
    tracking = 0.0
    if k_air.any() and plan.drones_m is not None:
        flat = planned_q.reshape(len(plan.t_s), -1)
        want = np.stack([np.interp(t[k_air], plan.t_s, col) for col in flat.T], axis=1)
        got = run.drones_m[w][k_air].reshape(int(k_air.sum()), -1)
        tracking = float(np.linalg.norm((got - want).reshape(len(want), -1, 3), axis=2).max())
    lead = float(np.linalg.norm(plan.position_m - planned_q, axis=2).max())
    msg = (f"{plan.kind}: cables taut at {', '.join(f'{x:.2f}' for x in t_taut)} s (planned "
           f"{', '.join(f'{x:.2f}' for x in plan.taut_at_s)} s); payload "
           f"{'left' if plan.kind == 'liftoff' else 'reached'} the floor at {t_off:.2f} s; peak "
           f"tension {peak.max():.3f} N at {t[k_peak]:.3f} s = {ratio_max:.2f} x the formation's "
           f"largest ({ratio:.2f} x per cable); swing {1e3 * swing:.1f} mm, tilt "
           f"{tilt:.2f} deg; final error {1e3 * final_err:.1f} mm")
    if early:
        msg += (f"; cable(s) {', '.join(system.names[i] for i in early)} "
                f"{'taut before their turn' if plan.kind == 'liftoff' else 'slack in the air or taut at the end'}")
    if late > 0:
        msg += f"; a cable stayed taut {late:.2f} s past the end of its slackening move"
    names = system.names
    if not pose_ok:
        msg += (f"; the payload swung {1e3 * swing:.1f} mm off its planned path and ended "
                f"{1e3 * final_err:.1f} mm from its planned pose (accepted "
                f"{1e3 * PAYLOAD_TOL_M:g} mm)")
    weight = system.payload.mass_kg * system.gravity
    if plan.kind == "setdown" and ratio_max > peak_limit and t[k_peak] >= t_off - 0.05 \
            and plan.sideways_n <= 0.02 * weight:
        msg += (f"; the peak came as the payload met the floor ({t_off:.2f} s, planned "
                f"{a1:.2f} s): the drones trailed the planned lowering by up to "
                f"{1e3 * tracking:.1f} mm (their references lead them by up to {lead:.2f} m), "
                "so the payload met the floor off its plan with the cables "
                "still carrying it, and bounced; lower more slowly (raise liftoff.lift_s)")
    if dmin < dsafe - distance_tol_m:
        msg += (f"; drones {names[i0]} and {names[j0]} {dmin:.3f} m apart at {t_d:.2f} s in the "
                f"plan, closer than their safe distance {dsafe:g} m (simulated: {names[si]} and "
                f"{names[sj]} {sdmin:.3f} m at {st_d:.2f} s)")
        if plan.spread_m == 0.0:
            msg += (f"; the {plan.kind} moves every drone "
                    f"{'up from' if plan.kind == 'liftoff' else 'down to'} the floor straight "
                    "below its place in the formation, so drones stacked above nearly the same "
                    "floor spot fly inside each other's safe distance; the floor spots were not "
                    "spread (none found within the cables' reach, or spread=False"
                    + (f": {plan.spread_note}" if plan.spread_note else "") + ")")
    elif sdmin < sdsafe - distance_tol_m:
        msg += (f"; simulated drones {names[si]} and {names[sj]} {sdmin:.3f} m apart at "
                f"{st_d:.2f} s, closer than their safe distance {sdsafe:g} m (planned at least "
                f"{dmin:.3f} m: the drones left the plan)")
    if not floor_ok:
        n_low = int(np.sum(np.any(zref < ground_z_m - BELOW_FLOOR_M, axis=1)))
        msg += (f"; the reference of drone {names[i_low]} goes to z = {z_low:.3f} m at "
                f"{plan.t_s[k_low]:.2f} s, {1e3 * (ground_z_m - z_low):.0f} mm below the floor "
                f"({ground_z_m:g} m; {n_low} samples more than {1e3 * BELOW_FLOOR_M:g} mm "
                f"below): a real drone cannot be commanded there; the references lead the "
                f"drones by up to {lead:.2f} m (soft loop: raise kp or slow the "
                f"{plan.kind} down)")
    if not run.completed:
        msg += "; the simulation blew up"
    tilt_f = float(np.degrees(np.arccos(np.clip(np.asarray(formation.rotation)[2, 2], -1, 1))))
    if not ok and plan.sideways_n > 0.02 * weight:
        msg += (f"; the formation is tilted {tilt_f:.2f} deg from level: its cables, turned "
                f"level with the payload on the floor, pull the payload sideways by up to "
                f"{plan.sideways_n:.2f} N ({100 * plan.sideways_n / weight:.1f} % of its weight) "
                f"in the air, which the plan does not rebalance: "
                f"{'start' if plan.kind == 'liftoff' else 'end'} the mission with a level "
                "waypoint (rpy_deg [0, 0, yaw])")
    return LiftReport(ok, Status.VERIFIED if ok else Status.VERIFICATION_FAILED, msg, t_taut,
                      [float(x) for x in plan.taut_at_s], t_off, peak.tolist(), ten.tolist(),
                      ratio, rate, swing, tilt, final_err, ratio_max, float(t[k_peak]), impulse,
                      order_ok, late, dmin, dsafe, (names[i0], names[j0]), t_d, sdmin,
                      (names[si], names[sj]), st_d, dist_ok, tracking, lead, z_low,
                      distance_tol_m)
