"""Export fixes checked against hand derivations and independent readers: the flight script's
timescale, the controller model against the flight stack, references continuous across the
waypoints as the Crazyflie evaluates them, ROS names, the bag's yaw feed-forward, PX4 details."""

import json
import re
import shlex
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from test_export import fly_with_fake_swarm

import cli
from conftest import DATA


def _solve(root, name, data, formats="ros2bag,px4,crazyswarm"):
    mission = root / f"{name}.yaml"
    mission.write_text(yaml.safe_dump(data))
    out = root / name
    rc = cli.main(["solve", str(mission), "-o", str(out), "--quiet", "--no-plot",
                   "--export", formats])
    assert rc == 0
    return out


def _plate(dynamic: bool) -> dict:
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["trajectory"] = {"rate_hz": 20, "intermediate": 4, "dynamic": dynamic}
    d["export"] = {"crazyswarm": {"max_pieces": 8}}
    return d


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The rigid plate (pd, no feed-forward) solved with dynamic and quasi-static references."""
    root = tmp_path_factory.mktemp("fixes")
    return {"dynamic": _solve(root, "dyn", _plate(True)),
            "static": _solve(root, "qs", _plate(False)), "root": root}


def _rows(path):
    """A Crazyswarm file read by position, as uav_trajectory.loadcsv does."""
    d = np.loadtxt(path, delimiter=",", skiprows=1, usecols=range(33), ndmin=2)
    return d[:, 0], d[:, 1:33].reshape(-1, 4, 8)


# --------------------------------------------------------------------------- 1. timescale
def test_timescale_refused_for_a_dynamic_plan(runs, monkeypatch, capsys):
    """Hand argument: the formations of a dynamic plan carry the payload's planned inertia
    ``m_L a_L``; flown S times slower the payload accelerates ``a_L / S^2``, so the cables
    tilt by ``|a_h| (1 - 1/S^2) / g`` less and each drone should sit about
    ``l |a_h| (1 - 1/S^2) / g`` elsewhere than the stretched references put it: not the same
    path. A quasi-static plan's formations assume ``a_L = 0`` whatever the speed."""
    out = runs["dynamic"]
    pay = pd.read_csv(out / "payload_trajectory.csv")
    t = pay["t"].to_numpy()
    a_h = np.hypot(np.gradient(pay["vx"], t), np.gradient(pay["vy"], t)).max()
    shift_2x = 1.0 * a_h * (1 - 1 / 4) / 9.81           # 1 m cables
    assert shift_2x > 0.005                              # millimetres matter here: 5+ mm

    script = out / "fly_crazyswarm2.py"
    code = compile(script.read_text(), str(script), "exec")
    monkeypatch.setattr(sys, "argv", [str(script), "--timescale", "2"])
    monkeypatch.setitem(sys.modules, "crazyflie_py", None)   # must be refused before the import
    with pytest.raises(SystemExit) as exc:
        exec(code, {"__name__": "__main__", "__file__": str(script)})
    msg = str(exc.value)
    assert "--timescale 2 refused" in msg and "dynamic" in msg
    assert "trajectory.max_speed" in msg and "solve and export again" in msg
    plan = json.loads((out / "crazyswarm" / "uploads.json").read_text())
    assert plan["fixed_timescale"]
    assert "must stay 1" in script.read_text()


def test_timescale_flies_a_quasi_static_plan_slower(runs, monkeypatch):
    plan = json.loads((runs["static"] / "crazyswarm" / "uploads.json").read_text())
    assert plan["fixed_timescale"] is None
    fly_with_fake_swarm(runs["static"], 1.5, monkeypatch)
    text = (runs["static"] / "fly_crazyswarm2.py").read_text()
    assert "only approximately" in text and "the path is unchanged" not in text


