"""A flat payload's inertia written with rounded digits (J1 + J2 a little short of J3) is
accepted and moved onto the flat-body limit; MuJoCo (an independent check of the triangle
inequality) accepts the result. A shortfall that rounding cannot explain is still refused."""

import copy

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from conftest import DATA
from formation_opt import InputError
from formation_opt.model import system_from_dict

PLATE = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))


def _inertia(value):
    d = copy.deepcopy(PLATE)
    d["payload"]["inertia"] = value
    return system_from_dict(d, "plate.yaml").payload.inertia_kgm2


def _mujoco_accepts(J):
    import mujoco

    full = " ".join(f"{v:.12g}" for v in (J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]))
    mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/>"
        f"<inertial pos='0 0 0' mass='1' fullinertia='{full}'/></body></worldbody></mujoco>")


def test_mujoco_refuses_what_the_old_check_refused():
    import mujoco

    with pytest.raises(ValueError, match="A \\+ B >= C"):
        _mujoco_accepts(np.diag([2.5312, 2.5312, 5.0625]))    # why J is moved, not only allowed
    assert mujoco is not None


def test_thin_ring_rounded_to_4_decimals_is_accepted():
    # thin ring of mass m, radius r: J1 = J2 = m r^2 / 2, J3 = m r^2 (here m r^2 = 5.0625)
    given = np.array([2.5312, 2.5312, 5.0625])
    J = _inertia(given.tolist())
    ev = np.linalg.eigvalsh(J)
    assert ev[0] + ev[1] >= ev[2]
    np.testing.assert_allclose(np.diag(J), given, rtol=1e-3 * 5.0625 / 2.5312)
    assert np.count_nonzero(J - np.diag(np.diag(J))) == 0
    _mujoco_accepts(J)


def test_rotated_thin_disc_rounded_to_4_significant_digits():
    # thin disc m r^2 / 4, m r^2 / 4, m r^2 / 2 with m = 0.9 kg, r = 0.35 m, turned about x and z
    m, r = 0.9, 0.35
    R = Rotation.from_euler("xz", [30, 40], degrees=True).as_matrix()
    exact = R @ np.diag([m * r * r / 4, m * r * r / 4, m * r * r / 2]) @ R.T
    rounded = np.array([[float(f"{v:.4g}") for v in row] for row in exact])
    rounded = 0.5 * (rounded + rounded.T)
    ev = np.linalg.eigvalsh(rounded)
    J = _inertia(rounded.tolist())
    got = np.linalg.eigvalsh(J)
    assert got[0] + got[1] >= got[2]
    np.testing.assert_allclose(got, np.linalg.eigvalsh(exact), rtol=2e-3)
    np.testing.assert_allclose(J, rounded, atol=1e-3 * ev[2])
    _mujoco_accepts(J)


@pytest.mark.parametrize("j3, ok", [(2.0019, True),      # 0.0019 / 2.0019 = 0.095 % short
                                    (2.0021, False),     # 0.0021 / 2.0021 = 0.105 % short
                                    (2.01, False), (3.0, False)])
def test_the_tolerance_is_a_tenth_of_a_percent_of_j3(j3, ok):
    if ok:
        J = _inertia([1.0, 1.0, j3])
        assert J[2, 2] <= 2.0 and J[2, 2] == pytest.approx(2.0, rel=1e-8)
        return
    with pytest.raises(InputError) as e:
        _inertia([1.0, 1.0, j3])
    text = str(e.value)
    assert "plate.yaml: payload.inertia" in text and "triangle inequality" in text
    assert f"{(j3 - 2.0) / j3:.2%} of J3" in text
