"""`formation-opt export` on large teams: a mission file of another team is refused, initial
positions inside the safe distance are reported, the piece-count warning is one line.

The OUTDIRs are written by hand here (trajectory.csv, summary.json, Crazyswarm files of known
constant polynomials), so every expected number is derived in the test, not by the solver."""

import csv
import json

import numpy as np
import pytest
import yaml
from scipy.interpolate import PPoly

import cli
from formation_opt.trajectory import write_crazyswarm


def _outdir(root, positions, safe=0.7, names=None):
    """A verified run of drones resting at ``positions`` (n, 3) for 1 s, with Crazyswarm files."""
    positions = np.asarray(positions, float)
    names = names or [f"uav{i + 1}" for i in range(len(positions))]
    out = root / "out"
    (out / "crazyswarm").mkdir(parents=True)
    t = np.array([0.0, 0.5, 1.0])
    rows = [[f"{ti:g}", n, *(f"{v:.17g}" for v in p), 0, 0, 0, 0, 0, 0, 0]
            for ti in t for n, p in zip(names, positions)]
    with open(out / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw"])
        w.writerows(rows)
    files = []
    for n, p in zip(names, positions):   # two constant pieces: the drone stays at p
        c = np.zeros((8, 2, 4))
        c[-1, :, :3] = p
        files.append(str(write_crazyswarm(out / "crazyswarm" / f"{n}.csv",
                                          PPoly(c, np.array([0.0, 0.5, 1.0])))))
    (out / "summary.json").write_text(json.dumps({
        "drones": names, "trajectory": {"success": True, "status": "verified", "files": files,
                                        "safe_distance_m": safe,
                                        "waypoint_times_s": [0.0, 1.0]}}))
    return out


def _mission(path, n, origins=None, named=False):
    d = {"drones": [({"name": f"uav{i + 1}"} if named else {}) | {"mass": 1.0}
                    for i in range(n)]}
    if origins is not None:
        d["export"] = {"px4": {"origins": origins}}
    path.write_text(yaml.safe_dump(d))
    return path


def _ring(n, r=3.0, z=2.0):
    a = 2 * np.pi * np.arange(n) / n
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.full(n, z)])


def test_mission_of_another_team_is_refused(tmp_path, capsys):
    out = _outdir(tmp_path, _ring(20))
    m12 = _mission(tmp_path / "m12.yaml", 12, {"uav1": [5, 5, 0]})
    assert cli.main(["export", str(out), "--format", "px4", "--mission", str(m12)]) == 2
    err = capsys.readouterr().err
    assert "m12.yaml" in err and "12 drones" in err and "20 drones" in err
    assert "uav13" in err and "is this the mission" in err
    assert not (out / "px4").exists()
    # the same names in another order are another mission too (attachments go by position)
    names = [f"uav{i + 1}" for i in range(20)]
    d = {"drones": [{"name": n} for n in names[::-1]]}
    (tmp_path / "rev.yaml").write_text(yaml.safe_dump(d))
    assert cli.main(["export", str(out), "--format", "px4", "--mission",
                     str(tmp_path / "rev.yaml")]) == 2
    assert "another order" in capsys.readouterr().err


def test_origin_of_a_drone_not_solved_is_refused(tmp_path, capsys):
    out = _outdir(tmp_path, _ring(20))
    m = _mission(tmp_path / "m20.yaml", 20, {"uav1": [5, 5, 0], "uav21": [0, 0, 0]})
    assert cli.main(["export", str(out), "--format", "px4", "--mission", str(m)]) == 2
    assert "export.px4.origins.uav21: unknown drone" in capsys.readouterr().err
    only = tmp_path / "only_export.yaml"      # a file with just an export: section
    only.write_text(yaml.safe_dump({"export": {"px4": {"origins": {"cf1": [0, 0, 0]}}}}))
    assert cli.main(["export", str(out), "--format", "px4", "--mission", str(only)]) == 2
    assert "export.px4.origins.cf1" in capsys.readouterr().err


