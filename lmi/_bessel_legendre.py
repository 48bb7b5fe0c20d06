"""Less conservative delay LMIs: the Bessel-Legendre hierarchy (Jensen, Wirtinger, order N).

References
----------
* A. Seuret, F. Gouaisbaut, "Wirtinger-based integral inequality: application to time-delay
  systems", Automatica 49(9), 2013 (Theorem 5: the augmented functional with ``int x``).
* A. Seuret, F. Gouaisbaut, "Hierarchy of LMI conditions for the stability analysis of
  time-delay systems", Systems & Control Letters 81, 2015 (Theorem 3: order N; N = 0 is the
  Jensen-based condition, N = 1 the Wirtinger-based one).

System ``x' = A x + A_d x(t - h)``. With the decay rate alpha the exponential transformation
``z = e^{alpha t} x`` gives ``z' = (A1 + alpha I) z + e^{alpha h} A2 z(t - h)`` *exactly* (every
characteristic root moves right by alpha), so stability of the transformed system is
exponential stability of the original with decay rate alpha; the LMI below is applied to
``A = A1 + alpha I``, ``A_d = e^{alpha h} A2``.

The condition (derived in this module's terms)
----------------------------------------------
Shifted Legendre polynomials on ``u in [0, 1]``: ``L_k(1) = 1``, ``L_k(0) = (-1)^k``,
``int_0^1 L_j L_k du = delta_jk / (2k + 1)``, ``L_k' = sum_{j<k, k-j odd} 2 (2j+1) L_j``.
``Omega_k(t) = int_0^1 L_k(u) x(t - h + h u) du``.

* Functional: ``V = xi^T P xi + int_{t-h}^t x^T S x + h int_{t-h}^t (h - t + s) x'^T R x' ds``,
  ``xi = [x; h Omega_0; ...; h Omega_{N-1}]`` (``(N+1) n``).
* ``d/dt (h Omega_k) = Gamma_k zeta`` with ``Gamma_k = e_x - (-1)^k e_d - sum_{j<k, k-j odd}
  2 (2j+1) e_{Omega_j}`` in ``zeta = [x(t); x(t-h); Omega_0; ...; Omega_{N-1}]`` (``(N+2) n``);
  integrating by parts, ``h int_0^1 L_k(u) x'(t-h+hu) du = Gamma_k zeta`` as well.
* Bessel's inequality: ``h int_{t-h}^t x'^T R x' >= sum_{k=0}^N (2k+1) (Gamma_k zeta)^T R
  (Gamma_k zeta)``. Hence ``V' <= zeta^T Phi zeta`` with::

      Phi = He(G^T P H) + e_x^T S e_x - e_d^T S e_d + h^2 e_a^T R e_a
            - sum_{k=0}^N (2k+1) Gamma_k^T R Gamma_k,
      G = [e_x; h e_{Omega_0}; ...; h e_{Omega_{N-1}}],   H = [e_a; Gamma_0; ...; Gamma_{N-1}],
      e_a = A e_x + A_d e_d  (so that x' = e_a zeta).

* Positivity: ``P > 0`` (the published Theorem 3 of the 2015 paper, whose maximal delays the
  tests reproduce), or, with ``relaxed_positivity=True``, only
  ``P_h = P + (1/h) diag(0, S, 3 S, ..., (2N - 1) S) > 0`` (Bessel on the S term gives
  ``V >= xi^T P_h xi``; slightly less conservative: N = 2 certifies 6.1689 instead of 6.1663
  on the classic benchmark, still below the exact 6.1726).

``P > 0`` (or ``P_h > 0``), ``S > 0``, ``R > 0``, ``Phi < 0`` prove asymptotic stability of the transformed
system (``V' <= -eps |x|^2``, ``V >= eps |x|^2``), i.e. decay rate alpha of the original.

Normalisation (as for Theorem 4: never a bare feasibility problem)::

    maximise t  s.t.  t I <= P <= I (or P_h),  t I <= S <= I,  t I <= R <= I,  Phi <= -t I

bounded, always feasible (t = 0 with all variables zero), invariant under orthogonal changes of
coordinates (so the axis / modal reductions of :mod:`lmi._structure` are exact, by the same
group-averaging argument: every term is a congruence in ``P, S, R``), and ``t* > 0`` iff the
strict LMI is feasible. As everywhere in lmi, ``t* > 0`` proves nothing by itself: a result
counts only after :func:`verify_bessel_legendre` rebuilds ``P_h`` and ``Phi`` in numpy from the
returned variables and confirms the signs with a relative tolerance ``BL_RTOL = 1e-9`` (the
symmetric eigenvalue routine's backward error is ~1e-16 of the norm, so this still leaves seven
orders of magnitude; with Theorem 4's 1e-8 the last ~1e-3 s before the LMI's true limit would be
lost on the benchmark, where the published values are the limits to printed precision).
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from formation_opt.core import CVXPY_STATUS, Status, map_status

from ._matrices import DelaySystem
from ._structure import Decomposition
from ._theorem4 import CertificateCheck

METHODS = ("theorem4", "wirtinger", "bessel-legendre")
DEFAULT_BL_ORDER = 2
BL_RTOL = 1e-9


def parse_method(text: str) -> tuple[str, int | None]:
    """``"theorem4" | "jensen" | "wirtinger" | "bessel-legendre[:N]"`` -> ``(method, order)``.

    ``jensen`` is Bessel-Legendre of order 0 and ``wirtinger`` of order 1; ``order`` is None for
    Theorem 4. Raises ValueError on anything else.
    """
    s = str(text).strip().lower()
    if s in ("theorem4", "theorem-4", "thm4"):
        return "theorem4", None
    if s == "jensen":
        return "bessel-legendre", 0
    if s == "wirtinger":
        return "wirtinger", 1
    name, _, order = s.partition(":")
    if name in ("bessel-legendre", "bl"):
        if not order:
            return "bessel-legendre", DEFAULT_BL_ORDER
        if not order.isdigit() or int(order) > 8:
            raise ValueError(f"expected bessel-legendre:N with an integer 0 <= N <= 8, got {text!r}")
        return "bessel-legendre", int(order)
    raise ValueError(f"expected theorem4, jensen, wirtinger or bessel-legendre[:N], got {text!r}")


def method_label(method: str, order: int | None) -> str:
    if method == "theorem4":
        return "Theorem 4 (thesis eq. 7.2)"
    if order == 0:
        return "Jensen (Bessel-Legendre N = 0)"
    if order == 1:
        return "Wirtinger (Seuret & Gouaisbaut 2013; Bessel-Legendre N = 1)"
    return f"Bessel-Legendre N = {order} (Seuret & Gouaisbaut 2015)"


def _selectors(N: int, n: int, h: float, A: np.ndarray, Ad: np.ndarray):
    """``(G, H, Gammas, e_x, e_d, e_a)`` of the module docstring (numpy, constant data)."""
    m = (N + 2) * n
    I = np.eye(n)

    def e(k):  # block k of zeta: 0 = x, 1 = x(t-h), 2 + j = Omega_j
        E = np.zeros((n, m))
        E[:, k * n:(k + 1) * n] = I
        return E

    ex, ed = e(0), e(1)
    ea = A @ ex + Ad @ ed
    gam = []
    for k in range(N + 1):
        g = ex - (-1) ** k * ed
        for j in range(k):
            if (k - j) % 2 == 1:
                g = g - 2 * (2 * j + 1) * e(2 + j)
        gam.append(g)
    G = np.vstack([ex] + [h * e(2 + j) for j in range(N)])
    H = np.vstack([ea] + gam[:N])
    return G, H, gam, ex, ed, ea


def phi_matrix(P, S, R, A, Ad, h: float, N: int) -> np.ndarray:
    """``Phi`` of the module docstring (numpy), shape ``((N+2) n, (N+2) n)``."""
    n = A.shape[0]
    G, H, gam, ex, ed, ea = _selectors(N, n, h, A, Ad)
    M = G.T @ P @ H
    Phi = M + M.T + ex.T @ S @ ex - ed.T @ S @ ed + h * h * ea.T @ R @ ea
    for k, g in enumerate(gam):
        Phi -= (2 * k + 1) * g.T @ R @ g
    return 0.5 * (Phi + Phi.T)


def p_h(P, S, h: float, N: int) -> np.ndarray:
    """``P_h = P + (1/h) diag(0, S, 3S, ..., (2N-1) S)`` (numpy)."""
    n = S.shape[0]
    D = np.zeros(((N + 1) * n, (N + 1) * n))
    for j in range(N):
        D[(j + 1) * n:(j + 2) * n, (j + 1) * n:(j + 2) * n] = (2 * j + 1) * S / h
    out = P + D
    return 0.5 * (out + out.T)


def phi_maps(A, Ad, h: float, N: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(C_P, C_S, C_R)`` with ``vec(Phi) = C_P vec(P) + C_S vec(S) + C_R vec(R)``.

    Column-major ``vec``; ``vec(X M Y) = (Y^T (x) X) vec(M)``. Used to write the LMI with the
    data as cvxpy Parameters (compiled once, re-solved fast on a sweep).
    """
    n = A.shape[0]
    G, H, gam, ex, ed, ea = _selectors(N, n, h, A, Ad)
    CP = np.kron(H.T, G.T) + np.kron(G.T, H.T)
    CS = np.kron(ex.T, ex.T) - np.kron(ed.T, ed.T)
    CR = (h * h) * np.kron(ea.T, ea.T)
    for k, g in enumerate(gam):
        CR -= (2 * k + 1) * np.kron(g.T, g.T)
    return CP, CS, CR


