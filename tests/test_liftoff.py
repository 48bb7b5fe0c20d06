"""Lift-off and set-down of the bundled Crazyflie mission in MuJoCo with a floor."""

import numpy as np
import pytest

import formation_opt as fo
from conftest import DATA


@pytest.fixture(scope="module")
def crazyflie():
    # lift-off with the firmware's default PID (integral action), as these tests were written
    # for; the bundled file flies the Mellinger PD (model: pd), tested in test_crazyflie_flight
    raw = fo.read_yaml(DATA / "crazyflie_3.yaml")
    raw["controller"]["model"] = "integral"
    s = fo.system_from_dict(raw, source=str(DATA / "crazyflie_3.yaml"))
    solver = fo.FormationSolver(s, fo.SolverOptions(starts=4, seed=0))
    return s, [solver.solve(w.position_m, w.rotation) for w in (s.waypoints[0], s.waypoints[-1])]


def test_liftoff_cables_taut_one_after_another_then_the_payload_leaves(crazyflie):
    from formation_opt.liftoff import plan_liftoff, validate

    s, (f0, _) = crazyflie
    w = s.waypoints[0]
    plan = plan_liftoff(s, f0.positions_m, f0.references_m, w.position_m, w.rotation,
                        tensions_n=f0.tensions_n)
    # planned geometry: on the floor the drones' cables are slack; at the end the formation
    p_g = fo.attachment_points(s, plan.ground_payload_m, fo.quat_to_matrix(plan.ground_quat))
    assert np.all(np.linalg.norm(plan.start_drones_m - p_g, axis=1) < s.cable_lengths_m - 0.02)
    np.testing.assert_allclose(plan.position_m[-1], f0.references_m, atol=1e-9)
    rep = validate(s, plan, f0)
    assert rep.success, rep.message
    taut = np.array(rep.taut_s)
    assert np.all(np.diff(taut) > 1.0)                      # one after another, 1.5 s apart
    assert np.all(taut <= np.array(rep.planned_taut_s) + 1e-9)
    assert np.all(taut > np.array(rep.planned_taut_s) - 0.5)
    assert rep.liftoff_s > taut.max()                       # lifts only once all are taut
    assert rep.peak_tension_ratio < 1.3                     # no snap: at most 30 % overshoot
    assert rep.swing_m < 0.005 and rep.tilt_deg < 1.0
    # weight check: in the end the cables carry the payload's weight
    assert sum(rep.formation_tension_n) * 1.0 >= s.payload.mass_kg * s.gravity * 0.99


def test_setdown_reaches_the_floor_then_the_cables_slacken(crazyflie):
    from formation_opt.liftoff import plan_setdown, validate

    s, (_, fl) = crazyflie
    w = s.waypoints[-1]
    plan = plan_setdown(s, fl.positions_m, fl.references_m, w.position_m, w.rotation,
                        tensions_n=fl.tensions_n)
    rep = validate(s, plan, fl)
    assert rep.success, rep.message
    assert rep.liftoff_s < min(rep.taut_s)                   # on the floor before any slackens
    assert rep.peak_tension_ratio < 1.3 and rep.final_error_m < 0.01


def test_pd_pretension_keeps_the_payload_from_sliding():
    """Point-mass mission, PD loop: pre-tensioned cables pull in balance on the floor."""
    from formation_opt.liftoff import plan_liftoff, validate

    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    w = s.waypoints[0]
    f = fo.FormationSolver(s, fo.SolverOptions(starts=4, seed=0)).solve(w.position_m, w.rotation)
    plan = plan_liftoff(s, f.positions_m, f.references_m, w.position_m, w.rotation, slack_m=0.1,
                        rise_s=4, tighten_s=2, lift_s=6)
    rep = validate(s, plan, f)
    assert np.all(np.diff(rep.taut_s) > 1.0)       # in order, one after another
    assert rep.swing_m < 0.005                     # 33 mm without the pre-tension
    assert rep.liftoff_s > plan.lift_s[0] - 1.0    # leaves the floor near the end of it
    assert rep.final_error_m < 0.01


def _first_formation(name):
    s = fo.load_system(DATA / f"{name}.yaml")
    w = s.waypoints[0]
    f = fo.FormationSolver(s, fo.SolverOptions(starts=4, seed=0)).solve(w.position_m, w.rotation)
    return s, w, f


