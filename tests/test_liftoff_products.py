"""``liftoff: {enabled: true}``: the lift-off and set-down in trajectory.csv, the exports, the
Crazyswarm2 script (fake swarm) and the simulation that starts and ends on the floor."""

import json
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from test_export import _fake_modules

import cli
from conftest import DATA


def _mission(root, liftoff):
    d = yaml.safe_load(open(DATA / "crazyflie_3.yaml"))
    d["trajectory"] = {**(d.get("trajectory") or {}), "rate_hz": 50}
    if liftoff is not None:
        d["liftoff"] = liftoff
    path = root / ("lift.yaml" if liftoff is not None else "plain.yaml")
    path.write_text(yaml.safe_dump(d))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("liftoff")
    out = {}
    for key, lift in (("plain", None), ("lift", {"enabled": True})):
        o = root / key
        rc = cli.main(["solve", str(_mission(root, lift)), "-o", str(o), "--quiet", "--no-plot",
                       "--export", "crazyswarm,px4"] + (["--simulate"] if lift else []))
        assert rc == 0
        out[key] = o
    return out


def test_trajectory_csv_starts_and_ends_on_the_floor(runs):
    plain = pd.read_csv(runs["plain"] / "trajectory.csv")
    lift = pd.read_csv(runs["lift"] / "trajectory.csv")
    info = json.loads((runs["lift"] / "liftoff.json").read_text())
    assert "phase" not in plain.columns                    # default off: the files as before
    assert not (runs["plain"] / "liftoff.json").exists()
    phases = lift["phase"].tolist()
    assert phases[0] == "liftoff" and phases[-1] == "setdown"
    order = pd.unique(lift["phase"]).tolist()
    assert order == ["liftoff", "mission", "setdown"]
    first, last = lift.groupby("drone").head(1), lift.groupby("drone").tail(1)
    np.testing.assert_allclose(first["z"], 0.0, atol=1e-9)  # on the floor (ground_z 0)
    np.testing.assert_allclose(last["z"], 0.0, atol=1e-6)
    np.testing.assert_allclose(first[["vx", "vy", "vz"]], 0.0, atol=1e-9)
    # the mission part is the plain run's, shifted by the lift-off
    mid = lift[lift["phase"] == "mission"].reset_index(drop=True)
    assert len(mid) == len(plain)
    np.testing.assert_allclose(mid["t"] - info["mission_offset_s"], plain["t"], atol=1e-9)
    np.testing.assert_allclose(mid[["x", "y", "z", "vx", "vz"]], plain[["x", "y", "z", "vx", "vz"]],
                               atol=1e-12)
    # continuous at the joints: the last lift-off sample is one step before the mission's first
    for _name, g in lift.groupby("drone"):
        xyz = g[["x", "y", "z"]].to_numpy()
        assert np.abs(np.diff(xyz, axis=0)).max() < 0.01     # no jump anywhere (m per 20 ms)


def test_summary_and_the_whole_flight_in_the_simulator(runs):
    s = json.loads((runs["lift"] / "summary.json").read_text())
    lo = s["liftoff"]
    for kind in ("liftoff", "setdown"):
        assert lo[kind]["success"], lo[kind]["message"]
        assert lo[kind]["peak_ratio_of_max"] <= 1.5 and lo[kind]["order_ok"]
        assert lo[kind]["swing_m"] < 0.005 and lo[kind]["fit_error_m"] < 1e-3
    # the simulation of the published files (floor, lift-off, mission, set-down) in one flight
    assert s["simulation"]["success"], s["simulation"]["message"]
    forms = pd.read_csv(runs["lift"] / "formations.csv")
    ss = json.loads((runs["lift"] / "sim" / "sim_summary.json").read_text())
    # every control step of the whole flight (the simulator's own maximum, unfiltered)
    assert ss["max_tension_n"] <= 1.5 * forms["tension"].max()
    assert ss["final"]["payload_position_error_m"] < 0.01      # back on the floor


def test_flight_script_starts_on_the_floor_without_the_firmware_take_off(runs, monkeypatch):
    out = runs["lift"]
    plan = json.loads((out / "crazyswarm" / "uploads.json").read_text())
    assert plan["from_floor"] and plan["to_floor"]
    log = []
    for k, v in _fake_modules(plan["drones"], plan["max_pieces"], log).items():
        monkeypatch.setitem(sys.modules, k, v)
    script = out / "fly_crazyswarm2.py"
    monkeypatch.setattr(sys, "argv", [str(script)])
    exec(compile(script.read_text(), str(script), "exec"),
         {"__name__": "__main__", "__file__": str(script)})
    kinds = [e[0] for e in log]
    assert "takeoff" not in kinds and "goTo" not in kinds
    assert kinds[-1] == "land" and log[-1][3] == pytest.approx(0.0)   # at floor height
    starts = [e for e in log if e[0] == "start"]
    traj = pd.read_csv(out / "trajectory.csv")
    for name in plan["drones"]:
        durs, coefs = zip(*starts[0][6][name])
        p0 = np.array(coefs[0])[:, 0]                          # the first piece at t = 0
        g = traj[traj["drone"] == name].iloc[0]
        np.testing.assert_allclose(p0[:3], g[["x", "y", "z"]].to_numpy(float), atol=1e-9)
    frag = yaml.safe_load((out / "crazyswarm" / "crazyflies.yaml").read_text())
    for name in plan["drones"]:
        assert frag["robots"][name]["initial_position"][2] == pytest.approx(0.0, abs=1e-9)
    px4 = pd.read_csv(out / "px4" / f"{plan['drones'][0]}.csv")
    assert len(px4) == len(traj) // len(plan["drones"])       # the lift-off is in the setpoints


