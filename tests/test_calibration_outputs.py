"""Review fixes of `calibrate` / `simulate-log`: output paths checked before computing, the
output set written all-or-nothing, -o and --report distinct, every number finite and in range."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import yaml

import calibration._cli as ccli
import cli
from calibration import calibrate, log_from_frame, log_to_frame, simulate_log
from conftest import DATA
from formation_opt import InputError, load_system

SYSTEM = str(DATA / "calib_system.yaml")


@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    p = tmp_path_factory.mktemp("log") / "hover.csv"
    assert cli.main(["simulate-log", SYSTEM, "-o", str(p), "--seed", "1",
                     "--rate-hz", "50", "--quiet"]) == 0
    return p


@pytest.fixture()
def no_compute(monkeypatch):
    """Fail loudly if the calibration or the simulation starts (checks must come first)."""
    def boom(*a, **k):
        raise AssertionError("computed before the inputs were checked")
    monkeypatch.setattr(ccli, "calibrate", boom)
    monkeypatch.setattr(ccli, "simulate_log", boom)


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, (n, err)
    return err


def _calib(log, tmp_path, *extra):
    return cli.main(["calibrate", str(log), "--system", SYSTEM, *extra])


# ----------------------------------------------------------------- 1. unwritable outputs
@pytest.mark.parametrize("case", ["proc_out", "proc_report", "folder_slash", "folder",
                                  "new_folder_slash", "under_a_file", "device", "report_folder",
                                  "empty", "dot"])
def test_unwritable_outputs_exit_2_before_computing(tmp_path, good_log, capsys, no_compute, case):
    folder = tmp_path / "folder"
    folder.mkdir()
    ok = tmp_path / "ok.yaml"
    args, key, path = {
        "proc_out": (["-o", "/proc/x/out.yaml"], "-o", "/proc/x/out.yaml"),
        "proc_report": (["-o", str(ok), "--report", "/proc/x/r.json"], "--report", "/proc/x/r.json"),
        "folder_slash": (["-o", f"{folder}/"], "-o", f"{folder}/"),
        "folder": (["-o", str(folder)], "-o", str(folder)),
        "new_folder_slash": (["-o", f"{tmp_path / 'new'}/"], "-o", "new/"),
        "under_a_file": (["-o", f"{good_log}/x.yaml"], "-o", "x.yaml"),
        "device": (["-o", "/dev/null"], "-o", "/dev/null"),
        "report_folder": (["-o", str(ok), "--report", str(folder)], "--report", str(folder)),
        "empty": (["-o", ""], "-o", "folder"),
        "dot": (["-o", str(tmp_path / ".")], "-o", "folder"),
    }[case]
    assert _calib(good_log, tmp_path, *args) == 2
    _one_line_error(capsys, key, path)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["folder"]
    assert list(folder.iterdir()) == []


def test_simulate_log_unwritable_exit_2(tmp_path, capsys, no_compute):
    (tmp_path / "d").mkdir()
    for out in ("/proc/x.csv", str(tmp_path / "d"), f"{tmp_path / 'd'}/"):
        assert cli.main(["simulate-log", SYSTEM, "-o", out]) == 2
        _one_line_error(capsys, "-o", out)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["d"]


def test_second_file_failing_leaves_first_unchanged(tmp_path, good_log, capsys, monkeypatch):
    ok, rep = tmp_path / "ok.yaml", tmp_path / "r.json"
    ok.write_text("old payload\n")
    real = os.replace  # the replace atomic_write_set renames with

    def replace(src, dst):
        if str(dst) == str(rep):
            raise OSError(28, "No space left on device")
        return real(src, dst)
    monkeypatch.setattr(os, "replace", replace)
    assert _calib(good_log, tmp_path, "-o", str(ok), "--report", str(rep), "--quiet") == 2
    _one_line_error(capsys, "--report", str(rep), "No space left")
    assert ok.read_text() == "old payload\n"              # restored from its backup
    assert sorted(x.name for x in tmp_path.iterdir()) == ["ok.yaml"]   # no temporaries left
    # the same without a previous file: the new one is removed again
    ok.unlink()
    assert _calib(good_log, tmp_path, "-o", str(ok), "--report", str(rep), "--quiet") == 2
    assert list(tmp_path.iterdir()) == []


def test_failure_writing_temporaries_removes_created_folders(tmp_path, good_log, capsys,
                                                             monkeypatch):
    out, rep = tmp_path / "a" / "b" / "ok.yaml", tmp_path / "c" / "r.json"
    from formation_opt.core import _io as core_io
    real = core_io.tempfile.mkstemp

    def mkstemp(*a, dir=None, **k):
        if str(dir) == str(rep.parent):
            raise PermissionError(13, "Permission denied")
        return real(*a, dir=dir, **k)
    monkeypatch.setattr(core_io.tempfile, "mkstemp", mkstemp)
    assert _calib(good_log, tmp_path, "-o", str(out), "--report", str(rep), "--quiet") == 2
    _one_line_error(capsys, "--report", "Permission denied")
    assert list(tmp_path.iterdir()) == []


def test_existing_outputs_replaced_together(tmp_path, good_log):
    out, rep = tmp_path / "sub" / "p.yaml", tmp_path / "sub" / "p.json"
    out.parent.mkdir()
    out.write_text("old")
    rep.write_text("old")
    assert _calib(good_log, tmp_path, "-o", str(out), "--report", str(rep), "--quiet") == 0
    assert "payload" in yaml.safe_load(out.read_text())
    assert rep.read_text().lstrip().startswith("{")
    assert sorted(x.name for x in out.parent.iterdir()) == ["p.json", "p.yaml"]  # no backups


# ----------------------------------------------------------------- 2. -o == --report
@pytest.mark.parametrize("report", ["same.yaml", "sub/../same.yaml"])
def test_output_and_report_same_file_refused(tmp_path, good_log, capsys, no_compute, monkeypatch,
                                             report):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    assert _calib(good_log, tmp_path, "-o", "same.yaml", "--report", report) == 2
    _one_line_error(capsys, "--report", "is also the output of -o")
    assert sorted(x.name for x in tmp_path.iterdir()) == ["sub"]


# ----------------------------------------------------------------- 3. numbers
@pytest.mark.parametrize("opt,value", [
    ("--smooth-s", "inf"), ("--smooth-s", "nan"), ("--smooth-s", "-1"),
    ("--max-speed", "nan"), ("--max-speed", "0"), ("--max-accel", "inf"),
    ("--min-window-s", "nan"), ("--settle-s", "-inf"), ("--trim-s", "nan"), ("--trim-s", "-0.5"),
    ("--max-bad-fraction", "nan"), ("--max-bad-fraction", "1"),
    ("--bootstrap", "-1"), ("--bootstrap", "1000000000"), ("--seed", "-1"),
])
def test_calibrate_numbers_finite_and_in_range(tmp_path, good_log, capsys, no_compute, opt,
                                               value):
    out = tmp_path / "p.yaml"
    assert _calib(good_log, tmp_path, "-o", str(out), f"{opt}={value}") == 2
    err = _one_line_error(capsys, opt, "expected a finite")
    assert value in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("opt,value", [
    ("--tilt-deg", "nan"), ("--tilt-deg", "90"), ("--tilt-deg", "-5"),
    ("--rate-hz", "inf"), ("--rate-hz", "1e-3"), ("--rate-hz", "nan"),
    ("--noise-m", "inf"), ("--noise-m", "-1"), ("--hover-s", "nan"), ("--hover-s", "1"),
    ("--outliers", "nan"), ("--outliers", "0.5"), ("--seed", "-3"),
])
def test_simulate_log_numbers_finite_and_in_range(tmp_path, capsys, no_compute, opt, value):
    assert cli.main(["simulate-log", SYSTEM, "-o", str(tmp_path / "l.csv"), f"{opt}={value}"]) == 2
    _one_line_error(capsys, opt, "expected a finite")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("opt,value,needle", [
    ("--hover-s", "1e9", "limit"), ("--position", "1e9,0,0", "--position"),
    ("--position", "0,0,1;1,1,1", "one position"), ("--orientations", "0,0,nan", "finite"),
    ("--orientations", "0,0,1e6", "--orientations"),
])
def test_simulate_log_sizes_and_vectors(tmp_path, capsys, no_compute, opt, value, needle):
    assert cli.main(["simulate-log", SYSTEM, "-o", str(tmp_path / "l.csv"), f"{opt}={value}"]) == 2
    _one_line_error(capsys, needle)
    assert list(tmp_path.iterdir()) == []


def test_low_rate_and_long_smoothing_still_work(tmp_path, capsys):
    log = tmp_path / "slow.csv"
    assert cli.main(["simulate-log", SYSTEM, "-o", str(log), "--rate-hz", "1", "--quiet"]) == 0
    assert len(log.read_text().splitlines()) == 1 + 3 * 5 * 8
    system = load_system(SYSTEM)
    s = simulate_log(system, rate_hz=50.0, seed=2)
    log = log_from_frame(log_to_frame(s["t_s"], s["positions_m"], s["references_m"], system.names),
                         system.names)
    res = calibrate(log, system, smooth_s=1e300, n_boot=0)     # = the mean of each window
    assert np.isfinite(res.estimate.attachments_m).all()
    for bad in (math.inf, math.nan, -1.0):
        with pytest.raises(InputError, match="smooth-s"):
            calibrate(log, system, smooth_s=bad)