def test_inverted_references_bring_the_cables_taut_without_a_snap():
    """PD loop without feed-forward (drones lag their references by about kd/kp = 0.4 s).

    Judged on the simulator's tension series, every control step, unfiltered: the
    references from the inverted controller law keep the peak within 1.5 x the formation's
    largest tension and no cable comes taut before its turn; the references that only follow
    the planned motion (the baseline) snap two cables taut during the rise.
    """
    from formation_opt.liftoff import plan_liftoff, validate

    s, w, f = _first_formation("point_mass_ch8")
    args = (s, f.positions_m, f.references_m, w.position_m, w.rotation)
    inv = plan_liftoff(*args)
    base = plan_liftoff(*args, invert=False)
    # hand derivation: at the fastest point of the rise (all drones together, no
    # acceleration, neighbour terms cancel) law 7.8 with D = -q' holds the drone's speed v
    # only if kp E = kd v, i.e. its reference leads it by kd/kp v
    vz = np.gradient(inv.drones_m[:, 0, 2], inv.t_s)
    k = int(np.argmax(vz))
    assert inv.t_s[k] < 3.0                                   # during the rise
    lead = inv.position_m[k, 0, 2] - inv.drones_m[k, 0, 2]
    kz = s.controller.kd[0, 2, 2] / s.controller.kp[0, 2, 2]
    assert lead == pytest.approx(kz * vz[k], rel=0.02)
    slack = base.t_s < base.turn_s[:, 1].max()                 # until the pre-tension
    np.testing.assert_allclose(base.position_m[slack], base.drones_m[slack], atol=1e-12)
    r = validate(s, inv, f)
    b = validate(s, base, f)
    assert r.success, r.message
    assert r.order_ok and r.peak_ratio_of_max <= 1.5 and r.excess_impulse_n_s == 0.0
    assert np.all(np.array(r.taut_s) >= inv.turn_s[:, 0])
    assert r.swing_m < 0.005 and r.final_error_m < 0.01
    assert not b.success and not b.order_ok and b.peak_ratio_of_max > 5.0


def test_rigid_plate_rests_on_its_footprint_and_lifts_level():
    """Attachments above the centre of mass: the plate rests on its footprint, not on a
    single sphere below the centre of mass (it used to tip over on the floor)."""
    from formation_opt.liftoff import plan_liftoff, plan_setdown, validate

    s, w, f = _first_formation("rigid_plate_4")
    up = validate(s, plan_liftoff(s, f.positions_m, f.references_m, w.position_m, w.rotation), f)
    assert up.success, up.message
    assert up.tilt_deg < 0.5 and up.peak_ratio_of_max <= 1.5
    down = validate(s, plan_setdown(s, f.positions_m, f.references_m, w.position_m, w.rotation), f)
    assert down.success, down.message


def _stacked_ring(n=6, safe=0.6, radius=0.3):
    """A ring whose cables alternate 1.0 / 1.6 m: the formation has two layers of drones, the
    long-cable ones 0.6 m above the short-cable ones and only 0.35 m beside them. Controller
    ``integral`` with the default (soft) gains kp = kd = 1, ki = 1."""
    ang = 2 * np.pi * np.arange(n) / n
    return {"name": "stacked ring", "gravity": 9.81, "constraints": {"safe_distance": safe},
            "controller": {"model": "integral"},
            "drones": [{"name": f"d{i + 1}", "mass": 0.5, "cable_length": [1.0, 1.6][i % 2],
                        "max_thrust": 20.0, "power_coeff": 1.0} for i in range(n)],
            "payload": {"mass": 2.0, "inertia": {"box": [2 * radius, 2 * radius, 0.02]},
                        "attachments": [[float(radius * np.cos(a)), float(radius * np.sin(a)),
                                         0.0] for a in ang]},
            "mission": {"waypoints": [{"t": 0.0, "position": [0, 0, 1.5],
                                       "rpy_deg": [0, 0, 0]}]}}