# --------------------------------------------------------------------------- 2. controller
def test_controller_model_warning_names_the_offset(runs):
    """The pd plan's setpoints carry the eq. 8.2 offsets; their size by hand: each drone at
    rest has ``f_i = m_i g e_z - thrust_i`` (its own static balance, formations.csv's thrust
    columns), and ``K_p_i qt_i + sum_j K_p_ij (qt_i - qt_j) = f_i`` (all-to-all coupling,
    diagonal gains: one 4 x 4 system per axis)."""
    from formation_opt.export import export_run

    d = _plate(True)
    c = d["controller"]
    masses = np.array([dr["mass"] for dr in d["drones"]])
    form = pd.read_csv(runs["dynamic"] / "formations.csv")
    n = len(masses)
    worst = 0.0
    for _, w in form.groupby("waypoint"):
        f = -w[["thrust_x", "thrust_y", "thrust_z"]].to_numpy()
        f[:, 2] += masses * d["gravity"]
        qt = np.zeros((n, 3))
        for ax in range(3):
            L = np.full((n, n), -c["kp_coupling"][ax])
            np.fill_diagonal(L, c["kp"][ax] + (n - 1) * c["kp_coupling"][ax])
            qt[:, ax] = np.linalg.solve(L, f[:, ax])
        worst = max(worst, float(np.linalg.norm(qt, axis=1).max()))
    assert worst > 0.1
    res = export_run(runs["dynamic"], "px4,crazyswarm,ros2bag")
    px4 = [w for w in res.warnings if w.startswith("px4: the plan is for controller.model: pd")]
    cs = [w for w in res.warnings if w.startswith("crazyswarm: the plan is for controller.model")]
    assert len(px4) == 1 and len(cs) == 1
    assert "integral" in px4[0] and "solve again" in px4[0]
    assert "Mellinger" in cs[0] and "ki_xy = ki_z = 0" in cs[0]
    size = float(re.search(r"up to ([0-9.]+) m", px4[0]).group(1))
    assert size == pytest.approx(worst, abs=1.5e-3)
    manifest = json.loads((runs["dynamic"] / "px4" / "manifest.json").read_text())
    assert manifest["controller_model"] == "pd" and manifest["warnings"] == px4
    plan = json.loads((runs["dynamic"] / "crazyswarm" / "uploads.json").read_text())
    assert plan["warnings"] == cs
    assert not any("ros2bag" in w and "controller" in w for w in res.warnings)


def test_integral_plan_has_no_px4_controller_warning(tmp_path):
    d = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))
    d["controller"]["model"] = "integral"
    out = _solve(tmp_path, "pm", d, "px4")
    from formation_opt.export import export_run

    assert not any("controller.model" in w for w in export_run(out, "px4").warnings)


# --------------------------------------------------------------------------- 3. continuity
def _limits(durs, coefs, k):
    """Value, velocity, acceleration, jerk (x, y, z) at the end of piece k and the start of
    piece k + 1 (numpy's ascending-power polynomials, an evaluator of our own)."""
    P = np.polynomial.polynomial
    end = [[P.polyval(durs[k], P.polyder(coefs[k, a], m)) for a in range(3)] for m in range(4)]
    start = [[P.polyval(0.0, P.polyder(coefs[k + 1, a], m)) for a in range(3)] for m in range(4)]
    return np.array(end), np.array(start)


@pytest.mark.parametrize("kind", ["dynamic", "static"])
def test_references_continuous_at_every_waypoint(runs, kind):
    """C3 through the waypoints (README): the pieces on both sides of every boundary agree in
    position, velocity, acceleration and jerk (the dynamic plate had acceleration steps of
    0.5-1 m/s^2 at every waypoint)."""
    out = runs[kind]
    for f in sorted((out / "crazyswarm").glob("cf*.csv")):
        durs, coefs = _rows(f)
        for k in range(len(durs) - 1):
            end, start = _limits(durs, coefs, k)
            jump = np.abs(end - start).max(axis=1)
            scale = np.array([1e-7, 1e-6, 1e-5, 1e-4])
            assert np.all(jump < scale), (f.name, k, jump)


def test_quasi_static_references_at_rest_at_the_waypoints(runs):
    out = runs["static"]
    wt = json.loads((out / "summary.json").read_text())["trajectory"]["waypoint_times_s"]
    durs, coefs = _rows(out / "crazyswarm" / "cf1.csv")
    b = np.concatenate([[0], np.cumsum(durs)])
    P = np.polynomial.polynomial
    for t in wt:
        k = int(np.argmin(np.abs(b - t)))
        assert abs(b[k] - t) < 1e-9
        k, u = (k, 0.0) if k < len(durs) else (k - 1, durs[-1])     # the last: its end
        for m in (1, 2):
            assert np.abs([P.polyval(u, P.polyder(coefs[k, a], m)) for a in range(3)]).max() < 1e-9


