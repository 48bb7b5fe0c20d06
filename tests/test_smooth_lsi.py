"""The dynamic step's numerical pieces against independent methods.

- ``_lsi`` (least squares with linear inequalities, Lawson-Hanson via NNLS) against cvxpy
  (Clarabel) on random problems, including one whose fit matrix is rank deficient;
- ``PosePath.rotation`` (Rodrigues) against scipy's Slerp of the two end orientations.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from formation_opt.trajectory._polynomial import PosePath
from formation_opt.trajectory._smooth import _lsi


@pytest.mark.parametrize("seed, rank_deficient", [(0, False), (1, False), (2, True)])
def test_lsi_matches_cvxpy(seed, rank_deficient):
    cp = pytest.importorskip("cvxpy")
    rng = np.random.default_rng(seed)
    m, k, nl, nc = 9, 5, 3, 40
    A_small = rng.normal(size=(m, k))
    if rank_deficient:
        A_small[:, -1] = A_small[:, 0] + A_small[:, 1]
    y = rng.normal(size=m * nl)
    C = rng.normal(size=(nc, k * nl))
    x_free = np.linalg.lstsq(np.kron(A_small, np.eye(nl)), y, rcond=None)[0]
    x_feas = x_free + rng.normal(size=k * nl)       # feasible by construction, away from the
    d = C @ x_feas - rng.uniform(0.0, 0.3, nc)       # free fit: some constraints are active
    assert (C @ x_free < d).sum() >= 3              # the free fit breaks some of them
    x_ref = np.zeros(k * nl)
    ridge = 1e-3
    x = _lsi(A_small, y, C, d, x_ref, ridge=ridge)
    assert x is not None
    # the same problem, written out independently
    A = np.kron(A_small, np.eye(nl))
    rho = ridge * np.linalg.norm(A_small, 2)
    z = cp.Variable(k * nl)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(A @ z - y) + rho ** 2 * cp.sum_squares(z - x_ref)),
                      [C @ z >= d])
    prob.solve(solver=cp.CLARABEL)
    assert prob.status == "optimal"
    assert (C @ x - d).min() > -1e-8
    obj = lambda v: float(np.sum((A @ v - y) ** 2) + rho ** 2 * np.sum((v - x_ref) ** 2))  # noqa: E731
    assert obj(x) == pytest.approx(prob.value, rel=1e-6, abs=1e-8)
    assert np.abs(x - z.value).max() < 1e-4 * (1 + np.abs(x).max())


def test_lsi_infeasible_is_none():
    A_small = np.eye(2)
    C = np.array([[1.0, 0.0], [-1.0, 0.0]])          # x0 >= 1 and x0 <= -1
    assert _lsi(A_small, np.zeros(2), C, np.array([1.0, 1.0]), np.zeros(2)) is None


def test_pose_rotation_is_slerp():
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 23)
    for _ in range(5):
        R0, R1 = Rotation.random(2, random_state=rng).as_matrix()
        path = PosePath.between(np.zeros(3), R0, np.ones(3), R1)
        ref = Slerp([0.0, 1.0], Rotation.from_matrix([R0, R1]))(s).as_matrix()
        assert np.abs(path.rotation(s) - ref).max() < 1e-12
    path = PosePath.between(np.zeros(3), R0, np.ones(3), R0)
    assert np.abs(path.rotation(s) - R0).max() < 1e-15
