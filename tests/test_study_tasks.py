"""Grid studies split into tasks by the number of workers: the split changes nothing in the table,
and a resumed study (with another split) computes only the cases no part holds."""

from __future__ import annotations

import pandas as pd
import pyarrow.parquet as pq
import pytest
import yaml

import formation_opt as fo
from formation_opt.study import LocalBackend, load_study, run_study
from formation_opt.study._cases import case_id
from formation_opt.study._run import build_tasks, grid_cases_per_task

GRID = {"payload_mass": [0.3, 0.45, 0.6], "cable_length": [1.0, 1.3],
        "safe_distance": [0.7, 2.6]}          # 2.6 m with <= 1.3 m cables: infeasible points too
TIMING = ["solve_time_s", "case_time_s"]      # wall-clock columns: differ from run to run


def _spec(tmp_path, grid=GRID):
    f = tmp_path / "grid.yaml"
    f.write_text(yaml.safe_dump({"kind": "grid", "mission": "point_mass_ch8.yaml",
                                 "solver": {"starts": 4}, "grid": grid}))
    return load_study(f)


def test_cases_per_task_by_hand():
    # 1,000 cases: 16 tasks per worker -> ceil(1000 / 32) = 32 cases a task on 2 workers,
    # ceil(1000 / 16) = 63 on one; never more than 64, never fewer than 1
    assert grid_cases_per_task(1000, 2) == 32
    assert grid_cases_per_task(1000, 1) == 63
    assert grid_cases_per_task(10 ** 6, 4) == 64
    assert grid_cases_per_task(5, 8) == 1
    assert grid_cases_per_task(0, 1) == 1


def test_tasks_cover_every_case_once_and_skip_done(tmp_path):
    spec = _spec(tmp_path)
    ids = [case_id(p) for p in spec.grid_points()]
    for workers in (1, 2, 7):
        _, tasks, keys, sizes = build_tasks(spec, workers)
        got = [cid for t in tasks for cid, _ in t[-1]]
        assert sorted(got) == sorted(ids) and sum(sizes) == len(ids) == 12
        assert len(set(keys)) == len(keys)
    done = frozenset(ids[::3])
    _, tasks, _, sizes = build_tasks(spec, 2, done)
    got = {cid for t in tasks for cid, _ in t[-1]}
    assert got == set(ids) - done and sum(sizes) == 8


def test_repeated_grid_value_is_refused(tmp_path):
    with pytest.raises(fo.InputError, match=r"grid\.cable_length\[2\].*repeats 1"):
        _spec(tmp_path, dict(GRID, cable_length=[1.0, 1.3, 1.0]))


def test_split_and_resume_do_not_change_the_table(tmp_path):
    spec = _spec(tmp_path)
    one = run_study(spec, tmp_path / "one", LocalBackend(1), progress=False, plot=False)
    ref = pd.read_parquet(tmp_path / "one" / "results.parquet")
    assert one.success and len(ref) == 12
    # grid order, the independent expectation: itertools order of the three lists
    assert list(ref["case_id"]) == [case_id(p) for p in spec.grid_points()]
    assert (~ref["success"]).sum() >= 1 and ref["success"].sum() >= 1
    two = run_study(spec, tmp_path / "two", LocalBackend(2), progress=False, plot=False)
    got = pd.read_parquet(tmp_path / "two" / "results.parquet")
    assert two.n_tasks == 12 and one.n_tasks == 12            # 12 cases: one case a task
    pd.testing.assert_frame_equal(got.drop(columns=TIMING), ref.drop(columns=TIMING))

    # interrupted: parts of 5 cases lost; resumed on one worker, whose split differs
    parts = sorted((tmp_path / "two" / "parts").glob("*.parquet"))
    lost = parts[:5]
    lost_ids = {c for p in lost for c in pq.read_table(p).column("case_id").to_pylist()}
    kept = {p: p.stat().st_mtime_ns for p in parts[5:]}
    for p in lost:
        p.unlink()
    res = run_study(spec, tmp_path / "two", LocalBackend(1), progress=False, plot=False)
    assert res.n_tasks_resumed == 7 and res.n_tasks == 12
    for p, mtime in kept.items():                     # finished parts are not recomputed
        assert p.stat().st_mtime_ns == mtime
    new = set(sorted((tmp_path / "two" / "parts").glob("*.parquet"))) - set(kept)
    assert {c for p in new for c in pq.read_table(p).column("case_id").to_pylist()} == lost_ids
    again = pd.read_parquet(tmp_path / "two" / "results.parquet")
    pd.testing.assert_frame_equal(again.drop(columns=TIMING), ref.drop(columns=TIMING))
