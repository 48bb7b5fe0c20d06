"""Thrust margin and cable clearance: against hand-made geometry and brute-force sampling."""

import json

import numpy as np
import pytest
import yaml

import cli
import formation_opt as fo
from conftest import DATA


def _brute_point_segment(x, a, b, k=20001):
    s = np.linspace(0, 1, k)[:, None]
    return np.min(np.linalg.norm(a + s * (b - a) - x, axis=1))


def _brute_segment_segment(p1, q1, p2, q2):
    """A second method: the squared distance is convex in (s, t), so a bounded quasi-Newton
    minimisation from a coarse grid's best point finds its global minimum."""
    from scipy.optimize import minimize

    s = np.linspace(0, 1, 41)
    S, T = np.meshgrid(s, s, indexing="ij")
    A = p1 + S[..., None] * (q1 - p1)
    B = p2 + T[..., None] * (q2 - p2)
    k = np.unravel_index(np.argmin(np.linalg.norm(A - B, axis=-1)), S.shape)

    def f(x):
        return float(np.sum((p1 + x[0] * (q1 - p1) - p2 - x[1] * (q2 - p2)) ** 2))

    r = minimize(f, [s[k[0]], s[k[1]]], bounds=[(0, 1), (0, 1)], method="L-BFGS-B",
                 options={"ftol": 1e-15, "gtol": 1e-12})
    return float(np.sqrt(r.fun))


def test_distances_against_brute_force_sampling():
    from formation_opt.formation import point_segment_distance, segment_segment_distance

    rng = np.random.default_rng(3)
    for _ in range(30):
        p1, q1, p2, q2, x = rng.normal(size=(5, 3))
        assert point_segment_distance(x, p1, q1) == pytest.approx(
            _brute_point_segment(x, p1, q1), abs=1e-7)
        assert segment_segment_distance(p1, q1, p2, q2) == pytest.approx(
            _brute_segment_segment(p1, q1, p2, q2), abs=1e-6)
    # parallel and crossing cases by hand
    assert segment_segment_distance([0, 0, 0], [0, 0, 1], [0.3, 0, 0], [0.3, 0, 1]) == \
        pytest.approx(0.3)
    assert segment_segment_distance([-1, 0, 0], [1, 0, 0], [0, -1, 0.2], [0, 1, 0.2]) == \
        pytest.approx(0.2)


def test_casadi_rows_match_numpy():
    """The NLP's clearance expressions equal the verifier's distances (squared)."""
    import casadi as ca

    from formation_opt.formation._clearance import (
        casadi_point_segment_sq,
        casadi_segment_segment_sq,
    )

    v = [ca.SX.sym(f"v{k}", 3) for k in range(5)]
    f = ca.Function("f", v, [casadi_point_segment_sq(ca, v[4], v[0], v[1]),
                             casadi_segment_segment_sq(ca, v[0], v[1], v[2], v[3])])
    rng = np.random.default_rng(4)
    for _ in range(30):
        p1, q1, p2, q2, x = rng.normal(size=(5, 3))
        a, b = (float(z) for z in f(p1, q1, p2, q2, x))
        assert np.sqrt(a) == pytest.approx(_brute_point_segment(x, p1, q1), abs=1e-7)
        assert np.sqrt(b) == pytest.approx(_brute_segment_segment(p1, q1, p2, q2), abs=1e-6)


def _two_on_one_line():
    """Two drones on one hook, a short and a long cable: hanging straight, the short-cable
    drone sits on the long cable (the vertical lower bound's formation)."""
    return fo.system_from_dict({
        "drones": [{"name": "low", "mass": 0.5, "cable_length": 0.5, "max_thrust": 12},
                   {"name": "high", "mass": 0.5, "cable_length": 1.5, "max_thrust": 12}],
        "payload": {"mass": 0.4},
        "constraints": {"safe_distance": 0.6, "cable_clearance": 0.05},
        "controller": {"model": "integral"},
    })


def test_verifier_flags_a_drone_on_another_cable():
    s = _two_on_one_line()
    q = np.array([[0, 0, 0.5], [0, 0, 1.5]])
    T = np.array([0.0, 0.4 * 9.81])
    v = fo.verify_formation(s, np.zeros(3), np.eye(3), q, T)
    assert "cable_clearance" in v.failed
    # the low drone is on the cable: distance 0, required rotor radius 0.15 + clearance 0.05
    assert v.residuals["cable_clearance"] == pytest.approx(0.2)


