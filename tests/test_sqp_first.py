"""SQP first (SolverOptions.nlp_solver="auto"): same formations as IPOPT alone, and the gate.

The SQP answers themselves are checked independently by test_formation_optimality.py (KKT
conditions in numpy, scipy SLSQP from the same starts), which runs the default solver. Here: the
multistart and the warm path give the formations IPOPT alone gives, and nothing the SQP pass
returns is kept unless it passes verification.
"""

import numpy as np
import pytest

import formation_opt as fo
from conftest import DATA
from formation_opt.formation import _nlp

MISSIONS = ["point_mass_ch8", "rigid_plate_4", "heavy_lift_8", "crazyflie_3"]


def solve_pair(name, k, **kw):
    s = fo.load_system(DATA / f"{name}.yaml")
    wp = s.waypoints[k % len(s.waypoints)]
    out = []
    for solver in ("auto", "ipopt"):
        sol = fo.FormationSolver(s, fo.SolverOptions(nlp_solver=solver, **kw))
        kept = []
        real = sol._run_sqp

        def counted(*a, real=real, kept=kept):
            att = real(*a)
            kept.append(att is not None)
            return att

        sol._run_sqp = counted
        out.append((sol.solve(wp.position_m, wp.rotation), kept))
    return out


@pytest.mark.parametrize("name", MISSIONS)
def test_multistart_finds_the_formation_ipopt_finds(name):
    (a, kept), (b, kept_ipopt) = solve_pair(name, 0)
    assert a.success and b.success
    assert a.cost_w == pytest.approx(b.cost_w, rel=1e-7)
    if name == "rigid_plate_4":                    # (the others are symmetric: equal-cost
        np.testing.assert_allclose(a.positions_m, b.positions_m, atol=1e-4)  # turned copies)
    assert kept_ipopt == []                         # nlp_solver="ipopt": no SQP pass at all
    assert sum(kept) >= len(kept) // 2              # most starts are settled by the SQP pass


def test_warm_path_follows_ipopt_along_a_tilted_path():
    s = fo.load_system(DATA / "rigid_plate_4.yaml")
    from scipy.spatial.transform import Rotation

    res = {}
    for solver in ("auto", "ipopt"):
        sol = fo.FormationSolver(s, fo.SolverOptions(nlp_solver=solver))
        prev = sol.solve([0, 0, 1.0])
        costs = []
        for k in range(1, 12):
            R = Rotation.from_euler("xyz", [0.02 * k, -0.01 * k, 0.05 * k]).as_matrix()
            prev = sol.solve([0.03 * k, 0.01 * k, 1.0], R, warm=prev, refresh=0)
            assert prev.success
            costs.append(prev.cost_w)
        res[solver] = (costs, prev)
    np.testing.assert_allclose(res["auto"][0], res["ipopt"][0], rtol=1e-7)
    assert res["auto"][1].nlp_solver == "sqpmethod"


class _Bogus:
    """Stands in for the SQP: 'succeeds' at once, returning the start unchanged."""

    def __init__(self):
        self.calls = 0

    def __call__(self, **kw):
        self.calls += 1
        m, n = np.size(kw["lbg"]), np.size(kw["x0"])
        return {"x": np.asarray(kw["x0"], float), "lam_g": np.zeros(m), "lam_x": np.zeros(n),
                "f": 0.0}

    def stats(self):
        return {"return_status": "Solve_Succeeded", "iter_count": 0, "success": True}


def test_an_sqp_answer_that_fails_verification_is_not_kept(monkeypatch):
    bogus = _Bogus()
    monkeypatch.setattr(_nlp.CompiledNLP, "sqp", property(lambda self: bogus))
    (a, kept), (b, _) = solve_pair("point_mass_ch8", 0)
    assert bogus.calls > 0 and not any(kept)
    assert a.success and a.nlp_solver == "ipopt" and a.cost_w == pytest.approx(b.cost_w, rel=1e-9)


def test_a_failed_sqp_run_goes_to_ipopt():
    (a, kept), (b, _) = solve_pair("rigid_plate_4", 1, sqp_max_iter=1)
    assert not any(kept) and a.nlp_solver == "ipopt"
    assert a.cost_w == pytest.approx(b.cost_w, rel=1e-9)


def test_teams_above_sqp_max_n_use_ipopt_only(monkeypatch):
    def refuse(self):
        raise AssertionError("SQP pass used above sqp_max_n")

    monkeypatch.setattr(_nlp.CompiledNLP, "sqp", property(refuse))
    s = fo.load_system(DATA / "heavy_lift_8.yaml")
    r = fo.FormationSolver(s, fo.SolverOptions(sqp_max_n=7)).solve(s.waypoints[0].position_m,
                                                                    s.waypoints[0].rotation)
    assert r.success and r.nlp_solver == "ipopt"


@pytest.mark.parametrize("kw, key", [({"nlp_solver": "snopt"}, "nlp_solver"),
                                     ({"sqp_max_n": -1}, "sqp_max_n"),
                                     ({"sqp_max_iter": 2.5}, "sqp_max_iter")])
def test_bad_solver_options_are_refused(kw, key):
    with pytest.raises(fo.InputError) as e:
        fo.SolverOptions(**kw)
    assert e.value.key == key


def test_on_the_process_pool_failed_sqp_runs_go_to_ipopt_on_the_workers():
    s = fo.load_system(DATA / "rigid_plate_4.yaml")
    w = s.waypoints[1]
    ref = fo.FormationSolver(s, fo.SolverOptions(starts=6, seed=3, nlp_solver="ipopt")).solve(
        w.position_m, w.rotation)
    with fo.FormationSolver(s, fo.SolverOptions(starts=6, seed=3, workers=2,
                                                sqp_max_iter=1)) as sol:
        redone = []
        real = sol._run_ipopt
        sol._run_ipopt = lambda *a, **k: redone.append(1) or real(*a, **k)
        r = sol.solve(w.position_m, w.rotation)
        assert sol._pool is not None and not redone     # nothing redone in this process
    assert r.success and r.nlp_solver == "ipopt"
    assert r.cost_w == ref.cost_w and np.array_equal(r.positions_m, ref.positions_m)


def test_an_unlisted_sqp_status_is_not_an_error_and_not_kept():
    s = fo.load_system(DATA / "point_mass_ch8.yaml")
    sol = fo.FormationSolver(s)
    par = sol.problem.parameter(np.array([0.0, 0.0, 0.6]), np.eye(3))
    n = s.n
    raw = {"x": np.zeros(4 * n), "lam_g": np.zeros(sol.nlp.lbg.size), "lam_x": np.zeros(4 * n),
           "f": 0.0, "return_status": "Non_Regular_Sensitivities", "iter_count": 3,
           "solver": "sqpmethod"}
    att = sol._attempt(raw, par, "multistart")
    assert att.status is fo.Status.NOT_CONVERGED and not att.good
