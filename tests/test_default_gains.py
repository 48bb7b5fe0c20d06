"""A mission flown on default (soft) gains says so.

The loader records which of ``controller.kp`` / ``kd`` the file left out
(``Controller.gains_defaulted``); the closed-loop simulation's report (``simulate`` and
``solve --simulate``: its message, ``warnings`` in sim_summary.json, the solve summary) then
names those gains, their values and where to set them. A 30-drone ring on
``model: integral`` without gains strayed 0.2-0.56 m from its plan with nothing saying the
gains were never set. Missions that give their gains get no warning.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

import cli
from conftest import DATA
from formation_opt.model import read_yaml, system_from_dict


def plate(**controller):
    """data/rigid_plate_4.yaml with its controller section replaced by ``controller``."""
    data = copy.deepcopy(read_yaml(DATA / "rigid_plate_4.yaml"))
    data["controller"] = controller
    return data


def test_gains_given_in_the_file_are_not_defaulted():
    sysm = system_from_dict(read_yaml(DATA / "rigid_plate_4.yaml"))
    assert sysm.controller.gains_defaulted == ()
    np.testing.assert_allclose(sysm.controller.kp[0], np.diag([9, 9, 12]))   # the file's


def test_gains_left_out_are_recorded_with_their_default_value():
    sysm = system_from_dict(plate(model="integral"))
    assert sysm.controller.gains_defaulted == ("kp", "kd")
    for k in (sysm.controller.kp, sysm.controller.kd):        # 1 on every axis, every drone
        np.testing.assert_array_equal(k, np.broadcast_to(np.eye(3), (4, 3, 3)))
    # pd needs kp; kd alone may be left out
    assert system_from_dict(plate(model="pd", kp=5.0)).controller.gains_defaulted == ("kd",)


def test_per_drone_gains_count_as_given_only_for_every_drone():
    every = plate(model="integral", kd=2.0)
    for d in every["drones"]:
        d["kp"] = 4.0
    assert system_from_dict(every).controller.gains_defaulted == ()
    some = copy.deepcopy(every)
    del some["drones"][2]["kp"]                  # cf3 falls back to the default kp
    sysm = system_from_dict(some)
    assert sysm.controller.gains_defaulted == ("kp",)
    np.testing.assert_array_equal(sysm.controller.kp[2], np.eye(3))
    # the warning names the one drone that flew the default, not the whole team
    from formation_opt.simulation._report import default_gains_warning

    assert sysm.controller.defaulted_drones == (some["drones"][2]["name"],)
    w = default_gains_warning(sysm)
    assert f"for {some['drones'][2]['name']} (1 of {len(some['drones'])} drones" in w


def point_mass_mission(tmp_path, controller=None):
    """data/point_mass_ch8.yaml (one waypoint, three drones), optionally its controller
    replaced: the cheapest solve with a trajectory and a simulation."""
    data = read_yaml(DATA / "point_mass_ch8.yaml")
    if controller is not None:
        data["controller"] = controller
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def solve_simulate(tmp_path, capsys, controller=None):
    mission = point_mass_mission(tmp_path, controller)
    out = tmp_path / "out"
    rc = cli.main(["solve", str(mission), "-o", str(out), "--no-plot", "--simulate"])
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    return mission, out, printed.out


@pytest.fixture(scope="module")
def defaulted_run(tmp_path_factory):
    """``solve --simulate`` of the point-mass mission on ``model: integral`` without gains."""
    tmp = tmp_path_factory.mktemp("defaulted")
    mission = point_mass_mission(tmp, {"model": "integral"})
    out = tmp / "out"
    assert cli.main(["solve", str(mission), "-o", str(out), "--no-plot", "--simulate",
                     "--quiet"]) == 0
    return mission, out


def check_warning(text: str, mission) -> None:
    # names the file, both gains left out, their values, ki of the integral loop, the remedy
    assert f"{mission} gives no controller.kp and controller.kd" in text
    assert "kp = 1 N/m, kd = 1 N s/m on every axis" in text
    assert "ki = 1/s" in text
    assert "formation-opt tune" in text


def test_solve_simulate_warns_about_default_gains(defaulted_run):
    mission, out = defaulted_run
    sim = json.loads((out / "summary.json").read_text())["simulation"]
    assert sim["status"] != "skipped"
    (warning,) = json.loads((out / "sim" / "sim_summary.json").read_text())["warnings"]
    check_warning(warning, mission)
    assert sim["message"].endswith(f"; warning: {warning}")     # solve's summary line


def test_simulate_prints_the_warning(defaulted_run, tmp_path, capsys):
    mission, out = defaulted_run
    rc = cli.main(["simulate", str(mission), str(out), "-o", str(tmp_path / "sim"),
                   "--hold-s", "0.2", "--no-plot"])
    printed = capsys.readouterr().out
    assert rc == 0
    (line,) = [ln for ln in printed.splitlines() if "warning:" in ln]
    check_warning(line, mission)


def test_no_warning_when_the_gains_are_given(tmp_path, capsys):
    _, out, printed = solve_simulate(tmp_path, capsys)        # the file's pd gains
    sim = json.loads((out / "summary.json").read_text())["simulation"]
    assert sim["status"] == "within_limits"
    assert json.loads((out / "sim" / "sim_summary.json").read_text())["warnings"] == []
    assert "warning" not in sim["message"] and "controller.kp" not in printed
