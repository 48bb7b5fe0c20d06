"""The faster paths of ``certify`` for large blocks, each against a second method.

* the deflated Kronecker pencil of the delay margin against the companion linearisation
  (built here from the quadratic eigenproblem's definition);
* the block-by-block verdict (SCS first, Clarabel fallback) against the joint Clarabel problem,
  and its certificates re-checked here in numpy;
* the exact "decay rate alpha" limit taken on the plot's curve against the rightmost root at
  the limit (real part -alpha) and just below it.
"""

import numpy as np
import pytest
import scipy.linalg as sla

from lmi import (
    LmiProblem,
    certify,
    characteristic_roots,
    decompose,
    delay_margin,
    make_gains,
    verify_certificate,
)
from lmi._bessel_legendre import block_problems, blockwise_solve, sweep_solver_mode
from lmi._certify import _alpha_limit_on_grid, exact_alpha_margin
from lmi._exact import _kronecker_z
from lmi._threads import single_blas_thread


def _companion_z(A1, A2):
    """Unit-circle z of z^2 (A2 (x) I) + z (A1 (x) I + I (x) A1) + I (x) A2, companion form."""
    d = A1.shape[0]
    I, m = np.eye(d), d * d
    C2, C1, C0 = np.kron(A2, I), np.kron(A1, I) + np.kron(I, A1), np.kron(I, A2)
    L = np.block([[np.zeros((m, m)), np.eye(m)], [-C0, -C1]])
    B = np.block([[np.eye(m), np.zeros((m, m))], [np.zeros((m, m)), C2]])
    a, b = sla.eig(L, B, right=False, homogeneous_eigvals=True)
    fin = np.abs(b) > 1e-12 * np.maximum(np.abs(a), 1e-300)
    z = a[fin] / b[fin]
    return z[np.abs(np.abs(z) - 1) < 1e-6]


def test_deflated_pencil_finds_the_companion_forms_unit_circle_eigenvalues():
    rng = np.random.default_rng(11)
    found = 0
    for _ in range(60):
        d = int(rng.integers(2, 7))
        r = int(rng.integers(1, d + 1))  # every rank of A2, full rank included
        A1 = rng.normal(size=(d, d)) - 2 * np.eye(d)
        A2 = rng.normal(size=(d, r)) @ rng.normal(size=(r, d))
        z1, z2 = _kronecker_z(A1, A2), _companion_z(A1, A2)
        assert len(z1) == len(z2)
        if len(z1):
            D = np.abs(z1[:, None] - z2[None, :])
            assert D.min(axis=1).max() < 1e-8 and D.min(axis=0).max() < 1e-8
        found += len(z1)
    assert found > 50  # the comparison is not vacuous


def _seven():
    """Seven non-identical drones (three 14-state axis blocks, above the SCS threshold)."""
    rng = np.random.default_rng(3)
    n = 7
    W = np.zeros((n, n))
    for i in range(n):
        W[i, (i + 1) % n] = W[(i + 1) % n, i] = rng.uniform(0.7, 1.3)
    return make_gains(rng.uniform(2, 4, (n, 3)), rng.uniform(2.5, 4, (n, 3)),
                      [0.5, 0.4, 0.45], [0.35, 0.3, 0.3], delay_s=0.04,
                      masses_kg=rng.uniform(0.5, 0.8, n), graph=W)


@pytest.fixture(scope="module")
def seven():
    return _seven()


def test_blockwise_verdict_agrees_with_the_joint_clarabel_problem(seven):
    dec = decompose(seven)
    solvers, fast = sweep_solver_mode(dec)
    assert fast and {b.A1.shape[0] for b in dec.blocks} == {14}
    joint = LmiProblem(dec, "free", solvers=("CLARABEL",), dpp=False)
    for h, alpha in ((0.04, 0.5), (3.0, 0.5)):
        r = blockwise_solve(block_problems(dec, "theorem4", None, False, solvers, fast), h, alpha)
        j = joint.solve(h, alpha)
        assert r.success == j.success, (h, alpha)
        if r.success:  # every block's certificate checked again here
            assert len(r.P) == len(dec.blocks)
            for P, Q, b in zip(r.P, r.Q, dec.blocks):
                assert verify_certificate(P, Q, b.system(h), alpha).success
            assert r.margin == pytest.approx(j.margin, rel=0.05)


def test_blockwise_verdict_falls_back_to_clarabel(seven):
    """A first solver that fails on every block: Clarabel answers for every block."""
    dec = decompose(seven)
    probs = block_problems(dec, "theorem4", None, False, ("SCS",), True)
    for p in probs:
        p.problem.solvers = ("NOT_A_SOLVER",)
    r = blockwise_solve(probs, 0.04, 0.5)
    assert r.success and r.solver == "CLARABEL"
    assert [a[0] for a in r.attempts].count("NOT_A_SOLVER") == len(dec.blocks)
    none = blockwise_solve(probs, 0.04, 0.5, fallback=None)  # the memo: same SCS answers
    assert none.success  # the fallback's verified answers were kept for the sweeps


def test_alpha_limit_from_the_curve_is_where_the_root_reaches_minus_alpha():
    # the grid method does not depend on the block size: four drones, 8-state axis blocks
    rng = np.random.default_rng(5)
    g = make_gains(rng.uniform(2, 4, (4, 3)), rng.uniform(2.5, 4, (4, 3)), 0.5, 0.35, 0.04,
                   masses_kg=rng.uniform(0.5, 0.8, 4))
    dec = decompose(g)
    with single_blas_thread():  # as certify does (lmi._threads)
        _alpha_limit_checks(dec)


def _alpha_limit_checks(dec):
    re0 = max(characteristic_roots(b.A1, b.A2, 0.04).rightmost.real for b in dec.blocks)
    alpha = -re0 - 0.05  # holds at the given delay, fails at a larger one
    hs = np.linspace(0.0, 2.0, 11)
    re = [max(characteristic_roots(b.A1, b.A2, h).rightmost.real for b in dec.blocks)
          for h in hs]
    lim = _alpha_limit_on_grid(dec, alpha, hs, re)
    assert lim is not None and 0.04 < lim < 2.0

    def right(h):
        return max(characteristic_roots(b.A1, b.A2, h).rightmost.real for b in dec.blocks)

    assert right(lim) == pytest.approx(-alpha, abs=1e-6)
    assert right(0.999 * lim) < -alpha
    assert exact_alpha_margin(dec, alpha, 2.0, 2.0, 10) == pytest.approx(lim, rel=1e-6)
    assert _alpha_limit_on_grid(dec, 10.0, hs, re) == 0.0
    assert _alpha_limit_on_grid(dec, 0.01, hs, re) is None


def test_certify_large_blocks_bounds_stay_below_the_exact_answers(seven):
    c = certify(seven, alpha=0.5)
    dec = decompose(seven)
    assert c.success and c.lmi.verified and c.lmi_q_identity.verified
    exact = min(delay_margin(b.A1, b.A2).delay_s for b in dec.blocks)
    assert 0.04 <= c.lmi_margin_s <= c.lmi_margin_alpha0_s * (1 + 2e-2)
    assert c.lmi_margin_alpha0_s <= exact
    if c.exact_alpha_margin_s is not None:
        assert c.lmi_margin_s <= c.exact_alpha_margin_s
    assert 0.5 <= c.lmi_max_alpha < c.exact_decay_rate
    assert len(c.curve["delay_s"]) == 11