def test_mission_of_the_same_team_sets_its_origin(tmp_path):
    pos = _ring(20)
    out = _outdir(tmp_path, pos)
    m = _mission(tmp_path / "m20.yaml", 20, {"uav1": [5, 5, 0]}, named=True)
    assert cli.main(["export", str(out), "--format", "px4", "--mission", str(m), "--quiet"]) == 0
    for name, origin in (("uav1", (5, 5, 0)), ("uav2", (0, 0, 0))):
        i = int(name[3:]) - 1
        row = next(csv.DictReader(open(out / "px4" / f"{name}.csv")))
        e, n, u = pos[i] - np.array(origin, float)       # NED = (north, east, down)
        got = [float(row[k]) for k in row if k.startswith("position")][:3]
        np.testing.assert_allclose(got, [n, e, -u], atol=1e-9)


def test_initial_positions_inside_the_safe_distance_are_reported(tmp_path, capsys):
    # b is 0.3 m beside a and 0.7 m higher: 0.762 m apart in the air, 0.3 m on the floor
    pos = [[0.0, 0.0, 1.0], [0.3, 0.0, 1.7], [3.0, 0.0, 1.0], [0.0, 3.0, 1.0]]
    out = _outdir(tmp_path, pos, safe=0.7, names=["a", "b", "c", "d"])
    assert cli.main(["export", str(out), "--format", "crazyswarm"]) == 0
    text = capsys.readouterr().out
    lines = [ln for ln in text.splitlines() if "safe distance" in ln]
    assert len(lines) == 1
    assert "a and b 0.300 m apart on the floor" in lines[0]
    assert f"first references {np.hypot(0.3, 0.7):.3f} m apart" in lines[0]
    assert "0.7 m" in lines[0] and "pairs in all" not in lines[0]
    frag = yaml.safe_load((out / "crazyswarm" / "crazyflies.yaml").read_text())
    assert frag["robots"]["b"]["initial_position"] == [0.3, 0.0, 0.0]


@pytest.mark.parametrize("n", [20, 30])
def test_crowded_floor_is_one_line_and_a_spread_one_none(tmp_path, n, capsys):
    # a ring of radius r: neighbours 2 r sin(pi / n) apart
    r = 0.9
    out = _outdir(tmp_path, _ring(n, r=r), safe=0.7)
    assert cli.main(["export", str(out), "--format", "crazyswarm"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "safe distance" in ln]
    assert len(lines) == 1 and f"{2 * r * np.sin(np.pi / n):.3f} m apart" in lines[0]
    # drones k steps apart on the ring are 2 r sin(k pi / n) apart: n pairs for each such k < n / 2
    k_inside = [k for k in range(1, n // 2) if 2 * r * np.sin(k * np.pi / n) < 0.7]
    assert f"{n * len(k_inside)} pairs in all" in lines[0]
    wide = _outdir(tmp_path / "wide", _ring(n, r=0.36 / np.sin(np.pi / n)), safe=0.7)
    assert cli.main(["export", str(wide), "--format", "crazyswarm"]) == 0
    assert "safe distance" not in capsys.readouterr().out


def test_piece_warning_is_one_line_for_the_team():
    from formation_opt.trajectory._crazyswarm import piece_warnings

    names = [f"uav{i + 1}" for i in range(20)]
    counts = [33] * 20
    counts[7] = 35
    counts[3] = 30                                  # fits: not counted
    w = piece_warnings(names, counts)
    assert len(w) == 1
    assert w[0].startswith("19 drones") and "up to 35" in w[0] and "firmware holds" in w[0]
    assert "uav8 35, uav1 33, uav2 33" in w[0] and "uav3" not in w[0] and "uav4" not in w[0]
    assert "19 in all" in w[0]
    assert piece_warnings(names[:2], [31, 31]) == []
    assert piece_warnings(["b"], [32]) == ["b: 32 polynomial pieces; the Crazyflie firmware "
                                          "holds about 31 per drone: `formation-opt export "
                                          "OUTDIR --format crazyswarm` splits a verified plan "
                                          "into uploads that fit"]


def test_px4_origin_warning_names_a_few_drones(tmp_path):
    from formation_opt.export import export_run

    out = _outdir(tmp_path, _ring(20))
    res = export_run(out, "px4", origins={"uav1": np.zeros(3)})
    (w,) = [w for w in res.warnings if "no local origin" in w]
    assert "19 of the 20 drones (uav2, uav3, uav4, ...)" in w and "uav5" not in w
    (w,) = [w for w in export_run(out, "px4").warnings if "no local origin" in w]
    assert "any of the 20 drones" in w
