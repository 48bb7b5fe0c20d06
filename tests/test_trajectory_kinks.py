"""Quasi-static trajectories of a large team whose formations kink along the path.

A 22-drone ring flown 3 m sideways and 0.5 m up while pitching 5 degrees: safe distances start
to bind along the way, and a spline through the continuation formations cuts inside the safe
distance by more than the dense check's 5 mm. The references then follow a smooth balanced
path instead. Everything below is checked from the written files with the test's own numpy:
pair distances, cable lengths, a static balance with non-negative tensions (scipy NNLS on the
cable directions) and the hover power against fresh solves at the same poses. The smoothing's
linearised step, which gives NNLS only a working set of its distance rows, is checked against
cvxpy on the whole problem.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.interpolate import make_interp_spline
from scipy.optimize import nnls
from scipy.spatial.transform import Rotation

import formation_opt as fo
from conftest import ring_team_data
from formation_opt.trajectory._continuation import continue_segment
from formation_opt.trajectory._kinks import smooth_kinked_path

N = 22
WAYPOINTS = [{"t": 0.0, "position": [0.0, 0.0, 1.5]},
             {"t": 6.0, "position": [3.0, 0.0, 2.0], "rpy_deg": [0.0, 5.0, 0.0]}]
G = 9.81


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    data = ring_team_data(N)
    data["mission"] = {"waypoints": WAYPOINTS}
    system = fo.system_from_dict(data, source="ring22.yaml")
    # (the barrier update and the starts' clearance rows pinned: this case is about the
    # trajectory, and the formations a multistart lands on depend on both)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("formation_opt.formation._rows.CLEARANCE_COVER_FACTOR", 0.0)
        solver = fo.FormationSolver(system, fo.SolverOptions(seed=0, starts=8,
                                                             ipopt={"mu_strategy": "adaptive"}))
        mission = fo.solve_mission(system, solver=solver)
        assert mission.success
        out = tmp_path_factory.mktemp("kinks")
        report = fo.write_trajectories(system, mission, out, solver=solver, plot=False)
        yield system, solver, mission, report, out


def test_the_spline_through_the_formations_would_cut_the_safe_distance(flown):
    """The premise, computed here: a quintic spline in s through the continuation formations
    (scipy) comes more than the dense check's 5 mm inside the 0.7 m safe distance."""
    system, solver, mission, _, _ = flown
    path = continue_segment(solver, 0, mission.formations[0], mission.formations[1], 10)
    q = np.stack([f.positions_m for f in path.formations])
    s = np.linspace(0.0, 1.0, 2001)
    qs = make_interp_spline(path.s, q, k=5)(s)
    i, j = np.triu_indices(N, 1)
    assert np.linalg.norm(qs[:, i] - qs[:, j], axis=-1).min() < 0.7 - 0.005


def test_smooth_path_keeps_distances_cables_and_balance_in_the_files(flown):
    system, _, mission, report, out = flown
    assert report.success, report.message
    assert report.smoothed_segments and report.smoothed_segments[0]["smooth"]
    traj = pd.read_csv(out / "trajectory.csv")
    pay = pd.read_csv(out / "payload_trajectory.csv")
    t = pay["t"].to_numpy()
    q = traj[["x", "y", "z"]].to_numpy().reshape(len(t), N, 3)   # integral: reference = drone
    assert np.allclose(traj["t"].to_numpy().reshape(len(t), N), t[:, None])
    i, j = np.triu_indices(N, 1)
    assert np.linalg.norm(q[:, i] - q[:, j], axis=-1).min() >= 0.7 - 0.005
    R = Rotation.from_quat(pay[["qx", "qy", "qz", "qw"]].to_numpy()).as_matrix()
    r = np.array(ring_team_data(N)["payload"]["attachments"])
    p = pay[["x", "y", "z"]].to_numpy()[:, None, :] + np.einsum("kab,ib->kia", R, r)
    c = q - p
    lengths = np.linspace(1.0, 1.5, N)
    assert np.abs(np.linalg.norm(c, axis=-1) - lengths).max() <= 0.01
    # static balance at every 10th sample: some tensions >= 0 along the cables carry the
    # payload's weight with no moment about its centre (NNLS; the files are degree-7 fits)
    u = c / np.linalg.norm(c, axis=-1, keepdims=True)
    weight = 0.25 * N * G
    worst = 0.0
    for k in range(0, len(t), 10):
        arm = p[k] - pay[["x", "y", "z"]].to_numpy()[k]
        A = np.vstack([u[k].T, np.cross(arm, u[k]).T])
        _, res = nnls(A, np.array([0, 0, weight, 0, 0, 0.0]))
        worst = max(worst, res / weight)
    assert worst < 2e-3


