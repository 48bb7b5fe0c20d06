"""Which trajectory files exist after a run: rejected output, stale files, figures, the sample cap,
chunked checking."""

from __future__ import annotations

import copy

import numpy as np
import pandas as pd
import pytest

import formation_opt as fo
from conftest import DATA
from formation_opt.model import attachment_points
from formation_opt.trajectory import _output as _traj_output
from formation_opt.trajectory._options import parse_options
from formation_opt.trajectory._output import (
    FIGURE_FILES,
    attachment_points_along,
    sample,
    stale_trajectory_outputs,
    write_trajectories,
)

PLATE = fo.read_yaml(DATA / "rigid_plate_4.yaml")
# waypoints 1 -> 2 of rigid_plate_4: without continuation the straight interpolation breaks the
# cable lengths and the safe distance (a fast way to get a rejected trajectory)
WPS = PLATE["mission"]["waypoints"][1:3]
FLYABLE = ("trajectory.csv", "payload_trajectory.csv")
BAD = {"intermediate": 0, "cable_tol": 0.002}


def plate(trajectory=None, waypoints=WPS) -> fo.System:
    d = copy.deepcopy(PLATE)
    d["mission"] = {"waypoints": waypoints}
    if trajectory is not None:
        d["trajectory"] = trajectory
    return fo.system_from_dict(d, "plate.yaml")


@pytest.fixture(scope="module")
def solved():
    system = plate()
    solver = fo.FormationSolver(system)
    mission = fo.solve_mission(system, solver=solver)
    assert mission.success
    return solver, mission


def run(solved, out, trajectory=None, **kw):
    solver, mission = solved
    return write_trajectories(plate(trajectory), mission, out, solver=solver, **kw)


def names(out):
    """Files in ``out`` (the manifest and the lock file, both hidden, are not listed)."""
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")
                  if p.is_file() and not p.name.startswith("."))


def cs_files(folder):
    return [f"{folder}crazyswarm/cf{i}.csv" for i in range(1, 5)]


# --------------------------------------------------------------------------- rejected output
def test_violations_go_to_rejected(solved, tmp_path):
    rep = run(solved, tmp_path, BAD)
    assert not rep.success and rep.status is fo.Status.VERIFICATION_FAILED and rep.n_violations > 0
    assert "rejected" in rep.message and "not flyable" in rep.message.lower()
    expected = sorted([f"rejected/{f}" for f in FLYABLE] + cs_files("rejected/") + list(FIGURE_FILES))
    assert names(tmp_path) == expected
    assert sorted(str(p.relative_to(tmp_path)) for p in map(type(tmp_path), rep.files)) == expected
    assert not (tmp_path / "crazyswarm").exists()
    df = pd.read_csv(tmp_path / "rejected" / "trajectory.csv")     # same format, for diagnosis
    assert list(df.columns) == ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az",
                                "yaw"]
    assert len(df) == rep.n_samples * 4
    assert len(pd.read_csv(tmp_path / "rejected" / "crazyswarm" / "cf1.csv")) == rep.n_pieces["cf1"]


def test_failed_check_removes_stale_flyable_files_and_success_removes_rejected(solved, tmp_path):
    ok = run(solved, tmp_path)
    assert ok.success and ok.removed_files == []
    assert names(tmp_path) == sorted(list(FLYABLE) + cs_files("") + list(FIGURE_FILES))

    bad = run(solved, tmp_path, BAD)                  # same folder: the old files must not stay
    assert not bad.success
    gone = sorted(list(FLYABLE) + cs_files(""))
    assert sorted(str(type(tmp_path)(p).relative_to(tmp_path)) for p in bad.removed_files) == gone
    assert not any((tmp_path / f).exists() for f in gone) and not (tmp_path / "crazyswarm").exists()
    assert (tmp_path / "rejected" / "trajectory.csv").is_file()

    (tmp_path / "crazyswarm").mkdir()
    (tmp_path / "crazyswarm" / "ghost.csv").write_text("Duration\n1\n")   # the user's own file
    again = run(solved, tmp_path)
    assert again.success
    assert names(tmp_path) == sorted(list(FLYABLE) + cs_files("") + list(FIGURE_FILES)
                                     + ["crazyswarm/ghost.csv"])     # not ours: never removed
    assert not (tmp_path / "rejected").exists()
    assert sorted(str(type(tmp_path)(p).relative_to(tmp_path)) for p in again.removed_files) == \
        sorted([f"rejected/{f}" for f in FLYABLE] + cs_files("rejected/"))


def test_rejected_run_replaces_an_earlier_rejected_run(solved, tmp_path):
    run(solved, tmp_path, BAD)
    rep = run(solved, tmp_path, {**BAD, "crazyswarm": False})
    assert not rep.success
    assert names(tmp_path) == sorted([f"rejected/{f}" for f in FLYABLE] + list(FIGURE_FILES))


def test_failed_mission_removes_flyable_files(solved, tmp_path):
    run(solved, tmp_path, plot=False)
    solver, mission = solved
    from dataclasses import replace
    rep = write_trajectories(plate(), replace(mission, success=False, message="x"), tmp_path)
    assert rep.status is fo.Status.UPSTREAM_FAILED and rep.files == [] and len(rep.removed_files) == 6
    assert names(tmp_path) == []


