"""Large teams: safe distances through an active set of pairs, checked against all pairs.

The reduced NLP only has rows for pairs that can come close; every answer is checked here by a
numpy all-pairs distance computation (independent of the solver and of its verifier), and its
cost is compared with the all-pairs NLP solved from the same starts.
"""

from pathlib import Path

import numpy as np
import pytest

import formation_opt as fo
from conftest import ring_team_data

DATA = Path(__file__).resolve().parent.parent / "data"


def random_team(n: int, seed: int) -> fo.System:
    rng = np.random.default_rng(seed)
    rad = 0.25 * np.sqrt(n) * np.sqrt(rng.uniform(0.3, 1.0, n))
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    data = {
        "name": f"random team {n}",
        "drones": [{"name": f"d{i + 1}", "mass": float(rng.uniform(0.5, 0.7)),
                    "cable_length": float(rng.uniform(0.9, 1.3)), "max_thrust": 30.0,
                    "power_coeff": 1.0} for i in range(n)],
        "payload": {"mass": 0.2 * n,
                    "attachments": [[float(r * np.cos(a)), float(r * np.sin(a)), 0.0]
                                    for r, a in zip(rad, ang)]},
        "constraints": {"safe_distance": 0.6},
        "controller": {"model": "integral"},
    }
    return fo.system_from_dict(data, source="<random team>")


def min_gap(system: fo.System, q: np.ndarray) -> float:
    """Smallest ||q_i - q_j|| - d_ij over ALL pairs (numpy, written here)."""
    n = system.n
    gaps = [np.linalg.norm(q[i] - q[j]) - system.constraints.safe_distance_m[i, j]
            for i in range(n) for j in range(i + 1, n)]
    return float(min(gaps))


def test_active_pairs_match_all_pairs_on_a_random_team():
    s = random_team(18, seed=4)
    pos = np.array([0.0, 0.0, 1.0])
    act = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active", seed=1))
    full = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="all", seed=1))
    ra = act.solve(pos, starts=3)
    rf = full.solve(pos, starts=3)
    assert ra.success and rf.success
    assert full.n_safe_rows == 18 * 17 // 2
    assert act.n_safe_rows < full.n_safe_rows          # fewer rows...
    assert min_gap(s, ra.positions_m) > -1e-6          # ...and still safe against every pair
    assert ra.cost_w <= rf.cost_w * (1 + 1e-3)
    # the numbers themselves: hover power recomputed from the thrust vectors
    assert ra.cost_w == pytest.approx(float(np.sum(np.linalg.norm(ra.thrusts_n, axis=1) ** 1.5)),
                                      rel=1e-9)


def test_left_out_pair_is_added_and_resolved():
    """The chapter 8 point mass from an empty active set: the optimum needs a safe-distance row."""
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active"))
    sol.set_safe_pairs([])
    assert sol.n_safe_rows == 0
    r = sol.solve([0, 0, 0.6])
    assert r.success
    assert sol.n_safe_rows >= 1                          # grew after a violating solution
    assert min_gap(s, r.positions_m) > -1e-6
    assert r.cost_w == pytest.approx(67.334, abs=5e-4)   # thesis, ch. 8 (printed precision)


def test_unreachable_pairs_never_get_rows():
    """Attachments farther apart than l_i + l_j + d_ij: no row can ever be needed."""
    s = random_team(14, seed=2)
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active"))
    r = np.asarray(s.payload.attachments_m)
    L, d = s.cable_lengths_m, s.constraints.safe_distance_m
    for i, j in sol.reach_pairs:
        assert np.linalg.norm(r[i] - r[j]) < L[i] + L[j] + d[i, j]
    far = [(i, j) for i in range(s.n) for j in range(i + 1, s.n)
           if np.linalg.norm(r[i] - r[j]) >= L[i] + L[j] + d[i, j]]
    assert not (set(far) & sol.reach_pairs)


def test_bad_safe_pairs_option_is_an_input_error():
    with pytest.raises(fo.InputError, match="safe_pairs"):
        fo.SolverOptions(safe_pairs="some")
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    with pytest.raises(fo.InputError, match="safe_pairs"):
        fo.FormationSolver(s, fo.SolverOptions(safe_pairs="all")).set_safe_pairs([])