def test_smooth_path_stays_close_to_optimal_formations_in_between(flown):
    """Mid-path the smooth path may cost more than the optimum, but not much: fresh solves
    (cold, 8 starts) at three interior poses are at most 0.1 % cheaper (measured: 0.005-0.008 %)."""
    system, solver, mission, report, out = flown
    info = report.smoothed_segments[0]
    assert info["max_deviation_m"] < 0.05
    traj = report.trajectory
    fit = traj.segments[0]
    for s in (0.3, 0.6, 0.85):
        pos, R = fit.path.pose.position(s), fit.path.pose.rotation(s)[0]
        best = solver.solve(np.atleast_2d(pos)[0], R, starts=8, rng=np.random.default_rng(1))
        assert best.success
        mu = fit.mu_spl(s)
        power = float((np.linalg.norm(mu, axis=-1) ** 1.5).sum())
        assert best.cost_w * (1 - 1e-6) <= power <= best.cost_w * (1 + 1e-3)


def test_smoothing_is_not_tried_across_a_branch_switch_or_with_altitude_constraints(flown):
    """The guards: a segment whose formation changes branch, or a system whose altitudes are
    constrained (which the smooth path does not model), keeps the spline and says why."""
    system, solver, mission, _, _ = flown
    path = continue_segment(solver, 0, mission.formations[0], mission.formations[1], 10)
    path.switches = [{"s": (0.4, 0.5), "drones": [0], "value": 0.3}]
    info = smooth_kinked_path(system, path, 0.005, 0.01)
    assert info["cause"] == "branch_switch" and not info["smooth"] and path.samples is None
    path.switches = []
    data = ring_team_data(N)
    data["constraints"]["equal_altitude"] = True
    data["mission"] = {"waypoints": WAYPOINTS}
    level = fo.system_from_dict(data, source="ring22_level.yaml")
    info = smooth_kinked_path(level, path, 0.005, 0.01)
    assert info["cause"] == "altitude" and path.samples is None
    assert info["spline_shortfall_m"] > 0.005


def test_a_waypoint_formation_on_another_branch_is_replaced_by_the_arrival(tmp_path):
    """14-drone ring pitching 5 degrees in place (8 starts, seed 0): the mission's formation at
    the second waypoint, solved from the first waypoint, is on another branch than the one the
    continuation arrives at (the premise, computed here: a cable turns by more than 0.25 between
    them). `solve` flies to the arrival's formation and writes it to formations.csv; checked from
    the files with numpy: balance, cable lengths, distances, and the trajectory ending there."""
    import json

    import yaml

    import cli

    data = ring_team_data(14)
    data["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.5]},
                                     {"t": 6.0, "position": [0.0, 0.0, 1.5],
                                      "rpy_deg": [0.0, 5.0, 0.0]}]}
    path = tmp_path / "ring14.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    out = tmp_path / "out"
    assert cli.main(["solve", str(path), "-o", str(out), "--starts", "8", "--seed", "0",
                     "--no-plot", "--quiet"]) == 0
    forms = pd.read_csv(out / "formations.csv")
    w1 = forms[forms["waypoint"] == 1]
    q = w1[["x", "y", "z"]].to_numpy()
    T = w1["tension"].to_numpy()
    R = Rotation.from_euler("xyz", [0.0, 5.0, 0.0], degrees=True).as_matrix()
    r = np.array(data["payload"]["attachments"])
    centre = np.array([0.0, 0.0, 1.5])
    p = centre + r @ R.T
    c = q - p
    lengths = np.linalg.norm(c, axis=1)
    assert np.abs(lengths - np.linspace(1.0, 1.5, 14)).max() < 1e-6
    i, j = np.triu_indices(14, 1)
    assert np.linalg.norm(q[i] - q[j], axis=1).min() >= 0.7 - 1e-6
    # the premise first: the mission's own formation there is another branch
    system = fo.system_from_dict(data, source="ring14.yaml")
    mission = fo.solve_mission(system, fo.SolverOptions(seed=0, starts=8))
    qm = mission.formations[1].positions_m
    turn = np.linalg.norm((qm - p) / np.linalg.norm(qm - p, axis=1)[:, None]
                          - c / lengths[:, None], axis=1)
    assert turn.max() > 0.25, "premise: the mission's formation is on the path's branch"
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert [r["waypoint"] for r in summary["trajectory"]["replaced_waypoints"]] == [1]
    f = T[:, None] * c / lengths[:, None]
    weight = 0.25 * 14 * G
    assert np.abs(f.sum(axis=0) - [0.0, 0.0, weight]).max() < 1e-6 * weight
    assert np.abs(np.cross(p - centre, f).sum(axis=0)).max() < 1e-6 * weight
    assert T.min() >= -1e-9
    # the trajectory ends at this formation (integral controller: reference = drone)
    traj = pd.read_csv(out / "trajectory.csv")
    last = traj[traj["t"] == traj["t"].max()][["x", "y", "z"]].to_numpy()
    assert np.abs(last - q).max() < 1e-6


