"""Forward statics against hand derivations (symmetric two-drone V, a slack cable) and against
the formation solver's answer (a different method: IPOPT on the inverse problem)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

import formation_opt as fo
from conftest import DATA
from formation_opt.model import StaticsParams, forward_statics

G = 9.81


def _two_drone_system(kx=4.0, kz=9.0, m_payload=0.3, length=1.0, coupling=0.0):
    return fo.system_from_dict({
        "gravity": G,
        "drones": [{"name": "a", "mass": 0.5, "cable_length": length, "max_thrust": 20.0},
                   {"name": "b", "mass": 0.5, "cable_length": length, "max_thrust": 20.0}],
        "payload": {"mass": m_payload},
        "constraints": {"safe_distance": 0.1},
        "controller": {"model": "pd", "kp": [kx, kx, kz], "kd": [1, 1, 1],
                       "kp_coupling": coupling, "kd_coupling": 0.0},
    })


def _hand_v(a, h, kx, kz, m_payload, length, coupling=0.0):
    """Symmetric V: references at (+-a, 0, h). Unknown: the cable angle theta from vertical.

    Tension T = m_L g / (2 cos theta). Drone at x_d = a - T sin(theta) / k_eff (the coupling
    spring between the drones sees twice the offset: k_eff = kx + 2 k_c), z_d = h - T cos / kz
    (the vertical offsets are equal, so the coupling does not act), payload at x = 0, and the
    geometry asks x_d = l sin(theta)."""
    keff = kx + 2 * coupling

    def resid(th):
        T = m_payload * G / (2 * np.cos(th))
        return a - T * np.sin(th) / keff - length * np.sin(th)

    th = brentq(resid, 0.0, np.pi / 2 - 1e-9, xtol=1e-15)
    T = m_payload * G / (2 * np.cos(th))
    xd = length * np.sin(th)
    zd = h - T * np.cos(th) / kz
    return th, T, xd, zd, zd - length * np.cos(th)


@pytest.mark.parametrize("coupling", [0.0, 1.5])
def test_symmetric_v_matches_hand_derivation(coupling):
    a, h = 0.6, 2.0
    s = _two_drone_system(coupling=coupling)
    e = forward_statics(s, [[-a, 0, h], [a, 0, h]])
    assert e.success[0], e.message
    th, T, xd, zd, zL = _hand_v(a, h, 4.0, 9.0, 0.3, 1.0, coupling)
    np.testing.assert_allclose(e.tensions_n[0], [T, T], atol=1e-9)
    np.testing.assert_allclose(e.positions_m[0], [[-xd, 0, zd], [xd, 0, zd]], atol=1e-9)
    np.testing.assert_allclose(e.payload_position_m[0], [0, 0, zL], atol=1e-9)
    # thrust at rest: weight plus the cable pull, and the hover power xi ||mu||^1.5 (xi = 1)
    mu = np.array([T * np.sin(th), 0, 0.5 * G + T * np.cos(th)])
    np.testing.assert_allclose(e.power_w[0], [np.linalg.norm(mu) ** 1.5] * 2, rtol=1e-9)


def test_payload_mass_error_batched_against_hand_derivation():
    s = _two_drone_system()
    masses = np.array([0.2, 0.3, 0.45])
    e = forward_statics(s, [[-0.6, 0, 2.0], [0.6, 0, 2.0]], StaticsParams(payload_mass_kg=masses))
    assert e.success.all()
    for k, m in enumerate(masses):
        _, T, _, _, zL = _hand_v(0.6, 2.0, 4.0, 9.0, m, 1.0)
        assert e.tensions_n[k, 0] == pytest.approx(T, abs=1e-9)
        assert e.payload_position_m[k, 2] == pytest.approx(zL, abs=1e-9)


def test_slack_cable_carries_nothing():
    """Drone b is sent to the payload's height beside it: its cable goes slack and the payload
    hangs straight below drone a, which sags by m_L g / k_z."""
    s = _two_drone_system()
    e = forward_statics(s, [[0, 0, 2.0], [0.5, 0, 1.0]])
    assert e.success[0], e.message
    assert e.slack[0].tolist() == [False, True]
    assert e.tensions_n[0, 1] == 0.0
    za = 2.0 - 0.3 * G / 9.0
    np.testing.assert_allclose(e.positions_m[0, 0], [0, 0, za], atol=1e-9)
    np.testing.assert_allclose(e.positions_m[0, 1], [0.5, 0, 1.0], atol=1e-9)
    np.testing.assert_allclose(e.payload_position_m[0], [0, 0, za - 1.0], atol=1e-9)


@pytest.mark.parametrize("mission", ["point_mass_ch8.yaml", "rigid_plate_4.yaml"])
def test_references_of_solved_formation_settle_at_it(mission):
    """The formation solver (IPOPT, inverse problem) and forward statics (Newton on the
    equilibrium) are different computations; the solver's references must settle at its
    formation, payload pose included."""
    s = fo.load_system(DATA / mission)
    w = s.waypoints[-1]
    r = fo.FormationSolver(s, fo.SolverOptions(seed=0)).solve(w.position_m, w.rotation)
    assert r.success
    e = forward_statics(s, r.references_m)
    assert e.success[0], e.message
    np.testing.assert_allclose(e.positions_m[0], r.positions_m, atol=1e-7)
    np.testing.assert_allclose(e.payload_position_m[0], w.position_m, atol=1e-7)
    np.testing.assert_allclose(e.payload_rotation[0], w.rotation, atol=1e-7)
    np.testing.assert_allclose(e.tensions_n[0], r.tensions_n, atol=1e-6)


def test_integral_controller_drones_sit_on_their_references():
    d = fo.read_yaml(DATA / "point_mass_ch8.yaml")
    d["controller"]["model"] = "integral"
    s = fo.system_from_dict(d)
    refs = np.array([[0.9, -0.8, 2.0], [-0.4, -0.2, 2.0], [0.1, 0.45, 2.0]])
    e = forward_statics(s, refs)
    assert e.success[0]
    np.testing.assert_allclose(e.positions_m[0], refs, atol=1e-12)
    # the payload hangs where every taut cable has its length
    c = e.positions_m[0] - e.payload_position_m[0]
    taut = ~e.slack[0]
    np.testing.assert_allclose(np.linalg.norm(c, axis=1)[taut], s.cable_lengths_m[taut], atol=1e-9)
    np.testing.assert_allclose((e.tensions_n[0][:, None] * c / s.cable_lengths_m[:, None]).sum(0),
                               [0, 0, s.payload.mass_kg * s.gravity], atol=1e-9)


def test_bad_input_is_refused():
    s = _two_drone_system()
    with pytest.raises(fo.InputError, match="references_m"):
        forward_statics(s, np.zeros((3, 3)))
    with pytest.raises(fo.InputError, match="references_m"):
        forward_statics(s, [[0, 0, np.nan], [1, 0, 2]])
    with pytest.raises(fo.InputError, match="cable_lengths_m"):
        forward_statics(s, [[0, 0, 2], [1, 0, 2]], StaticsParams(cable_lengths_m=[1.0, -1.0]))
    with pytest.raises(fo.InputError, match="batch sizes"):
        forward_statics(s, np.zeros((4, 2, 3)), StaticsParams(payload_mass_kg=[0.1, 0.2]))
    with pytest.raises(fo.InputError, match="System"):
        forward_statics(None, np.zeros((2, 3)))


def test_integral_teams_with_more_cables_than_the_payload_has_freedoms_are_refused():
    """Integral action pins the drones, so the payload hangs from fixed points: its 6 (rigid) or
    3 (point mass) freedoms cannot share the load of more taut cables without their elasticity,
    which the model leaves out. Newton's Jacobian is singular there: a 30-drone ring's optimised
    formation itself "did not settle", and a failure study reported a 282 km payload shift."""
    from conftest import ring_team_data

    ring = fo.system_from_dict(ring_team_data(8), source="ring8.yaml")       # rigid, 8 > 6
    with pytest.raises(fo.InputError, match="controller.model") as exc:
        forward_statics(ring, np.zeros((8, 3)) + [0.0, 0.0, 2.5])
    assert "8 drones" in str(exc.value) and "at most 6" in str(exc.value)
    d = fo.read_yaml(DATA / "point_mass_ch8.yaml")
    d["controller"]["model"] = "integral"
    d["drones"].append({**d["drones"][0], "name": "uav4"})
    if "attachments" in d["payload"]:
        d["payload"]["attachments"] = [[0.0, 0.0, 0.0]] * 4
    four = fo.system_from_dict(d, source="pm4.yaml")                         # point mass, 4 > 3
    with pytest.raises(fo.InputError, match="at most 3"):
        forward_statics(four, np.zeros((4, 3)) + [0.0, 0.0, 2.0])
    pd8 = fo.system_from_dict({**ring_team_data(8), "controller": {"model": "pd", "kp": 5.0,
                                                                    "kd": 3.0}}, source="pd8.yaml")
    r = fo.FormationSolver(pd8).solve(np.array([0.0, 0.0, 1.5]))
    e = forward_statics(pd8, r.references_m)                                 # pd: determinate
    assert e.success[0]
    np.testing.assert_allclose(e.positions_m[0], r.positions_m, atol=1e-6)
