"""The exact answer: characteristic roots and the delay margin of ``x' = A1 x + A2 x(t - h)``.

Characteristic equation ``det M(s) = 0``, ``M(s) = s I - A1 - A2 e^{-s h}``.

* **Rightmost roots** by spectral discretisation of the infinitesimal generator (Breda, Maset,
  Vermiglio): Chebyshev collocation on ``[-h, 0]`` with N + 1 nodes gives a ``d (N + 1)``
  matrix whose rightmost eigenvalues converge spectrally to the rightmost roots. N is doubled
  until the rightmost eigenvalue stops moving, then every reported root is Newton-polished on
  the eigenvalue ``mu(s)`` of ``M(s)`` nearest zero (``mu' = w^H M'(s) v / w^H v``), which also
  converges quadratically for the semisimple multiple roots that identical drones produce.
* **Delay margin** by the Kronecker-sum method (Chen, Gu, Nett 1995): ``s = i omega`` is a root
  for some h iff ``z = e^{-i omega h}`` on the unit circle solves the quadratic eigenproblem
  ``z^2 (A2 (x) I) + z (A1 (x) I + I (x) A1) + I (x) A2``; each such z gives the crossing
  frequencies omega as the imaginary eigenvalues of ``A1 + z A2`` and the delays
  ``h = (-arg z mod 2 pi) / omega`` (the quadratic is linearised with the rank of ``A2``
  deflated: ``d^2 + rank(A2) d`` rows, see :func:`_kronecker_z`). No crossing frequency with
  ``A1 + A2`` Hurwitz means stability for every delay ("delay independent"). Above ``dim > 24`` a frequency sweep of the
  eigenvalues of ``(i omega I - A1)^{-1} A2`` crossing the unit circle replaces the (d^2-sized)
  eigenproblem.

Kept as own code, and why: scipy has no characteristic-root solver for delay equations (the
spectral discretisation above is the standard method, and ``cheb`` is Trefethen's collocation
matrix, which ``numpy.polynomial.chebyshev`` does not provide). The two Newton iterations
(:func:`newton_polish`, :func:`_refine_crossing`) take the residual *and* its derivative from
one eigen-decomposition of ``M(s)`` and give up when the iterate leaves the neighbourhood of its
start (it would converge to another root); ``scipy.optimize.newton`` / ``root`` would evaluate
them separately and have no such guard. The frequency sweep's bisection is on an integer count
(a predicate), so it uses the shared :func:`formation_opt.core.bisect_largest`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from formation_opt.core import bisect_largest


def cheb(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Chebyshev differentiation matrix and nodes ``x_j = cos(j pi / N)`` (Trefethen)."""
    if N == 0:
        return np.zeros((1, 1)), np.ones(1)
    x = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.ones(N + 1)
    c[0] = c[-1] = 2.0
    c *= (-1.0) ** np.arange(N + 1)
    X = np.tile(x, (N + 1, 1)).T
    dX = X - X.T
    D = np.outer(c, 1.0 / c) / (dX + np.eye(N + 1))
    D -= np.diag(D.sum(axis=1))
    return D, x


def generator_matrix(A1: np.ndarray, A2: np.ndarray, h: float, N: int) -> np.ndarray:
    """Spectral discretisation of the infinitesimal generator, shape ``(d (N+1), d (N+1))``.

    Nodes ``theta_j = (h/2)(x_j - 1)``: ``theta_0 = 0`` (row 0 holds the DDE), ``theta_N = -h``.
    """
    d = A1.shape[0]
    D, _ = cheb(N)
    G = np.kron((2.0 / h) * D, np.eye(d))
    G[:d, :] = 0.0
    G[:d, :d] = A1
    G[:d, N * d:] += A2
    return G


def char_matrix(s: complex, A1: np.ndarray, A2: np.ndarray, h: float) -> np.ndarray:
    """``M(s) = s I - A1 - A2 e^{-s h}``, shape (d, d)."""
    return s * np.eye(A1.shape[0]) - A1 - A2 * np.exp(-s * h)