@pytest.mark.parametrize("section, key", [({"enabled": "yes"}, "liftoff.enabled"),
                                          ({"enabled": True, "slack_m": -1}, "liftoff.slack_m"),
                                          ({"enabled": True, "spacing": 1}, "liftoff.spacing")])
def test_bad_liftoff_section_is_refused_before_solving(tmp_path, capsys, section, key):
    out = tmp_path / "out"
    rc = cli.main(["solve", str(_mission(tmp_path, section)), "-o", str(out), "--quiet"])
    assert rc == 2
    assert key in capsys.readouterr().err and not out.exists()


def _stacked_mission(root):
    from test_liftoff import _stacked_ring

    d = _stacked_ring()
    # stiffer than the default kp = kd = 1: with those the set-down's references (the
    # integrators unloading 3 N through kp = 1 N/m) go 0.5 m below the floor, which fails
    d["controller"] = {"model": "integral", "kp": 6.0, "kd": 4.0}
    d["liftoff"] = {"enabled": True}
    d["trajectory"] = {"rate_hz": 50}
    path = root / "stacked.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_stacked_team_lifts_off_from_spread_floor_spots(tmp_path, capsys):
    """Two layers of drones above nearly the same floor spots (0.35 m apart, safe 0.6 m):
    ``solve`` starts them on spread floor spots; judged on the written files (pair distances
    recomputed from trajectory.csv and crazyflies.yaml) and on the whole flight simulated."""
    out = tmp_path / "out"
    rc = cli.main(["solve", str(_stacked_mission(tmp_path)), "-o", str(out), "--quiet",
                   "--no-plot", "--export", "crazyswarm", "--simulate"])
    assert rc == 0, capsys.readouterr().err
    traj = pd.read_csv(out / "trajectory.csv")
    first = traj.groupby("drone").head(1).set_index("drone")
    last = traj.groupby("drone").tail(1).set_index("drone")
    frag = yaml.safe_load((out / "crazyswarm" / "crazyflies.yaml").read_text())
    for rows in (first, last):
        xyz = rows[["x", "y", "z"]].to_numpy(float)
        iu, ju = np.triu_indices(len(xyz), 1)
        assert np.linalg.norm(xyz[iu] - xyz[ju], axis=1).min() >= 0.6 - 1e-6
        np.testing.assert_allclose(xyz[:, 2], 0.0, atol=1e-6)        # on the floor
    init = np.array([frag["robots"][n]["initial_position"] for n in first.index], float)
    np.testing.assert_allclose(init, first[["x", "y", "z"]].to_numpy(float), atol=5e-4)  # mm
    info = json.loads((out / "liftoff.json").read_text())
    for kind in ("liftoff", "setdown"):
        assert info[kind]["success"] and info[kind]["distance_ok"], info[kind]["message"]
        assert info[kind]["floor_spread_m"] > 0.1
    ss = json.loads((out / "sim" / "sim_summary.json").read_text())
    assert ss["min_distance_m"] >= 0.6 - 0.005           # the whole flight, every step
    assert "closer than the safe distance" not in capsys.readouterr().err


def test_stacked_team_without_a_spread_fails_naming_the_pair(tmp_path, capsys, monkeypatch):
    """No spread found (forced here): the lift-off fails on the safe distance, and solve
    exits 1 with a message naming the pair, its distance and the time."""
    import formation_opt.liftoff._spots as spots

    monkeypatch.setattr(spots, "spread_spots", lambda *a, **k: None)
    out = tmp_path / "out"
    rc = cli.main(["solve", str(_stacked_mission(tmp_path)), "-o", str(out), "--no-plot"])
    cap = capsys.readouterr()
    assert rc == 1
    assert "TOO CLOSE" in cap.out
    assert "0.346 m apart at 0.00 s in the plan, closer than their safe distance 0.6 m" in cap.err
    info = json.loads((out / "liftoff.json").read_text())
    assert not info["success"] and not info["liftoff"]["distance_ok"]
    assert info["liftoff"]["min_distance_m"] == pytest.approx(0.3464, abs=1e-4)