@pytest.fixture(scope="module")
def stacked():
    s = fo.system_from_dict(_stacked_ring(), source="stacked ring")
    w = s.waypoints[0]
    f = fo.FormationSolver(s, fo.SolverOptions(starts=8, seed=0)).solve(w.position_m, w.rotation)
    assert f.success
    return s, w, f


def test_soft_integral_loop_follows_the_inverted_rise(stacked):
    """The 20-drone ring's failure, on 6 drones: with references equal to the motion (what
    the integral loop used to get) the soft loop trails the 3 s rise and overshoots its end
    past the 3 cm of slack, so every cable snaps taut at once; the references from the
    integral law inverted along the motion make the simulated drones follow it."""
    from scipy.integrate import cumulative_trapezoid

    from formation_opt.liftoff import plan_liftoff, validate

    s, w, f = stacked
    args = (s, f.positions_m, f.references_m, w.position_m, w.rotation)
    base = validate(s, plan_liftoff(*args, tensions_n=f.tensions_n, invert=False, spread=False), f)
    assert not base.order_ok and base.peak_ratio_of_max > 10.0
    assert max(base.taut_s) < 3.5                           # all at the end of the rise
    plan = plan_liftoff(*args, tensions_n=f.tensions_n)
    # hand derivation, during the rise (slack cables, no couplings, no feed-forward): the
    # loop kp E + kd D + ki kp int E with D = -q' must give m q'' (+ m g), i.e.
    # kp E + ki kp Z = m q'' + kd q', Z = int E dt (here by the trapezoid rule)
    k = plan.t_s <= 3.0
    E = (plan.position_m - plan.drones_m)[k, 0, 2]
    Z = cumulative_trapezoid(E, plan.t_s[k], initial=0.0)
    q = plan.drones_m[k, 0, 2]
    qd = np.gradient(q, plan.t_s[k])
    qdd = np.gradient(qd, plan.t_s[k])
    kp, kd, m = s.controller.kp[0, 2, 2], s.controller.kd[0, 2, 2], s.masses_kg[0]
    lhs = kp * E + 1.0 * kp * Z
    rhs = m * qdd + kd * qd
    assert np.abs(lhs - rhs)[5:-5].max() < 0.01 * np.abs(rhs).max()
    rep = validate(s, plan, f)
    assert rep.success, rep.message
    assert rep.peak_ratio_of_max <= 1.5 and rep.tracking_m < 0.005
    assert np.all(np.array(rep.taut_s) >= plan.turn_s[:, 0])


def test_stacked_drones_start_on_spread_floor_spots(stacked):
    """Below their places the long- and short-cable drones sit 0.35 m apart (safe 0.6 m):
    the validation says so, naming the pair; the default plan spreads the floor spots
    within the cables' reach and rises in two stages, every pair apart at every sample."""
    from formation_opt.liftoff import plan_liftoff, validate

    s, w, f = stacked
    args = (s, f.positions_m, f.references_m, w.position_m, w.rotation)
    safe = 0.6
    iu, ju = np.triu_indices(s.n, 1)
    close = plan_liftoff(*args, tensions_n=f.tensions_n, spread=False)
    g = close.start_drones_m
    d_floor = np.linalg.norm(g[iu] - g[ju], axis=1)
    assert d_floor.min() < 0.4
    rep = validate(s, close, f)
    assert not rep.success and not rep.distance_ok
    assert rep.min_distance_m == pytest.approx(d_floor.min(), abs=1e-9)
    assert rep.min_distance_t_s == 0.0
    assert f"drones {rep.min_distance_pair[0]} and {rep.min_distance_pair[1]} 0.346 m apart" \
        in rep.message and "safe distance 0.6 m" in rep.message

    plan = plan_liftoff(*args, tensions_n=f.tensions_n)
    assert plan.spread_m > 0.1
    X = plan.drones_m                                       # every sample, the floor included
    d = np.linalg.norm(X[:, iu] - X[:, ju], axis=2)
    assert d.min() >= safe - 1e-3
    # on the floor every cable is slack: the drone is within its cable's reach, slack_m short
    p_g = fo.attachment_points(s, plan.ground_payload_m, fo.quat_to_matrix(plan.ground_quat))
    assert np.all(np.linalg.norm(plan.start_drones_m - p_g, axis=1) <= s.cable_lengths_m - 0.03 + 1e-9)
    np.testing.assert_allclose(plan.start_drones_m[:, 2], 0.0)
    rep = validate(s, plan, f)
    assert rep.success, rep.message
    assert rep.distance_ok and rep.sim_min_distance_m >= safe - 0.005
    assert rep.peak_ratio_of_max <= 1.5