def newton_on_eigenvalue(s0: complex, M, dM, *, tol: float, maxit: int = 40,
                         jump: float = 1.0) -> tuple[complex, bool]:
    """Newton on the eigenvalue of ``M(s)`` nearest zero (any characteristic matrix).

    The step is ``mu / (w^H M'(s) v / w^H v)`` with the left and right eigenvectors of one
    decomposition; a step that moves farther than ``jump + |s0| / 2`` from the seed is taken as a
    jump to another root and refused. Returns ``(root, converged)``.
    """
    s = complex(s0)
    for _ in range(maxit):
        mu, W, V = sla.eig(M(s), left=True, right=True)
        k = int(np.argmin(np.abs(mu)))
        v, w = V[:, k], W[:, k]
        den = np.vdot(w, dM(s) @ v) / np.vdot(w, v)
        if den == 0 or not np.isfinite(den):
            return s, False
        step = mu[k] / den
        s -= step
        if abs(step) <= tol * (1.0 + abs(s)):
            return s, True
        if abs(s - s0) > jump + 0.5 * abs(s0):
            return complex(s0), False
    return s, False


def newton_polish(s0: complex, A1: np.ndarray, A2: np.ndarray, h: float, tol: float = 1e-13,
                  maxit: int = 40) -> tuple[complex, bool]:
    """Newton on the eigenvalue of ``M(s)`` nearest zero; returns ``(root, converged)``."""
    eye = np.eye(A1.shape[0])
    return newton_on_eigenvalue(s0, lambda s: char_matrix(s, A1, A2, h),
                                lambda s: eye + h * A2 * np.exp(-s * h), tol=tol, maxit=maxit)


@dataclass(frozen=True, eq=False)
class Roots:
    """Rightmost characteristic roots.

    Attributes
    ----------
    roots : ndarray of complex, shape (k,)
        Sorted by decreasing real part (conjugate pairs both listed).
    N : int
        Chebyshev degree used.
    converged : bool
        The rightmost raw eigenvalue agreed between N/2 and N, and Newton converged.
    residual : float
        Smallest singular value of ``M(s)`` at the rightmost root, relative to ``||M||``.
    """

    roots: np.ndarray
    N: int
    converged: bool
    residual: float

    @property
    def rightmost(self) -> complex:
        return complex(self.roots[0])