def test_liftoff_without_payload_inertia_is_refused_before_solving(tmp_path, capsys, monkeypatch):
    """The lift-off is validated in the simulator: a rigid payload without ``payload.inertia``
    is refused at once (it used to be refused after every formation had been solved)."""
    import formation_opt._cli as solve_cli

    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    del d["payload"]["inertia"]
    d["trajectory"]["dynamic"] = False        # (dynamic references need it too: refused first)
    d["liftoff"] = {"enabled": True}
    path = tmp_path / "plate.yaml"
    path.write_text(yaml.safe_dump(d))

    def no_solving(*a, **k):
        raise AssertionError("solved before the input was refused")

    monkeypatch.setattr(solve_cli, "FormationSolver", no_solving)
    out = tmp_path / "out"
    rc = cli.main(["solve", str(path), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "payload.inertia" in err and "lift-off" in err and not out.exists()


def _bar_mission(root, kp, kd):
    from test_liftoff import _bar

    d = _bar(kp, kd, waypoints=[{"t": 0.0, "position": [0, 0, 1.5]},
                                {"t": 5.0, "position": [0.5, 0, 1.5]}],
             liftoff={"enabled": True})
    path = root / f"bar_{kp:g}.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def test_whole_flight_fails_when_the_payload_lands_off_its_spot(tmp_path, capsys):
    """Soft integral loop (kp = kd = ki = 1): the mission's references are not inverted, the
    team overshoots the last waypoint (the loaded loop even grows slowly) and the payload is
    set down 0.34 m from liftoff.json's end spot: the whole-flight simulation fails and solve
    exits 1 naming both positions (it used to say "within limits" and exit 0). The set-down
    references also go far below the floor, which fails the phase."""
    out = tmp_path / "soft"
    rc = cli.main(["solve", str(_bar_mission(tmp_path, 1.0, 1.0)), "-o", str(out), "--no-plot",
                   "--simulate"])
    cap = capsys.readouterr()
    assert rc == 1
    info = json.loads((out / "liftoff.json").read_text())
    ss = json.loads((out / "sim" / "sim_summary.json").read_text())
    err = ss["final"]["payload_position_error_m"]
    assert err > 0.02 and not ss["success"]
    assert "from its planned end spot (0.500, 0.000, 0.010) m" in cap.out + cap.err
    # recomputed from the simulated series: the settled payload, against end.payload_m
    sim = pd.read_csv(out / "sim" / "sim.csv")
    tail = sim[sim["t"] >= sim["t"].iloc[-1] - 0.5]
    p_end = tail[["payload_x", "payload_y", "payload_z"]].mean().to_numpy()
    assert np.linalg.norm(p_end - info["end"]["payload_m"]) == pytest.approx(err, abs=1e-9)
    assert info["ki_per_s"] == 1.0 and "simulate --ki must match" in cap.out
    assert info["hold_before_setdown"]["decay_rate_per_s"] < 0      # grows: no hold helps
    assert "below the floor" in info["setdown"]["message"]
    assert info["setdown"]["min_reference_z_m"] < -0.01


def test_stiffer_integral_loop_holds_then_lands_on_its_spot(tmp_path):
    """kp = 6, kd = 4: the loaded loop decays (about 0.52/s), the set-down waits ln(50)/rate
    at the last waypoint and the payload lands within 20 mm of its spot (without the hold:
    6.2 mm, with it 0.06 mm); every rest_s mark is a time when trajectory.csv's references
    are at rest."""
    out = tmp_path / "stiff"
    rc = cli.main(["solve", str(_bar_mission(tmp_path, 6.0, 4.0)), "-o", str(out), "--quiet",
                   "--no-plot", "--simulate"])
    assert rc == 0
    info = json.loads((out / "liftoff.json").read_text())
    hold = info["hold_before_setdown"]
    assert hold["decay_rate_per_s"] > 0.3
    assert hold["hold_s"] == pytest.approx(np.log(50) / hold["decay_rate_per_s"], abs=0.011)
    traj = pd.read_csv(out / "trajectory.csv")
    sd = traj[traj["phase"] == "setdown"]
    t0 = info["setdown_s"][0]
    held = sd[sd["t"] <= t0 + hold["hold_s"] - 1e-6]
    assert held["t"].min() < t0 + 0.05
    for _, g in held.groupby("drone"):                     # the references held in place
        assert np.ptp(g[["x", "y", "z"]].to_numpy(), axis=0).max() < 1e-9
    ss = json.loads((out / "sim" / "sim_summary.json").read_text())
    assert ss["success"] and ss["final"]["payload_position_error_m"] < 0.02
    # rest marks, against trajectory.csv's positions (central differences of the samples)
    for _, g in traj.groupby("drone"):
        t, x = g["t"].to_numpy(), g[["x", "y", "z"]].to_numpy()
        v = np.gradient(x, t, axis=0, edge_order=2)
        for m in info["rest_s"]:
            k = int(np.argmin(np.abs(t - m)))
            assert np.linalg.norm(v[k]) < 5e-3, (m, v[k])