def test_solver_keeps_the_drone_off_the_cable():
    s = _two_on_one_line()
    res = fo.FormationSolver(s, fo.SolverOptions(starts=8, seed=0)).solve(np.zeros(3))
    assert res.success, res.message
    q = res.positions_m
    d = _brute_point_segment(q[0], np.zeros(3), q[1])
    assert d >= 0.2 - 1e-6 and d == pytest.approx(0.2, abs=1e-5)   # binding
    assert res.cost_w > res.lower_bound_w * (1 + 1e-4)


def test_thrust_margin_limits_formations_and_trajectories(tmp_path):
    """The default mission at thrust_margin 0.82 (8.2 of 10 N; unconstrained: up to 8.53 N)."""
    d = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))
    d["constraints"]["thrust_margin"] = 0.82
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    import pandas as pd

    df = pd.read_csv(out / "formations.csv")
    mu = np.linalg.norm(df[["thrust_x", "thrust_y", "thrust_z"]].to_numpy(), axis=1)
    assert mu.max() <= 8.2 + 1e-6 and mu.max() == pytest.approx(8.2, abs=1e-4)   # binding
    tm = summary["thrust_margins"]
    assert max(tm["trajectory"].values()) <= 0.82 + 1e-6
    # whatever the margin, above 80 % is still warned about
    assert tm["thrust_margin"] == 0.82 and len(tm["warnings"]) >= 1


def test_thrust_warning_above_80_percent(tmp_path, capsys):
    """The default mission's drones hover at 84-85 % of max_thrust: warned, exit 0."""
    assert cli.main(["solve", "-o", str(tmp_path), "--no-plot"]) == 0
    out = capsys.readouterr().out
    assert "worst thrust / max_thrust: uav1 69%, uav2 84%, uav3 85%" in out
    assert out.count("warning: uav") == 2
    tm = json.loads((tmp_path / "summary.json").read_text())["thrust_margins"]
    f = tm["formations"]["uav3"]["fraction"]
    import pandas as pd

    df = pd.read_csv(tmp_path / "formations.csv")
    row = df[df["drone"] == "uav3"].iloc[0]
    assert f == pytest.approx(np.hypot.reduce([row.thrust_x, row.thrust_y, row.thrust_z]) / 10.0)
    assert len(tm["warnings"]) == 2


@pytest.mark.parametrize("raw, key", [
    ({"thrust_margin": 1.2}, "constraints.thrust_margin"),
    ({"thrust_margin": 0}, "constraints.thrust_margin"),
    ({"cable_clearance": -0.1}, "constraints.cable_clearance"),
    ({"rotor_radius": [0.1, 0.1]}, "constraints.rotor_radius"),
])
def test_bad_margins_refused(raw, key):
    d = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))
    d["constraints"].update(raw)
    with pytest.raises(fo.InputError, match=key.replace(".", r"\.")):
        fo.system_from_dict(d, "m.yaml")


def test_dense_check_clearance_agrees_with_the_files(tmp_path):
    """Integral controller: predicted drones = references, so the least clearance along the
    trajectory can be recomputed from trajectory.csv and payload_trajectory.csv alone."""
    import pandas as pd

    d = {"drones": [{"name": "low", "mass": 0.5, "cable_length": 0.5, "max_thrust": 12},
                    {"name": "high", "mass": 0.5, "cable_length": 1.5, "max_thrust": 12}],
         "payload": {"mass": 0.4},
         "constraints": {"safe_distance": 0.6, "cable_clearance": 0.05},
         "controller": {"model": "integral"},
         "mission": {"waypoints": [{"t": 0, "position": [0, 0, 0.5]},
                                   {"t": 3, "position": [1, 0, 0.7]}]},
         "trajectory": {"rate_hz": 50, "intermediate": 4}}
    f = tmp_path / "m.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 0
    rep = json.loads((out / "summary.json").read_text())["trajectory"]
    tr = pd.read_csv(out / "trajectory.csv")
    pl = pd.read_csv(out / "payload_trajectory.csv")
    low = tr[tr.drone == "low"][["x", "y", "z"]].to_numpy()
    high = tr[tr.drone == "high"][["x", "y", "z"]].to_numpy()
    hook = pl[["x", "y", "z"]].to_numpy()          # point mass: attachment = payload position
    gap = min(_brute_point_segment(low[k], hook[k], high[k], 2001) - 0.15 for k in range(len(pl)))
    assert rep["min_cable_clearance_m"] == pytest.approx(gap, abs=1e-5)
    assert gap >= 0.05 - 0.005                      # within distance_tol of the clearance


