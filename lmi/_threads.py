"""BLAS on one thread while certifying (``threadpoolctl``).

The linear algebra of a certification is many medium-sized problems: Chebyshev
eigenproblems of 200-1500 rows, the Kronecker pencils of the delay margin (2 d^2 rows), the PSD
cone projections of SCS (40 x 40). Measured on the 2-core machine (n = 10 non-identical drones,
``docs/performance.md``): on an idle machine one OpenBLAS thread is as fast as two (a 380-row
``eigvals`` 0.059 s against 0.073 s, the 800-row pencil 1.47 s against 1.55 s), and with the
cores shared by other processes the two threads wait for each other: the same ``certify`` took
107 s with OpenBLAS's default threads against 33 s on one thread (curve 60 s against 2.7 s).
``threadpoolctl`` (the joblib / scikit-learn maintainers' library) sets the limit for every
BLAS loaded in the process (numpy's, scipy's and SCS's own OpenBLAS) and restores it on exit.
"""

from __future__ import annotations

import contextlib


def single_blas_thread():
    """Context manager: every loaded BLAS on one thread (a no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # declared in pyproject; without it the defaults apply
        return contextlib.nullcontext()
    with contextlib.suppress(ImportError):  # SCS ships its own OpenBLAS: load it first
        import scs  # noqa: F401
    return threadpool_limits(limits=1, user_api="blas")
