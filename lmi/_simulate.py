"""Time-domain simulation of ``x' = A1 x + A2 x(t - h)`` (method of steps, fixed-step RK4).

The step divides the delay exactly (``dt = h / m``), so delayed values at the RK4 stage times
``t - h`` and ``t - h + dt`` are grid values; the half-step value ``x(t - h + dt/2)`` is the
cubic Hermite interpolant of the stored states and derivatives (fourth-order accurate, like
RK4). The history is a constant initial function ``x(theta) = x0`` on ``[-h, 0]``.
Used by the tests as an independent cross-check of the characteristic roots.
"""

from __future__ import annotations

import numpy as np


def simulate(A1: np.ndarray, A2: np.ndarray, h: float, x0: np.ndarray, t_end: float,
             steps_per_delay: int = 40, dt_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the delay system.

    Parameters
    ----------
    A1, A2 : ndarray, shape (d, d)
    h : float
        Delay, > 0.
    x0 : ndarray, shape (d,)
        Constant initial function on ``[-h, 0]``.
    t_end : float
    steps_per_delay : int
        ``m`` in ``dt = h / m`` (increased if ``dt`` would exceed ``dt_max``).
    dt_max : float, optional
        Largest step (default ``0.2 / max(1, ||A1|| + ||A2||)``).

    Returns
    -------
    t : ndarray, shape (K + 1,)
    x : ndarray, shape (K + 1, d)
    """
    A1 = np.asarray(A1, float)
    A2 = np.asarray(A2, float)
    x0 = np.asarray(x0, float)
    if h <= 0:
        raise ValueError("simulate needs a positive delay")
    if dt_max is None:
        dt_max = 0.2 / max(1.0, np.linalg.norm(A1, 2) + np.linalg.norm(A2, 2))
    m = max(int(steps_per_delay), int(np.ceil(h / dt_max)))
    dt = h / m
    K = int(np.ceil(t_end / dt))
    d = x0.shape[0]
    # storage: indices 0..m are the history grid t = -h..0, then the solution
    X = np.empty((m + K + 1, d))
    F = np.empty((m + K + 1, d))
    X[: m + 1] = x0
    F[:m] = 0.0  # derivative of the constant history
    f = lambda x, xd: A1 @ x + A2 @ xd  # noqa: E731
    F[m] = f(x0, x0)
    for k in range(K):
        i = m + k          # current index (time k dt)
        j = i - m          # delayed index (time k dt - h)
        xd0, xd1 = X[j], X[j + 1]
        fd0 = F[j]
        fd1 = 0.0 if j + 1 == m else F[j + 1]  # the history is constant up to t = 0
        xdh = 0.5 * (xd0 + xd1) + dt / 8.0 * (fd0 - fd1)
        x = X[i]
        k1 = f(x, xd0)
        k2 = f(x + 0.5 * dt * k1, xdh)
        k3 = f(x + 0.5 * dt * k2, xdh)
        k4 = f(x + dt * k3, xd1)
        X[i + 1] = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        F[i + 1] = f(X[i + 1], X[j + 1])
    t = np.arange(K + 1) * dt
    return t, X[m:]


def decay_rate(t: np.ndarray, x: np.ndarray, t_from: float) -> float:
    """Exponential rate of ``||x(t)||`` for ``t >= t_from`` (slope of the log of its envelope).

    The envelope is the running maximum over windows, which removes the oscillation of a
    complex rightmost pair; the slope estimates ``Re`` of the rightmost root.
    """
    sel = t >= t_from
    tt, nn = t[sel], np.linalg.norm(x[sel], axis=1)
    nw = 20
    edges = np.linspace(tt[0], tt[-1], nw + 1)
    tc, env = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        w = (tt >= a) & (tt <= b)
        if w.any():
            k = int(np.argmax(nn[w]))
            tc.append(tt[w][k])
            env.append(nn[w][k])
    return float(np.polyfit(np.array(tc), np.log(np.array(env)), 1)[0])