def test_clearance_rows_re_solve_only_the_candidates_that_broke_them():
    """A 12-drone ring (cables alternating 1.0 / 1.5 m, the default 0.05 m cable clearance):
    cables come close in many candidates. The rows of the pairs that came close are added and
    only those candidates are solved again; before, each of 10 such rounds re-ran the whole
    48-start multistart (480 IPOPT runs, 22-36 s; now 50). The answer keeps every cable pair
    0.05 m apart (the segment distances minimised here) and the payload balanced."""
    from conftest import ring_team_data

    data = ring_team_data(12, lengths_m=[1.0, 1.5] * 6)
    system = fo.system_from_dict(data, source="ring12.yaml")
    sol = fo.FormationSolver(system, fo.SolverOptions(seed=0))
    runs = []
    sol.on_solve = lambda: runs.append(1)
    centre = np.array([0.0, 0.0, 1.5])
    r = sol.solve(centre)
    assert r.success
    assert len(runs) < 2 * sol.options.starts_for(12)          # not a multistart per round
    p = centre + np.array(data["payload"]["attachments"])
    q = r.positions_m
    worst = min(_brute_segment_segment(p[i], q[i], p[j], q[j])
                for i in range(12) for j in range(i + 1, 12))
    assert worst >= 0.05 - 1e-6
    f = r.tensions_n[:, None] * (q - p) / np.linalg.norm(q - p, axis=1)[:, None]
    assert np.abs(f.sum(axis=0) - [0.0, 0.0, 0.25 * 12 * 9.81]).max() < 1e-6
    # a second method: every cable pair's clearance row from the start (no rounds at all),
    # the same seed and starts: the same minimum
    full = fo.FormationSolver(system, fo.SolverOptions(seed=0))
    full.clearance_pairs = {("cable_cable", i, j) for i in range(12) for j in range(i + 1, 12)}
    full.nlp = full._build()
    ref = full.solve(centre)
    assert ref.success and r.cost_w == pytest.approx(ref.cost_w, rel=1e-9)


def test_a_rejected_trajectory_does_not_count_in_the_thrust_margins(tmp_path):
    """Only the flown plan counts: a NOT FLYABLE trajectory (here the plate's waypoints 1 -> 2
    without continuation, which breaks the cable lengths) goes to rejected/, and its thrusts
    used to be reported as the drones' worst (a 30-drone ring: "d12 100 %", formations 35 %)."""
    import pandas as pd

    d = yaml.safe_load(open(DATA / "rigid_plate_4.yaml"))
    d["mission"]["waypoints"] = d["mission"]["waypoints"][1:3]
    d["trajectory"] = {"intermediate": 0, "cable_tol": 0.002}
    f = tmp_path / "plate.yaml"
    f.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(f), "-o", str(out), "--quiet", "--no-plot"]) == 1
    assert (out / "rejected" / "trajectory.csv").exists()
    tm = json.loads((out / "summary.json").read_text())["thrust_margins"]
    assert tm["trajectory"] == {}
    df = pd.read_csv(out / "formations.csv")
    fmax = {n: float(np.max(np.linalg.norm(g[["thrust_x", "thrust_y", "thrust_z"]].to_numpy(),
                                           axis=1)))
            for n, g in df.groupby("drone")}
    max_thrust = {dr["name"]: dr["max_thrust"] for dr in d["drones"]}
    for n, w in tm["worst_fraction"].items():
        assert w == pytest.approx(fmax[n] / max_thrust[n], rel=1e-9)


def test_drones_that_carry_nothing_are_warned_about(tmp_path, capsys):
    """A drone five times as power-hungry as the others is left hanging on a slack cable by the
    optimum (tension 0 N): a simulation then flags its cable; solve says so (a 100-drone ring
    had 23 such drones and no warning). With constraints.min_tension every drone lifts."""
    import pandas as pd

    d = yaml.safe_load(open(DATA / "point_mass_ch8.yaml"))
    d["drones"][0]["power_coeff"] = 5.0
    for key, min_t in (("free", None), ("min", 0.1)):
        if min_t is not None:
            d["constraints"]["min_tension"] = min_t
        f = tmp_path / f"{key}.yaml"
        f.write_text(yaml.safe_dump(d))
        out = tmp_path / key
        assert cli.main(["solve", str(f), "-o", str(out), "--no-plot", "--no-trajectory"]) == 0
        printed = capsys.readouterr().out
        tension = pd.read_csv(out / "formations.csv").set_index("drone")["tension"]
        tm = json.loads((out / "summary.json").read_text())["thrust_margins"]
        if min_t is None:
            assert abs(tension["uav1"]) < 1e-6 and tension.drop("uav1").min() > 1.0
            assert tm["unloaded"] == {"uav1": [0]}
            assert "warning: uav1 carries no load at waypoint 0" in printed
        else:
            assert tension.min() >= min_t - 1e-6 and tm["unloaded"] == {}
            assert "carries no load" not in printed
