"""Exact (characteristic-root) delay limits of a certification: the rightmost root over the
decomposition's blocks at a delay, and the largest delay keeping the decay rate ``alpha``
(:func:`exact_alpha_margin` by marching, :func:`_alpha_limit_on_grid` from a computed curve).
Used by :func:`lmi.certify`.
"""

from __future__ import annotations

import numpy as np

from ._exact import characteristic_roots
from ._structure import Decomposition


def _exact_blocks(dec: Decomposition, h: float, hints: dict | None = None,
                  tol: float = 1e-9) -> list:
    """Each block's :class:`~lmi.Roots` (rightmost root) at delay ``h``; ``hints`` carries each
    block's last Chebyshev degree; ``tol`` the relative agreement of two successive degrees
    (1e-6 is ample for the plot: the roots are Newton-polished either way)."""
    roots = []
    for k, b in enumerate(dec.blocks):
        N0 = 12 if hints is None else max(12, hints.get(k, 12) * 2 // 3)
        r = characteristic_roots(b.A1, b.A2, h, count=1, N0=N0, tol=tol)
        if hints is not None and r.N:
            hints[k] = r.N
        roots.append(r)
    return roots


def _exact(dec: Decomposition, h: float, hints: dict | None = None, tol: float = 1e-9):
    """Rightmost root over all blocks and whether every block converged."""
    roots = _exact_blocks(dec, h, hints, tol)
    k = int(np.argmax([r.rightmost.real for r in roots]))
    return roots[k].rightmost, all(r.converged for r in roots)


EXACT_ALPHA_CAP = 30.0  # largest delay searched for the exact "decay rate alpha" limit


def exact_alpha_margin(dec: Decomposition, alpha: float, h_hint: float,
                       h_cap: float = EXACT_ALPHA_CAP, n_grid: int = 10) -> float | None:
    """Smallest delay at which the exact rightmost root reaches ``-alpha``.

    So every delay below it keeps the decay rate alpha. Marches ``h`` (a fine linear grid up
    to ``h_hint``, then steps of x1.25 up to ``h_cap``) and refines the first bracket with
    Brent's method (``n_grid`` points on the linear part). Returns 0 when the decay rate fails already at ``h = 0`` and None when it
    holds up to ``h_cap``.
    """
    from scipy.optimize import brentq

    hints: dict = {}
    f = lambda h: _exact(dec, h, hints)[0].real + alpha  # noqa: E731
    if f(0.0) >= 0:
        return 0.0
    grid = list(np.linspace(0.0, h_hint, n_grid + 1)[1:])
    x = h_hint
    while x < h_cap:
        x = min(1.25 * x, h_cap)
        grid.append(x)
    prev = 0.0
    for x in grid:
        if f(x) >= 0:
            return float(brentq(f, prev, x, xtol=1e-7 * x))
        prev = x
    return None


def _alpha_limit_on_grid(dec: Decomposition, alpha: float, hs, re) -> float | None:
    """The exact "decay rate alpha" limit (as :func:`exact_alpha_margin`) from the rightmost
    real parts ``re`` already computed on the increasing delays ``hs`` (``hs[0] = 0``): 0 when
    it fails at ``h = 0``, None when it holds at every ``hs``, else Brent's method on the first
    bracket (the roots at the full agreement tolerance)."""
    from scipy.optimize import brentq

    if re[0] + alpha >= 0:
        return 0.0
    hints: dict = {}

    def f(x):
        return _exact(dec, x, hints)[0].real + alpha

    for k in range(1, len(hs)):
        if re[k] + alpha >= 0:
            a, b = float(hs[k - 1]), float(hs[k])
            fa, fb = f(a), f(b)
            # the plot's roots and the strict ones can only disagree in sign where the real
            # part is -alpha to ~1e-10: that end is then the limit to that precision
            if fa >= 0:
                return a
            if fb < 0:
                return b
            return float(brentq(f, a, b, xtol=1e-7 * b))
    return None
