"""Messages users read: grammar, whole numbers written in full, and the thesis called the
thesis (never "the seed", a word only the project's authors use)."""

import re

import pytest
import yaml

import cli
from conftest import DATA, ring_team_data
from formation_opt import InputError
from formation_opt.model import system_from_dict


def _refusal(d):
    with pytest.raises(InputError) as e:
        system_from_dict(d, "m.yaml")
    return str(e.value)


def test_pair_matrix_of_the_wrong_size_reads_as_english():
    d = ring_team_data(20)
    d["constraints"]["safe_distance"] = [[0, 1, 1], [1, 0, 1], [1, 1, 0]]
    text = _refusal(d)
    assert "constraints.safe_distance" in text and "an 20" not in text
    assert "a matrix of 20 x 20 entries (one row per drone), got shape (3, 3)" in text


def test_whole_numbers_are_written_in_full():
    d = ring_team_data(4)
    d["payload"]["mass"] = 200000
    assert "expected a value in [1e-06, 100000] kg, got 200000" in _refusal(d)
    from formation_opt.export import parse_export

    with pytest.raises(InputError) as e:
        parse_export({"crazyswarm": {"takeoff_duration": 100000}}, "m.yaml", ["cf1", "cf2"])
    assert "export.crazyswarm.takeoff_duration: expected at most 600 s, got 100000" in str(e.value)


SEED_WORDING = re.compile(r"seed (ch|eq|§)|\(seed\b|seed's|bundled seed|the seed\b", re.I)


@pytest.mark.parametrize("command", ["solve", "calibrate", "certify"])
def test_help_says_thesis_not_seed(command, capsys):
    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert not SEED_WORDING.search(text), SEED_WORDING.search(text)
    assert "thesis" in text
    if command == "solve":
        assert "the bundled point-mass example of the thesis' chapter 8" in text


def test_certify_report_says_thesis(tmp_path):
    report = tmp_path / "r.md"
    assert cli.main(["certify", str(DATA / "point_mass_ch8.yaml"), "--report", str(report),
                     "--no-sweep", "--no-whole-system", "--quiet"]) == 0
    text = report.read_text()
    assert not SEED_WORDING.search(text), SEED_WORDING.search(text)
    assert "# Delay certification (thesis chapter 7)" in text
    assert "Theorem 4 (thesis eq. 7.2)" in text and "| I (thesis) |" in text


def test_calibration_and_bundled_names_say_thesis():
    from calibration._calibrate import FRAME_TEXT

    assert not SEED_WORDING.search(FRAME_TEXT) and "thesis eq. 8.7" in FRAME_TEXT
    for f in ("point_mass_ch8.yaml", "calib_system.yaml"):
        text = (DATA / f).read_text()
        assert not SEED_WORDING.search(text), (f, SEED_WORDING.search(text))
    assert yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))["name"] == (
        "point-mass experiment (thesis ch. 8.3)")
