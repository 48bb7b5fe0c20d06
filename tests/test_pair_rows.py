"""The active set's cheap rebuild: safe-distance rows with hand-written derivatives, carried
multipliers, and the warm re-solve after a left-out pair was broken.

Checked against CasADi's automatic derivatives of the same rows (a second method), against
numpy distances, and against the all-pairs NLP solved with automatic derivatives.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import formation_opt as fo
from conftest import ring_team_data
from formation_opt.formation._nlp import build_nlp
from formation_opt.formation._pairrows import safe_distance_block
from formation_opt.formation._rows import WARM_REGROW_RATIO, carry_multipliers


def ring_team(n: int, radius: float = 0.9) -> fo.System:
    data = ring_team_data(n, radius_m=radius, lengths_m=1.0 + 0.5 * np.arange(n) / n)
    s = fo.system_from_dict(data, source="<ring>")
    c = dataclasses.replace(s.constraints, cable_clearance_m=0.0, rotor_radius_m=np.zeros(n))
    return dataclasses.replace(s, constraints=c)


def test_safe_distance_block_equals_automatic_derivatives():
    n = 6
    x = ca.SX.sym("x", 4 * n)
    pairs = [(0, 1), (0, 4), (1, 5), (2, 3), (3, 5)]
    d = np.array([0.7, 0.5, 0.9, 0.6, 0.8])
    g, jac, lam, hess = safe_distance_block(x, n, pairs, d)
    f = ca.Function("f", [x, lam], [g, jac, ca.jacobian(g, x), hess,
                                    ca.triu(ca.hessian(ca.dot(lam, g), x)[0])])
    rng = np.random.default_rng(3)
    xv, lv = rng.normal(size=4 * n), rng.normal(size=len(pairs))
    gv, jv, jad, hv, had = (np.array(ca.DM(v)) for v in f(xv, lv))
    q = xv[:3 * n].reshape(n, 3)
    dist2 = np.array([np.sum((q[i] - q[j]) ** 2) for i, j in pairs])
    np.testing.assert_allclose(gv.ravel(), (dist2 - d ** 2) / d, rtol=1e-12)
    np.testing.assert_allclose(jv, jad, atol=1e-12)
    np.testing.assert_allclose(hv, had, atol=1e-12)
    assert np.all(np.tril(hv, -1) == 0)                  # upper triangle, as nlpsol expects


def test_active_set_nlp_solves_like_the_automatic_all_pairs_nlp():
    s = ring_team(8)
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="all"))
    pairs = frozenset((i, j) for i in range(8) for j in range(i + 1, 8))
    cache: dict = {}
    fast = build_nlp(sol.problem, sol.options, safe_pairs=pairs, cache=cache)
    auto = build_nlp(sol.problem, sol.options)            # every pair, CasADi's derivatives
    build_nlp(sol.problem, sol.options, safe_pairs=frozenset(list(pairs)[:5]), cache=cache)
    assert len(cache) == 1                                # the other rows derived once
    pos = np.array([0.0, 0.0, 1.0])
    par = sol.problem.parameter(pos, np.eye(3))
    x0 = sol.random_start(np.random.default_rng(2), pos, np.eye(3))
    out = []
    for nlp in (fast, auto):
        r = nlp.cold(x0=x0, p=par, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
        assert nlp.cold.stats()["success"]
        out.append(np.asarray(r["x"]).ravel())
    np.testing.assert_allclose(out[0], out[1], atol=1e-6)


def test_carried_multipliers_keep_old_rows_and_zero_new_ones():
    s = ring_team(6)
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active"))
    old = build_nlp(sol.problem, sol.options, safe_pairs=frozenset({(0, 1), (2, 4)}))
    new = build_nlp(sol.problem, sol.options, safe_pairs=frozenset({(0, 1), (1, 3), (2, 4)}))
    lam = np.arange(old.lbg.size, dtype=float) + 1.0
    out = carry_multipliers(old, new, lam)
    safe_old = next(g for g in old.groups if g.name == "safe_distance")
    safe_new = next(g for g in new.groups if g.name == "safe_distance")
    by_pair = dict(zip(safe_new.drones, out[safe_new.rows]))
    assert by_pair[(0, 1)] == lam[safe_old.rows][0] and by_pair[(2, 4)] == lam[safe_old.rows][1]
    assert by_pair[(1, 3)] == 0.0
    for go, gn in zip(old.groups, new.groups):
        if go.name != "safe_distance":
            np.testing.assert_array_equal(out[gn.rows], lam[go.rows])


def test_large_team_regrows_a_dropped_binding_pair(monkeypatch):
    """A binding pair's row removed after the solve: a solve from the optimum breaks it (to
    more than half its distance: the warm case), the growth round gives the row back and
    re-solves warm from there, landing on the same optimum, safe against every pair."""
    s = ring_team(16)
    n = s.n
    sol = fo.FormationSolver(s, fo.SolverOptions(safe_pairs="active", large_team=6, seed=1))
    pos, R = np.array([0.0, 0.0, 1.0]), np.eye(3)
    par = sol.problem.parameter(pos, R)
    r1 = sol.solve(pos, starts=2)
    assert r1.success
    d = s.constraints.safe_distance_m
    rows = set(sol.safe_pairs)
    binding = sorted(p for p in rows
                     if abs(np.linalg.norm(r1.positions_m[p[0]] - r1.positions_m[p[1]]) - d[p])
                     < 1e-6)
    assert binding
    for pair in binding:
        sol.set_safe_pairs(rows - {pair})
        a = sol._run("cold", r1.x, par, origin="test")
        qa = a.x[:3 * n].reshape(n, 3)
        if np.linalg.norm(qa[pair[0]] - qa[pair[1]]) >= WARM_REGROW_RATIO * d[pair]:
            break
    else:
        pytest.fail("no binding pair is broken only mildly without its row")
    assert "safe_distance" in a.verification.failed
    runs = []
    run = sol._run
    monkeypatch.setattr(sol, "_run", lambda which, *a, **k: runs.append(which) or run(which, *a, **k))
    attempts = [a]
    sol._complete_safe_pairs(attempts, par, pos, R)
    b = attempts[0]
    assert pair in sol.safe_pairs and runs == ["warm"]
    assert b.good
    qb = b.physics.positions_m
    gaps = [np.linalg.norm(qb[i] - qb[j]) - d[i, j] for i in range(n) for j in range(i + 1, n)]
    assert min(gaps) > -1e-6
    assert b.cost == pytest.approx(r1.cost_w, rel=1e-6)
