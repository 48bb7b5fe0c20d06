"""The README's ``data/NAME.yaml`` commands from a folder without ``data/`` (a wheel user's):
every command that reads a mission, system, study or log file finds the bundled example of that
name and says so; an existing file always wins; ``--help`` says where the examples are."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

import formation_opt as fo
from conftest import ROOT

BUNDLED = ROOT / "formation_opt" / "data"      # where the wheel installs them too


def _cli(cwd, *args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout, cwd=cwd)


def _noted(r, name, given) -> bool:
    return (f"using the bundled example {name} ({BUNDLED / name}): there is no {given} here"
            in r.stderr)


@pytest.mark.parametrize("args, given", [
    (["certify", "data/point_mass_ch8.yaml", "--no-sweep", "--no-whole-system"],
     ["data/point_mass_ch8.yaml"]),
    (["compare", "point_mass_ch8.yaml", "--thesis-table-8-1"], ["point_mass_ch8.yaml"]),
    (["calibrate", "data/calib_example_log.csv", "--system", "data/calib_system.yaml",
      "-o", "p.yaml", "--bootstrap", "0"],
     ["data/calib_system.yaml", "data/calib_example_log.csv"]),
    (["simulate-log", "data/calib_system.yaml", "-o", "h.csv", "--hover-s", "3"],
     ["data/calib_system.yaml"]),
    (["tune", "data/point_mass_ch8.yaml", "--max-evals", "4"], ["data/point_mass_ch8.yaml"]),
    (["sweep", "data/study_failure.yaml", "-o", "st", "--no-plot"], ["data/study_failure.yaml"]),
])
def test_readme_names_work_from_another_folder(tmp_path, args, given):
    assert not (tmp_path / "data").exists()
    r = _cli(tmp_path, *args)
    assert r.returncode in (0, 1), r.stderr[-2000:]       # (tune: 1 = no better gains)
    assert "file not found" not in r.stderr
    for g in given:
        assert _noted(r, os.path.basename(g), g), r.stderr[-2000:]


def test_solve_export_simulate_chain_from_another_folder(tmp_path):
    r = _cli(tmp_path, "solve", "data/crazyflie_3.yaml", "-o", "out", "--no-plot")
    assert r.returncode == 0, r.stderr[-2000:]
    assert _noted(r, "crazyflie_3.yaml", "data/crazyflie_3.yaml")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["mission"] == str(BUNDLED / "crazyflie_3.yaml")
    r = _cli(tmp_path, "export", "out", "--format", "px4", "--mission", "data/crazyflie_3.yaml")
    assert r.returncode == 0 and _noted(r, "crazyflie_3.yaml", "data/crazyflie_3.yaml"), r.stderr
    assert len(list((tmp_path / "out" / "px4").glob("*.csv"))) == 3     # one per drone
    r = _cli(tmp_path, "simulate", "crazyflie_3.yaml", "out", "-o", "sim", "--no-plot",
             "--hold-s", "0", "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "using the bundled example" not in r.stderr               # --quiet: no note
    assert (tmp_path / "sim" / "sim.csv").is_file()


def test_an_existing_file_wins_and_a_missing_one_lists_the_examples(tmp_path):
    (tmp_path / "data").mkdir()
    mine = (BUNDLED / "point_mass_ch8.yaml").read_text().replace("mass: 0.41", "mass: 0.45")
    assert mine.count("mass: 0.45") == 1
    (tmp_path / "data" / "point_mass_ch8.yaml").write_text(mine)
    r = _cli(tmp_path, "solve", "data/point_mass_ch8.yaml", "-o", "out", "--no-plot",
             "--no-trajectory", "--starts", "4")
    assert r.returncode == 0 and "bundled" not in r.stderr, r.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["mission"] == "data/point_mass_ch8.yaml"
    # ... its payload: 0.45 kg (3 drones of 0.67 kg: the all-vertical bound is
    # 3 ((3 * 0.67 + 0.45) g / 3)^1.5, the bundled 0.41 kg would give less)
    bound = 3 * ((3 * 0.67 + 0.45) * 9.81 / 3) ** 1.5
    assert summary["waypoints"][0]["lower_bound_w"] == pytest.approx(bound, rel=1e-9)
    for missing in ("data/no_such.yaml", "other/point_mass_ch8.yaml"):
        r = _cli(tmp_path, "certify", missing, "--no-sweep")
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert f"{missing}: file not found" in r.stderr
        assert all(n in r.stderr for n in os.listdir(BUNDLED) if n.endswith(".yaml"))


def test_example_path_by_hand(tmp_path, monkeypatch, capsys):
    from formation_opt.model import example_path

    monkeypatch.chdir(tmp_path)
    assert example_path("data/rigid_plate_4.yaml", quiet=True) == BUNDLED / "rigid_plate_4.yaml"
    assert example_path("rigid_plate_4.yaml") == BUNDLED / "rigid_plate_4.yaml"
    assert "using the bundled example rigid_plate_4.yaml" in capsys.readouterr().err
    (tmp_path / "rigid_plate_4.yaml").write_text("x: 1\n")
    assert example_path("rigid_plate_4.yaml").resolve() == tmp_path / "rigid_plate_4.yaml"
    for bad in ("data/data/rigid_plate_4.yaml", str(tmp_path / "nope" / "rigid_plate_4.yaml")):
        with pytest.raises(fo.InputError, match="file not found"):
            example_path(bad)


def test_help_says_where_the_examples_are(tmp_path):
    r = _cli(tmp_path, "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert f"bundled examples, in {BUNDLED}:" in text
    for name in os.listdir(BUNDLED):
        if name.endswith((".yaml", ".csv")):
            assert name in text
