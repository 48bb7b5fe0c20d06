"""The system model refuses malformed or non-physical input before any solve."""

import copy

import numpy as np
import pytest
import yaml

import formation_opt as fo
from conftest import DATA
from formation_opt import InputError

BASE = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))


def load(mod):
    d = copy.deepcopy(BASE)
    mod(d)
    return fo.system_from_dict(d, "mission.yaml")


def test_bundled_examples_load():
    for f in sorted(DATA.glob("*.yaml")):
        data = yaml.safe_load(open(f))
        if "drones" in data and "mission" in data:
            s = fo.load_system(f, require_mission=True)
            assert s.n >= 3 and len(s.waypoints) >= 1


def test_point_mass_example_values():
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    np.testing.assert_allclose(s.cable_lengths_m, [1.65, 1.02, 0.98])
    np.testing.assert_allclose(s.masses_kg, [0.67] * 3)
    assert s.payload.mass_kg == 0.41
    assert s.constraints.equal_altitude
    np.testing.assert_allclose(s.controller.kp[1], np.diag([9, 6, 9]))
    np.testing.assert_allclose(s.controller.kp_coupling[0, 1], 2.25 * np.eye(3))
    np.testing.assert_allclose(s.controller.kp_coupling[1, 1], 0.0)
    with pytest.raises(ValueError):  # stored arrays are read-only
        s.payload.attachments_m[0, 0] = 1.0


