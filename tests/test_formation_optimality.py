"""Optimality of the solver's formations (IPOPT, or SQP first for 9-12 drones) checked by
other methods, written out here in numpy.

The formation problem (thesis eq. 8.3, signs corrected; ``docs/model.md``) is restated from the
YAML dictionary with analytic first derivatives, x = [q_1..q_n, T_1..T_n]:

    minimise   P(x) = sum_i xi_i ||mu_i||^1.5,      mu_i = m_i g z + T_i c_i / l_i,  c_i = q_i - p_i
    subject to ||c_i||^2 = l_i^2,  sum_i T_i c_i / l_i = m_L g z,  sum_i (R r_i) x T_i c_i / l_i = 0,
               (equal altitude: z_i = z_1),  T_i >= T_min,  ||mu_i||^2 <= f_sat_i^2,
               ||q_i - q_j||^2 >= d_ij^2,  (altitude bounds).

Two independent checks of a returned formation:

* the KKT conditions: the objective gradient is a combination of the equality-constraint
  gradients and of the *active* inequality gradients with non-negative multipliers (recovered
  by bounded least squares), inactive constraints get none (complementarity);
* scipy's SLSQP with these exact derivatives, from the same initial points the solver drew
  (``FormationSolver.random_start`` with the same seed), and from IPOPT's answer perturbed:
  it never finds a cheaper feasible formation, and it finds IPOPT's.
"""

from __future__ import annotations

import copy

import handphysics as hp
import numpy as np
import pytest
import yaml
from scipy.optimize import lsq_linear, minimize

import formation_opt as fo
from conftest import DATA, ring_team_data