def characteristic_roots(A1: np.ndarray, A2: np.ndarray, h: float, *, count: int = 6,
                         N0: int = 12, N_max: int | None = None, tol: float = 1e-9) -> Roots:
    """Rightmost ``count`` characteristic roots of ``x' = A1 x + A2 x(t - h)``.

    Parameters
    ----------
    A1, A2 : ndarray, shape (d, d)
    h : float
        Delay (``h = 0``: the eigenvalues of ``A1 + A2``).
    count : int
        Number of roots returned.
    N0, N_max : int
        First and largest Chebyshev degree (N grows by half until two successive degrees agree;
        default N_max keeps the matrix <= ~1500). Pass the N of a nearby delay as N0 to save
        the small degrees on a sweep.
    tol : float
        Relative agreement of the rightmost raw eigenvalue between two successive N.
    """
    A1 = np.asarray(A1, float)
    A2 = np.asarray(A2, float)
    d = A1.shape[0]
    if h == 0:
        ev = np.linalg.eigvals(A1 + A2)
        ev = ev[np.argsort(-ev.real, kind="stable")]
        return Roots(ev[:count], 0, True, 0.0)
    if N_max is None:
        N_max = int(max(N0, min(256, 1500 // d)))
    prev = None
    N = min(N0, N_max)
    conv = False
    while True:
        ev = np.linalg.eigvals(generator_matrix(A1, A2, h, N))
        ev = ev[np.isfinite(ev)]
        ev = ev[np.argsort(-ev.real, kind="stable")]
        lead = ev[0]
        if prev is not None and abs(lead - prev) <= tol * (1.0 + abs(lead)):
            conv = True
            break
        if N >= N_max:
            break
        prev = lead
        N = min(N + max(N // 2, 4), N_max)
    cand = ev[: max(count, 1) + 4]
    pol = []
    ok_all = True
    for s0 in cand:
        s, ok = newton_polish(s0, A1, A2, h)
        ok_all &= ok or abs(s0 - cand[0]) > 1e-6
        pol.append(s if ok else s0)
    pol = np.array(pol)
    pol = pol[np.argsort(-pol.real, kind="stable")][:count]
    M = char_matrix(pol[0], A1, A2, h)
    sv = np.linalg.svd(M, compute_uv=False)
    return Roots(pol, N, bool(conv and ok_all), float(sv[-1] / max(sv[0], 1e-300)))


def rightmost_root(A1: np.ndarray, A2: np.ndarray, h: float) -> complex:
    """The rightmost characteristic root (see :func:`characteristic_roots`)."""
    return characteristic_roots(A1, A2, h, count=1).rightmost


@dataclass(frozen=True, eq=False)
class DelayMargin:
    """Exact delay margin.

    Attributes
    ----------
    delay_s : float
        Smallest delay at which a root reaches the imaginary axis (``inf``: none, i.e. stable
        for every delay when ``stable_at_zero``; ``0`` when unstable without delay).
    stable_at_zero : bool
        ``A1 + A2`` is Hurwitz.
    crossings : list of (omega, h)
        Every crossing frequency with its smallest positive delay.
    method : str
    """

    delay_s: float
    stable_at_zero: bool
    crossings: list = field(default_factory=list)
    method: str = "kronecker"

    @property
    def delay_independent(self) -> bool:
        return self.stable_at_zero and not np.isfinite(self.delay_s)


def _refine_crossing(omega: float, h: float, A1, A2, maxit: int = 30) -> tuple[float, float]:
    """Newton on ``mu(omega, h) = 0`` (two real equations, two real unknowns)."""
    d = A1.shape[0]
    for _ in range(maxit):
        M = char_matrix(1j * omega, A1, A2, h)
        mu, W, V = sla.eig(M, left=True, right=True)
        k = int(np.argmin(np.abs(mu)))
        v, w = V[:, k], W[:, k]
        wv = np.vdot(w, v)
        E = A2 * np.exp(-1j * omega * h)
        dmu_dw = np.vdot(w, 1j * (np.eye(d) + h * E) @ v) / wv
        dmu_dh = np.vdot(w, 1j * omega * E @ v) / wv
        J = np.array([[dmu_dw.real, dmu_dh.real], [dmu_dw.imag, dmu_dh.imag]])
        try:
            step = np.linalg.solve(J, [mu[k].real, mu[k].imag])
        except np.linalg.LinAlgError:
            break
        omega, h = omega - step[0], h - step[1]
        if abs(step[0]) < 1e-14 * (1 + abs(omega)) and abs(step[1]) < 1e-14 * (1 + abs(h)):
            break
    return omega, h


def _crossings_from_z(zs, A1, A2, scale: float) -> list[tuple[float, float]]:
    out = []
    for z in zs:
        ev = np.linalg.eigvals(A1 + z * A2)
        for lam in ev:
            if abs(lam.real) <= 1e-6 * scale and abs(lam.imag) > 1e-9 * scale:
                w, zz = lam.imag, z
                if w < 0:
                    w, zz = -w, np.conj(z)
                h = (-np.angle(zz)) % (2 * np.pi) / w
                out.append((float(w), float(h)))
    return out


def _kronecker_z(A1, A2) -> np.ndarray:
    """Unit-circle eigenvalues z of ``z^2 C2 + z C1 + C0`` (module docstring).

    Linearised with the rank of ``A2`` deflated: with ``A2 = L R^T`` (rank r, from the SVD),
    ``C2 = (L (x) I)(R (x) I)^T`` and ``u = z (R (x) I)^T x`` give the pencil
    ``[[-C0, 0], [0, I]] y = z [[C1, L (x) I], [(R (x) I)^T, 0]] y`` of size ``d^2 + r d``
    instead of the companion form's ``2 d^2``; the eigenvalues dropped are the infinite ones
    of the singular ``C2`` only (the drones' ``A2`` has rank d/2: 600 rows instead of 800 at
    d = 20, a third of the QZ time).
    """
    d = A1.shape[0]
    I = np.eye(d)
    U, sv, Vt = np.linalg.svd(A2)
    r = int((sv > 1e-13 * max(sv[0], 1e-300)).sum())
    L, R = U[:, :r] * sv[:r], Vt[:r].T
    C1 = np.kron(A1, I) + np.kron(I, A1)
    C0 = np.kron(I, A2)
    m, k = d * d, r * d
    Lk, Rk = np.kron(L, I), np.kron(R, I)
    Apen = np.block([[-C0, np.zeros((m, k))], [np.zeros((k, m)), np.eye(k)]])
    Bpen = np.block([[C1, Lk], [Rk.T, np.zeros((k, k))]])
    ab = sla.eig(Apen, Bpen, right=False, homogeneous_eigvals=True)
    a, b = ab[0], ab[1]
    fin = np.abs(b) > 1e-12 * np.maximum(np.abs(a), 1e-300)
    z = a[fin] / b[fin]
    return z[np.abs(np.abs(z) - 1.0) < 1e-6]


def _sweep_z(A1, A2, scale: float, npts: int = 4000) -> np.ndarray:
    """Unit-circle z = 1/mu for eigenvalues mu of (i w I - A1)^-1 A2 crossing |mu| = 1."""
    d = A1.shape[0]
    wmax = 2.0 * (np.linalg.norm(A1, 2) + np.linalg.norm(A2, 2))
    ws = np.concatenate([[1e-6 * scale], np.geomspace(1e-4 * scale, wmax, npts)])

    def count(w):
        mu = np.linalg.eigvals(np.linalg.solve(1j * w * np.eye(d) - A1, A2))
        return int((np.abs(mu) > 1).sum()), mu

    zs = []
    prev, _ = count(ws[0])
    for a, b in zip(ws[:-1], ws[1:]):
        c, _ = count(b)
        if c != prev:
            # the count is an integer (a step function of w): bisect on "has it changed yet?"
            lo, hi = bisect_largest(lambda w, clo=prev: count(w)[0] == clo, a, b)
            _, mu = count(0.5 * (lo + hi))
            k = int(np.argmin(np.abs(np.abs(mu) - 1)))
            zs.append(1.0 / mu[k])
        prev = c
    return np.array(zs, dtype=complex)


def delay_margin(A1: np.ndarray, A2: np.ndarray, *, method: str = "auto") -> DelayMargin:
    """Exact delay margin of ``x' = A1 x + A2 x(t - h)``.

    Parameters
    ----------
    A1, A2 : ndarray, shape (d, d)
    method : {"auto", "kronecker", "sweep"}
        ``auto``: Kronecker sum for ``d <= 24``, frequency sweep above.

    Returns
    -------
    DelayMargin
    """
    A1 = np.asarray(A1, float)
    A2 = np.asarray(A2, float)
    d = A1.shape[0]
    scale = max(1.0, np.abs(A1).max(), np.abs(A2).max())
    stable0 = bool(np.linalg.eigvals(A1 + A2).real.max() < 0)
    if not np.any(A2):  # no delayed term: nothing depends on h
        return DelayMargin(float("inf") if stable0 else 0.0, stable0, [], "no delayed term")
    if method == "auto":
        method = "kronecker" if d <= 24 else "sweep"
    zs = None
    if method == "kronecker":
        try:
            zs = _kronecker_z(A1, A2)
        except (np.linalg.LinAlgError, sla.LinAlgError):
            method = "sweep"  # LAPACK did not converge on the pencil: the sweep is robust
    if zs is None:
        zs = _sweep_z(A1, A2, scale)
    raw = _crossings_from_z(zs, A1, A2, scale)
    cross = []
    for w, h in raw:
        w2, h2 = _refine_crossing(w, h, A1, A2)
        if np.isfinite(w2) and np.isfinite(h2) and w2 > 0 and h2 >= 0:
            h2 = h2 % (2 * np.pi / w2)
            w, h = w2, h2
        if not any(abs(w - c[0]) < 1e-8 * (1 + w) and abs(h - c[1]) < 1e-8 * (1 + h) for c in cross):
            cross.append((float(w), float(h)))
    cross.sort(key=lambda c: c[1])
    if not stable0:
        return DelayMargin(0.0, False, cross, method)
    hmin = min((c[1] for c in cross), default=float("inf"))
    return DelayMargin(float(hmin), True, cross, method)