def test_the_smooth_path_is_refused_where_it_breaks_a_bound_it_does_not_model():
    """Altitude bounds and min_tension are not modelled by the smooth path: a path 1 cm under
    min_altitude, or with a cable below min_tension, is refused (hand-made arrays)."""
    from formation_opt.trajectory._kinks import _outside_bounds

    data = ring_team_data(4)
    data["constraints"].update({"min_altitude": 1.0, "min_tension": 2.0})
    system = fo.system_from_dict(data, source="bounds.yaml")
    q = np.zeros((5, 4, 3))
    q[..., 2] = 1.2
    F = np.zeros((5, 4, 3))
    F[..., 2] = 3.0
    assert _outside_bounds(system, q, F, 0.005) is None
    q[2, 1, 2] = 0.99
    assert "min_altitude" in _outside_bounds(system, q, F, 0.005)
    q[2, 1, 2] = 0.996                                  # within distance_tol: accepted
    assert _outside_bounds(system, q, F, 0.005) is None
    F[3, 2, 2] = 1.5
    assert "min_tension" in _outside_bounds(system, q, F, 0.005)


def test_with_formations_judges_the_audit_of_a_replaced_waypoint_again():
    from dataclasses import replace

    from conftest import DATA

    system = fo.load_system(DATA / "point_mass_ch8.yaml")
    mission = fo.solve_mission(system, fo.SolverOptions(seed=0), audit_starts=3)
    f = mission.formations[0]
    best = mission.audit[0]["best_cost_w"]
    dearer = replace(f, cost_w=best * 1.01)               # 1 % above the audit's best
    m2 = fo.with_formations(mission, [dearer])
    a = m2.audit[0]
    assert a["replaced"] and not a["matches"] and a["mission_cost_w"] == best * 1.01
    assert a["excess_rel"] == pytest.approx(0.01, rel=1e-9)
    assert fo.with_formations(mission, [f]).audit[0] is mission.audit[0]   # unchanged: kept


def test_the_working_set_step_solves_every_row_without_giving_them_all_to_nnls(monkeypatch):
    """The smoothing's linearised step (``_lsi_rows``) hands NNLS only a working set of its
    distance rows (Kronecker rows ``V_c (x) W_c``: a polynomial basis at ``s_c`` times a pair's
    direction, nearly parallel between neighbouring samples of one pair). Against cvxpy
    (Clarabel) on the whole problem written out densely: same objective, every row met, and
    NNLS saw fewer rows than the problem has."""
    cp = pytest.importorskip("cvxpy")
    import scipy.optimize

    from formation_opt.trajectory._smooth import _lsi_rows

    rng = np.random.default_rng(5)
    k, nl, n_pairs, n_s = 3, 4, 40, 60
    s = np.linspace(0.02, 0.98, n_s)
    basis = np.polynomial.legendre.legvander(2 * s - 1, k - 1) * (s * (1 - s))[:, None]
    pair_dir = rng.normal(size=(n_pairs, nl))
    V = np.repeat(basis, n_pairs, axis=0)                          # row = (sample, pair)
    W = np.tile(pair_dir, (n_s, 1)) + 0.05 * rng.normal(size=(n_s * n_pairs, nl))
    C = (V[:, :, None] * W[:, None, :]).reshape(len(V), k * nl)     # dense, for cvxpy only
    A_small = rng.normal(size=(6, k))
    y = rng.normal(size=6 * nl)
    A = np.kron(A_small, np.eye(nl))
    x_free = np.linalg.lstsq(A, y, rcond=None)[0]
    d = C @ (x_free + 0.5 * rng.normal(size=k * nl)) - rng.uniform(0.0, 0.05, len(C))
    assert (C @ x_free < d).sum() > 300                # the free fit breaks many rows

    seen = []
    nnls = scipy.optimize.nnls
    monkeypatch.setattr(scipy.optimize, "nnls",
                        lambda E, f, **kw: (seen.append(E.shape[1]), nnls(E, f, **kw))[1])
    ridge = 1e-3
    x, used = _lsi_rows(A_small, y, V, W, d, np.zeros(k * nl), ridge=ridge,
                        group=np.tile(np.arange(n_pairs), n_s))
    assert seen and max(seen) < len(C) / 2            # rows were left out of every NNLS
    assert (C @ x - d).min() > -1e-8                   # ... and still all met
    assert len(used) <= k * nl and (C[used] @ x - d[used]).max() < 1e-8   # active rows
    rho = ridge * np.linalg.norm(A_small, 2)
    z = cp.Variable(k * nl)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(A @ z - y) + rho ** 2 * cp.sum_squares(z)),
                      [C @ z >= d])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    obj = float(np.sum((A @ x - y) ** 2) + rho ** 2 * np.sum(x ** 2))
    assert obj == pytest.approx(prob.value, rel=1e-6, abs=1e-8)
    assert np.abs(x - z.value).max() < 1e-4 * (1 + np.abs(x).max())
