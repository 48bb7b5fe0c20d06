"""Path primitives: rest-to-rest timing laws, degree-7 Hermite pieces and the payload pose path.

The polynomial work is done by libraries: the timing laws are evaluated and differentiated with
``numpy.polynomial.polynomial``; the degree-7 pieces are ``scipy.interpolate.BPoly
.from_derivatives`` (Hermite data in the Bernstein basis, well conditioned) converted to the
power basis with ``PPoly.from_bernstein_basis``, and every piecewise polynomial of the package
is a ``scipy.interpolate.PPoly`` (evaluation and derivatives by ``pp(x, nu)``). The only
polynomial code the project keeps is the Crazyswarm file serialiser (:mod:`._crazyswarm`).

- :func:`timing_law` gives the rest-to-rest law ``s(tau)`` on ``tau in [0, 1]``: minimum snap
  (degree 7: velocity, acceleration and jerk zero at both ends) or minimum jerk (degree 5:
  velocity and acceleration zero at both ends), ascending coefficients.
- :func:`hermite_pieces` builds the C3 piecewise polynomial of degree 7 matching value and
  first three derivatives at every knot.
- :func:`to_seconds` and :func:`join` turn the per-segment pieces (in normalised time) into one
  piecewise polynomial in seconds along the mission.
- :class:`PosePath` is the payload pose between two waypoints as a function of ``s``
  (position linear in ``s``, orientation by the model's slerp with the same ``s``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as npoly
from scipy.interpolate import BPoly, PPoly, make_interp_spline
from scipy.spatial.transform import Rotation

from ..model import matrix_to_quat, slerp

SHAPES = ("min_snap", "min_jerk", "min_crackle", "min_pop")

_LAW = {
    # s(tau) = 35 tau^4 - 84 tau^5 + 70 tau^6 - 20 tau^7: s', s'', s''' vanish at 0 and 1.
    "min_snap": np.array([0.0, 0.0, 0.0, 0.0, 35.0, -84.0, 70.0, -20.0]),
    # s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: s', s'' vanish at 0 and 1.
    "min_jerk": np.array([0.0, 0.0, 0.0, 10.0, -15.0, 6.0]),
    # s(tau) = 126 tau^5 - 420 tau^6 + 540 tau^7 - 315 tau^8 + 70 tau^9: derivatives 1 to 4
    # (velocity to snap) vanish at 0 and 1.
    "min_crackle": np.array([0.0, 0.0, 0.0, 0.0, 0.0, 126.0, -420.0, 540.0, -315.0, 70.0]),
    # s(tau) = 462 tau^6 - 1980 tau^7 + 3465 tau^8 - 3080 tau^9 + 1386 tau^10 - 252 tau^11:
    # derivatives 1 to 5 vanish at 0 and 1.
    "min_pop": np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 462.0, -1980.0, 3465.0, -3080.0,
                         1386.0, -252.0]),
}
# the highest derivative of s that vanishes at both ends of each law
REST_ORDER = {"min_jerk": 2, "min_snap": 3, "min_crackle": 4, "min_pop": 5}


def timing_law(shape: str = "min_snap") -> np.ndarray:
    """Ascending coefficients of the rest-to-rest law ``s(tau)``, ``s(0) = 0``, ``s(1) = 1``.

    Parameters
    ----------
    shape : {"min_snap", "min_jerk", "min_crackle", "min_pop"}

    Returns
    -------
    ndarray, shape (8,), (6,), (10,) or (12,)
    """
    if shape not in _LAW:
        raise ValueError(f"unknown timing law {shape!r}; expected one of {SHAPES}")
    return _LAW[shape].copy()


def law_derivatives(shape: str, tau) -> np.ndarray:
    """``s`` and its first three derivatives with respect to ``tau``.

    Parameters
    ----------
    shape : {"min_snap", "min_jerk", "min_crackle", "min_pop"}
    tau : array_like, shape (N,)
        Normalised segment time in [0, 1] (clipped).

    Returns
    -------
    ndarray, shape (4, N)
    """
    c = timing_law(shape)
    tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
    return np.stack([npoly.polyval(tau, npoly.polyder(c, m)) for m in range(4)])


def spline_in_s(s: np.ndarray, y: np.ndarray):
    """Interpolating spline of samples ``y`` (M, ...) at path parameters ``s`` (M,).

    Quintic with at least 6 samples (C4, so the composed jerk is continuous), else cubic or
    linear. Returns a ``scipy.interpolate.BSpline``; ``spl(s, nu)`` gives the ``nu``-th
    derivative.
    """
    k = 5 if len(s) >= 6 else (3 if len(s) >= 4 else 1)
    return make_interp_spline(s, y, k=k)


def compose_law(spl, law: np.ndarray) -> np.ndarray:
    """Derivatives 0..3 in ``tau`` of ``y(s(tau))`` (Faa di Bruno).

    Parameters
    ----------
    spl : callable
        ``spl(s, nu)``: the ``nu``-th derivative of ``y`` in ``s``, shape (N, ...).
    law : ndarray, shape (4, N)
        ``s`` and its derivatives in ``tau`` (:func:`law_derivatives`).

    Returns
    -------
    ndarray, shape (4, N, ...)
    """
    s, s1, s2, s3 = law
    y = [spl(s, nu) for nu in range(4)]
    ex = (slice(None),) + (None,) * (y[0].ndim - 1)
    s1, s2, s3 = s1[ex], s2[ex], s3[ex]
    return np.stack([y[0], y[1] * s1, y[2] * s1 ** 2 + y[1] * s2,
                     y[3] * s1 ** 3 + 3 * y[2] * s1 * s2 + y[1] * s3])


def hermite_pieces(g: np.ndarray, knots_idx: np.ndarray, tau: np.ndarray) -> PPoly:
    """Degree-7 pieces between grid points ``knots_idx`` matching derivatives 0..3 of ``g``.

    Parameters
    ----------
    g : ndarray, shape (4, N, ...)
        Value and derivatives in ``tau`` on the grid ``tau`` (N,).
    knots_idx : ndarray of int, shape (P + 1,)
    tau : ndarray, shape (N,)

    Returns
    -------
    scipy.interpolate.PPoly
        ``P`` pieces of degree 7 in ``tau`` (breakpoints ``tau[knots_idx]``), coefficients of
        shape ``(8, P, ...)``; C3 at the knots.
    """
    g = np.asarray(g, float)
    bp = BPoly.from_derivatives(tau[knots_idx], [g[:, k] for k in knots_idx])
    return PPoly.from_bernstein_basis(bp)


def powers(pp: PPoly) -> np.ndarray:
    """The power of each row of ``pp.c`` (scipy stores descending powers), shape (K,)."""
    return np.arange(pp.c.shape[0] - 1, -1, -1)


def to_seconds(pp: PPoly, T: float) -> PPoly:
    """The pieces of ``pp`` (in ``tau = t / T``) in seconds from the start of ``pp``.

    Parameters
    ----------
    pp : PPoly
        In normalised time, ``pp.x[0] == 0``.
    T : float
        Duration that maps ``tau = 1`` (s).

    Returns
    -------
    PPoly
        Same pieces, local coefficients ``c_k / T^k`` (``k`` the power) in seconds.
    """
    scale = float(T) ** -powers(pp).astype(float)
    return PPoly(pp.c * scale.reshape((-1,) + (1,) * (pp.c.ndim - 1)), pp.x * float(T))


def join(parts: list[PPoly]) -> PPoly:
    """Piecewise polynomials (each from 0, same degree and trailing shape) end to end.

    Breakpoints are the cumulative sums of all piece durations, so the joined time axis runs
    from 0 to the sum of the parts' durations.
    """
    h = np.concatenate([np.diff(p.x) for p in parts])
    return PPoly(np.concatenate([p.c for p in parts], axis=1), np.concatenate([[0.0], np.cumsum(h)]))


# --------------------------------------------------------------------------- payload path
@dataclass(frozen=True, eq=False)
class PosePath:
    """Payload pose between two waypoints as a function of the path parameter ``s``.

    Orientation ``Q(s) = Q0 exp(s log(Q0^-1 Q1))``: the model's :func:`slerp` (scipy ``Slerp``,
    shorter arc, quaternions continuous in ``s`` from the ``w >= 0`` quaternion of ``R0``); the
    world-frame angular velocity is ``R0 rotvec ds/dt``.

    Attributes
    ----------
    p0, p1 : ndarray, shape (3,)
    q0, q1 : ndarray, shape (4,)
        ``[w, x, y, z]`` of the end orientations (``w >= 0``).
    R0 : ndarray, shape (3, 3)
    rotvec : ndarray, shape (3,)
        Body-frame rotation vector of ``Q0^-1 Q1`` (rad), norm in [0, pi].
    """

    p0: np.ndarray
    p1: np.ndarray
    q0: np.ndarray
    q1: np.ndarray
    R0: np.ndarray
    rotvec: np.ndarray

    @classmethod
    def between(cls, p0, R0, p1, R1) -> PosePath:
        R0, R1 = np.asarray(R0, float), np.asarray(R1, float)
        rotvec = (Rotation.from_matrix(R0).inv() * Rotation.from_matrix(R1)).as_rotvec()
        return cls(np.asarray(p0, float), np.asarray(p1, float), matrix_to_quat(R0),
                   matrix_to_quat(R1), R0, rotvec)

    def position(self, s) -> np.ndarray:
        s = np.asarray(s, float)[..., None]
        return self.p0 + s * (self.p1 - self.p0)

    def quaternion(self, s) -> np.ndarray:
        """``[w, x, y, z]`` at ``s`` (clipped to [0, 1]), shape (N, 4); no sign flips in s."""
        return slerp(self.q0, self.q1, np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0))

    def rotation(self, s) -> np.ndarray:
        """Rotation matrices at ``s`` (clipped to [0, 1]), shape (N, 3, 3).

        ``R0 exp(s [rotvec]x)`` (Rodrigues' formula, vectorised): the same rotation as the
        slerp of :meth:`quaternion` (``rotvec`` is the shorter arc), without a scipy
        ``Rotation`` per call (the dynamic step evaluates thousands)."""
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
        angle = float(np.linalg.norm(self.rotvec))
        if angle < 1e-12:
            return np.broadcast_to(self.R0, (len(s), 3, 3)).copy()
        x, y, z = self.rotvec / angle
        K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
        th = s * angle
        E = (np.eye(3)[None] + np.sin(th)[:, None, None] * K[None]
             + (1.0 - np.cos(th))[:, None, None] * (K @ K)[None])
        return self.R0[None] @ E

    def angular_velocity(self, sdot) -> np.ndarray:
        """World-frame angular velocity for path speed ``sdot`` (1/s), shape (N, 3)."""
        return np.asarray(sdot, float)[..., None] * (self.R0 @ self.rotvec)