def test_self_check_sees_a_jump_at_a_piece_boundary():
    """Two pieces that meet 50 um apart: a sample at the boundary matches the right piece,
    but the Crazyflie (first piece with t <= end) flies the left one there."""
    from scipy.interpolate import PPoly

    from formation_opt.core import InputError
    from formation_opt.export._crazyswarm2 import check_against_samples
    from formation_opt.export._run import Run

    delta = 5e-5
    c = np.zeros((8, 2, 4))
    c[-2, :, 0] = 1.0                   # x = t on both pieces (local times)
    c[-1, 1, 0] = 1.0                   # the second piece starts at x = 1
    c[0, 0, 0] = delta                  # the first ends at 1 + delta (delta u^7)
    c[-1, :, 2] = 1.0                   # z = 1
    pp = PPoly(c, [0.0, 1.0, 2.0])
    t = np.array([0.0, 0.5, 1.0, 2.0])
    pos = np.stack([t, 0 * t, 1 + 0 * t], axis=1)[:, None]
    z = np.zeros_like(pos)
    run = Run(None, ["a"], t, pos, z, z, np.zeros((4, 1)), {}, None)
    with pytest.raises(InputError, match="both sides"):
        check_against_samples(run, {"a": pp})
    c[0, 0, 0] = 0.0
    assert check_against_samples(run, {"a": PPoly(c, [0.0, 1.0, 2.0])}) < 1e-12


# --------------------------------------------------------------------------- 4. names
@pytest.mark.parametrize("name, ok", [("cf1", True), ("cf_1", True), ("uav3", True),
                                      ("cf-1", False), ("2b", False), ("cf 1", False),
                                      ("cf.1", False), ("", False)])
def test_ros_name_rule_by_hand(name, ok):
    """ROS 2 name tokens: letters, digits, underscores; no leading digit."""
    from formation_opt.export import bad_ros_names

    assert (bad_ros_names([name]) == []) is ok


@pytest.fixture(scope="module")
def odd(tmp_path_factory):
    d = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))
    d["drones"][0]["name"], d["drones"][1]["name"] = "cf-1", "2b"
    root = tmp_path_factory.mktemp("odd")
    return root, d, _solve(root, "odd", d, "ros2bag,px4")


def test_crazyswarm_export_refuses_invalid_ros_names(odd, capsys):
    root, d, out = odd
    assert cli.main(["export", str(out), "--format", "crazyswarm"]) == 2
    err = capsys.readouterr().err
    assert "'cf-1', '2b'" in err and "not starting with a digit" in err
    assert not (out / "fly_crazyswarm2.py").exists()
    mission = root / "odd.yaml"
    assert cli.main(["solve", str(mission), "-o", str(root / "o2"), "--quiet", "--no-plot",
                     "--export", "crazyswarm"]) == 2
    assert "'cf-1', '2b'" in capsys.readouterr().err
    assert not (root / "o2").exists()          # refused before solving: nothing written


def test_ros2bag_says_which_topics_are_renamed(odd):
    from formation_opt.export import export_run

    _, _, out = odd
    res = export_run(out, "ros2bag")
    w = [x for x in res.warnings if x.startswith("ros2bag:")]
    assert len(w) == 1 and "cf-1 -> /cf_1/trajectory" in w[0] and "2b -> /d_2b/trajectory" in w[0]
    topics = json.loads((out / "ros2bag" / "topics.json").read_text())
    assert topics["renamed"] == {"cf-1": "/cf_1/trajectory", "2b": "/d_2b/trajectory"}
    assert topics["topics"]["/uav3/trajectory"] == ["uav3"]


