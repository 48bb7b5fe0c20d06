"""Issue 11, smaller things: stretched waypoint times, aggregated infeasibility reasons."""

import json

import numpy as np
import pandas as pd
import pytest
import yaml

import cli
from conftest import DATA


def _stretched_plate(tmp_path, segments=None):
    """Solve rigid_plate_4 (its first ``segments`` segments) with a max_speed that stretches
    it; returns (output folder, the summary's trajectory report)."""
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    if segments is not None:
        d["mission"]["waypoints"] = d["mission"]["waypoints"][:segments + 1]
    d["trajectory"] = {"rate_hz": 20, "intermediate": 3, "max_speed": 0.2}   # forces stretching
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 0
    return out, json.loads((out / "summary.json").read_text())["trajectory"]


def test_one_stretched_segment_is_singular(tmp_path):
    """Report messages count in words that agree with the count."""
    _, rep = _stretched_plate(tmp_path, segments=1)
    assert len(rep["stretched_segments"]) == 1
    assert rep["message"].startswith("1 segment, ")
    assert "; 1 segment stretched" in rep["message"]


def test_formations_csv_has_planned_and_flown_times(tmp_path):
    out, rep = _stretched_plate(tmp_path)
    assert rep["stretched_segments"]
    df = pd.read_csv(out / "formations.csv").drop_duplicates("waypoint")
    planned = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))["mission"]["waypoints"]
    assert df["t"].tolist() == [w["t"] for w in planned]
    assert df["t_flown"].tolist() == pytest.approx(rep["waypoint_times_s"], abs=1e-6)
    assert df["t_flown"].iloc[-1] > df["t"].iloc[-1] + 1.0


def test_infeasible_reasons_are_aggregated(tmp_path, capsys):
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["payload"]["mass"] = 6.0
    d["constraints"]["safe_distance"] = 3.0
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    assert cli.main(["solve", str(f), "-o", str(tmp_path / "o"), "--no-plot"]) == 1
    cap = capsys.readouterr()
    err = [ln for ln in cap.err.splitlines() if "waypoint" in ln and "wp/s" not in ln]
    assert len(err) == 1                                  # five waypoints, one reason
    assert err[0].startswith("5 waypoints (0, 1, 2, 3, 4; t = 0 to 16 s): infeasible:")
    assert err[0].count("safe distance") == 2             # one sentence for the four pairs
    assert "4 pairs cannot be as far apart" in err[0] and "cf1-cf4 2.600 m" in err[0]
    assert "payload too heavy by 3.507 kg" not in cap.out  # the reason is printed once


def test_dense_check_diagnosis_suggests_an_intermediate_waypoint(tmp_path):
    """A cable tolerance tighter than the polynomial fit fails in mid-segment."""
    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["trajectory"] = {"rate_hz": 20, "intermediate": 3, "cable_tol": 1e-5}
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 1
    rep = json.loads((out / "summary.json").read_text())["trajectory"]
    (diag,) = rep["diagnosis"]
    first = rep["violations"][0]
    assert diag["check"] == first["check"] == "cable_length"
    assert diag["t_start_s"] == first["t_start"] and diag["t_worst_s"] == first["t"]
    k = diag["segment"]
    wt = rep["waypoint_times_s"]
    assert wt[k] <= diag["t_worst_s"] <= wt[k + 1]
    # the suggested waypoint is the planned payload pose at the worst sample
    pl = pd.read_csv(out / "rejected" / "payload_trajectory.csv")
    row = pl.iloc[(pl["t"] - diag["t_worst_s"]).abs().argmin()]
    assert diag["waypoint"]["position"] == pytest.approx(row[["x", "y", "z"]].tolist(), abs=1e-4)
    assert diag["waypoint"]["t"] == pytest.approx(diag["t_worst_s"], abs=1e-3)   # not stretched
    assert "insert an intermediate waypoint there" in rep["message"]


def test_formation_figure_equal_aspect_one_set_of_circles_grouped_labels():
    import formation_opt as fo
    from formation_opt.formation._plot import plot_formations

    system = fo.load_system(DATA / "crazyflie_3.yaml")
    mission = fo.solve_mission(system, fo.SolverOptions(starts=4, seed=0))
    fig = plot_formations(system, mission)
    ax3, ax2 = fig.axes[:2]
    spans = [np.ptp(lim) for lim in (ax3.get_xlim(), ax3.get_ylim(), ax3.get_zlim())]
    assert spans == pytest.approx([spans[0]] * 3)          # equal scale on x, y, z
    dashed = [ln for ln in ax2.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == system.n                          # circles of one waypoint only
    labels = sorted(t.get_text() for t in ax2.texts)
    assert "wp0, wp4" in labels and len(labels) == 4        # wp0 and wp4 share a place
    legend = [t.get_text() for t in ax3.get_legend().get_texts()]
    assert {"payload", "predicted drone", "reference"} <= set(legend)


def test_level_hover_calibration_says_not_observable(tmp_path, capsys):
    system = str(DATA / "calib_system.yaml")
    log = tmp_path / "level.csv"
    assert cli.main(["simulate-log", system, "-o", str(log), "--orientations", "0,0,0",
                     "--quiet"]) == 0
    assert cli.main(["calibrate", str(log), "--system", system, "-o", str(tmp_path / "p.yaml"),
                     "--bootstrap", "0"]) == 1
    rows = [ln for ln in capsys.readouterr().out.splitlines() if "+- [" in ln]
    assert len(rows) == 3
    for ln in rows:          # gravity is the attachment frame's z: no interval on z
        ci = ln.split("+- [")[1].rstrip("]").split()
        assert ci[-2:] == ["not", "observable"] and all(float(c) < 5 for c in ci[:2])


def test_certify_console_pairs_like_with_like(capsys):
    assert cli.main(["certify", str(DATA / "point_mass_ch8.yaml")]) == 0
    out = capsys.readouterr().out
    # the README's table: 0.089 / 0.748 s at decay rate 1; 0.236 s / none as alpha -> 0
    assert "largest delay keeping decay rate 1: LMI 0.08875 s, exact 0.7485 s" in out
    assert ("delay margin (stability, decay rate -> 0): LMI 0.2358 s, exact none "
            "(delay independent)") in out
