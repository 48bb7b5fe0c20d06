"""Design studies: the STUDY.yaml contract, case construction checked by hand, backend
independence (1 worker, 2 processes, a Dask LocalCluster on loopback), resuming, N-1 and the
Table 8.1 comparison."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml

import formation_opt as fo
from conftest import DATA, ROOT
from formation_opt.study import DaskBackend, LocalBackend, load_study, run_study
from formation_opt.study._cases import failure_mission

G = 9.81


def _write(tmp_path, doc: dict, name="study.yaml"):
    f = tmp_path / name
    f.write_text(yaml.safe_dump(doc))
    return f


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.parametrize("doc, key", [
    ({"kind": "grids", "mission": "point_mass_ch8.yaml"}, "kind"),
    ({"kind": "grid", "mission": "nope.yaml", "grid": {"payload_mass": [1]}}, "mission"),
    ({"kind": "grid", "mission": "point_mass_ch8.yaml", "grid": {"payload_mas": [1]}},
     "grid.payload_mas"),
    ({"kind": "grid", "mission": "point_mass_ch8.yaml", "grid": {"payload_mass": [-1]}},
     "grid.payload_mass[0]"),
    ({"kind": "grid", "mission": "rigid_plate_4.yaml", "grid": {"n_drones": [3]}},
     "grid.n_drones"),
    ({"kind": "monte_carlo", "mission": "point_mass_ch8.yaml",
      "monte_carlo": {"cases": 10 ** 9, "sigma": {"cable_length_m": 0.01}}}, "monte_carlo.cases"),
    ({"kind": "monte_carlo", "mission": "point_mass_ch8.yaml",
      "monte_carlo": {"cases": 10, "sigma": {"cable_length_m": float("nan")}}},
     "monte_carlo.sigma.cable_length_m"),
    ({"kind": "failure", "mission": "point_mass_ch8.yaml", "waypoints": [3]}, "waypoints"),
])
def test_bad_study_exit_2_names_the_key(tmp_path, doc, key):
    f = _write(tmp_path, doc)
    with pytest.raises(fo.InputError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_study(f)
    r = _cli("sweep", f, "-o", tmp_path / "out", "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr and key in r.stderr
    assert not (tmp_path / "out" / "results.parquet").exists()


def _bound(n, m_drone, m_payload, g=G):
    """All-vertical bound for n identical drones with xi = 1: equal shares of the total weight."""
    u = (n * m_drone + m_payload) * g / n
    return n * u ** 1.5


def test_grid_cases_are_the_teams_asked_for(tmp_path):
    f = _write(tmp_path, {"kind": "grid", "mission": "point_mass_ch8.yaml", "solver": {"starts": 4},
                          "grid": {"n_drones": [3, 4], "payload_mass": [0.3, 0.5]}})
    res = run_study(load_study(f), tmp_path / "out", LocalBackend(1), progress=False, plot=False)
    assert res.success and res.n_rows == 4
    df = pd.read_parquet(tmp_path / "out" / "results.parquet")
    for r in df.itertuples():
        assert r.success
        assert r.lower_bound_w == pytest.approx(_bound(r.n_drones, 0.67, r.payload_mass), rel=1e-12)
        assert r.cost_w >= r.lower_bound_w * (1 - 1e-9)
        assert r.min_distance_m >= 0.7 - 1e-7
    # more payload costs more power for the same team
    for _n, sub in df.groupby("n_drones"):
        assert sub.sort_values("payload_mass")["cost_w"].is_monotonic_increasing


MC_DOC = {"kind": "monte_carlo", "mission": "rigid_plate_4.yaml", "waypoints": [0, 1],
          "monte_carlo": {"cases": 1200, "seed": 3,
                          "sigma": {"cable_length_m": 0.01, "payload_mass_kg": 0.02,
                                    "attachment_m": 0.003, "gain_rel": 0.05}}}


def _mc_frame(path):
    df = pd.read_parquet(path / "results.parquet")
    return df.sort_values(["case", "waypoint"]).reset_index(drop=True)


@pytest.fixture(scope="module")
def mc_reference(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("mc")
    f = _write(tmp, MC_DOC)
    res = run_study(load_study(f), tmp / "one", LocalBackend(1), progress=False, plot=False)
    assert res.success
    return f, tmp, _mc_frame(tmp / "one")


def test_monte_carlo_same_rows_on_two_processes_and_resumes(mc_reference):
    f, tmp, ref = mc_reference
    assert len(ref) == 2400 and ref["success"].all()
    # errors of a few millimetres and degrees, not zero and not absurd
    assert 1e-4 < ref["payload_position_error_m"].median() < 0.05
    res = run_study(load_study(f), tmp / "two", LocalBackend(2), progress=False, plot=True)
    assert res.n_tasks == 3 and res.n_tasks_resumed == 0
    pd.testing.assert_frame_equal(_mc_frame(tmp / "two"), ref)
    assert (tmp / "two" / "study.png").is_file()
    # interrupted: one part lost; the rerun computes only that one and gives the same table
    parts = sorted((tmp / "two" / "parts").glob("*.parquet"))
    parts[1].unlink()
    res = run_study(load_study(f), tmp / "two", LocalBackend(1), progress=False, plot=False)
    assert res.n_tasks_resumed == 2
    pd.testing.assert_frame_equal(_mc_frame(tmp / "two"), ref)


def test_monte_carlo_same_rows_on_a_dask_local_cluster(mc_reference):
    distributed = pytest.importorskip("distributed")
    f, tmp, ref = mc_reference
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster, timeout=60) as client:
        backend = DaskBackend(client=client)
        assert backend.describe()["workers"] == 2
        res = run_study(load_study(f), tmp / "dask", backend, progress=False, plot=False)
    assert res.success
    pd.testing.assert_frame_equal(_mc_frame(tmp / "dask"), ref)


def test_zero_spread_flies_exactly_onto_the_waypoint(tmp_path):
    doc = dict(MC_DOC, monte_carlo={"cases": 5, "seed": 0, "sigma": {"cable_length_m": 0.0}})
    res = run_study(load_study(_write(tmp_path, doc)), tmp_path / "o", LocalBackend(1),
                    progress=False, plot=False)
    df = pd.read_parquet(tmp_path / "o" / "results.parquet")
    assert res.success and df["payload_position_error_m"].max() < 1e-8
    assert df["payload_orientation_error_deg"].max() < 1e-6


def test_another_study_in_the_folder_is_refused(tmp_path, mc_reference):
    f, tmp, _ = mc_reference
    other = _write(tmp_path, dict(MC_DOC, monte_carlo=dict(MC_DOC["monte_carlo"], seed=4)))
    with pytest.raises(fo.InputError, match="another study"):
        run_study(load_study(other), tmp / "one", LocalBackend(1), progress=False)


def test_failed_drone_that_hangs_moves_the_centre_of_mass(tmp_path):
    """Hand derivation: the hanging drone's weight acts at its attachment point, so the payload's
    mass grows by m_k and its centre moves by m_k r_k / (m_L + m_k)."""
    f = _write(tmp_path, {"kind": "failure", "mission": "rigid_plate_4.yaml", "waypoints": [0]})
    spec = load_study(f)
    raw = spec.mission_raw
    after = failure_mission(spec, 1)
    m_k, m_L = raw["drones"][1]["mass"], raw["payload"]["mass"]
    r = np.asarray(raw["payload"]["attachments"], float)
    shift = m_k * r[1] / (m_L + m_k)
    assert after["payload"]["mass"] == pytest.approx(m_L + m_k)
    np.testing.assert_allclose(after["payload"]["attachments"], np.delete(r, 1, 0) - shift)
    assert [d["name"] for d in after["drones"]] == [d["name"] for i, d in
                                                    enumerate(raw["drones"]) if i != 1]


def test_failure_study_of_the_chapter_8_team(tmp_path):
    f = _write(tmp_path, {"kind": "failure", "mission": "point_mass_ch8.yaml",
                          "failure": {"failed_drone": "released"}, "solver": {"starts": 8}})
    r = _cli("sweep", f, "-o", tmp_path / "o", "--workers", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    df = pd.read_parquet(tmp_path / "o" / "results.parquet")
    assert sorted(df["failed_drone"]) == ["uav1", "uav2", "uav3"]
    # two 0.67 kg drones with 10 N each can hold the 0.41 kg payload: every case is holdable,
    # and the new formation costs at least the two-drone all-vertical bound
    assert df["holdable"].all()
    assert (df["cost_w"] >= 2 * ((2 * 0.67 + 0.41) * G / 2) ** 1.5 * (1 - 1e-9)).all()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["success"] and summary["kind"] == "failure" and len(summary["cases"]) == 3


def test_compare_table_8_1_optimised_formation_uses_least_power(tmp_path):
    out = tmp_path / "cmp.json"
    r = _cli("compare", DATA / "point_mass_ch8.yaml", "--thesis-table-8-1", "--json", out)
    assert r.returncode == 0, r.stderr
    d = json.loads(out.read_text())
    power = {f["name"]: f["power_w"] for f in d["formations"]}
    assert len(power) == 4
    for name, p in power.items():
        if name != "optimised":
            assert power["optimised"] < p, (name, p)
    for f in d["formations"]:
        assert f["success"] and f["safe_distance_ok"] and f["payload_error_m"] < 1e-8
        assert min(f["tensions_n"]) > 0


def test_compare_given_references_from_a_solve(tmp_path):
    assert _cli("solve", DATA / "point_mass_ch8.yaml", "-o", tmp_path / "s", "--quiet",
                "--no-plot", "--no-trajectory").returncode == 0
    out = tmp_path / "c.json"
    r = _cli("compare", DATA / "point_mass_ch8.yaml", "--references",
             tmp_path / "s" / "formations.csv", "--json", out)
    assert r.returncode == 0, r.stderr
    f = json.loads(out.read_text())["formations"]
    assert f[1]["power_w"] == pytest.approx(f[0]["power_w"], rel=1e-7)
    bad = tmp_path / "bad.yaml"
    bad.write_text("references: {uav1: [0, 0, 2]}\n")
    r = _cli("compare", DATA / "point_mass_ch8.yaml", "--references", bad)
    assert r.returncode == 2 and "uav2" in r.stderr and "Traceback" not in r.stderr
    # a waypoint the mission does not have is named as such (the mission has 1 waypoint)
    for k in ("5", "-1"):
        r = _cli("compare", DATA / "point_mass_ch8.yaml", "--references",
                 tmp_path / "s" / "formations.csv", "--waypoint", k)
        assert r.returncode == 2 and "--waypoint" in r.stderr and "0..0" in r.stderr, r.stderr
        assert "no reference" not in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("name", ["study_monte_carlo.yaml", "study_failure.yaml"])
def test_bundled_example_studies_load(name):
    spec = load_study(DATA / name)
    assert spec.kind in ("monte_carlo", "failure") and spec.waypoints
