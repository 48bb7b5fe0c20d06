"""`formation-opt export`: ROS 2 bag read back with rosbags, PX4 frames by hand, Crazyswarm2
uploads flown by a fake swarm that models the firmware's trajectory memory."""

import csv
import json
import sys
import types

import numpy as np
import pandas as pd
import pytest
import yaml

import cli
from conftest import DATA


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    """The rigid-plate mission, solved at a coarse rate (fast), with its trajectory."""
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["trajectory"] = {"rate_hz": 20, "intermediate": 4}
    d["export"] = {"px4": {"origins": {"cf2": [0.5, -1.0, 0.2]}},
                   "crazyswarm": {"max_pieces": 8, "uris": {"cf1": "radio://0/80/2M/E7E7E7E701"}}}
    root = tmp_path_factory.mktemp("export")
    mission = root / "plate.yaml"
    mission.write_text(yaml.safe_dump(d))
    out = root / "out"
    rc = cli.main(["solve", str(mission), "-o", str(out), "--quiet", "--no-plot",
                   "--export", "ros2bag,px4,crazyswarm"])
    assert rc == 0
    return out


def _samples(out):
    df = pd.read_csv(out / "trajectory.csv")
    return {name: g.reset_index(drop=True) for name, g in df.groupby("drone", sort=False)}