def test_tilted_formation_that_cannot_be_rebalanced_fails_with_the_reason():
    """A first formation pitched 5 deg: turned level on the floor, its six cables cannot
    carry the weight without a sideways pull (W sin 5 deg by hand); the payload swings off
    its path in the simulator and the lift-off fails saying why."""
    from formation_opt.liftoff import plan_liftoff, validate

    d = _stacked_ring()
    d["mission"]["waypoints"][0]["rpy_deg"] = [0, 5, 0]
    s = fo.system_from_dict(d, source="tilted ring")
    w = s.waypoints[0]
    f = fo.FormationSolver(s, fo.SolverOptions(starts=8, seed=0)).solve(w.position_m, w.rotation)
    plan = plan_liftoff(s, f.positions_m, f.references_m, w.position_m, w.rotation,
                        tensions_n=f.tensions_n)
    weight = s.payload.mass_kg * s.gravity
    assert plan.sideways_n == pytest.approx(weight * np.sin(np.radians(5.0)), rel=0.05)
    rep = validate(s, plan, f)
    assert not rep.success and rep.swing_m > 0.02
    assert "tilted 5.00 deg from level" in rep.message and "level waypoint" in rep.message


def _bar(kp, kd, waypoints=None, liftoff=None):
    """Two 0.6 kg drones on vertical 1 m cables holding a 1 kg bar (attachments +-0.2 m on x)."""
    d = {"name": "bar", "gravity": 9.81, "constraints": {"safe_distance": 0.0},
         "controller": {"model": "integral", "kp": kp, "kd": kd},
         "drones": [{"name": f"d{i}", "mass": 0.6, "cable_length": 1.0, "max_thrust": 30.0,
                     "power_coeff": 1.0} for i in (1, 2)],
         "payload": {"mass": 1.0, "attachments": [[0.2, 0, 0], [-0.2, 0, 0]],
                     "inertia": {"box": [0.4, 0.1, 0.02]}},
         "mission": {"waypoints": waypoints or [{"t": 0.0, "position": [0, 0, 1.5]}]}}
    if liftoff is not None:
        d["liftoff"] = liftoff
    return d


def _swing(m, M, k, kp, kd, ki):
    """Eigenvalues of a drone (mass m, PID) with a mass M hanging on a spring k (the cable's
    horizontal stiffness T / l): states [Z, x, x', x_M, x_M']."""
    return np.linalg.eigvals(np.array([[0, 1, 0, 0, 0], [0, 0, 1, 0, 0],
                                       [-ki * kp / m, -(kp + k) / m, -kd / m, k / m, 0],
                                       [0, 0, 0, 0, 1], [0, k / M, 0, -k / M, 0]]))


@pytest.mark.parametrize("kp, kd, ki", [(6.0, 4.0, 1.0), (1.0, 1.0, 1.0), (3.0, 2.0, 0.5)])
def test_loaded_integral_decay_rate_matches_a_hand_derivation(kp, kd, ki):
    """Two drones holding a bar on vertical cables, references fixed, per drone (tension
    T = m_L g / 2, k = T / l, r = 0.2 m, J the bar's inertia): together up/down
    (m + m_L/2) s^3 + kd s^2 + kp s + ki kp; opposite up/down (pitch)
    (m + J_yy / (2 r^2)) s^3 + ...; together sideways a swing with m_L / 2; opposite along y
    (yaw) a swing with J_zz / (2 r^2); opposite along x (the bar cannot stretch) a drone on
    the spring k alone: m s^3 + kd s^2 + (kp + k) s + ki kp. The roll about the bar is
    neutral. The rate is -max Re over these."""
    from formation_opt.liftoff._integral import loaded_decay_rate_per_s

    s = fo.system_from_dict(_bar(kp, kd), source="bar")
    w = s.waypoints[0]
    f = fo.FormationSolver(s).solve(w.position_m, w.rotation)
    m, mL, g, L, r = 0.6, 1.0, 9.81, 1.0, 0.2
    Jyy, Jzz = (0.4 ** 2 + 0.02 ** 2) / 12, (0.4 ** 2 + 0.1 ** 2) / 12
    k = mL * g / 2 / L
    lam = np.concatenate([np.roots([m + mL / 2, kd, kp, ki * kp]),
                          np.roots([m + Jyy / (2 * r * r), kd, kp, ki * kp]),
                          np.roots([m, kd, kp + k, ki * kp]),
                          _swing(m, mL / 2, k, kp, kd, ki), _swing(m, Jzz / (2 * r * r), k, kp, kd, ki)])
    want = -lam.real.max()
    assert loaded_decay_rate_per_s(s, f, ki) == pytest.approx(want, rel=1e-6, abs=1e-9)