@pytest.mark.parametrize("mod, key, words", [
    (lambda d: d["drones"][1].__setitem__("mass", -0.67), "drones[1].mass", "positive"),
    (lambda d: d["drones"][0].__setitem__("mass", float("nan")), "drones[0].mass", "finite"),
    (lambda d: d["drones"][2].__setitem__("cable_length", 0), "drones[2].cable_length", "positive"),
    (lambda d: d["drones"][0].__setitem__("mass", "heavy"), "drones[0].mass", "number"),
    (lambda d: d["drones"][0].pop("max_thrust"), "drones[0].max_thrust", "missing"),
    (lambda d: d["drones"][0].__setitem__("cable_lenght", 1.0), "drones[0].cable_lenght", "cable_length"),
    (lambda d: d.__setitem__("contraints", {}), "contraints", "constraints"),
    (lambda d: d["payload"].__setitem__("attachments", [[0, 0, 0]] * 2), "payload.attachments", "3 attachment"),
    (lambda d: d["payload"].__setitem__("attachments", [[0, 0]] * 3), "payload.attachments", "3 numbers"),
    (lambda d: d["payload"].__setitem__("mass", 0), "payload.mass", "positive"),
    (lambda d: d["controller"].__setitem__("kp", [[1, 2], [3, 4]]), "controller.kp", "3x3"),
    (lambda d: d["controller"].__setitem__("kp", [9, -6, 9]), "controller.kp", "positive definite"),
    (lambda d: d["controller"].__setitem__("model", "pid"), "controller.model", "'pd' or 'integral'"),
    (lambda d: d["controller"].__setitem__("delay", -0.1), "controller.delay", "non-negative"),
    (lambda d: d["constraints"].__setitem__("safe_distance", [[0, 1], [1, 0]]), "constraints.safe_distance", "3 x 3"),
    (lambda d: d["constraints"].__setitem__("equal_altitude", "yes"), "constraints.equal_altitude", "true or false"),
    (lambda d: d["mission"]["waypoints"][0].__setitem__("position", [0, 0]), "mission.waypoints[0].position", "shape"),
    (lambda d: d["mission"]["waypoints"].append({"t": 0.0, "position": [0, 0, 1]}), "mission.waypoints[1].t", "increase"),
    (lambda d: d["drones"].__setitem__(1, dict(d["drones"][0])), "drones[1].name", "unique"),
    (lambda d: d.__setitem__("gravity", 0), "gravity", "positive"),
])
def test_bad_input_names_key(mod, key, words):
    with pytest.raises(InputError) as exc:
        load(mod)
    msg = str(exc.value)
    assert msg.startswith("mission.yaml: "), msg
    assert exc.value.key == key, msg
    assert words in msg, msg


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(InputError, match="file not found"):
        fo.load_system(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("drones: [ {name: a\n")
    with pytest.raises(InputError, match=r"bad.yaml: line \d+"):
        fo.load_system(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(InputError, match="empty"):
        fo.load_system(empty)


def test_per_drone_gains_and_graph():
    def mod(d):
        d["drones"][0]["kp"] = [[10, 1, 0], [1, 10, 0], [0, 0, 10]]
        d["drones"][2]["delay"] = 0.08
        d["controller"]["graph"] = [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    s = load(mod)
    np.testing.assert_allclose(s.controller.kp[0], [[10, 1, 0], [1, 10, 0], [0, 0, 10]])
    np.testing.assert_allclose(s.controller.delay_s, [0.04, 0.04, 0.08])
    np.testing.assert_allclose(s.controller.kp_coupling[0, 2], 0.0)
    np.testing.assert_allclose(s.controller.kp_coupling[1, 2], 2.25 * np.eye(3))


def test_rotations_roundtrip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform([-80, -80, -170], [80, 80, 170])
        R = fo.rpy_to_matrix(rpy)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(fo.matrix_to_rpy(R), rpy, atol=1e-9)
        np.testing.assert_allclose(fo.quat_to_matrix(fo.matrix_to_quat(R)), R, atol=1e-12)
    # R = Rz(yaw) Ry(pitch) Rx(roll): a pure yaw of 90 deg maps x to y
    np.testing.assert_allclose(fo.rpy_to_matrix([0, 0, 90]) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_rotation_convention_by_hand():
    """rpy_to_matrix (a scipy wrapper) against elementary rotations written here."""
    roll, pitch, yaw = np.radians([30.0, 20.0, 10.0])
    c, s = np.cos, np.sin
    Rx = np.array([[1, 0, 0], [0, c(roll), -s(roll)], [0, s(roll), c(roll)]])
    Ry = np.array([[c(pitch), 0, s(pitch)], [0, 1, 0], [-s(pitch), 0, c(pitch)]])
    Rz = np.array([[c(yaw), -s(yaw), 0], [s(yaw), c(yaw), 0], [0, 0, 1]])
    R = fo.rpy_to_matrix([30.0, 20.0, 10.0])
    np.testing.assert_allclose(R, Rz @ Ry @ Rx, atol=1e-12)
    # [w, x, y, z] of the same rotation, from the half-angle product of the three axes
    qx = np.array([c(roll / 2), s(roll / 2), 0, 0])
    qy = np.array([c(pitch / 2), 0, s(pitch / 2), 0])
    qz = np.array([c(yaw / 2), 0, 0, s(yaw / 2)])

    def mul(a, b):  # Hamilton product, scalar first
        return np.array([a[0] * b[0] - a[1:] @ b[1:],
                         *(a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:]))])

    q = mul(qz, mul(qy, qx))
    np.testing.assert_allclose(fo.matrix_to_quat(R), q, atol=1e-12)
    np.testing.assert_allclose(fo.quat_to_matrix(q), R, atol=1e-12)
    np.testing.assert_allclose(fo.quat_to_matrix(-3.0 * q), R, atol=1e-12)   # any scale or sign
    with pytest.raises(ValueError, match="non-zero, finite"):
        fo.quat_to_matrix([0.0, 0.0, 0.0, 0.0])
    assert fo.matrix_to_quat(fo.rpy_to_matrix([0, 0, 270]))[0] >= 0       # w >= 0
    # overflow-safe normalisation: a 90 degree roll written with huge components
    np.testing.assert_allclose(fo.matrix_to_rpy(fo.quat_to_matrix([1e308, 1e308, 0, 0])),
                               [90, 0, 0], atol=1e-9)
    # slerp halfway between identity and a 90 degree yaw is a 45 degree yaw (shorter arc,
    # also when q1 is given with the other sign)
    Rz90 = fo.rpy_to_matrix([0, 0, 90])
    q1 = fo.matrix_to_quat(Rz90)
    for sign in (1.0, -1.0):
        np.testing.assert_allclose(fo.quat_to_matrix(fo.slerp([1, 0, 0, 0], sign * q1, 0.5)),
                                   fo.rpy_to_matrix([0, 0, 45]), atol=1e-12)
    np.testing.assert_allclose(fo.quat_to_matrix(fo.slerp([1, 0, 0, 0], q1, 1.0)), Rz90, atol=1e-12)


def test_numbers_yaml_reads_as_text_and_duplicate_keys(tmp_path):
    # YAML 1.1 reads a plain 41e-2 (no dot) as a string: read_yaml reads the number
    f = tmp_path / "exp.yaml"
    text = (DATA / "point_mass_ch8.yaml").read_text().replace("mass: 0.41", "mass: 41e-2")
    assert "  mass: 41e-2\n" in text and yaml.safe_load(text)["payload"]["mass"] == "41e-2"
    f.write_text(text)
    assert fo.load_system(f).payload.mass_kg == pytest.approx(0.41)
    with pytest.raises(InputError, match="without quotes"):   # a quoted number is text
        load(lambda d: d["payload"].__setitem__("mass", "41e-2"))
    with pytest.raises(InputError, match="finite"):
        load(lambda d: d["drones"][0].__setitem__("mass", 10 ** 400))
    f = tmp_path / "dup.yaml"
    f.write_text("gravity: 9.81\ngravity: 9.8\ndrones: []\n")
    with pytest.raises(InputError, match="appears twice"):
        fo.load_system(f)


def test_per_drone_controller_gains_forms():
    s = load(lambda d: d["controller"].__setitem__(
        "kp", {"uav1": [9, 6, 9], "uav2": [10, 6, 9], "uav3": 11}))
    np.testing.assert_allclose(s.controller.kp[:, 0, 0], [9, 10, 11])
    np.testing.assert_allclose(s.controller.kp[2], 11 * np.eye(3))
    s = load(lambda d: d["controller"].__setitem__(
        "kd", [np.diag([3, 2, 2]).tolist(), np.diag([4, 2, 2]).tolist(), np.diag([5, 2, 2]).tolist()]))
    np.testing.assert_allclose(s.controller.kd[:, 0, 0], [3, 4, 5])
    with pytest.raises(InputError, match="no kp for drone"):
        load(lambda d: d["controller"].__setitem__("kp", {"uav1": [9, 6, 9]}))
    with pytest.raises(InputError, match="unknown drone"):
        load(lambda d: d["controller"].__setitem__("kp", {"uav9": [9, 6, 9]}))
    # three drones' diagonals written as a 3x3 list are not silently read as one matrix
    with pytest.raises(InputError, match="one full gain matrix"):
        load(lambda d: d["controller"].__setitem__("kp", [[9, 6, 9]] * 3))
    with pytest.raises(InputError, match="one diagonal per drone"):
        load(lambda d: d["controller"].__setitem__("kp_coupling", [[2.25, 2.25, 2.25]] * 3))
    # nearly symmetric is not symmetric (numpy's default rtol would have let it through)
    with pytest.raises(InputError, match="symmetric"):
        load(lambda d: d["controller"].__setitem__("kp", [[9, 1, 0], [1.000005, 6, 0], [0, 0, 9]]))
