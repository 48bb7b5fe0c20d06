"""The ``trajectory:`` section, time stretching under limits, the one-piece trap, violations."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

import formation_opt as fo
from conftest import DATA
from formation_opt.trajectory._options import parse_options
from formation_opt.trajectory._output import write_trajectories

PLATE = fo.read_yaml(DATA / "rigid_plate_4.yaml")
PLATE.pop("trajectory", None)          # the options' own defaults (the bundled file sets dynamic)
# the file's text without its trajectory section (the last one), for appending another
PLATE_TEXT = (DATA / "rigid_plate_4.yaml").read_text().split("\ntrajectory:")[0] + "\n"


def plate(trajectory=None, waypoints=None) -> fo.System:
    d = copy.deepcopy(PLATE)
    if trajectory is not None:
        d["trajectory"] = trajectory
    if waypoints is not None:
        d["mission"] = {"waypoints": waypoints}
    return fo.system_from_dict(d, "plate.yaml")


def export(system, tmp_path):
    solver = fo.FormationSolver(system)
    mission = fo.solve_mission(system, solver=solver)
    assert mission.success
    return mission, write_trajectories(system, mission, tmp_path, solver=solver)


# --------------------------------------------------------------------------- options
def test_defaults():
    o = parse_options(plate())
    assert o.shape == "min_snap" and o.rate_hz == 100 and o.intermediate == 10 and o.crazyswarm
    assert o.max_speed is None and o.max_accel is None
    np.testing.assert_allclose(o.max_thrust_n, 12.0)
    np.testing.assert_allclose(o.yaw_rad, 0.0)


def test_all_keys_accepted():
    o = parse_options(plate({"shape": "min_jerk", "rate_hz": 50, "max_speed": 1.0, "max_accel": 2,
                             "max_thrust": [10, 10, 11, 11], "yaw_deg": [0, 90, 180, -90],
                             "intermediate": 15, "crazyswarm": False, "pieces_per_segment": 3,
                             "hold": 4.0, "fit_tol": 5e-4, "cable_tol": 0.02,
                             "distance_tol": 0.01}))
    assert o.shape == "min_jerk" and o.pieces_per_segment == 3 and not o.crazyswarm
    np.testing.assert_allclose(np.degrees(o.yaw_rad), [0, 90, 180, -90])
    assert parse_options(plate({"yaw_deg": "payload"})).yaw_rad is None
    assert parse_options(plate({"pieces_per_segment": "auto"})).pieces_per_segment is None


@pytest.mark.parametrize("section, key", [
    ({"bogus": 1}, "trajectory.bogus"),
    ({"max_sped": 1.0}, "trajectory.max_sped"),
    ({"shape": "cubic"}, "trajectory.shape"),
    ({"rate_hz": 0}, "trajectory.rate_hz"),
    ({"rate_hz": "fast"}, "trajectory.rate_hz"),
    ({"max_speed": -1}, "trajectory.max_speed"),
    ({"max_accel": True}, "trajectory.max_accel"),
    ({"max_thrust": [10, 10]}, "trajectory.max_thrust"),
    ({"max_thrust": 13}, "trajectory.max_thrust"),
    ({"yaw_deg": [0, 0]}, "trajectory.yaw_deg"),
    ({"yaw_deg": "north"}, "trajectory.yaw_deg"),
    ({"intermediate": 2.5}, "trajectory.intermediate"),
    ({"intermediate": -1}, "trajectory.intermediate"),
    ({"crazyswarm": "yes"}, "trajectory.crazyswarm"),
    ({"pieces_per_segment": 0}, "trajectory.pieces_per_segment"),
    ({"hold": 0}, "trajectory.hold"),
    ({"cable_tol": float("nan")}, "trajectory.cable_tol"),
    ({"rate_hz": 10**400}, "trajectory.rate_hz"),
    ({"rate_hz": 5}, "trajectory.rate_hz"),
    ({"rate_hz": 1001}, "trajectory.rate_hz"),
    ({"rate_hz": float("inf")}, "trajectory.rate_hz"),
    ({"max_speed": 10**400}, "trajectory.max_speed"),
    ({"max_accel": -10**400}, "trajectory.max_accel"),
    ({"max_thrust": 10**400}, "trajectory.max_thrust"),
    ({"max_thrust": [10, 10, 10**400, 10]}, "trajectory.max_thrust[2]"),
    ({"yaw_deg": 10**400}, "trajectory.yaw_deg"),
    ({"yaw_deg": [0, 0, 0, 10**5000]}, "trajectory.yaw_deg[3]"),
    ({"yaw_deg": 721}, "trajectory.yaw_deg"),
    ({"intermediate": 10**400}, "trajectory.intermediate"),
    ({"pieces_per_segment": 10**400}, "trajectory.pieces_per_segment"),
    ({"hold": 10**400}, "trajectory.hold"),
    ({"hold": 601}, "trajectory.hold"),
    ({"fit_tol": 10**400}, "trajectory.fit_tol"),
    ({"distance_tol": float("-inf")}, "trajectory.distance_tol"),
    ({"shape": ["min_snap"]}, "trajectory.shape"),
    ([1, 2], "trajectory"),
])
def test_bad_options_raise_input_error(section, key, tmp_path):
    system = plate(section)
    with pytest.raises(fo.InputError) as exc:
        parse_options(system)
    assert exc.value.key == key and exc.value.source == "plate.yaml"
    assert key in str(exc.value)
    # write_trajectories refuses before building or writing anything
    mission = fo.MissionResult(True, "optimal", "", [], np.zeros(0), 0.0)
    with pytest.raises(fo.InputError):
        write_trajectories(system, mission, tmp_path)
    assert not any(tmp_path.iterdir())


def test_huge_integer_in_the_yaml_file(tmp_path):
    text = PLATE_TEXT + f"trajectory: {{rate_hz: {10**400}}}\n"
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(fo.InputError) as exc:
        parse_options(fo.load_system(tmp_path / "m.yaml"))
    assert exc.value.key == "trajectory.rate_hz" and "finite" in exc.value.message
    assert len(str(exc.value)) < 200


def test_yaml_file_section(tmp_path):
    text = PLATE_TEXT + "trajectory: {shape: min_jerk, maxspeed: 1}\n"
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(fo.InputError, match="trajectory.maxspeed"):
        parse_options(fo.load_system(tmp_path / "m.yaml"))


# --------------------------------------------------------------------------- stretching
def test_speed_and_accel_limits_stretch_segments(tmp_path):
    mission, rep = export(plate({"max_speed": 0.4, "max_accel": 0.5}), tmp_path)
    assert rep.success
    assert [s["segment"] for s in rep.stretched_segments] == [0, 1, 2, 3]
    for s in rep.stretched_segments:
        assert s["original_duration_s"] == 4.0 and s["new_duration_s"] > 4.0
        assert s["limit"] in ("max_speed", "max_accel")
    df = pd.read_csv(tmp_path / "trajectory.csv")
    speed = np.linalg.norm(df[["vx", "vy", "vz"]].to_numpy(), axis=1)
    accel = np.linalg.norm(df[["ax", "ay", "az"]].to_numpy(), axis=1)
    assert speed.max() <= 0.4 and accel.max() <= 0.5
    assert speed.max() > 0.39                      # stretched just enough
    wt = np.array(rep.waypoint_times_s)
    np.testing.assert_allclose(np.diff(wt), [s["new_duration_s"] for s in rep.stretched_segments])
    assert df["t"].max() == pytest.approx(wt[-1])


def test_accel_limit_alone(tmp_path):
    mission, rep = export(plate({"max_accel": 0.3, "crazyswarm": False}), tmp_path)
    assert {s["limit"] for s in rep.stretched_segments} == {"max_accel"}
    assert rep.max_accel_mps2 <= 0.3 and not (tmp_path / "crazyswarm").exists()


def test_thrust_limit_stretches_fast_segments(tmp_path):
    wps = [dict(w, t=w["t"] / 8) for w in PLATE["mission"]["waypoints"]]
    mission, rep = export(plate({"intermediate": 6}, wps), tmp_path)
    assert rep.stretched_segments and all(s["limit"] == "max_thrust" for s in rep.stretched_segments)
    assert rep.max_thrust_n <= 12.0
    assert not [v for v in rep.violations if v["check"] == "thrust"]
    assert any("max_accel" in w for w in rep.warnings)        # fast for a quasi-static model


# --------------------------------------------------------------------------- one-piece trap
@pytest.mark.parametrize("pps", ["auto", 1])
def test_two_waypoint_straight_line_still_two_pieces(pps, tmp_path):
    wps = [{"t": 0.0, "position": [0, 0, 1.0]}, {"t": 3.0, "position": [1.0, 0, 1.0]}]
    mission, rep = export(plate({"pieces_per_segment": pps}, wps), tmp_path)
    assert rep.success
    for name in fo.load_system(DATA / "rigid_plate_4.yaml").names:
        rows = pd.read_csv(tmp_path / "crazyswarm" / f"{name}.csv")
        assert len(rows) == rep.n_pieces[name] >= 2
        assert rows["Duration"].sum() == pytest.approx(3.0)


# --------------------------------------------------------------------------- violations
def test_no_continuation_is_flagged(tmp_path):
    """Straight interpolation between two formations is not valid in between: flagged."""
    mission, rep = export(plate({"intermediate": 0, "cable_tol": 0.002}), tmp_path)
    assert not rep.success and rep.status is fo.Status.VERIFICATION_FAILED
    cable = [v for v in rep.violations if v["check"] == "cable_length"]
    assert cable
    for v in cable:
        assert v["t_start"] <= v["t"] <= v["t_end"] and v["value"] > 0.002
        assert len(v["drones"]) == 1 and v["drones"][0] in ("cf1", "cf2", "cf3", "cf4")
    # not where it would be flown: under rejected/ (same formats), figures kept
    assert not (tmp_path / "trajectory.csv").exists() and not (tmp_path / "crazyswarm").exists()
    assert (tmp_path / "rejected" / "trajectory.csv").is_file()
    assert (tmp_path / "rejected" / "crazyswarm" / "cf1.csv").is_file()
    assert (tmp_path / "power.png").is_file() and "rejected" in rep.message


def test_failed_mission_writes_nothing(tmp_path):
    system = plate()
    mission = fo.solve_mission(system)
    bad = replace(mission, success=False, message="waypoint 2 infeasible")
    rep = write_trajectories(system, bad, tmp_path)
    assert not rep.success and rep.status is fo.Status.UPSTREAM_FAILED and rep.files == []
    assert not any(tmp_path.iterdir())


def test_payload_yaw_and_min_jerk(tmp_path):
    mission, rep = export(plate({"yaw_deg": "payload", "shape": "min_jerk", "intermediate": 6}),
                          tmp_path)
    assert rep.success
    df = pd.read_csv(tmp_path / "trajectory.csv")
    for w in fo.load_system(DATA / "rigid_plate_4.yaml").waypoints:
        yaw = df.loc[np.isclose(df["t"], w.t_s), "yaw"].to_numpy()
        np.testing.assert_allclose(np.degrees(yaw), w.rpy_deg[2], atol=1e-6)


def _swapped_azimuth():
    """Point-mass mission whose second formation is replaced by another (equally cheap)
    azimuth: ``(system, solver, mission, swapped, f1)``."""
    d = fo.read_yaml(DATA / "point_mass_ch8.yaml")
    d["mission"] = {"waypoints": [{"t": 0, "position": [0, 0, 0.6]},
                                  {"t": 4, "position": [0.5, 0, 0.6]}]}
    system = fo.system_from_dict(d, "pm2.yaml")
    solver = fo.FormationSolver(system)
    mission = fo.solve_mission(system, solver=solver)
    f1 = mission.formations[1]
    other = None
    for seed in range(20):
        r = solver.solve(f1.position_m, f1.rotation, starts=1, rng=np.random.default_rng(seed))
        if r.success and np.abs(r.positions_m - f1.positions_m).max() > 1.0:
            other = r
            break
    assert other is not None
    swapped = replace(mission, formations=[mission.formations[0], other])
    return system, solver, mission, swapped, f1


def _no_arrival(solver, f1):
    """Make the solve at the last waypoint fail: no formation there continues the path."""
    solve = solver.solve

    def no_arrival(pos, R=None, **kw):
        r = solve(pos, R, **kw)
        at_end = np.allclose(pos, f1.position_m) and kw.get("refresh") == 0
        return replace(r, success=False) if at_end else r

    solver.solve = no_arrival


def _record_titles(monkeypatch):
    """Write each trajectory figure's titles (suptitle and axes titles) as text instead of
    the PNG, in this process, to read back what a reader of the figure would see."""
    from formation_opt.trajectory import _output

    def titles(path, fig, **kw):
        text = [fig.get_suptitle()] + [a.get_title() for a in fig.axes]
        with open(path, "w") as fh:
            fh.write("\n".join(t for t in text if t))

    monkeypatch.setenv("FORMATION_OPT_BACKGROUND", "0")
    monkeypatch.setattr(_output, "atomic_savefig", titles)


def test_branch_switch_is_flagged(tmp_path, monkeypatch):
    """The point-mass formation can turn freely about the vertical: a mission whose second
    formation is another (equally cheap) azimuth cannot be reached continuously."""
    system, solver, mission, swapped, f1 = _swapped_azimuth()
    _record_titles(monkeypatch)
    other = swapped.formations[1]
    # the continuation arrives at the mission's own azimuth, not at the swapped one: the
    # formation it arrives at replaces the swapped one, and the trajectory is flyable
    rep = write_trajectories(system, swapped, tmp_path / "a", solver=solver)
    assert rep.success, rep.message
    assert [r["waypoint"] for r in rep.replaced_waypoints] == [1]
    arrival = rep.trajectory.waypoint_formations[1]
    assert np.abs(arrival.positions_m - f1.positions_m).max() < 1e-4
    assert arrival.cost_w == pytest.approx(other.cost_w, rel=1e-6)      # equally cheap
    assert any("another branch" in w for w in rep.warnings)
    for name in ("trajectory_3d.png", "trajectory_time.png", "power.png"):   # flyable
        text = (tmp_path / "a" / name).read_text()
        assert text and "rejected" not in text and "NOT FLYABLE" not in text
    # when no formation at the waypoint continues the path (its solve fails here), the
    # switch is flagged
    _no_arrival(solver, f1)
    rep = write_trajectories(system, swapped, tmp_path / "b", solver=solver)
    assert not rep.success
    sw = [v for v in rep.violations if v["check"] == "branch_switch"]
    assert sw and sw[0]["t_end"] <= rep.waypoint_times_s[-1] + 1e-9 and sw[0]["drones"]
    assert any("branch" in w for w in rep.warnings)


def test_a_segment_broken_by_a_branch_switch_is_not_stretched(tmp_path, monkeypatch):
    """A branch switch breaks the path whatever its duration: the segment keeps the mission
    file's 4 s (stretching it for the jump's thrust made it 11.3 s; a 6 s segment of a
    50-drone ring became 304 s), and its fit error is put on the jump, not on too few pieces."""
    system, solver, mission, swapped, f1 = _swapped_azimuth()
    _no_arrival(solver, f1)
    _record_titles(monkeypatch)
    rep = write_trajectories(system, swapped, tmp_path, solver=solver)
    assert not rep.success and rep.status is fo.Status.VERIFICATION_FAILED
    # the figures (kept beside rejected/) say in their titles that the trajectory is rejected
    for name in ("trajectory_3d.png", "trajectory_time.png", "power.png"):
        assert "(rejected: NOT FLYABLE)" in (tmp_path / name).read_text()
    sw = [v for v in rep.violations if v["check"] == "branch_switch"]
    assert len(sw) == 1
    # the planned waypoint times of the mission file (t: 0 and 4), nothing stretched
    assert [w.t_s for w in system.waypoints] == [0, 4]
    assert rep.stretched_segments == [] and rep.waypoint_times_s == [0.0, 4.0]
    df = pd.read_csv(tmp_path / "rejected" / "trajectory.csv")
    assert df["t"].max() == pytest.approx(4.0, abs=1e-9)
    durations = pd.read_csv(tmp_path / "rejected" / "crazyswarm" / "uav1.csv")["Duration"]
    assert durations.sum() == pytest.approx(4.0, abs=1e-9)
    assert "branch_switch" in rep.message and "segment stretched" not in rep.message
    assert "segment 0 not stretched (no stretching tried: the path is broken" in rep.message
    text = " ".join(rep.warnings)
    assert "no stretching for max_speed, max_accel or max_thrust was tried" in text
    # the fit error (well above fit_tol: the cables jump) names the jumping drones
    assert rep.max_fit_error_m > 0.01
    assert "raise pieces_per_segment" not in text
    fit = [w for w in rep.warnings if "polynomial fit error" in w]
    assert len(fit) == 1 and "more pieces will not help" in fit[0]
    assert all(name in fit[0] for name in sw[0]["drones"])


def test_large_yaw_quaternions_continuous_and_yaw_unwrapped(tmp_path):
    d = fo.read_yaml(DATA / "point_mass_ch8.yaml")
    d["mission"] = {"waypoints": [{"t": 0, "position": [0, 0, 0.6], "rpy_deg": [0, 0, 0]},
                                  {"t": 4, "position": [0.4, 0, 0.6], "rpy_deg": [0, 0, 170]},
                                  {"t": 8, "position": [0.4, 0.4, 0.6], "rpy_deg": [0, 0, 340]}]}
    d["trajectory"] = {"yaw_deg": "payload", "intermediate": 5}
    system = fo.system_from_dict(d, "pm3.yaml")
    mission, rep = export(system, tmp_path)
    assert rep.success, rep.violations[:3]
    pay = pd.read_csv(tmp_path / "payload_trajectory.csv")
    q = pay[["qw", "qx", "qy", "qz"]].to_numpy()
    assert (np.sum(q[1:] * q[:-1], axis=1) > 0.99).all()        # no sign flips
    df = pd.read_csv(tmp_path / "trajectory.csv")
    last = df[np.isclose(df["t"], rep.waypoint_times_s[-1])]
    np.testing.assert_allclose(np.degrees(last["yaw"]), 340.0, atol=1e-6)   # unwrapped


def test_integral_controller_reference_is_position(tmp_path):
    d = copy.deepcopy(PLATE)
    d["controller"]["model"] = "integral"
    d["trajectory"] = {"intermediate": 4, "crazyswarm": False}
    mission, rep = export(fo.system_from_dict(d, "int.yaml"), tmp_path)
    assert rep.success
    from formation_opt.trajectory._output import sample
    smp = sample(rep.trajectory, np.linspace(0, 16, 801))
    np.testing.assert_allclose(smp["q"], smp["ref"], atol=1e-12)
