"""Theorem 4 on a decomposition, and the sweeps (largest certified delay, largest decay rate).

:class:`LmiProblem` holds one cvxpy problem for all blocks of a :class:`Decomposition` with a
common margin t (the normalisation of :mod:`lmi._theorem4` per block; the full problem's optimal
margin is the minimum over blocks, so the common t equals it). The problem is written in DPP
form when every block is small (``Abar``, ``h e^{alpha h} Abar^T`` and ``h`` are cvxpy
Parameters, so the sweeps re-solve without re-compiling). For blocks larger than
``DPP_MAX_BLOCK`` the parametrised canonicalisation (a tensor of size params x variables) costs
far more than rebuilding, so the problem is rebuilt with constants at each solve.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from formation_opt.core import Status, bisect_largest, deprecated_alias, map_status

from ._structure import Decomposition
from ._theorem4 import (
    DEFAULT_RTOL,
    NORMALISED_LMI_STATUS,
    CertificateCheck,
    _no_answer_text,
    solve_theorem4,
    verify_certificate,
)

DPP_MAX_BLOCK = 8
LARGE_BLOCK = 30


@dataclass(frozen=True, eq=False)
class BlockLmiResult:
    """Theorem 4 on every block.

    Attributes
    ----------
    success : bool
        Solver success and every block's certificate verified in numpy.
    status : Status
        As :class:`~lmi._theorem4.LmiResult` (the worst block's when solved block by block).
    message : str
    margin : float
        Common optimal margin t* (minimum over blocks).
    solver, solver_status : str
    verifications : list of CertificateCheck
        One per block.
    P, Q : list of ndarray
        Per-block certificates (Q is the identity when fixed).
    delay_s, alpha : float
    solve_time_s : float
    attempts : list of (solver, raw status, error text)
    """

    success: bool
    status: Status
    message: str
    margin: float
    solver: str
    solver_status: str
    verifications: list
    P: list
    Q: list
    delay_s: float
    alpha: float
    solve_time_s: float
    attempts: list = field(default_factory=list)

    certified = deprecated_alias("success", "certified")
    seconds = deprecated_alias("solve_time_s", "seconds")

    @property
    def verified(self) -> bool:
        """Every block's numpy certificate check passed."""
        return bool(self.verifications) and all(v.success for v in self.verifications)

    def worst_verification(self) -> CertificateCheck | None:
        if not self.verifications:
            return None
        return max(self.verifications, key=lambda v: v.s_max_eig / v.s_scale)


class LmiProblem:
    """Normalised Theorem 4 LMI over all blocks of a decomposition (re-solvable).

    Parameters
    ----------
    decomposition : Decomposition
    q_mode : {"free", "identity"}
        Q a decision variable, or ``Q = I`` (the seed's choice).
    solvers : tuple of str, optional
        Tried in order. Default: Clarabel, then the SCS fallback; for blocks larger than
        ``LARGE_BLOCK`` SCS first (an interior-point method on a 2d x 2d LMI with d > 30 takes
        minutes: Clarabel needs ~18 s at d = 30, SCS ~6 s at d = 60), Clarabel as fallback.
    rtol : float
        Relative tolerance of the numpy verification.
    dpp : bool, optional
        Parametrise (compile once, re-solve fast: for sweeps). Default: when every block has
        at most ``DPP_MAX_BLOCK`` states; True forces it (cheap for one block of ~20 states:
        compiling it takes a fraction of a second). For a single solve, False is faster.
    warm_start : bool
        With ``dpp``: start SCS from the previous solution (consecutive bisection steps are
        close problems). The verdict is still the numpy check alone.
    scs_max_iters : int, optional
        Iteration cap of SCS (default: cvxpy's). An unconverged SCS answer is "not certified
        at this point", never a certificate.
    scs_eps : float, optional
        SCS's ``eps_abs`` = ``eps_rel`` (default: cvxpy's); a looser one stops sooner, and the
        numpy check still judges the answer.
    """

    def __init__(self, decomposition: Decomposition, q_mode: str = "free",
                 solvers: tuple[str, ...] | None = None, rtol: float = DEFAULT_RTOL,
                 dpp: bool | None = None, warm_start: bool = False,
                 scs_max_iters: int | None = None, scs_eps: float | None = None):
        if q_mode not in ("free", "identity"):
            raise ValueError("q_mode must be 'free' or 'identity'")
        self.decomposition = decomposition
        self.blocks = decomposition.blocks
        self.q_mode = q_mode
        big = max(b.A1.shape[0] for b in self.blocks) > LARGE_BLOCK
        self.solvers = solvers or (("SCS", "CLARABEL") if big else ("CLARABEL", "SCS"))
        self.rtol = rtol
        self._built = None
        small = max(b.A1.shape[0] for b in self.blocks) <= DPP_MAX_BLOCK
        self.dpp = small if dpp is None else bool(dpp)
        self.warm_start = bool(warm_start)
        self.scs_max_iters = scs_max_iters
        self.scs_eps = scs_eps

    def _build(self, values=None):
        """Build the problem; with ``values = (h, [Abar], [B])`` use constants (no DPP)."""
        import cvxpy as cp

        if values is None:
            hpar = cp.Parameter(nonneg=True)
        else:
            hpar = values[0]
        t = cp.Variable()
        cons = []
        Ps, Qs, Ab, Bb = [], [], [], []
        for idx, b in enumerate(self.blocks):
            k = b.A1.shape[0]
            Ik = np.eye(k)
            P = cp.Variable((k, k), symmetric=True)
            if values is None:
                A = cp.Parameter((k, k))
                B = cp.Parameter((k, k))
            else:
                A, B = values[1][idx], values[2][idx]
            cons += [P >> t * Ik]
            if self.q_mode == "free":
                Q = cp.Variable((k, k), symmetric=True)
                cons += [P << Ik, Q >> t * Ik, Q << Ik]
                hQ = hpar * Q
            else:
                Q = None
                hQ = hpar * Ik
            top = A.T @ P + P @ A
            off = B @ P @ b.A2
            S = cp.bmat([[top + hQ, off], [off.T, -hQ]])
            cons.append(0.5 * (S + S.T) << -t * np.eye(2 * k))
            Ps.append(P)
            Qs.append(Q)
            Ab.append(A)
            Bb.append(B)
        prob = cp.Problem(cp.Maximize(t), cons)
        self._built = (prob, t, hpar, Ps, Qs, Ab, Bb)

    def solve(self, delay_s: float, alpha: float) -> BlockLmiResult:
        """Solve at delay ``h`` and decay rate ``alpha`` (statuses, never exceptions)."""
        import cvxpy as cp

        t0 = time.perf_counter()
        h = float(delay_s)
        if h == 0:
            return self._solve_each(h, alpha, t0)
        e = math.exp(alpha * h)
        abars = [b.A1 + alpha * np.eye(b.A1.shape[0]) + b.A2 * e for b in self.blocks]
        bs = [(h * e) * a.T for a in abars]
        if not self.dpp:
            self._build((h, abars, bs))
        elif self._built is None:
            self._build()
        prob, t, hpar, Ps, Qs, Ab, Bb = self._built
        if self.dpp:
            hpar.value = h
            for A, B, a, bb in zip(Ab, Bb, abars, bs):
                A.value = a
                B.value = bb
        attempts = []
        got = None
        for name in self.solvers:
            try:
                opts = {}
                if name == "SCS":
                    opts["warm_start"] = self.warm_start and self.dpp
                    if self.scs_max_iters:
                        opts["max_iters"] = int(self.scs_max_iters)
                    if self.scs_eps:
                        opts["eps_abs"] = opts["eps_rel"] = float(self.scs_eps)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    prob.solve(solver=name, **opts)
                raw = prob.status
                status = map_status(NORMALISED_LMI_STATUS, raw, name)
            except (cp.error.SolverError, ValueError, OverflowError) as exc:  # NaN/inf data too
                attempts.append((name, "solver_error", str(exc).splitlines()[0] if str(exc) else ""))
                got = got or (name, "solver_error", Status.NUMERICAL_ERROR, None, None, float("nan"))
                continue
            attempts.append((name, raw, ""))
            if not status.success or t.value is None:
                got = got or (name, raw, status, None, None, float("nan"))
                continue
            Pn = [np.array(P.value) for P in Ps]
            Qn = [np.array(Q.value) if Q is not None else np.eye(b.A1.shape[0])
                  for Q, b in zip(Qs, self.blocks)]
            got = (name, raw, status, Pn, Qn, float(t.value))
            vers = self._verify(Pn, Qn, h, alpha)
            if all(v.success for v in vers) or float(t.value) <= 0:
                break
        return self._finish(got, h, alpha, t0, attempts)

    def _verify(self, Pn, Qn, h, alpha):
        return [verify_certificate(P, Q, b.system(h), alpha, self.rtol)
                for P, Q, b in zip(Pn, Qn, self.blocks)]

    def _finish(self, got, h, alpha, t0, attempts) -> BlockLmiResult:
        name, raw, status, Pn, Qn, tval = got
        secs = time.perf_counter() - t0
        if Pn is None:
            return BlockLmiResult(False, status, _no_answer_text(name, raw), tval, name, raw, [],
                                  [], [], h, alpha, secs, attempts)
        vers = self._verify(Pn, Qn, h, alpha)
        ok = all(v.success for v in vers)
        thresh = 1e-7 * (1.0 if self.q_mode == "free" else max(h, 1e-12))
        if ok:
            final, msg = status, "certificate verified in numpy"
        elif tval <= thresh:
            final, msg = Status.INFEASIBLE, (f"no certificate: optimal margin t* = {tval:.3g} is "
                                             "zero to solver precision")
        else:
            final = Status.VERIFICATION_FAILED
            w = max(vers, key=lambda v: v.s_max_eig / v.s_scale)
            msg = f"solver margin t* = {tval:.3g} but numpy check failed (max eig S* = {w.s_max_eig:.3g})"
        return BlockLmiResult(ok, final, msg, tval, name, raw, vers, Pn, Qn, h, alpha, secs, attempts)

    def _solve_each(self, h, alpha, t0) -> BlockLmiResult:
        """``h = 0``: the Lyapunov LMI per block (the generic solver handles it)."""
        res = [solve_theorem4(b.system(h), alpha, Q=None if self.q_mode == "free" else "identity",
                              solvers=self.solvers, rtol=self.rtol) for b in self.blocks]
        worst = min(res, key=lambda r: (r.success, r.margin if np.isfinite(r.margin) else -np.inf))
        vers = [r.verification for r in res if r.verification is not None]
        ok = all(r.success for r in res)
        return BlockLmiResult(ok, worst.status, worst.message, float(min(r.margin for r in res)),
                              worst.solver, worst.solver_status, vers, [r.P for r in res],
                              [r.Q for r in res], h, alpha, time.perf_counter() - t0,
                              [a for r in res for a in r.attempts])


def lmi_delay_margin(problem: LmiProblem, alpha: float, *, h_start: float = 0.01,
                     h_cap: float | None = None, rel_tol: float = 1e-3,
                     progress: bool = False) -> float:
    """Largest delay the LMI certifies at decay rate ``alpha`` (bisection on the verdict).

    Parameters
    ----------
    problem : LmiProblem
    alpha : float
    h_start : float
        First delay tried; doubled until the LMI fails (or ``h_cap``).
    h_cap : float, optional
        Upper bound of the search, e.g. the exact delay margin (the LMI cannot certify beyond
        it). Default 100 s.
    rel_tol : float
        Relative width of the final bracket.
    progress : bool
        Show a tqdm bar.

    Returns
    -------
    float
        0 when not even ``h -> 0`` is certified; ``h_cap`` if everything up to it is.
    """
    ok = lambda h: problem.solve(h, alpha).success  # noqa: E731
    return _sweep(ok, h_start, 100.0 if h_cap is None else h_cap, rel_tol, progress,
                  f"LMI delay margin (alpha={alpha:g})")


def lmi_max_alpha(problem: LmiProblem, delay_s: float, *, alpha_cap: float,
                  rel_tol: float = 1e-3, progress: bool = False, alpha_start: float = 0.0,
                  cap_fails: bool = False) -> float:
    """Largest decay rate the LMI certifies at delay ``delay_s`` (bisection on the verdict).

    ``alpha_cap`` bounds the search: the exact decay rate ``-Re(rightmost root)`` is a valid cap
    (the LMI cannot certify more). ``alpha_start``: the lower end of the bracket (solved first:
    0 when not certified there either); ``cap_fails``: the cap is known not to be certifiable
    (e.g. it is the exact decay rate), so it is not solved.
    """
    ok = lambda a: problem.solve(delay_s, a).success  # noqa: E731
    return _sweep(ok, alpha_start, alpha_cap, rel_tol, progress,
                  f"LMI decay rate (h={delay_s:g} s)", grow=False, cap_fails=cap_fails)


def _sweep(ok, start: float, cap: float, rel_tol: float, progress: bool, desc: str,
           grow: bool = True, cap_fails: bool = False) -> float:
    from formation_opt.core import Progress  # tqdm on a terminal, plain lines in a log

    bar = Progress(f"certify: {desc}", 12, enabled=progress, unit="LMI solves") \
        if progress else None
    step = None if bar is None else (lambda: bar.update(1))
    # LMI feasibility is a yes/no verdict, not a continuous function: brentq does not apply,
    # so the bracket found by doubling is refined with the shared predicate bisection
    try:
        if grow:
            lo, hi = 0.0, None
            x = min(start, cap)
            while True:
                if bar is not None:
                    bar.update(1)
                if ok(x):
                    lo = x
                    if x >= cap:
                        return cap
                    x = min(2 * x, cap)
                else:
                    hi = x
                    break
            if lo == 0.0:
                lo_ok = ok(1e-6 * start)
                if not lo_ok:
                    return 0.0
                lo = 1e-6 * start
            return bisect_largest(ok, lo, hi, rtol=rel_tol, on_step=step)[0]
        if not cap_fails and ok(cap):
            return cap
        lo = start
        if not ok(max(lo, 1e-9)):
            if lo <= 0 or not ok(1e-9):
                return 0.0
            lo = 1e-9
        return bisect_largest(ok, lo, cap, rtol=rel_tol, on_step=step)[0]
    finally:
        if bar is not None:
            bar.close()
