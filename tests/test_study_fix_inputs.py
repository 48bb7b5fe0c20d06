"""Numbers in YAML read alike by the study and the mission loaders, the row of a bad
``compare --references`` cell, and the acceleration warning of quasi-static plans only."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

import formation_opt as fo
from conftest import DATA, ROOT
from formation_opt.study import load_study


def _cli(*args, timeout=240):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


# ----------------------------------------------------------------- numbers (YAML 1.1 vs 1.2)
def _mission_text(length: str) -> str:
    """point_mass_ch8.yaml with its first cable length written as ``length``."""
    text = (DATA / "point_mass_ch8.yaml").read_text()
    assert text.count("cable_length: 1.65,") == 1
    return text.replace("cable_length: 1.65,", f"cable_length: {length},")


@pytest.mark.parametrize("text, value", [("1e0", 1.0), ("15e-1", 1.5), ("1.2e0", 1.2),
                                         ("+12E-1", 1.2)])
def test_exponent_numbers_without_a_dot_are_numbers_in_a_mission(tmp_path, text, value):
    f = tmp_path / "m.yaml"
    f.write_text(_mission_text(text))
    assert yaml.safe_load(f.read_text())["drones"][0]["cable_length"] in (text, value)
    assert fo.load_system(f).cable_lengths_m[0] == value


@pytest.mark.parametrize("quote", ["'", '"'])
def test_a_quoted_number_is_refused_in_a_mission(tmp_path, quote):
    f = tmp_path / "m.yaml"
    f.write_text(_mission_text(f"{quote}1e0{quote}"))
    with pytest.raises(fo.InputError, match=r"drones\[0\]\.cable_length.*'1e0'.*without quotes"):
        fo.load_system(f)
    f.write_text(f.read_text().replace(f"cable_length: {quote}1e0{quote}", "cable_length: 1.0")
                 .replace("mass: 0.41", f"mass: {quote}0.41{quote}"))
    with pytest.raises(fo.InputError, match=r"payload\.mass.*without quotes"):
        fo.load_system(f)


def test_a_quoted_number_inside_a_list_is_refused(tmp_path):
    data = yaml.safe_load((DATA / "point_mass_ch8.yaml").read_text())
    data["payload"]["attachments"][1] = [0, "0", 0]     # numpy would have read '0' as 0.0
    with pytest.raises(fo.InputError, match=r"payload\.attachments.*'0'.*without quotes"):
        fo.system_from_dict(data, "m.yaml")


def _study(tmp_path, grid_text: str):
    f = tmp_path / "s.yaml"
    f.write_text(f"kind: grid\nmission: point_mass_ch8.yaml\ngrid: {{{grid_text}}}\n")
    return f


def test_exponent_numbers_in_a_study_read_as_in_a_mission(tmp_path):
    spec = load_study(_study(tmp_path, "cable_length: [8e-1, 1e0, 12E-1], payload_mass: [5e-1]"))
    assert spec.grid == {"cable_length": (0.8, 1.0, 1.2), "payload_mass": (0.5,)}
    # the tester's file: 1e9 is a number, refused for its range (not as "got '1e9'")
    with pytest.raises(fo.InputError, match=r"grid\.cable_length\[1\]: expected a value in "
                                            r"\(0, 10000\], got 1e\+09"):
        load_study(_study(tmp_path, "cable_length: [0.0001, 1e9]"))
    with pytest.raises(fo.InputError, match=r"grid\.cable_length\[0\].*'1e0'.*without quotes"):
        load_study(_study(tmp_path, "cable_length: ['1e0']"))
    f = tmp_path / "mc.yaml"
    f.write_text("kind: monte_carlo\nmission: rigid_plate_4.yaml\n"
                 "monte_carlo: {cases: 10, sigma: {cable_length_m: 5e-3}}\n")
    assert load_study(f).sigma == {"cable_length_m": 0.005}


def _strings(x):
    if isinstance(x, str):
        yield x
    elif isinstance(x, dict):
        for k, v in x.items():
            yield from _strings(k)
            yield from _strings(v)
    elif isinstance(x, list):
        for v in x:
            yield from _strings(v)


@pytest.mark.parametrize("path", sorted(DATA.glob("*.yaml")), ids=lambda p: p.name)
def test_no_bundled_file_relies_on_a_quoted_number(path):
    def numeric(s):
        try:
            float(s)
        except ValueError:
            return False
        return s.strip().lower() not in ("nan", "inf", "infinity", "-inf", "+inf")
    assert [s for s in _strings(fo.read_yaml(path)) if numeric(s)] == []


# ----------------------------------------------------------------- compare --references
def test_compare_names_the_line_and_column_of_a_bad_reference_cell(tmp_path):
    header = "waypoint,drone,x_ref,y_ref,z_ref\n"
    good = {"uav1": "0.9,-1.06,1.61", "uav2": "-0.47,-0.02,1.71", "uav3": "0.29,0.20,1.72"}
    rows = [f"0,{d},{v}\n" for d, v in good.items()]
    cases = {"nan": (2, "y_ref", "0,uav3,0.29,nan,1.72\n"),
             "empty": (2, "z_ref", "0,uav3,0.29,0.20,\n"),
             "text": (1, "x_ref", "0,uav2,abc,-0.02,1.71\n")}
    for what, (row, col, bad) in cases.items():
        f = tmp_path / f"refs {what}.csv"
        lines = rows.copy()
        lines[row] = bad
        f.write_text(header + "".join(lines))
        r = _cli("compare", DATA / "point_mass_ch8.yaml", "--references", f, "--quiet")
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
        # line 1 is the header: row k (0-based) is line k + 2
        assert f"{f}: line {row + 2}:" in r.stderr and col in r.stderr, r.stderr
    f = tmp_path / "refs.yaml"
    f.write_text("references:\n  uav1: [0.9, -1.06, 1.61]\n  uav2: [-0.47, .nan, 1.71]\n"
                 "  uav3: [0.29, 0.20, 1.72]\n")
    r = _cli("compare", DATA / "point_mass_ch8.yaml", "--references", f, "--quiet")
    assert r.returncode == 2 and "references.uav2" in r.stderr, r.stderr


# ----------------------------------------------------------------- the quasi-static warning
def _max_accel_by_differences(csv) -> float:
    """Largest reference acceleration from the positions alone (second differences)."""
    import pandas as pd

    df = pd.read_csv(csv)
    worst = 0.0
    for _, d in df.groupby("drone"):
        t = d["t"].to_numpy()
        p = d[["x", "y", "z"]].to_numpy()
        a = np.gradient(np.gradient(p, t, axis=0), t, axis=0)
        worst = max(worst, float(np.linalg.norm(a[2:-2], axis=1).max()))
    return worst


@pytest.mark.parametrize("dynamic, period_s", [(True, 4.0), (False, 1.5)])
def test_acceleration_warning_only_for_quasi_static_references(tmp_path, dynamic, period_s):
    """The tester's plan (dynamic): the plate yawed through +-180 deg in 4 s segments; the same
    path in 1.5 s segments with quasi-static references. Both references accelerate beyond
    2 m/s^2, the threshold above which quasi-static references are flagged."""
    data = fo.read_yaml(DATA / "rigid_plate_4.yaml")
    data["mission"]["waypoints"] = [
        {"t": 0.0, "position": [0, 0, 1.0], "rpy_deg": [0, 0, 160]},
        {"t": period_s, "position": [0.5, 0, 1.0], "rpy_deg": [0, 0, -160]},
        {"t": 2 * period_s, "position": [1.0, 0, 1.0], "rpy_deg": [0, 0, 170]}]
    data["trajectory"] = {"dynamic": dynamic, "yaw_deg": "payload"}
    f = tmp_path / "yaw wrap.yaml"
    f.write_text(yaml.safe_dump(data))
    r = _cli("solve", f, "-o", tmp_path / "out", "--no-plot")
    assert r.returncode == 0, r.stderr[-2000:]
    assert _max_accel_by_differences(tmp_path / "out" / "trajectory.csv") > 2.0
    warnings = json.loads((tmp_path / "out" / "summary.json").read_text())["trajectory"]["warnings"]
    flagged = [w for w in warnings if "quasi-static" in w and "accelerate" in w]
    assert bool(flagged) == (not dynamic), warnings
    assert ("the formations are quasi-static" in r.stdout + r.stderr) == (not dynamic)