def test_spread_start_keeps_every_pair_apart_on_the_cable_spheres():
    """The spread start of a large team: each drone at its cable length from its attachment,
    above it, and every pair (all of them, numpy here) at least its safe distance apart."""
    s = random_team(24, seed=3)
    sol = fo.FormationSolver(s)
    pos, R = np.array([0.0, 0.0, 1.0]), np.eye(3)
    x0 = sol.multistart_start(0, np.random.default_rng(0), pos, R)
    q = x0[:3 * s.n].reshape(-1, 3)
    p = pos + np.asarray(s.payload.attachments_m) @ R.T
    assert np.allclose(np.linalg.norm(q - p, axis=1), s.cable_lengths_m, atol=1e-12)
    assert np.all(q[:, 2] > p[:, 2])
    assert min_gap(s, q) > -0.01 * 0.6          # within 1 % of d (a penalty, margin 5 %)
    # and the solve from such starts is verified against all pairs
    r = sol.solve(pos, R, starts=2)
    assert r.success and min_gap(s, r.positions_m) > -1e-6


def test_tilted_payload_carries_the_level_spread_starts_rigidly(monkeypatch):
    """At a tilted payload the two deterministic starts are the level payload's carried with
    it: every drone on its cable sphere about its tilted attachment, every pair at the same
    distance as in the level start (a rigid motion; numpy here), so still apart, and tensions
    of the weight share over the cosine of the carried cable's tilt. Above a 10 degree tilt,
    or when a carried cable would point lower than the elevation bound (raised to 60 degrees
    here, so that the 6 degree pose trips it), they are computed at the pose instead: every
    drone above its attachment there."""
    from formation_opt.formation import _starts

    s = random_team(24, seed=3)
    n, pos = s.n, np.array([0.5, -0.2, 1.0])
    w = s.payload.mass_kg * s.gravity / n
    L = s.cable_lengths_m

    def starts(sol, R):
        return [sol.multistart_start(k, np.random.default_rng(0), pos, R) for k in range(2)]

    sol = fo.FormationSolver(s)
    level = [x[:3 * n].reshape(n, 3) - pos for x in starts(sol, np.eye(3))]
    for rpy, carried, min_elevation_deg in (([6.0, -4.0, 20.0], True, 0.0),
                                             ([0.0, 0.0, 90.0], True, 0.0),
                                             ([12.0, 0.0, 0.0], False, 0.0),
                                             ([70.0, 0.0, 0.0], False, 0.0),
                                             ([6.0, -4.0, 20.0], False, 60.0)):
        monkeypatch.setattr(_starts, "CARRY_MIN_ELEVATION_DEG", min_elevation_deg)
        fresh = fo.FormationSolver(s)
        R = fo.rpy_to_matrix(rpy)
        p = pos + np.asarray(s.payload.attachments_m) @ R.T
        for k, x in enumerate(starts(fresh, R)):
            q, T = x[:3 * n].reshape(n, 3), x[3 * n:]
            assert np.allclose(np.linalg.norm(q - p, axis=1), L, atol=1e-12)
            pair = np.linalg.norm(q[:, None] - q[None], axis=2)
            pair0 = np.linalg.norm(level[k][:, None] - level[k][None], axis=2)
            assert np.allclose(pair, pair0, atol=1e-9) == carried
            if carried:
                assert np.allclose(q - pos, level[k] @ R.T, atol=1e-12)
                assert np.allclose(T, w * L / (q - p)[:, 2], rtol=1e-9)
            else:
                assert np.all(q[:, 2] > p[:, 2])
            assert min_gap(s, q) > -0.01 * 0.6
    r = sol.solve(pos, fo.rpy_to_matrix([6.0, -4.0, 20.0]), starts=2)
    assert r.success and min_gap(s, r.positions_m) > -1e-6


def test_multistart_on_two_processes_equals_in_process():
    s = fo.load_system(DATA / "rigid_plate_4.yaml")
    w = s.waypoints[1]
    a = fo.FormationSolver(s, fo.SolverOptions(starts=6, seed=3)).solve(w.position_m, w.rotation)
    with fo.FormationSolver(s, fo.SolverOptions(starts=6, seed=3, workers=2)) as sol:
        b = sol.solve(w.position_m, w.rotation)
        assert sol._pool is not None                 # the starts really went to the pool
    assert a.success and b.success and b.n_starts == a.n_starts == 6
    assert b.cost_w == a.cost_w
    assert np.array_equal(a.positions_m, b.positions_m)
    with pytest.raises(fo.InputError, match="workers"):
        fo.SolverOptions(workers=-1)