class Problem:
    """The formation NLP of one pose, in numpy, with analytic Jacobians."""

    def __init__(self, spec: dict, position_m, R):
        self.spec = spec
        self.P = P = hp.params(spec)
        self.n = P["n"]
        self.qL = np.asarray(position_m, float)
        self.R = np.asarray(R, float)
        self.arm = P["r"] @ np.asarray(R).T                       # R r_i, (n, 3)
        self.p = self.qL + self.arm
        self.point_mass = bool(np.allclose(P["r"], 0.0))
        self.pairs = [(i, j) for i in range(self.n) for j in range(i + 1, self.n)
                      if P["ds"][i, j] > 0]

    def split(self, x):
        n = self.n
        q = x[:3 * n].reshape(n, 3)
        return q, x[3 * n:], q - self.p

    def mu(self, x):
        q, T, c = self.split(x)
        return self.P["m"][:, None] * self.P["g"] * hp.Z + T[:, None] * c / self.P["l"][:, None]

    # ---------------------------------------------------------------- objective
    def f(self, x):
        return float(np.sum(self.P["xi"] * np.linalg.norm(self.mu(x), axis=1) ** 1.5))

    def grad(self, x):
        n, L = self.n, self.P["l"]
        q, T, c = self.split(x)
        mu = self.mu(x)
        w = 1.5 * self.P["xi"] * np.linalg.norm(mu, axis=1) ** -0.5        # dP/dmu = w mu
        g = np.zeros(4 * n)
        for i in range(n):
            g[3 * i:3 * i + 3] = w[i] * mu[i] * T[i] / L[i]
            g[3 * n + i] = w[i] * mu[i] @ c[i] / L[i]
        return g

    # ---------------------------------------------------------------- equalities h(x) = 0
    def h(self, x):
        P = self.P
        q, T, c = self.split(x)
        f = T[:, None] * c / P["l"][:, None]
        rows = [np.sum(c * c, axis=1) - P["l"] ** 2, f.sum(axis=0) - P["mL"] * P["g"] * hp.Z]
        if not self.point_mass:
            rows.append(np.cross(self.arm, f).sum(axis=0))
        if P["equal_alt"]:
            rows.append(q[1:, 2] - q[0, 2])
        return np.concatenate(rows)

    def h_jac(self, x):
        n, L = self.n, self.P["l"]
        q, T, c = self.split(x)
        J = []
        for i in range(n):                                     # cable lengths
            row = np.zeros(4 * n)
            row[3 * i:3 * i + 3] = 2 * c[i]
            J.append(row)
        F = np.zeros((3, 4 * n))                               # force balance
        for i in range(n):
            F[:, 3 * i:3 * i + 3] = T[i] / L[i] * np.eye(3)
            F[:, 3 * n + i] = c[i] / L[i]
        J.extend(F)
        if not self.point_mass:                                # moments a_i x f_i
            M = np.zeros((3, 4 * n))
            for i in range(n):
                a = self.arm[i]
                skew = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
                M[:, 3 * i:3 * i + 3] = T[i] / L[i] * skew
                M[:, 3 * n + i] = np.cross(a, c[i]) / L[i]
            J.extend(M)
        if self.P["equal_alt"]:
            for i in range(1, n):
                row = np.zeros(4 * n)
                row[3 * i + 2], row[2] = 1.0, -1.0
                J.append(row)
        return np.array(J)

    # ---------------------------------------------------------------- inequalities g(x) >= 0
    def g(self, x):
        P = self.P
        q, T, c = self.split(x)
        mu = self.mu(x)
        rows = [T - P["min_tension"], P["fmax"] ** 2 - np.sum(mu * mu, axis=1),
                np.array([np.sum((q[i] - q[j]) ** 2) - P["ds"][i, j] ** 2 for i, j in self.pairs])]
        if P["min_alt"] is not None:
            rows.append(q[:, 2] - P["min_alt"])
        if P["max_alt"] is not None:
            rows.append(P["max_alt"] - q[:, 2])
        return np.concatenate(rows)

    def g_jac(self, x):
        n, P, L = self.n, self.P, self.P["l"]
        q, T, c = self.split(x)
        mu = self.mu(x)
        J = []
        for i in range(n):                                     # tensions
            row = np.zeros(4 * n)
            row[3 * n + i] = 1.0
            J.append(row)
        for i in range(n):                                     # thrust limits
            row = np.zeros(4 * n)
            row[3 * i:3 * i + 3] = -2 * mu[i] * T[i] / L[i]
            row[3 * n + i] = -2 * mu[i] @ c[i] / L[i]
            J.append(row)
        for i, j in self.pairs:                                # safe distances
            row = np.zeros(4 * n)
            row[3 * i:3 * i + 3] = 2 * (q[i] - q[j])
            row[3 * j:3 * j + 3] = -2 * (q[i] - q[j])
            J.append(row)
        for sign, key in ((1.0, "min_alt"), (-1.0, "max_alt")):
            if P[key] is not None:
                for i in range(n):
                    row = np.zeros(4 * n)
                    row[3 * i + 2] = sign
                    J.append(row)
        return np.array(J)

    # ---------------------------------------------------------------- checks
    def kkt(self, x, active_tol=1e-6):
        """Stationarity residual (relative), multipliers and the active set at ``x``."""
        gf = self.grad(x)
        Je, Jg, gv = self.h_jac(x), self.g_jac(x), self.g(x)
        scale = np.maximum(np.linalg.norm(Jg, axis=1), 1e-12)
        active = gv / scale <= active_tol                   # distance-like slack
        A = np.hstack([Je.T, Jg[active].T])
        lo = np.r_[np.full(len(Je), -np.inf), np.zeros(int(active.sum()))]
        sol = lsq_linear(A, gf, bounds=(lo, np.full(A.shape[1], np.inf)), tol=1e-14,
                         lsmr_tol="auto", max_iter=10_000)
        resid = np.linalg.norm(A @ sol.x - gf) / np.linalg.norm(gf)
        return resid, sol.x[len(Je):], active

    def slsqp(self, x0):
        cons = [{"type": "eq", "fun": self.h, "jac": self.h_jac},
                {"type": "ineq", "fun": self.g, "jac": self.g_jac}]
        return minimize(self.f, x0, jac=self.grad, method="SLSQP", constraints=cons,
                        options={"ftol": 1e-12, "maxiter": 1000})

    def feasible(self, x, tol=1e-6):
        return bool(np.abs(self.h(x)).max() < tol and self.g(x).min() > -tol)


def ring_spec(n: int) -> dict:
    """``n`` drones on a ring payload (cables 1.0-1.5 m, 0.7 m apart at least), no cable
    clearance rows: a team solved SQP first (9-12 drones) whose safe distances bind."""
    spec = ring_team_data(n)
    spec["constraints"].update(cable_clearance=0.0, rotor_radius=0.0)
    spec["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.0],
                                      "rpy_deg": [4.0, -3.0, 10.0]}]}
    return spec


