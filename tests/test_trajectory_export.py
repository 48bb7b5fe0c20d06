"""End-to-end trajectory export on the bundled examples, checked from the files themselves.

The Crazyswarm files are read with an evaluator written here from the published format only
(header by name, 8 ascending coefficients per axis, local piece time), not with the package's.
"""

from __future__ import annotations

import csv
from pathlib import Path

import handphysics as hp
import numpy as np
import pandas as pd
import pytest
import yaml

import formation_opt as fo
from conftest import DATA
from formation_opt.core import json_clean
from formation_opt.trajectory._output import sample, write_trajectories


# --------------------------------------------------------------------------- own evaluator
def read_pieces(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    dur = np.array([float(r["Duration"]) for r in rows])
    coef = {ax: np.array([[float(r[f"{ax}^{k}"]) for k in range(8)] for r in rows])
            for ax in ("x", "y", "z", "yaw")}
    return dur, coef


def evaluate(dur: np.ndarray, coef: dict[str, np.ndarray], t: float, deriv: int = 0) -> np.ndarray:
    """x, y, z, yaw (or a time derivative) at time t from the start of the file."""
    start = np.concatenate([[0.0], np.cumsum(dur)])
    p = int(np.searchsorted(start, t, side="right") - 1)
    p = min(max(p, 0), len(dur) - 1)
    u = min(max(t - start[p], 0.0), dur[p])
    out = []
    for ax in ("x", "y", "z", "yaw"):
        c = coef[ax][p]
        val = 0.0
        for k in range(deriv, 8):
            fall = 1.0
            for j in range(deriv):
                fall *= k - j
            val += c[k] * fall * u ** (k - deriv)
        out.append(val)
    return np.array(out)


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def plate(tmp_path_factory):
    # the quasi-static export's contract (the bundled file flies dynamic references, which
    # tests/test_dynamic.py checks; their settling tail lengthens the files)
    raw = fo.read_yaml(DATA / "rigid_plate_4.yaml")
    raw["trajectory"] = {**raw.get("trajectory", {}), "dynamic": False}
    system = fo.system_from_dict(raw, source=str(DATA / "rigid_plate_4.yaml"))
    solver = fo.FormationSolver(system)
    mission = fo.solve_mission(system, solver=solver)
    assert mission.success
    out = tmp_path_factory.mktemp("plate")
    rep = write_trajectories(system, mission, out, solver=solver)
    return system, mission, rep, out


@pytest.fixture(scope="module")
def point_mass(tmp_path_factory):
    system = fo.load_system(DATA / "point_mass_ch8.yaml")
    mission = fo.solve_mission(system)
    out = tmp_path_factory.mktemp("pm")
    return system, mission, write_trajectories(system, mission, out), out


# --------------------------------------------------------------------------- tests
def test_files_exist_and_report(plate):
    system, mission, rep, out = plate
    for name in ("trajectory.csv", "payload_trajectory.csv", "trajectory_3d.png",
                 "trajectory_time.png", "power.png"):
        assert (out / name).is_file() and str(out / name) in rep.files
    for d in system.names:
        assert (out / "crazyswarm" / f"{d}.csv").is_file()
    # no temporary files or staging folders left: only the manifest of the set
    assert [p.name for p in out.rglob(".*")] == [".formation-opt-manifest.json"]
    assert rep.success and rep.status is fo.Status.VERIFIED and rep.violations == []
    assert rep.stretched_segments == []
    assert rep.warnings == []
    assert rep.waypoint_times_s == [0.0, 4.0, 8.0, 12.0, 16.0]
    d = rep.to_dict()
    assert "trajectory" not in d and d["n_pieces"] == rep.n_pieces
    import json
    json.dumps(json_clean(d))


def test_trajectory_csv_contract(plate):
    system, mission, rep, out = plate
    df = pd.read_csv(out / "trajectory.csv")
    assert list(df.columns) == ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw"]
    assert set(df["drone"]) == set(system.names)
    t = np.unique(df["t"])
    assert t[0] == 0.0 and t[-1] == pytest.approx(16.0)
    assert np.allclose(np.diff(t), 0.01)
    pay = pd.read_csv(out / "payload_trajectory.csv")
    assert list(pay.columns[:8]) == ["t", "x", "y", "z", "qw", "qx", "qy", "qz"]
    assert {"vx", "vy", "vz"} <= set(pay.columns)
    np.testing.assert_allclose(np.linalg.norm(pay[["qw", "qx", "qy", "qz"]], axis=1), 1.0, atol=1e-8)
    for w in system.waypoints:
        row = pay.iloc[int(np.argmin(np.abs(pay["t"] - w.t_s)))]
        np.testing.assert_allclose(row[["x", "y", "z"]].to_numpy(float), w.position_m, atol=1e-8)


def test_crazyswarm_files_evaluate_to_the_samples(plate):
    system, mission, rep, out = plate
    df = pd.read_csv(out / "trajectory.csv")
    for name in system.names:
        dur, coef = read_pieces(out / "crazyswarm" / f"{name}.csv")
        assert len(dur) == rep.n_pieces[name] >= 2
        assert dur.sum() == pytest.approx(16.0)
        sub = df[df["drone"] == name].iloc[::37]
        for _, r in sub.iterrows():
            p, v, a = (evaluate(dur, coef, r["t"], m) for m in range(3))
            np.testing.assert_allclose(p, r[["x", "y", "z", "yaw"]].to_numpy(float), atol=2e-7)
            np.testing.assert_allclose(v[:3], r[["vx", "vy", "vz"]].to_numpy(float), atol=2e-6)
            np.testing.assert_allclose(a[:3], r[["ax", "ay", "az"]].to_numpy(float), atol=2e-5)


def test_boundary_conditions_at_waypoints(plate):
    system, mission, rep, out = plate
    for i, name in enumerate(system.names):
        dur, coef = read_pieces(out / "crazyswarm" / f"{name}.csv")
        for k, t in enumerate(rep.waypoint_times_s):
            for tt in {max(t - 1e-12, 0.0), t}:           # both pieces meeting at the waypoint
                p = evaluate(dur, coef, tt)
                np.testing.assert_allclose(p[:3], mission.formations[k].references_m[i], atol=1e-8)
                for m in (1, 2, 3):                       # at rest up to jerk (min_snap)
                    np.testing.assert_allclose(evaluate(dur, coef, tt, m), 0.0, atol=1e-6)


def test_continuity_inside_segments(plate):
    """C3 at every piece boundary, so the firmware sees no jumps in the setpoint."""
    system, mission, rep, out = plate
    dur, coef = read_pieces(out / "crazyswarm" / f"{system.names[0]}.csv")
    for b in np.cumsum(dur)[:-1]:
        for m in range(4):
            scale = 1.0 + np.abs(evaluate(dur, coef, b + 1e-9, m)).max()
            np.testing.assert_allclose(evaluate(dur, coef, b - 1e-9, m),
                                       evaluate(dur, coef, b + 1e-9, m), atol=1e-5 * scale)


def test_valid_formations_along_the_path(plate):
    """Independently of the report: safe distance and cable lengths on a 1 kHz grid."""
    system, mission, rep, out = plate
    traj = rep.trajectory
    t = np.linspace(0.0, 16.0, 16001)
    smp = sample(traj, t)
    q = smp["q"]
    ds = system.constraints.safe_distance_m
    dmin = min(np.linalg.norm(q[:, i] - q[:, j], axis=1).min()
               for i in range(system.n) for j in range(i + 1, system.n))
    assert dmin >= ds[0, 1] - 0.002
    assert rep.min_distance_m == pytest.approx(dmin, abs=1e-3)
    # payload pose by the public scalar slerp, not the vectorised path used inside
    wps = system.waypoints
    for tt in np.linspace(0.1, 15.9, 41):
        k = min(int(tt // 4), 3)
        tau = (tt - 4 * k) / 4
        s = 35 * tau**4 - 84 * tau**5 + 70 * tau**6 - 20 * tau**7
        quat = fo.slerp(fo.matrix_to_quat(wps[k].rotation), fo.matrix_to_quat(wps[k + 1].rotation), s)
        R = fo.quat_to_matrix(quat)
        pL = wps[k].position_m + s * (wps[k + 1].position_m - wps[k].position_m)
        p = pL + system.payload.attachments_m @ R.T
        j = int(np.argmin(np.abs(t - tt)))
        np.testing.assert_allclose(np.linalg.norm(q[j] - p, axis=1), system.cable_lengths_m, atol=2e-3)
    thrust = np.linalg.norm(smp["mu"], axis=-1)
    assert thrust.max() <= system.max_thrusts_n.min()
    assert rep.max_cable_error_m < 1e-3


def test_intermediate_formations_satisfy_hand_written_physics(plate):
    """Every continuation formation: its payload pose is on the straight-line / slerp path
    between the waypoints as the YAML states them (scipy Slerp), and the drones, tensions and
    references satisfy the steady-state physics written out in tests/handphysics.py."""
    from scipy.spatial.transform import Rotation, Slerp

    system, mission, rep, out = plate
    spec = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    wps = spec["mission"]["waypoints"]
    checked = 0
    for seg in rep.trajectory.segments:
        path = seg.path
        assert len(path.formations) >= 12 and not path.failed_s and not path.switches
        k = path.index
        a, b = np.array(wps[k]["position"], float), np.array(wps[k + 1]["position"], float)
        slerp = Slerp([0.0, 1.0], Rotation.from_matrix(
            [hp.rot_rpy(wps[k]["rpy_deg"]), hp.rot_rpy(wps[k + 1]["rpy_deg"])]))
        assert path.s[0] == 0.0 and path.s[-1] == 1.0 and np.all(np.diff(path.s) > 0)
        for s, f in zip(path.s, path.formations):
            np.testing.assert_allclose(f.position_m, a + s * (b - a), atol=1e-12)
            R = slerp([s]).as_matrix()[0]
            np.testing.assert_allclose(f.rotation, R, atol=1e-9)
            hp.assert_formation(spec, f.position_m, R, f.positions_m, f.tensions_n,
                                f.references_m, f.thrusts_n)
            checked += 1
    assert checked >= 4 * 12


def test_hold_for_one_waypoint(point_mass):
    system, mission, rep, out = point_mass
    assert rep.success and rep.status is fo.Status.VERIFIED
    assert "hold" in rep.message
    f = mission.formations[0]
    for i, name in enumerate(system.names):
        dur, coef = read_pieces(out / "crazyswarm" / f"{name}.csv")
        np.testing.assert_allclose(dur, [1.0, 1.0])
        for tt in (0.0, 0.7, 1.0, 2.0):
            np.testing.assert_allclose(evaluate(dur, coef, tt)[:3], f.references_m[i], atol=1e-12)
            np.testing.assert_allclose(evaluate(dur, coef, tt, 1), 0.0, atol=1e-12)
    df = pd.read_csv(out / "trajectory.csv")
    assert len(df) == 201 * system.n
    assert (df[["vx", "vy", "vz", "ax", "ay", "az"]].abs().to_numpy() == 0).all()
    assert rep.min_distance_m == pytest.approx(0.70, abs=1e-6)