def test_warm_comparison_policy():
    """Fresh comparison starts: at every refresh_every-th warm solve near the last compared
    pose, and always after a move of at least refresh_distance_m."""
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    sol = fo.FormationSolver(s, fo.SolverOptions(refresh_every=3, refresh_distance_m=0.1))
    a = sol.solve([0, 0, 0.6])
    near = [sol.solve([0.01 * k, 0, 0.6], warm=a).n_starts for k in range(1, 7)]
    assert near == [1, 1, 2, 1, 1, 2]            # warm only, warm only, warm + 1 fresh, ...
    assert sol.solve([0.3, 0, 0.6], warm=a).n_starts == 2           # moved 0.3 m: compared
    assert sol.solve([0.31, 0, 0.6], warm=a, refresh=0).n_starts == 1  # explicit: obeyed


def test_a_turn_of_exactly_refresh_angle_deg_is_compared():
    """The README's "turned at least 5 degrees": a waypoint given as rpy [0, 5, 0] after a
    level one is exactly 5 degrees (hand: a single-axis rotation), so it gets the fresh start;
    4.9 degrees does not. (arccos of the trace made it 4.9999999999998 degrees, no comparison.)"""
    s = fo.load_system(DATA / "rigid_plate_4.yaml")
    sol = fo.FormationSolver(s)
    pos = np.array([0.0, 0.0, 1.0])
    a = sol.solve(pos)
    assert sol.solve(pos, fo.rpy_to_matrix([0.0, 4.9, 0.0]), warm=a).n_starts == 1
    sol.solve(pos)                                  # compared at the level pose again
    assert sol.solve(pos, fo.rpy_to_matrix([0.0, 5.0, 0.0]), warm=a).n_starts == 2


def test_growth_round_cap_gives_a_clean_not_converged_result():
    """Point mass from an empty active set: the optimum breaks a left-out pair (hand reason: all
    three cables would hang vertically above one point), and with no growth round allowed the
    solve stops with a status and a message, not a wrong answer or an exception."""
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active", max_growth_rounds=0))
    sol.set_safe_pairs([])
    r = sol.solve([0, 0, 0.6], starts=2)
    assert not r.success
    assert r.status is fo.Status.NOT_CONVERGED
    assert "max_growth_rounds=0" in r.message
    assert sol.n_safe_rows == 0                          # no rebuild happened
    # the point it reports really breaks a safe distance (numpy, all pairs)
    assert min_gap(s, r.positions_m) < -1e-3


def test_time_limit_stops_after_the_first_start():
    """A budget every IPOPT run exceeds: one start is solved, and the message says so."""
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    r = fo.FormationSolver(s, fo.SolverOptions(time_limit_s=1e-9)).solve([0, 0, 0.6], starts=5)
    assert r.n_starts == 1
    assert "time limit" in r.message and "1 of 5 starts" in r.message
    # IPOPT's max_wall_time stopped that start too: nothing verified, a clean status
    assert not r.success and r.status is fo.Status.NOT_CONVERGED
    assert "Maximum_WallTime_Exceeded" in r.message


@pytest.mark.parametrize("bad", [{"max_growth_rounds": -1}, {"time_limit_s": 0.0},
                                 {"time_limit_s": float("nan")}])
def test_bad_limits_are_input_errors(bad):
    with pytest.raises(fo.InputError):
        fo.SolverOptions(**bad)


def test_continuation_answer_is_verified_against_all_pairs():
    """continuation=0.5 on an 18-drone team: the answer is safe against every pair (numpy
    here) and within 1e-3 of the direct multistart from the same number of starts
    (both local optima of the same problem; the hand check is the all-pairs gap)."""
    s = random_team(18, seed=4)
    pos = np.array([0.0, 0.0, 1.0])
    sol = fo.FormationSolver(s, fo.SolverOptions(seed=1, continuation=0.5))
    r = sol.solve(pos, starts=2)
    assert r.success and r.origin == "continuation"
    assert min_gap(s, r.positions_m) > -1e-6
    direct = fo.FormationSolver(s, fo.SolverOptions(seed=1)).solve(pos, starts=2)
    assert direct.success
    assert r.cost_w <= direct.cost_w * (1 + 1e-3)
    with pytest.raises(fo.InputError):
        fo.SolverOptions(continuation=1.0)


def test_growth_rounds_extend_the_progress_plan(monkeypatch):
    """A growth round's re-solves are announced through ``on_plan`` (the CLI's progress total
    grows with them: it used to print "N solves (about M planned)" for the rest of the run).
    (The clearance rows of cable pairs close in the starts are left out, so that the starts
    break a clearance and are solved again.)"""
    monkeypatch.setattr("formation_opt.formation._rows.CLEARANCE_COVER_FACTOR", 0.0)
    system = fo.system_from_dict(ring_team_data(20), source="ring20.yaml")
    sol = fo.FormationSolver(system, fo.SolverOptions(seed=0))
    runs, plan = [], [4]
    sol.on_solve = lambda: runs.append(1)
    sol.on_plan = plan.append
    assert sol.solve(np.array([0.0, 0.0, 1.5]), starts=4).success
    assert len(plan) > 1 and sum(plan) == len(runs)      # (4 starts, then 2 re-solves)