def test_integral_plan_needs_a_positive_ki():
    from formation_opt.core import InputError
    from formation_opt.liftoff import plan_liftoff

    s = fo.system_from_dict(_bar(6.0, 4.0), source="bar")
    w = s.waypoints[0]
    f = fo.FormationSolver(s).solve(w.position_m, w.rotation)
    with pytest.raises(InputError, match="ki"):
        plan_liftoff(s, f.positions_m, f.references_m, w.position_m, w.rotation,
                     tensions_n=f.tensions_n, ki_per_s=0.0)
    plan = plan_liftoff(s, f.positions_m, f.references_m, w.position_m, w.rotation,
                        tensions_n=f.tensions_n)
    # hand derivation: at t = 0 the motion is at rest with zero jerk, so E = A_P^-1 (w - K_I Z)
    # has E'(0) = A_P^-1 w'(0) = 0: the references start at rest (one-sided differences
    # gave 0.03 m/s on soft loops)
    assert np.abs(plan.velocity_mps[0]).max() < 1e-4


def _two_stacks(dx):
    """Two stacks of two drones each (0.1 m apart on the floor, the rise ending 1.0 and
    1.7 m up; safe 0.6 m), ``dx`` apart; attachments below on the floor, 2 m cables."""
    g0 = np.array([[0.0, 0.0], [0.1, 0.0], [dx, 0.0], [dx + 0.1, 0.0]])
    b = np.column_stack([g0, [1.0, 1.7, 1.0, 1.7]])
    a = np.column_stack([g0, np.zeros(4)])
    return g0, b, a, np.full(4, 2.0), np.full((4, 4), 0.6)


def test_far_pairs_left_out_of_the_spread_program_change_nothing(monkeypatch):
    """Two stacks 5 m apart: the program leaves out the pairs across the stacks (they can
    never conflict); its spots equal those of each stack spread on its own (a second
    solve), and every pair of the sampled motion (floor, straight up, straight to b) keeps
    its safe distance. A failed program names SLSQP's status."""
    import formation_opt.liftoff._spots as sp

    g0, b, a, L, safe = _two_stacks(5.0)
    g, zs = sp.spread_spots(g0, b, a, L, 0.03, safe, 0.0)
    for k in (slice(0, 2), slice(2, 4)):
        g1, z1 = sp.spread_spots(g0[k], b[k], a[k], L[k], 0.03, safe[k, k], 0.0)
        np.testing.assert_allclose(g[k], g1, atol=1e-5)
        np.testing.assert_allclose(zs[k], z1, atol=1e-5)
    s = np.linspace(0, 1, 101)[:, None, None]
    top = np.column_stack([g, zs])
    up = [np.column_stack([g, u * zs])[None] for u in np.linspace(0, 1, 51)]
    path = np.concatenate(up + [(1 - s) * top[None] + s * b[None]])
    iu, ju = np.triu_indices(4, 1)
    d = np.linalg.norm(path[:, iu] - path[:, ju], axis=2).min(axis=0)
    assert d.min() >= 0.6 - 0.002 - 1e-9                  # the end dip allowed at b
    monkeypatch.setattr(sp, "_check", lambda *a, **k: False)
    assert sp.spread_spots(g0, b, a, L, 0.03, safe, 0.0) is None
    assert "SLSQP status" in sp.LAST_STATUS["message"]
    assert "2 of 6 pairs constrained" in sp.LAST_STATUS["message"]