CASES = {
    "point_mass_ch8": ("point_mass_ch8.yaml", 0),
    "rigid_plate_4 waypoint 2": ("rigid_plate_4.yaml", 2),
    "ring of 10 (SQP first)": (10, 0),
}


@pytest.fixture(scope="module", params=list(CASES))
def case(request):
    name, k = CASES[request.param]
    if isinstance(name, int):
        spec = ring_spec(name)
        system = fo.system_from_dict(spec, source="<test ring>")
    else:
        spec = yaml.safe_load(open(DATA / name))
        system = fo.load_system(DATA / name)
    wp = spec["mission"]["waypoints"][k]
    R = hp.rot_rpy(wp.get("rpy_deg", [0, 0, 0]))
    solver = fo.FormationSolver(system, fo.SolverOptions(seed=0))
    starts, seed = 8, 11
    res = solver.solve(wp["position"], R, starts=starts, rng=np.random.default_rng(seed))
    assert res.success, res.message
    if isinstance(name, int):
        assert res.nlp_solver == "sqpmethod"     # the case covers the SQP-first path
    # the very initial points the solve drew, in order
    rng = np.random.default_rng(seed)
    x0s = [solver.random_start(rng, wp["position"], R) for _ in range(starts)]
    return Problem(spec, wp["position"], R), res, x0s


def test_ipopt_answer_satisfies_kkt_conditions(case):
    prob, res, _ = case
    x = np.concatenate([res.positions_m.ravel(), res.tensions_n])
    assert prob.f(x) == pytest.approx(res.cost_w, rel=1e-12)
    assert np.abs(prob.h(x)).max() < 1e-7 and prob.g(x).min() > -1e-7     # primal feasible
    resid, nu, active = prob.kkt(x)
    assert resid < 1e-6, resid                                              # stationary
    assert np.all(nu >= 0)                                                  # dual feasible
    assert active.any()        # a formation held by bounds: some inequality binds
    # the multipliers are needed: without the active inequalities, stationarity fails
    gf = prob.grad(x)
    Je = prob.h_jac(x)
    lam = np.linalg.lstsq(Je.T, gf, rcond=None)[0]
    assert np.linalg.norm(Je.T @ lam - gf) / np.linalg.norm(gf) > 1e-3


def test_kkt_check_rejects_a_feasible_non_optimal_formation(case):
    """The KKT residual can fail: the minimum of a different objective (other power
    coefficients, same constraints) is feasible here but not stationary, and costs more."""
    prob, res, _ = case
    spec = copy.deepcopy(prob.spec)
    for i, d in enumerate(spec["drones"]):
        d["power_coeff"] = [1.0, 3.0, 0.3, 2.0][i % 4]
    other = Problem(spec, prob.qL, prob.R)
    x = np.concatenate([res.positions_m.ravel(), res.tensions_n])
    y = other.slsqp(x)
    assert y.success and prob.feasible(y.x)
    assert prob.f(y.x) > res.cost_w * (1 + 1e-4)
    assert prob.kkt(y.x)[0] > 1e-3
    assert other.kkt(y.x)[0] < 1e-5          # ... while it is a KKT point of its own problem


def test_slsqp_with_exact_derivatives_finds_no_cheaper_formation(case):
    prob, res, x0s = case
    best = np.inf
    for x0 in x0s:
        s = prob.slsqp(x0)
        if s.success and prob.feasible(s.x):
            assert s.fun >= res.cost_w * (1 - 1e-7), (s.fun, res.cost_w)
            q, T, _ = prob.split(s.x)
            hp.assert_formation(prob.spec, prob.qL, prob.R, q, T, scale=100.0)
            best = min(best, s.fun)
    assert best == pytest.approx(res.cost_w, rel=1e-6)
    # from IPOPT's answer moved by up to 2 cm, SLSQP returns to the same cost
    rng = np.random.default_rng(0)
    x = np.concatenate([res.positions_m.ravel(), res.tensions_n])
    for _ in range(2):
        y = x + np.r_[rng.uniform(-0.02, 0.02, 3 * prob.n), np.zeros(prob.n)]
        s = prob.slsqp(y)
        assert s.success and prob.feasible(s.x)
        assert s.fun == pytest.approx(res.cost_w, rel=1e-7)