# --------------------------------------------------------------------------- 5. yaw rate
def test_ros2bag_yaw_rate_and_acceleration(tmp_path):
    """Yaw 160 -> 200 -> 170 deg (through +-180): the bag's angular.z against central finite
    differences of the unwrapped yaw samples of trajectory.csv."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    d = _plate(False)
    d["trajectory"].update(rate_hz=50, yaw_deg="payload")
    d["mission"]["waypoints"] = [
        {"t": 0.0, "position": [0, 0, 1.0], "rpy_deg": [0, 0, 160]},
        {"t": 4.0, "position": [0.5, 0, 1.0], "rpy_deg": [0, 0, -160]},
        {"t": 8.0, "position": [1.0, 0, 1.0], "rpy_deg": [0, 0, 170]}]
    out = _solve(tmp_path, "yaw", d, "ros2bag")
    df = pd.read_csv(out / "trajectory.csv")
    g = df[df.drone == "cf1"]
    t, yaw = g["t"].to_numpy(), np.unwrap(g["yaw"].to_numpy())
    rate_fd = (yaw[2:] - yaw[:-2]) / (t[2:] - t[:-2])
    acc_fd = (yaw[2:] - 2 * yaw[1:-1] + yaw[:-2]) / (t[2] - t[1]) ** 2
    with AnyReader([out / "ros2bag"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        conn = next(c for c in r.connections if c.topic == "/cf1/trajectory")
        msg = r.deserialize(next(r.messages([conn]))[2], conn.msgtype)
    wz = np.array([p.velocities[0].angular.z for p in msg.points])
    az = np.array([p.accelerations[0].angular.z for p in msg.points])
    assert np.abs(rate_fd).max() > 0.2                      # it turns
    np.testing.assert_allclose(wz[1:-1], rate_fd, atol=0.01 * np.abs(rate_fd).max())
    np.testing.assert_allclose(az[1:-1], acc_fd, atol=0.03 * np.abs(acc_fd).max())
    assert wz[np.argmax(np.abs(wz))] > 0                    # 160 -> 200: counter-clockwise


# --------------------------------------------------------------------------- 6. details
def test_origins_far_or_twice_are_refused(runs, capsys):
    from formation_opt.core import InputError
    from formation_opt.export import MAX_ORIGIN_M, parse_origin_args

    # float32 (PX4's positions): at 1e9 m, steps of 64 m; below 2^14 m at most 2^-10 m
    assert float(np.spacing(np.float32(1e9))) == 64.0
    assert float(np.spacing(np.float32(MAX_ORIGIN_M))) <= 1e-3
    names = ["cf1", "cf2"]
    with pytest.raises(InputError, match="float32"):
        parse_origin_args(["cf1=1e9,0,0"], names)
    with pytest.raises(InputError, match="twice"):
        parse_origin_args(["cf1=0,0,0", "cf1=1,0,0"], names)
    assert parse_origin_args(["cf1=0,0,0", "cf2=1,0,0"], names)["cf2"][0] == 1.0
    assert cli.main(["export", str(runs["static"]), "--format", "px4", "--origin",
                     "cf1=1e9,0,0"]) == 2
    assert "float32" in capsys.readouterr().err


def test_export_of_a_file_says_it_is_a_file(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("")
    assert cli.main(["export", str(f), "--format", "px4"]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err


def test_px4_manifest_clock_and_rate(runs):
    out = runs["static"]
    m = json.loads((out / "px4" / "manifest.json").read_text())
    t = pd.read_csv(out / "trajectory.csv").groupby("drone")["t"].apply(list).iloc[0]
    assert m["rate_hz"] == 20.0
    assert m["first_waypoint_us"] == 0 and "start of trajectory.csv" in m["timestamp"]
    assert m["last_interval_s"] == pytest.approx(t[-1] - t[-2], abs=1e-9)


def test_report_hints_are_quoted(tmp_path):
    from formation_opt.export import export_run, report_lines

    d = _plate(False)
    out = _solve(tmp_path, "out cf", d, "ros2bag")
    res = export_run(out, "ros2bag,crazyswarm")
    text = report_lines(res, out)
    play = next(x for x in text.splitlines() if "ros2 bag play" in x).split("ros2 bag play ")[1]
    assert shlex.split(play) == [str(out / "ros2bag")]
    fly = next(x for x in text.splitlines() if "python3" in x).split("python3 ")[1]
    assert shlex.split(fly) == [str(out / "fly_crazyswarm2.py")]


@pytest.mark.parametrize("names, clash", [(["cf-1", "cf_1", "cf3"], "'cf-1' and 'cf_1'"),
                                          (["cf1", "formation", "cf3"], "'formation'")])
def test_ros2bag_refuses_names_that_share_a_topic(tmp_path, capsys, names, clash):
    """cf-1 and cf_1 both become /cf_1/trajectory, a drone named formation publishes on the
    whole formation's topic: rosbags refused the second connection with a traceback after the
    solve. Now refused before solving, nothing written."""
    d = yaml.safe_load(open(DATA / "crazyflie_3.yaml"))
    for dr, name in zip(d["drones"], names):
        dr["name"] = name
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot",
                     "--export", "ros2bag"]) == 2
    assert clash in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("name, fmt, text", [("all", "crazyswarm", "broadcast namespace"),
                                             ("cf__1", "crazyswarm", "'cf__1'")])
def test_crazyswarm_refuses_reserved_and_double_underscore_names(tmp_path, capsys, name, fmt,
                                                                 text):
    """Crazyswarm2 addresses every robot under /all (all/takeoff); ROS 2 names may not repeat
    underscores: both exported without a word before."""
    d = yaml.safe_load(open(DATA / "crazyflie_3.yaml"))
    d["drones"][0]["name"] = name
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot",
                     "--export", fmt]) == 2
    assert text in capsys.readouterr().err
    assert not out.exists()


def test_bag_topic_of_a_double_underscore_name_is_a_ros_name():
    from formation_opt.export._ros2bag import topic_name

    assert topic_name("cf__1") == "/cf_1/trajectory" and topic_name("a-_b") == "/a_b/trajectory"