# --------------------------------------------------------------------------- ROS 2 bag
def test_ros2bag_reads_back_like_trajectory_csv(solved):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    meta = yaml.safe_load((solved / "ros2bag" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["storage_identifier"] == "mcap"
    samples = _samples(solved)
    names = list(samples)
    msgs = {}
    with AnyReader([solved / "ros2bag"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for conn, _, raw in r.messages():
            assert conn.msgtype == "trajectory_msgs/msg/MultiDOFJointTrajectory"
            msgs[conn.topic] = r.deserialize(raw, conn.msgtype)
    assert set(msgs) == {f"/{n}/trajectory" for n in names} | {"/formation/trajectory"}
    combined = msgs["/formation/trajectory"]
    assert list(combined.joint_names) == names
    for i, name in enumerate(names):
        g = samples[name]
        for msg, j in ((msgs[f"/{name}/trajectory"], 0), (combined, i)):
            assert len(msg.points) == len(g)
            tr = np.array([[p.transforms[j].translation.x, p.transforms[j].translation.y,
                            p.transforms[j].translation.z] for p in msg.points])
            vel = np.array([[p.velocities[j].linear.x, p.velocities[j].linear.y,
                             p.velocities[j].linear.z] for p in msg.points])
            acc = np.array([[p.accelerations[j].linear.x, p.accelerations[j].linear.y,
                             p.accelerations[j].linear.z] for p in msg.points])
            q = np.array([[p.transforms[j].rotation.z, p.transforms[j].rotation.w]
                          for p in msg.points])
            tfs = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec
                            for p in msg.points])
            np.testing.assert_allclose(tr, g[["x", "y", "z"]].to_numpy(), atol=1e-12)
            np.testing.assert_allclose(vel, g[["vx", "vy", "vz"]].to_numpy(), atol=1e-12)
            np.testing.assert_allclose(acc, g[["ax", "ay", "az"]].to_numpy(), atol=1e-12)
            np.testing.assert_allclose(2 * np.arctan2(q[:, 0], q[:, 1]), g["yaw"], atol=1e-12)
            np.testing.assert_allclose(tfs, g["t"] - g["t"][0], atol=1e-9)
        assert msg.header.frame_id == "world"


# --------------------------------------------------------------------------- PX4
@pytest.mark.parametrize("yaw_enu, yaw_ned", [
    (0.0, np.pi / 2),            # facing east: heading 90 deg from north
    (np.pi / 2, 0.0),            # facing north
    (np.pi, -np.pi / 2),         # facing west
    (-np.pi / 2, np.pi),         # facing south: pi, not -pi, in (-pi, pi]
    (3 * np.pi / 4, -np.pi / 4),  # north-west
    (-3 * np.pi / 4, 5 * np.pi / 4 - 2 * np.pi),  # south-west: heading 225 deg = -135 deg
])
def test_px4_yaw_by_hand(yaw_enu, yaw_ned):
    from formation_opt.export import enu_to_ned_yaw

    assert float(enu_to_ned_yaw(yaw_enu)) == pytest.approx(yaw_ned, abs=1e-12)


def test_px4_positions_by_hand():
    from formation_opt.export import enu_to_ned_position, enu_to_ned_vector

    # 1 m east, 2 m north, 3 m up -> 2 m north, 1 m east, 3 m up = z -3
    np.testing.assert_allclose(enu_to_ned_position([1, 2, 3]), [2, 1, -3])
    # origin 0.5 m east, 1 m south, 0.2 m up of the world origin
    np.testing.assert_allclose(enu_to_ned_position([1, 2, 3], [0.5, -1, 0.2]), [3, 0.5, -2.8])
    np.testing.assert_allclose(enu_to_ned_vector([0.1, -0.2, 0.3]), [-0.2, 0.1, -0.3])


def test_px4_files_convert_every_sample(solved):
    samples = _samples(solved)
    manifest = json.loads((solved / "px4" / "manifest.json").read_text())
    assert manifest["origins_enu_m"]["cf2"] == [0.5, -1.0, 0.2]
    assert manifest["origin_given"] == {"cf1": False, "cf2": True, "cf3": False, "cf4": False}
    for name, g in samples.items():
        px = pd.read_csv(solved / "px4" / f"{name}.csv")
        o = np.array(manifest["origins_enu_m"][name])
        assert list(px.columns)[:4] == ["timestamp", "position[0]", "position[1]", "position[2]"]
        assert px["timestamp"].dtype.kind == "i"
        np.testing.assert_array_equal(px["timestamp"], np.rint((g["t"] - g["t"][0]) * 1e6))
        np.testing.assert_allclose(px["position[0]"], g["y"] - o[1], atol=1e-8)
        np.testing.assert_allclose(px["position[1]"], g["x"] - o[0], atol=1e-8)
        np.testing.assert_allclose(px["position[2]"], -(g["z"] - o[2]), atol=1e-8)
        np.testing.assert_allclose(px["velocity[0]"], g["vy"], atol=1e-8)
        np.testing.assert_allclose(px["acceleration[2]"], -g["az"], atol=1e-8)
        # the plate's yaw is 0 in the mission file's world: heading east
        np.testing.assert_allclose(px["yaw"], np.pi / 2 - g["yaw"], atol=1e-8)
        np.testing.assert_allclose(px["yawspeed"], 0.0, atol=1e-9)


def test_px4_yawspeed_from_a_turning_yaw():
    """Yaw turning at 0.3 rad/s counter-clockwise (ENU) is -0.3 rad/s in NED."""
    from formation_opt.export._run import Run, yaw_rate

    t = np.linspace(0, 10, 201)
    yaw = np.mod(0.3 * t + np.pi, 2 * np.pi) - np.pi     # wraps at +-pi
    assert np.allclose(yaw_rate(t, yaw[:, None]), 0.3, atol=1e-9)
    from formation_opt.export._px4 import setpoints

    z = np.zeros((len(t), 1, 3))
    run = Run(None, ["a"], t, z, z, z, yaw[:, None], {}, None)
    np.testing.assert_allclose(setpoints(run, 0, np.zeros(3))[:, 11], -0.3, atol=1e-9)


# --------------------------------------------------------------------------- Crazyswarm
def _read_like_loader(path):
    """An independent reader of the Crazyswarm format, by position as uav_trajectory.loadcsv
    (np.loadtxt(..., skiprows=1, usecols=range(33))): Duration, x^0..x^7, y.., z.., yaw.."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, body = rows[0], rows[1:]
    assert header[0] == "Duration" and header[1] == "x^0" and header[32] == "yaw^7"
    assert len(body) >= 2, "a one-row file breaks np.loadtxt-based loaders"
    data = np.array([[float(v) for v in r[:33]] for r in body])
    return data[:, 0], data[:, 1:33].reshape(-1, 4, 8)


def _eval(durs, coefs, t):
    """Position and yaw at times t (from the start) of a piecewise polynomial."""
    b = np.concatenate([[0], np.cumsum(durs)])
    k = np.clip(np.searchsorted(b, t, side="right") - 1, 0, len(durs) - 1)
    u = t - b[k]
    return np.array([[np.polyval(coefs[kk, a, ::-1], uu) for a in range(4)]
                     for kk, uu in zip(k, u)])


class _Memory:
    """The Crazyflie high-level commander: one memory of MAX pieces, trajectory definitions."""

    def __init__(self, size):
        self.slots = [None] * size
        self.defs = {}


class _FakeCf:
    def __init__(self, name, log, clock, size):
        self.name, self.log, self.clock, self.mem = name, log, clock, _Memory(size)

    def uploadTrajectory(self, trajectoryId, pieceOffset, trajectory):
        n = len(trajectory.durations)
        assert pieceOffset + n <= len(self.mem.slots), "upload does not fit the memory"
        self.log.append(("upload", self.name, self.clock.t, trajectoryId, pieceOffset, n))
        for k in range(n):
            self.mem.slots[pieceOffset + k] = (trajectory.durations[k], trajectory.coefs[k])
        self.mem.defs[trajectoryId] = (pieceOffset, n)

    def takeoff(self, targetHeight, duration, groupMask=0):
        self.log.append(("takeoff", self.name, self.clock.t, targetHeight, duration))

    def goTo(self, goal, yaw, duration, relative=False, groupMask=0):
        self.log.append(("goTo", self.name, self.clock.t, list(goal), yaw, relative))


class _Clock:
    def __init__(self):
        self.t = 100.0

    def time(self):
        return self.t

    def sleep(self, d):
        assert d >= 0
        self.t += d


def _fake_modules(names, size, log):
    clock = _Clock()
    cfs = {n: _FakeCf(n, log, clock, size) for n in names}

    class Server:
        crazyfliesByName = cfs
        crazyflies = list(cfs.values())

        def startTrajectory(self, trajectoryId, timescale=1.0, reverse=False, relative=True,
                            groupMask=0):
            # snapshot what each drone will fly: the defined pieces at this moment
            flown = {n: [cf.mem.slots[k] for k in range(cf.mem.defs[trajectoryId][0],
                                                      sum(cf.mem.defs[trajectoryId]))]
                     for n, cf in cfs.items()}
            log.append(("start", "all", clock.t, trajectoryId, timescale, relative, flown,
                        {n: cf.mem.defs[trajectoryId] for n, cf in cfs.items()}))

        def land(self, targetHeight, duration, groupMask=0):
            log.append(("land", "all", clock.t, targetHeight, duration))

    class Crazyswarm:
        def __init__(self):
            self.allcfs, self.timeHelper = Server(), clock

    class Trajectory:
        def loadcsv(self, filename):
            self.durations, self.coefs = _read_like_loader(filename)
            self.duration = float(self.durations.sum())

    root = types.ModuleType("crazyflie_py")
    root.Crazyswarm = Crazyswarm
    sub = types.ModuleType("crazyflie_py.uav_trajectory")
    sub.Trajectory = Trajectory
    root.uav_trajectory = sub
    return {"crazyflie_py": root, "crazyflie_py.uav_trajectory": sub}


def test_flight_script_flies_the_plan_with_a_fake_swarm(solved, monkeypatch):
    # a dynamic plan: only timescale 1 (tests/test_export_fixes.py flies a quasi-static one
    # at 1.5 and checks the refusal)
    fly_with_fake_swarm(solved, 1.0, monkeypatch)


def fly_with_fake_swarm(solved, scale, monkeypatch):
    """Run OUTDIR's fly_crazyswarm2.py at ``scale`` against the fake swarm and check what
    each drone flies against trajectory.csv."""
    plan = json.loads((solved / "crazyswarm" / "uploads.json").read_text())
    names = plan["drones"]
    assert len(plan["parts"]) >= 3          # 9 pieces per drone, memory of 8 (2 x 4)
    log = []
    for k, v in _fake_modules(names, plan["max_pieces"], log).items():
        monkeypatch.setitem(sys.modules, k, v)
    script = solved / "fly_crazyswarm2.py"
    code = compile(script.read_text(), str(script), "exec")
    monkeypatch.setattr(sys, "argv", [str(script), "--timescale", f"{scale:g}"])
    exec(code, {"__name__": "__main__", "__file__": str(script)})

    kinds = [e[0] for e in log]
    assert kinds.index("takeoff") < kinds.index("goTo") < kinds.index("start")
    assert kinds[-1] == "land" and "upload" in kinds[:kinds.index("takeoff")]
    samples = _samples(solved)
    starts = [e for e in log if e[0] == "start"]
    assert len(starts) == len(plan["parts"])
    t0 = starts[0][2]
    for name in names:
        take = next(e for e in log if e[0] == "takeoff" and e[1] == name)
        go = next(e for e in log if e[0] == "goTo" and e[1] == name)
        g = samples[name]
        assert take[3] == pytest.approx(g["z"][0], abs=1e-8)
        np.testing.assert_allclose(go[3], g[["x", "y", "z"]].to_numpy()[0], atol=1e-8)
    tcsv = samples[names[0]]["t"].to_numpy() - samples[names[0]]["t"][0]
    for k, (st, part) in enumerate(zip(starts, plan["parts"])):
        assert st[5] is False and st[4] == scale                # relative=False, timescale
        assert st[2] - t0 == pytest.approx(scale * part["start_s"], abs=1e-9)
        end = t0 + scale * (part["start_s"] + part["duration_s"])
        for name in names:
            # nothing overwrote this part's memory while it flew
            off, n = st[7][name]
            for e in log:
                if e[0] == "upload" and e[1] == name and st[2] <= e[2] < end:
                    assert e[4] >= off + n or e[4] + e[5] <= off, f"part {k} overwritten"
            # what the drone flies reproduces trajectory.csv on this part's window
            durs = np.array([s[0] for s in st[6][name]])
            coefs = np.array([s[1] for s in st[6][name]])
            assert durs.sum() == pytest.approx(part["duration_s"], abs=1e-9)
            m = (tcsv >= part["start_s"]) & (tcsv <= part["start_s"] + part["duration_s"])
            pos = _eval(durs, coefs, tcsv[m] - part["start_s"])
            g = samples[name]
            np.testing.assert_allclose(pos[:, :3], g[["x", "y", "z"]].to_numpy()[m], atol=2e-8)
            np.testing.assert_allclose(pos[:, 3], g["yaw"].to_numpy()[m], atol=2e-8)
    land = log[-1]
    assert land[2] >= t0 + scale * plan["duration_s"]


def test_crazyflies_yaml_fragment(solved):
    frag = yaml.safe_load((solved / "crazyswarm" / "crazyflies.yaml").read_text())
    samples = _samples(solved)
    assert set(frag["robots"]) == set(samples)
    assert frag["robots"]["cf1"]["uri"] == "radio://0/80/2M/E7E7E7E701"
    assert frag["robots"]["cf2"]["uri"] == "SET_ME"
    for name, g in samples.items():
        np.testing.assert_allclose(frag["robots"][name]["initial_position"],
                                   [g["x"][0], g["y"][0], 0.0], atol=1e-4)


def _random_polys(rng, n_drones, pieces, seg_T):
    """scipy PPoly per drone (the type the Crazyswarm reader returns): random pieces."""
    from scipy.interpolate import PPoly

    out = {}
    for d in range(n_drones):
        durs, coefs = [], []
        for T, k in zip(seg_T, pieces[d]):
            durs += [T / k] * k
            coefs.append(rng.normal(size=(k, 4, 8)) * 0.1)     # ascending, (P, D, K)
        asc = np.concatenate(coefs)
        out[f"d{d}"] = PPoly(np.moveaxis(asc, -1, 0)[::-1], np.r_[0, np.cumsum(durs)])
    return out


def _asc(pp):
    """(durations, ascending coefficients (P, 4, 8)) of a PPoly, for the test's own _eval."""
    return np.diff(pp.x), np.moveaxis(pp.c[::-1], 0, -1)


def test_split_fits_the_memory_and_keeps_the_polynomials():
    """121 pieces (the size of a 50-waypoint mission) and drones with different pieces."""
    from formation_opt.export import split

    rng = np.random.default_rng(0)
    seg_T = rng.uniform(0.5, 3.0, 49)
    pieces = [np.r_[rng.integers(1, 4, 48), 23], rng.integers(1, 5, 49)]
    pieces[0][:5] = 1
    polys = _random_polys(rng, 2, pieces, seg_T)
    rest = np.concatenate([[0], np.cumsum(seg_T)])
    parts = split(polys, 31, rest)
    T = rest[-1]
    assert parts[0].start_s == 0 and parts[-1].start_s + parts[-1].duration_s == pytest.approx(T)
    for a, b in zip(parts[:-1], parts[1:]):
        assert b.start_s == pytest.approx(a.start_s + a.duration_s, abs=1e-12)
        assert b.trajectory_id != a.trajectory_id and b.piece_offset != a.piece_offset
    cut_at_rest = 0
    for p in parts:
        assert p.piece_offset + max(p.n_pieces.values()) <= 31
        assert min(p.n_pieces.values()) >= 2 and max(p.n_pieces.values()) <= 15
        cut_at_rest += bool(np.min(np.abs(rest - p.start_s)) < 1e-9)
        t = np.linspace(0, p.duration_s, 37)[1:-1]   # random pieces jump at their ends
        for name, poly in p.polys.items():
            np.testing.assert_allclose(_eval(*_asc(poly), t),
                                       _eval(*_asc(polys[name]), p.start_s + t), atol=1e-9)
    # only the 23-piece segment needs cuts between waypoints
    assert cut_at_rest >= len(parts) - 2


def test_one_piece_part_is_split_in_two():
    from formation_opt.export import split

    polys = _random_polys(np.random.default_rng(1), 1, [[1]], [2.0])
    (part,) = split(polys, 31)
    p = part.polys["d0"]
    assert len(p.x) - 1 == 2
    t = np.linspace(0, 2, 21)
    np.testing.assert_allclose(_eval(*_asc(p), t), _eval(*_asc(polys["d0"]), t), atol=1e-12)


# --------------------------------------------------------------------------- refusals
def test_export_refuses_what_is_not_verified(tmp_path, solved, capsys):
    assert cli.main(["export", str(tmp_path), "--format", "px4"]) == 2
    assert "no summary.json" in capsys.readouterr().err
    (tmp_path / "summary.json").write_text(json.dumps(
        {"drones": ["a", "b"], "trajectory": {"success": False, "status": "violations"}}))
    assert cli.main(["export", str(tmp_path), "--format", "px4"]) == 2
    assert "not verified" in capsys.readouterr().err
    assert cli.main(["export", str(solved), "--format", "px4,mavlink"]) == 2
    assert "unknown export format 'mavlink'" in capsys.readouterr().err
    assert cli.main(["export", str(solved), "--format", "px4", "--origin", "cf9=1,2,3"]) == 2
    assert "--origin" in capsys.readouterr().err
    assert cli.main(["export", str(solved), "--format", "px4", "--origin", "cf1=1,2"]) == 2


def test_solve_refuses_a_bad_export_section_before_writing(tmp_path, capsys):
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["export"] = {"px4": {"origin": {"cf1": [0, 0, 0]}}}
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    assert cli.main(["solve", str(f), "-o", str(tmp_path / "o"), "--quiet"]) == 2
    assert "export.px4.origin: unknown key; did you mean 'origins'?" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert cli.main(["solve", "-o", str(tmp_path / "o"), "--no-trajectory", "--export", "px4"]) == 2


def test_solve_without_export_removes_stale_exports(tmp_path):
    out = tmp_path / "o"
    assert cli.main(["solve", "-o", str(out), "--quiet", "--no-plot", "--export",
                     "crazyswarm,px4"]) == 0
    assert (out / "fly_crazyswarm2.py").is_file() and (out / "px4" / "uav1.csv").is_file()
    assert cli.main(["solve", "-o", str(out), "--quiet", "--no-plot"]) == 0
    assert not (out / "fly_crazyswarm2.py").exists() and not (out / "px4" / "uav1.csv").exists()
    assert not list((out / "crazyswarm").glob("parts/*.csv"))


def test_bundled_crazyflie_mission_solves_and_exports(tmp_path, capsys):
    out = tmp_path / "cf"
    rc = cli.main(["solve", str(DATA / "crazyflie_3.yaml"), "-o", str(out), "--no-plot",
                   "--export", "ros2bag,px4,crazyswarm"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "(limit 80% by thrust_margin)" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trajectory"]["success"]
    worst = summary["thrust_margins"]["worst_fraction"]
    assert max(worst.values()) <= 0.8 + 1e-9 and summary["thrust_margins"]["warnings"] == []
    plan = json.loads((out / "crazyswarm" / "uploads.json").read_text())
    assert all(max(p["n_pieces"].values()) <= 31 for p in plan["parts"])
    assert (out / "fly_crazyswarm2.py").is_file()
    assert (out / "ros2bag" / "metadata.yaml").is_file()
    assert sorted(p.name for p in (out / "px4").glob("*.csv")) == ["cf1.csv", "cf2.csv", "cf3.csv"]
    # real Crazyflie numbers: hover thrust of drone + payload share within the 0.56 N
    s = summary["waypoints"][0]
    assert s["success"] and 0.5 < max(worst.values()) < 0.8


def test_export_result_fields(solved):
    from formation_opt import Status
    from formation_opt.export import export_run

    res = export_run(solved, "px4")
    assert res.success and res.status is Status.VERIFIED and res.message.startswith("exported")
    assert res.formats == ["px4"] and all(f.endswith((".csv", ".json")) for f in res.files)
