"""One safe-distance tolerance for `simulate` and a failure study's rest check.

A failure study judged the rest state with 1e-9 m while `simulate` accepts the mission's
`trajectory.distance_tol` (default 5 mm): an N-1 study of a 20-drone ring called all 40 rest
states 4-12 mm inside 0.7 m broken, where `simulate` calls 0.6952 m within limits. Hand-made
geometry: two drones 4.8 mm and 5.2 mm inside the safe distance, the third far away, judged
by both (the rest state of the study is given by hand, not computed).
"""

from types import SimpleNamespace

import numpy as np
import pytest
import yaml

import formation_opt as fo
from conftest import DATA
from formation_opt.model import load_system
from formation_opt.simulation import (
    DEFAULT_DISTANCE_TOL_M,
    SimOptions,
    SimRun,
    distance_tol,
    evaluate,
    static_hold,
)
from formation_opt.study import _evaluate, load_study


def _geometry(system, short_m):
    """Drones 0 and 1 at ``d_s - short_m`` apart, drone 2 far; payload below, at rest."""
    ds = float(system.constraints.safe_distance_m[0, 1])
    q = np.array([[0.0, 0.0, 2.0], [ds - short_m, 0.0, 2.0], [0.0, 3.0, 2.0]])
    return ds, q


def _study_verdict(monkeypatch, system, q, tol=None):
    """failure_task's rest check on the hand-made rest state ``q`` (solver and statics given)."""
    n = system.n
    rest = SimpleNamespace(positions_m=q[None], thrusts_n=np.zeros((1, n, 3)) + [0, 0, 1.0],
                           success=np.array([True]), payload_position_m=np.zeros((1, 3)),
                           payload_rotation=np.eye(3)[None], slack=np.zeros((1, n), bool))
    res = SimpleNamespace(success=True, status=fo.Status.OPTIMAL, message="", cost_w=1.0)
    monkeypatch.setattr(_evaluate, "solve_waypoints", lambda *a: (system, [(0, res)]))
    monkeypatch.setattr(_evaluate, "forward_statics", lambda *a, **k: rest)
    before = [(0, np.zeros((n + 1, 3)), np.zeros(3), np.eye(3), 1.0)]
    kw = {} if tol is None else {"distance_tol_m": tol}
    row, = _evaluate.failure_task({}, "hand", (0,), {}, n, "gone", before, **kw)
    return row


def _simulate_verdict(system, q):
    """simulate's evaluate on a three-sample flight holding ``q``."""
    K, n = 3, system.n
    p = np.array([0.0, 1.0, 1.0])
    refs = static_hold(system, q, q, p, [1.0, 0, 0, 0], np.zeros((n, 3)) + [0, 0, 1.0],
                       np.ones(n))
    run = SimRun(t_s=np.arange(K) * 0.002, drones_m=np.repeat(q[None], K, 0),
                 drones_mps=np.zeros((K, n, 3)), thrust_n=np.zeros((K, n, 3)),
                 thrust_cmd_norm_n=np.ones((K, n)), tension_n=np.ones((K, n)),
                 cable_length_m=np.ones((K, n)), payload_m=np.repeat(p[None], K, 0),
                 payload_quat=np.repeat([[1.0, 0, 0, 0]], K, 0), ref_m=np.repeat(q[None], K, 0),
                 completed=True, feedforward="none", delay_steps=np.zeros(n, int),
                 wall_time_s=0.0, engine_version="hand")
    rep = evaluate(system, refs, run, SimOptions(), distance_tol_m=distance_tol(system))
    return [v for v in rep.violations if v["check"] == "safe_distance"]


@pytest.mark.parametrize("short_m, broken", [(0.0048, False), (0.0052, True)])
def test_study_and_simulate_judge_the_same_distance_alike(monkeypatch, short_m, broken):
    system = load_system(DATA / "point_mass_ch8.yaml")
    assert distance_tol(system) == DEFAULT_DISTANCE_TOL_M == 0.005
    ds, q = _geometry(system, short_m)
    assert ds > 0.1
    row = _study_verdict(monkeypatch, system, q, tol=distance_tol(system))
    assert row["rest_min_distance_m"] == pytest.approx(ds - short_m)
    assert ("safe_distance" in row["rest_broken"]) is broken
    assert row["survivable_at_rest"] is (not broken)
    assert row["rest_distance_tol_m"] == 0.005
    assert bool(_simulate_verdict(system, q)) is broken


def test_failure_task_default_is_simulates_default(monkeypatch):
    """Called without a tolerance, the rest check accepts 4.8 mm short, as simulate does."""
    system = load_system(DATA / "point_mass_ch8.yaml")
    _, q = _geometry(system, 0.0048)
    assert _study_verdict(monkeypatch, system, q)["rest_broken"] == ""


def _study_file(tmp_path, failure=None, traj_tol=None):
    raw = yaml.safe_load((DATA / "point_mass_ch8.yaml").read_text())
    if traj_tol is not None:
        raw.setdefault("trajectory", {})["distance_tol"] = traj_tol
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(raw))
    doc = {"kind": "failure", "mission": str(tmp_path / "m.yaml")}
    if failure is not None:
        doc["failure"] = failure
    f = tmp_path / "s.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def test_study_tolerance_follows_the_mission_or_its_own_key(tmp_path):
    assert load_study(_study_file(tmp_path)).distance_tol_m == 0.005
    spec = load_study(_study_file(tmp_path, traj_tol=0.012))
    assert spec.distance_tol_m == 0.012 == distance_tol(load_system(tmp_path / "m.yaml"))
    spec = load_study(_study_file(tmp_path, failure={"distance_tol": 0.0}, traj_tol=0.012))
    assert spec.distance_tol_m == 0.0
    with pytest.raises(fo.InputError, match=r"failure\.distance_tol"):
        load_study(_study_file(tmp_path, failure={"distance_tol": -1}))