def transformed(system: DelaySystem, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """``(A1 + alpha I, e^{alpha h} A2)``: the exponential transformation."""
    d = system.dim
    return system.A1 + alpha * np.eye(d), math.exp(alpha * system.delay_s) * system.A2


def verify_bessel_legendre(P, S, R, system: DelaySystem, alpha: float, N: int,
                           rtol: float = BL_RTOL, relaxed_positivity: bool = False
                           ) -> CertificateCheck:
    """numpy check of a Bessel-Legendre certificate of order N at ``system.delay_s > 0``.

    Returns a :class:`~lmi.CertificateCheck` whose ``p_min_eig`` is that of ``P`` (``P_h`` when
    ``relaxed_positivity``), ``q_min_eig``
    the smaller of ``lambda_min(S)``, ``lambda_min(R)`` and ``s_max_eig`` that of ``Phi``.
    """
    h = system.delay_s
    if h <= 0:
        raise ValueError("the Bessel-Legendre condition needs a delay h > 0")
    A, Ad = transformed(system, alpha)
    P, S, R = (0.5 * (np.asarray(X, float) + np.asarray(X, float).T) for X in (P, S, R))
    ep = np.linalg.eigvalsh(p_h(P, S, h, N) if relaxed_positivity else P)
    es_ = np.linalg.eigvalsh(S)
    er = np.linalg.eigvalsh(R)
    ephi = np.linalg.eigvalsh(phi_matrix(P, S, R, A, Ad, h, N))
    scale = float(max(abs(ephi).max(), 1e-300))
    q_ok = bool(es_.min() > rtol * max(abs(es_).max(), 1e-300)
                and er.min() > rtol * max(abs(er).max(), 1e-300))
    return CertificateCheck.from_eigenvalues(
        float(ep.min()), float(min(es_.min(), er.min())), float(ephi.max()), scale, rtol,
        bool(ep.min() > rtol * max(abs(ep).max(), 1e-300)), q_ok, bool(ephi.max() < -rtol * scale))


class BesselLegendreProblem:
    """The normalised order-N condition over all blocks of a decomposition (common margin t).

    Same interface as :class:`lmi.LmiProblem`: ``solve(delay_s, alpha)`` returns a
    :class:`lmi.BlockLmiResult` whose ``P`` holds each block's ``P`` and ``Q`` each block's
    ``(S, R)``. Rebuilt with constant data at every solve (the data are products of h, alpha
    and the matrices, which cvxpy's DPP cannot parametrise). At ``h = 0`` the condition is the
    Lyapunov LMI of ``A1 + A2 + alpha I``, solved through Theorem 4's ``h = 0`` path.

    Parameters
    ----------
    decomposition : Decomposition
    order : int
        N >= 0 (0 Jensen, 1 Wirtinger).
    solvers : tuple of str, optional
        Default Clarabel then SCS; SCS first when the largest LMI exceeds ``LARGE_LMI`` rows.
    rtol : float
    relaxed_positivity : bool
        ``P_h > 0`` instead of the published ``P > 0`` (module docstring).
    """

    LARGE_LMI = 90
    DPP_MAX_BLOCK = 8
    q_mode = "free"

    def __init__(self, decomposition: Decomposition, order: int = DEFAULT_BL_ORDER,
                 solvers: tuple[str, ...] | None = None, rtol: float = BL_RTOL,
                 relaxed_positivity: bool = False):
        if order < 0:
            raise ValueError("order must be >= 0")
        self.decomposition = decomposition
        self.blocks = decomposition.blocks
        self.order = int(order)
        big = max(b.A1.shape[0] for b in self.blocks) * (order + 2) > self.LARGE_LMI
        self.solvers = solvers or (("SCS", "CLARABEL") if big else ("CLARABEL", "SCS"))
        self.rtol = rtol
        self.relaxed = bool(relaxed_positivity)
        self.dpp = max(b.A1.shape[0] for b in self.blocks) <= self.DPP_MAX_BLOCK
        self._dpp_built = None

    def _build_dpp(self):
        """The parametrised problem: ``vec(Phi)`` through the Parameter maps of :func:`phi_maps`."""
        import cvxpy as cp

        N = self.order
        t = cp.Variable()
        inv_h = cp.Parameter(nonneg=True)
        cons, Ps, Ss, Rs, pars = [], [], [], [], []
        for b in self.blocks:
            n = b.A1.shape[0]
            p, m = (N + 1) * n, (N + 2) * n
            P = cp.Variable((p, p), symmetric=True)
            S = cp.Variable((n, n), symmetric=True)
            R = cp.Variable((n, n), symmetric=True)
            CP, CS, CR = (cp.Parameter((m * m, p * p)), cp.Parameter((m * m, n * n)),
                          cp.Parameter((m * m, n * n)))
            vphi = CP @ cp.vec(P, order="F") + CS @ cp.vec(S, order="F") + CR @ cp.vec(R, order="F")
            Phi = cp.reshape(vphi, (m, m), order="F")
            if self.relaxed:
                D = [[np.zeros((n, n)) if i != j or i == 0 else (2 * i - 1) * S
                      for j in range(N + 1)] for i in range(N + 1)]
                Ph = P + inv_h * cp.bmat(D) if N > 0 else P
            else:
                Ph = P
            Ik, In = np.eye(p), np.eye(n)
            cons += [0.5 * (Ph + Ph.T) >> t * Ik, 0.5 * (Ph + Ph.T) << Ik,
                     S >> t * In, S << In, R >> t * In, R << In,
                     0.5 * (Phi + Phi.T) << -t * np.eye(m)]
            Ps.append(P)
            Ss.append(S)
            Rs.append(R)
            pars.append((CP, CS, CR))
        self._dpp_built = (cp.Problem(cp.Maximize(t), cons), t, Ps, Ss, Rs, pars, inv_h)

    def _build(self, h: float, alpha: float):
        if self.dpp:
            if self._dpp_built is None:
                self._build_dpp()
            prob, t, Ps, Ss, Rs, pars, inv_h = self._dpp_built
            inv_h.value = 1.0 / h
            e = math.exp(alpha * h)
            for b, (CP, CS, CR) in zip(self.blocks, pars):
                n = b.A1.shape[0]
                CP.value, CS.value, CR.value = phi_maps(b.A1 + alpha * np.eye(n), e * b.A2, h,
                                                        self.order)
            return prob, t, Ps, Ss, Rs
        return self._build_constant(h, alpha)

    def _build_constant(self, h: float, alpha: float):
        import cvxpy as cp

        N = self.order
        t = cp.Variable()
        cons, Ps, Ss, Rs = [], [], [], []
        e = math.exp(alpha * h)
        for b in self.blocks:
            n = b.A1.shape[0]
            A = b.A1 + alpha * np.eye(n)
            Ad = e * b.A2
            G, H, gam, ex, ed, ea = _selectors(N, n, h, A, Ad)
            P = cp.Variable(((N + 1) * n, (N + 1) * n), symmetric=True)
            S = cp.Variable((n, n), symmetric=True)
            R = cp.Variable((n, n), symmetric=True)
            M = G.T @ P @ H
            Phi = M + M.T + ex.T @ S @ ex - ed.T @ S @ ed + (h * h) * (ea.T @ R @ ea)
            for k, g in enumerate(gam):
                Phi = Phi - (2 * k + 1) * (g.T @ R @ g)
            blocks_d = [[None] * (N + 1) for _ in range(N + 1)]
            for i in range(N + 1):
                for j in range(N + 1):
                    if i == j and i > 0:
                        blocks_d[i][j] = ((2 * i - 1) / h) * S
                    else:
                        blocks_d[i][j] = np.zeros((n, n))
            Ph = P + cp.bmat(blocks_d) if self.relaxed else P
            Ik, In = np.eye((N + 1) * n), np.eye(n)
            cons += [0.5 * (Ph + Ph.T) >> t * Ik, 0.5 * (Ph + Ph.T) << Ik,
                     S >> t * In, S << In, R >> t * In, R << In,
                     0.5 * (Phi + Phi.T) << -t * np.eye((N + 2) * n)]
            Ps.append(P)
            Ss.append(S)
            Rs.append(R)
        return cp.Problem(cp.Maximize(t), cons), t, Ps, Ss, Rs

    def verify(self, Pn, SRn, h: float, alpha: float) -> list:
        return [verify_bessel_legendre(P, S, R, b.system(h), alpha, self.order, self.rtol,
                                       self.relaxed)
                for P, (S, R), b in zip(Pn, SRn, self.blocks)]

    def solve(self, delay_s: float, alpha: float):
        """Solve at delay ``h`` and decay rate ``alpha`` (statuses, never exceptions)."""
        import cvxpy as cp

        from ._solve import BlockLmiResult, LmiProblem

        h = float(delay_s)
        if h == 0:
            return LmiProblem(self.decomposition, "free", solvers=self.solvers, rtol=self.rtol,
                              dpp=False).solve(0.0, alpha)
        t0 = time.perf_counter()
        prob, t, Ps, Ss, Rs = self._build(h, alpha)
        attempts, got = [], None
        for name in self.solvers:
            try:
                with warnings.catch_warnings():  # "solution may be inaccurate": we verify anyway
                    warnings.simplefilter("ignore")
                    prob.solve(solver=name)
                raw = prob.status
                status = map_status(CVXPY_STATUS, raw, name)
            except (cp.error.SolverError, ValueError, OverflowError) as exc:
                attempts.append((name, "solver_error", str(exc).splitlines()[0] if str(exc) else ""))
                got = got or (name, "solver_error", Status.NUMERICAL_ERROR, None, None, float("nan"))
                continue
            attempts.append((name, raw, ""))
            if t.value is None or any(P.value is None for P in Ps):
                got = got or (name, raw, status, None, None, float("nan"))
                continue
            # optimal_inaccurate (Clarabel near the boundary) is not trusted either way: the
            # numpy check below is the only judge.
            Pn = [np.array(P.value) for P in Ps]
            SRn = [(np.array(S.value), np.array(R.value)) for S, R in zip(Ss, Rs)]
            vers = self.verify(Pn, SRn, h, alpha)
            got = (name, raw, status, Pn, SRn, float(t.value), vers)
            if all(v.success for v in vers) or (status.success and float(t.value) <= 0):
                break
        secs = time.perf_counter() - t0
        if got is None or got[3] is None:
            name, raw, status = (got[:3] if got else (self.solvers[-1], "solver_error",
                                                      Status.NUMERICAL_ERROR))
            return BlockLmiResult(False, status, f"{name} returned {raw}", float("nan"), name, raw,
                                  [], [], [], h, alpha, secs, attempts)
        name, raw, status, Pn, SRn, tval, vers = got
        ok = all(v.success for v in vers)
        if ok:
            final, msg = status, f"certificate verified in numpy (solver status {raw})"
        elif tval <= 1e-7:
            final, msg = Status.INFEASIBLE, (f"no certificate: optimal margin t* = {tval:.3g} is "
                                             "zero to solver precision")
        else:
            final = Status.VERIFICATION_FAILED
            w = max(vers, key=lambda v: v.s_max_eig / v.s_scale)
            msg = (f"solver margin t* = {tval:.3g} ({raw}) but numpy check failed "
                   f"(max eig Phi = {w.s_max_eig:.3g})")
        return BlockLmiResult(ok, final, msg, tval, name, raw, vers, Pn, SRn, h, alpha, secs,
                              attempts)


def make_problem(decomposition: Decomposition, method: str = "theorem4", order: int | None = None,
                 *, dpp: bool | None = None, solvers: tuple[str, ...] | None = None):
    """The re-solvable problem of a method: :class:`lmi.LmiProblem` (Theorem 4, Q free) or
    :class:`BesselLegendreProblem` (``wirtinger`` = order 1, ``bessel-legendre`` = order N)."""
    from ._solve import LmiProblem

    if method == "theorem4":
        return LmiProblem(decomposition, "free", solvers=solvers, dpp=dpp)
    if method == "wirtinger":
        return BesselLegendreProblem(decomposition, 1, solvers=solvers)
    if method == "bessel-legendre":
        return BesselLegendreProblem(decomposition, DEFAULT_BL_ORDER if order is None else order,
                                     solvers=solvers)
    raise ValueError(f"unknown method {method!r}")


def best_method(decomposition: Decomposition) -> tuple[str, int | None]:
    """The least conservative method affordable at this decomposition's largest block.

    Interior-point time grows like the LMI's size to the 5th-6th power, and the hierarchy's LMI
    has ``(N + 2) k`` rows for a k-state block: order 3 up to k = 4 (the 2x2 axis-mode blocks),
    order 2 up to k = 8 (the 6x6 modes, the axis blocks of up to four drones), Wirtinger
    (order 1) up to k = 12, Theorem 4 above (Wirtinger at k = 20 takes ~10x Theorem 4's time:
    tens of seconds per Clarabel solve on a loaded 2-core machine).
    """
    k = max(b.A1.shape[0] for b in decomposition.blocks)
    if k <= 4:
        return "bessel-legendre", 3
    if k <= 8:
        return "bessel-legendre", 2
    if k <= 12:
        return "wirtinger", 1
    return "theorem4", None


class MemoProblem:
    """A block problem that keeps its answers per ``(delay, alpha)``.

    A sweep that asks again at a point already solved (the verdict's point as the start of the
    delay search, the cap of the decay-rate search) gets the same numpy-verified answer
    without a second solve. Everything else is the wrapped problem's.
    """

    def __init__(self, problem):
        self.problem = problem
        self.answers: dict = {}

    def solve(self, delay_s: float, alpha: float):
        key = (float(delay_s), float(alpha))
        if key not in self.answers:
            self.answers[key] = self.problem.solve(*key)
        return self.answers[key]

    def known(self, delay_s: float, alpha: float):
        """The answer at this point if it was solved, else None."""
        return self.answers.get((float(delay_s), float(alpha)))

    def __getattr__(self, name):
        return getattr(self.problem, name)


def block_problems(decomposition: Decomposition, method: str, order: int | None, dpp=None,
                   solvers=None, fast: bool = False, q_mode: str = "free") -> list:
    """One :class:`MemoProblem` per block; ``fast`` (the SCS mode, see
    :func:`sweep_solver_mode`): Theorem 4 blocks compiled once (DPP) and SCS warm-started
    across the bisection steps. Build them once and pass them to the verdict and every sweep.
    ``q_mode="identity"``: Theorem 4 with the seed's ``Q = I`` (one solve: constant data, the
    same SCS tolerance; at 20 states 0.4 s against Clarabel's 1.2 s)."""
    from ._solve import LmiProblem

    out = []
    for b in decomposition.blocks:
        d1 = Decomposition((b,), decomposition.axes, decomposition.modes,
                           b.A1.shape[0] * b.multiplicity)
        if q_mode != "free":
            out.append(LmiProblem(d1, q_mode, solvers=solvers, dpp=False,
                                  scs_max_iters=SWEEP_SCS_MAX_ITERS, scs_eps=SWEEP_SCS_EPS))
        elif fast and method == "theorem4":
            out.append(LmiProblem(d1, "free", solvers=solvers, dpp=True, warm_start=True,
                                  scs_max_iters=SWEEP_SCS_MAX_ITERS, scs_eps=SWEEP_SCS_EPS))
        else:
            out.append(make_problem(d1, method, order, dpp=dpp, solvers=solvers))
    return [MemoProblem(p) for p in out]


def blockwise_solve(problems: list, delay_s: float, alpha: float,
                    fallback: tuple[str, ...] | None = ("CLARABEL",)):
    """The verdict of a decomposition one block at a time: one :class:`lmi.BlockLmiResult`.

    The blocks are independent (the joint normalised problem's margin is the minimum of the
    blocks' own), so the verdict is the conjunction of the blocks' verdicts and the margin the
    minimum. Each block is solved with its problem (SCS first in the fast mode); a block whose
    answer does not pass the numpy check is solved again with ``fallback`` (Clarabel, a
    constant-data problem of that block alone), whose answer then stands for the block.
    """
    from ._solve import BlockLmiResult, LmiProblem

    h, a = float(delay_s), float(alpha)
    res = []
    for p in problems:
        r = p.solve(h, a)
        if not r.success and fallback:
            q_mode = getattr(p, "q_mode", "free")
            if isinstance(p.problem, LmiProblem):
                alt = LmiProblem(p.decomposition, q_mode, solvers=fallback, dpp=False)
            else:
                alt = BesselLegendreProblem(p.decomposition, p.order, solvers=fallback,
                                            relaxed_positivity=p.relaxed)
            r2 = alt.solve(h, a)
            r = BlockLmiResult(r2.success, r2.status, r2.message, r2.margin, r2.solver,
                               r2.solver_status, r2.verifications, r2.P, r2.Q, h, a,
                               r.solve_time_s + r2.solve_time_s, r.attempts + r2.attempts)
            p.answers[(h, a)] = r
        res.append(r)
    worst = min(range(len(res)), key=lambda k: (res[k].success, res[k].margin
                                                if np.isfinite(res[k].margin) else -np.inf))
    w = res[worst]
    ok = all(r.success for r in res)
    msg = w.message if ok or len(res) == 1 else f"block {worst + 1} of {len(res)}: {w.message}"
    solvers = "+".join(dict.fromkeys(r.solver for r in res))
    return BlockLmiResult(ok, w.status, msg, float(min(r.margin for r in res)), solvers,
                          w.solver_status, [v for r in res for v in r.verifications],
                          [P for r in res for P in r.P], [Q for r in res for Q in r.Q], h, a,
                          float(sum(r.solve_time_s for r in res)),
                          [x for r in res for x in r.attempts])


SWEEP_SCS_BLOCK = 12  # blocks above this many states: SCS first in the sweeps
SWEEP_SCS_DPP_MAX = 30  # up to this many states: compiled once (DPP) and warm-started
SWEEP_SCS_MAX_ITERS = 3000  # an SCS run past this is "not certified at this point"
SWEEP_SCS_EPS = 1e-4  # SCS tolerance in the sweeps (cvxpy default 1e-5: ~4x the iterations)


def sweep_solver_mode(decomposition: Decomposition, mode: str = "auto"):
    """Solvers of the sweeps' block problems: ``(solvers, fast)``.

    ``auto``: for blocks above ``SWEEP_SCS_BLOCK`` states, SCS only (5-15x faster than
    Clarabel's interior point at 20 states, whose time grows like the 5th-6th power of the
    size), warm-started; every answer is still judged by the numpy check alone, so an
    inaccurate SCS answer only makes the swept bound smaller, never wrong. Above
    ``SWEEP_SCS_DPP_MAX`` states the problems already put SCS first (without compiling once).
    ``clarabel``: the
    default order (Clarabel first), as for the verdict.
    """
    if mode not in ("auto", "clarabel"):
        raise ValueError("sweep solver mode must be 'auto' or 'clarabel'")
    k = max(b.A1.shape[0] for b in decomposition.blocks)
    if mode == "auto" and SWEEP_SCS_BLOCK < k <= SWEEP_SCS_DPP_MAX:
        return ("SCS",), True
    return None, False


def blockwise_delay_margin(decomposition: Decomposition, method: str, order: int | None,
                           alpha: float, *, h_start: float, h_cap: float, rel_tol: float,
                           progress: bool = False, dpp=None, solvers=None,
                           fast: bool = False, problems: list | None = None) -> float:
    """:func:`lmi.lmi_delay_margin` of the whole decomposition, one block at a time.

    The blocks are independent (the verdict is the conjunction over blocks and the common
    margin the minimum), so the certified delay is the minimum of the blocks' own: after the
    first block, each further block is first tried at the running minimum and bisected only
    below it when it fails there. Same answer as the joint problem, with a fraction of the
    solves of the joint (larger) problem. ``problems`` (from :func:`block_problems`) reuses
    problems already compiled and their answers.
    """
    from ._solve import lmi_delay_margin

    if problems is None:
        problems = block_problems(decomposition, method, order, dpp, solvers, fast)
    cur = float(h_cap)
    for k, prob in enumerate(problems):
        if cur <= 0:
            return 0.0
        # the first block's search reaches the cap by doubling anyway: no solve at the cap
        if k > 0 and prob.solve(cur, alpha).success:
            continue
        cur = lmi_delay_margin(prob, alpha, h_start=min(h_start, cur), h_cap=cur,
                               rel_tol=rel_tol, progress=progress)
    return cur


def blockwise_max_alpha(decomposition: Decomposition, method: str, order: int | None,
                        delay_s: float, *, alpha_cap: float, rel_tol: float,
                        progress: bool = False, dpp=None, solvers=None,
                        fast: bool = False, problems: list | None = None,
                        block_caps=None, alpha_known: float = 0.0) -> float:
    """:func:`lmi.lmi_max_alpha` one block at a time (the minimum over blocks).

    ``block_caps`` (each block's exact decay rate, optional): the blocks are taken from the
    smallest cap up and each is searched below its own; no block is solved at its own exact
    decay rate (the transformed system has a root on the imaginary axis there: no strict LMI
    can hold). ``alpha_known``: a decay rate at which a block's certificate may already be
    known (the verdict's); its search starts there when it was certified.
    """
    from ._solve import lmi_max_alpha

    if problems is None:
        problems = block_problems(decomposition, method, order, dpp, solvers, fast)
    caps = [math.inf] * len(problems) if block_caps is None else [float(c) for c in block_caps]
    order_ = sorted(range(len(problems)), key=lambda k: caps[k])
    cur = float(alpha_cap)
    for k in order_:
        prob = problems[k]
        if cur <= 0:
            return 0.0
        own = caps[k] <= cur
        top = min(cur, caps[k])
        if not own and prob.solve(delay_s, top).success:
            continue
        known = getattr(prob, "known", lambda *a: None)(delay_s, alpha_known)
        start = alpha_known if (known is not None and known.success
                                and 0 < alpha_known < top) else 0.0
        cur = lmi_max_alpha(prob, delay_s, alpha_cap=top, rel_tol=rel_tol, progress=progress,
                            alpha_start=start, cap_fails=own)
    return cur