def test_solve_workers_option_writes_the_same_formations(tmp_path, monkeypatch):
    """``formation-opt solve --workers 2`` (the multistart on a process pool) writes the same
    formations.csv, byte for byte, as the default single process, and really ran the pool."""
    import yaml

    import cli
    from formation_opt.formation import _solver

    pools = []

    class Counted(_solver.StartPool):
        def map(self, key, x0s, par):
            pools.append((self.workers, len(x0s)))
            return super().map(key, x0s, par)

    monkeypatch.setattr(_solver, "StartPool", Counted)
    monkeypatch.setattr("formation_opt.core._cores.usable_cores", lambda: 2)  # a 1-core runner

    d = ring_team_data(14)
    d["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.5]}]}
    path = tmp_path / "ring14.yaml"
    path.write_text(yaml.safe_dump(d))
    files = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}"
        assert cli.main(["solve", str(path), "-o", str(out), "--quiet", "--no-plot",
                         "--no-trajectory", "--starts", "8", "--workers", w]) == 0
        files[w] = (out / "formations.csv").read_bytes()
        assert pools == ([] if w == "1" else [(2, 8)])     # the 8 starts on 2 processes
    assert files["1"] == files["2"]


def test_growth_round_re_solves_an_attempt_made_before_a_rebuild(monkeypatch):
    """An attempt solved before the NLP was rebuilt (a warm start, then the multistart's
    ``_cover_starts`` added rows) carries the multipliers of the smaller NLP; its warm re-solve
    in a growth round indexed them with the new rows' layout: IndexError at the 100-drone ring
    in a trajectory's continuation solve. The re-solve now maps them from its own NLP."""
    from formation_opt.formation import _rows

    d = ring_team_data(14)
    d["constraints"]["cable_clearance"] = 0.0
    system = fo.system_from_dict(d, source="ring14.yaml")
    sol = fo.FormationSolver(system, fo.SolverOptions(seed=0, progress=False))
    pos, R = np.array([0.0, 0.0, 1.5]), np.eye(3)
    par = sol.problem.parameter(pos, R)
    r = sol.solve(pos, R)
    q = r.positions_m
    dmat = system.constraints.safe_distance_m
    full = sorted(sol.safe_pairs)
    ratio = {p: np.linalg.norm(q[p[0]] - q[p[1]]) / dmat[p] for p in full}
    left_out = set(sorted(p for p in full if ratio[p] < 1 + 1e-6)[:3])   # three binding pairs
    far = {p for p in full if ratio[p] > 1.5}
    sol.set_safe_pairs(set(full) - left_out - far)
    a = sol._run("cold", r.x, par, origin="warm")        # breaks the left-out pairs
    assert "safe_distance" in a.verification.failed
    sol.set_safe_pairs(set(full) - left_out)             # a rebuild with more rows
    monkeypatch.setattr(_rows, "WARM_REGROW_RATIO", 0.0)  # the warm re-solve, whatever the depth
    attempts = [a]
    sol._complete_safe_pairs(attempts, par, pos, R)
    b = attempts[0]
    assert b.status.success
    qb = b.x[:3 * system.n].reshape(-1, 3)
    i, j = np.triu_indices(system.n, 1)
    assert np.min(np.linalg.norm(qb[i] - qb[j], axis=1) - dmat[i, j]) > -1e-6   # every pair


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf"])
def test_solve_time_limit_must_be_positive(tmp_path, capsys, bad):
    import cli

    assert cli.main(["solve", "-o", str(tmp_path / "o"), "--quiet", "--time-limit", bad]) == 2
    assert "--time-limit" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_solve_time_limit_bounds_a_large_team_multistart(tmp_path):
    """``solve --time-limit S``: the 20-drone multistart stops starting IPOPT runs after S
    seconds; the answer is still verified, and the waypoint's message says what was cut."""
    import json

    import yaml

    import cli

    d = ring_team_data(20)
    d["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.5]}]}
    path = tmp_path / "ring20.yaml"
    path.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    assert cli.main(["solve", str(path), "-o", str(out), "--quiet", "--no-plot",
                     "--no-trajectory", "--time-limit", "0.2"]) == 0
    wp = json.loads((out / "summary.json").read_text())["waypoints"][0]
    assert wp["success"] and "time limit (0.2 s) reached" in wp["message"]
    assert wp["n_starts"] < 64                           # (64 starts without the limit)