def test_stale_trajectory_outputs_lists_and_keeps(solved, tmp_path):
    assert stale_trajectory_outputs(tmp_path) == []
    assert stale_trajectory_outputs(tmp_path / "missing") == []
    run(solved, tmp_path)
    run(solved, tmp_path / "b", BAD)
    (tmp_path / "rejected" / "crazyswarm").mkdir(parents=True)
    (tmp_path / "rejected" / "crazyswarm" / "old.csv").write_text("x\n")
    (tmp_path / "formations.csv").write_text("not ours\n")
    listed = stale_trajectory_outputs(tmp_path)
    rel = sorted(str(p.relative_to(tmp_path)) for p in listed)
    assert rel == sorted(list(FLYABLE) + cs_files("") + list(FIGURE_FILES)
                         + ["rejected/crazyswarm/old.csv"])
    assert all(p.is_file() for p in listed)                    # nothing removed
    rel_b = sorted(str(p.relative_to(tmp_path / "b")) for p in stale_trajectory_outputs(tmp_path / "b"))
    assert rel_b == names(tmp_path / "b")


def test_plot_false_writes_no_figures(solved, tmp_path):
    rep = run(solved, tmp_path, plot=False)
    assert rep.success and not list(tmp_path.glob("*.png"))
    assert not any(f.endswith(".png") for f in rep.files)


# --------------------------------------------------------------------------- sample cap
def test_long_mission_is_refused_before_solving(tmp_path):
    wps = [dict(WPS[0], t=0.0), dict(WPS[1], t=3000.0)]
    system = plate({"rate_hz": 1000}, wps)
    with pytest.raises(fo.InputError) as exc:
        parse_options(system)
    e = exc.value
    assert e.key == "trajectory.rate_hz" and e.source == "plate.yaml"
    assert "3000 s" in e.message and "2,000,000" in e.message
    assert "lower trajectory.rate_hz to at most 166 Hz" in e.message
    assert parse_options(plate({"rate_hz": 166}, wps)).rate_hz == 166
    mission = fo.MissionResult(True, "optimal", "", [], np.array([0.0, 3000.0]), 0.0)
    with pytest.raises(fo.InputError, match="trajectory.rate_hz"):
        write_trajectories(system, mission, tmp_path)   # no formations needed: refused first
    assert not any(tmp_path.iterdir())


def test_hold_counts_against_the_cap():
    one = [WPS[0]]
    assert parse_options(plate({"rate_hz": 1000, "hold": 400}, one)).hold_s == 400
    with pytest.raises(fo.InputError, match="600 s .* at most 833 Hz"):
        parse_options(plate({"rate_hz": 1000, "hold": 600}, one))


def test_too_long_even_at_the_lowest_rate():
    wps = [dict(WPS[0], t=0.0), dict(WPS[1], t=1e7)]
    with pytest.raises(fo.InputError, match="split the mission"):
        parse_options(plate({"rate_hz": 10}, wps))


def test_stretching_past_the_cap_is_refused_before_sampling(solved, tmp_path):
    with pytest.raises(fo.InputError) as exc:
        run(solved, tmp_path, {"max_speed": 1e-4})
    e = exc.value
    assert e.key == "trajectory.rate_hz"
    assert "after stretching by max_speed" in e.message and "(4 s from the waypoint times)" in e.message
    assert not any(tmp_path.iterdir())


# --------------------------------------------------------------------------- chunks
def test_chunked_check_and_files_match_one_chunk(solved, tmp_path, monkeypatch):
    one = run(solved, tmp_path / "one", BAD, plot=False)
    monkeypatch.setattr(_traj_output, "CHUNK_ROWS", 4 * 37)     # 37 samples per chunk
    many = run(solved, tmp_path / "many", BAD, plot=False)
    assert one.n_samples > 10 * 37
    assert many.violations == one.violations and many.n_violations == one.n_violations
    assert any(v["t_end"] - v["t_start"] > 0.5 for v in one.violations)   # runs span chunks
    for key in ("min_distance_m", "max_thrust_n", "max_speed_mps", "max_accel_mps2",
                "max_cable_error_m"):
        assert getattr(many, key) == getattr(one, key)
    for f in FLYABLE:
        assert (tmp_path / "many" / "rejected" / f).read_bytes() == \
               (tmp_path / "one" / "rejected" / f).read_bytes()


def test_violation_list_is_capped(solved, tmp_path, monkeypatch):
    monkeypatch.setattr(_traj_output, "MAX_VIOLATIONS", 3)
    monkeypatch.setattr(_traj_output, "CHUNK_ROWS", 4 * 50)
    rep = run(solved, tmp_path, BAD, plot=False)
    assert len(rep.violations) == 3 and rep.n_violations > 3
    assert any("violations; the first 3 are listed" in w for w in rep.warnings)
    starts = [v["t_start"] for v in rep.violations]
    assert starts == sorted(starts)


def test_vectorised_attachment_points_match_the_model(solved):
    solver, mission = solved
    rep_sys = plate()
    rng = np.random.default_rng(0)
    pos = rng.normal(size=(7, 3))
    q = rng.normal(size=(7, 4))
    R = np.stack([fo.quat_to_matrix(x / np.linalg.norm(x)) for x in q])
    got = attachment_points_along(rep_sys, pos, R)
    for k in range(7):
        np.testing.assert_allclose(got[k], attachment_points(rep_sys, pos[k], R[k]), atol=1e-14)


def test_quaternion_signs_continue_across_chunks(solved, tmp_path):
    rep = run(solved, tmp_path, plot=False)
    t = np.linspace(rep.waypoint_times_s[0], rep.waypoint_times_s[-1], 101)
    whole = sample(rep.trajectory, t)["quat"]
    first = sample(rep.trajectory, t[:50])["quat"]
    second = sample(rep.trajectory, t[50:], prev_quat=first[-1])["quat"]
    np.testing.assert_array_equal(np.concatenate([first, second]), whole)
