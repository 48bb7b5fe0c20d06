"""What a moving payload asks of the cables: its inertial wrench and the drones' accelerations.

Along a planned payload trajectory (docs/model.md, "In motion") the cable forces must supply
``m_L (a_L + g z)`` and, about the centre of mass, the moment ``R_L M_b`` with
``M_b = J W' + W x J W`` (``W = R_L^T omega`` the body rate, ``J`` the inertia in the payload
frame); each drone's thrust is ``m_i (g z + a_i) + T_i c_i / l_i``. :class:`Motion` carries
these three quantities into the formation NLP (its parameter) and the verifier; all zero is the
static problem.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core import InputError
from ..model import System


@dataclass(frozen=True, eq=False)
class Motion:
    """The motion a formation has to carry at one instant.

    Attributes
    ----------
    payload_accel_mps2 : ndarray, shape (3,)
        ``a_L``, world frame.
    payload_moment_nm : ndarray, shape (3,)
        ``M_b = J W' + W x J W``, payload frame, about the centre of mass.
    drone_accels_mps2 : ndarray, shape (n, 3)
        ``a_i = q_i''``.
    """

    payload_accel_mps2: np.ndarray
    payload_moment_nm: np.ndarray
    drone_accels_mps2: np.ndarray

    @classmethod
    def rest(cls, n: int) -> Motion:
        return cls(np.zeros(3), np.zeros(3), np.zeros((n, 3)))

    @property
    def is_rest(self) -> bool:
        return not (np.any(self.payload_accel_mps2) or np.any(self.payload_moment_nm)
                    or np.any(self.drone_accels_mps2))


def inertia_matrix(value, key: str = "payload.inertia", source: str | None = None) -> np.ndarray:
    """A payload inertia (kg m^2, about the centre of mass, payload frame) as an SPD 3x3.

    Parameters
    ----------
    value : array_like, shape (3,) or (3, 3)
        Three principal values (a diagonal inertia) or a symmetric positive-definite matrix.

    Raises
    ------
    InputError
        Naming ``key`` when the value is not finite, not symmetric or not positive definite.
    """
    try:
        J = np.asarray(value, float)
    except (TypeError, ValueError):
        raise InputError(f"expected 3 principal values or a 3x3 matrix, got {value!r}",
                         key=key, source=source) from None
    if J.shape == (3,):
        J = np.diag(J)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        raise InputError(f"expected 3 finite principal values or a finite 3x3 matrix, got shape "
                         f"{J.shape}", key=key, source=source)
    if not np.allclose(J, J.T, atol=1e-12 * max(1.0, float(np.abs(J).max()))):
        raise InputError("expected a symmetric 3x3 matrix", key=key, source=source)
    if np.linalg.eigvalsh(0.5 * (J + J.T)).min() <= 0:
        raise InputError("expected a positive-definite inertia (kg m^2)", key=key, source=source)
    return 0.5 * (J + J.T)


def payload_inertia(system: System, inertia=None) -> np.ndarray | None:
    """The payload inertia to use: ``inertia`` when given, else the system's ``payload.inertia``.

    Returns None when neither is known (a point mass needs none).
    """
    if inertia is None:
        pl = system.payload
        inertia = getattr(pl, "inertia_kgm2", getattr(pl, "inertia", None))
    if inertia is None:
        return None
    return inertia_matrix(inertia, source=system.source)


def inertial_moment(inertia, body_rate_radps, body_rate_dot_radps2) -> np.ndarray:
    """``M_b = J W' + W x J W`` (Euler's equations, payload frame), shape (..., 3).

    Parameters
    ----------
    inertia : ndarray, shape (3, 3)
    body_rate_radps, body_rate_dot_radps2 : ndarray, shape (..., 3)
    """
    J = np.asarray(inertia, float)
    W = np.asarray(body_rate_radps, float)
    Wd = np.asarray(body_rate_dot_radps2, float)
    return Wd @ J.T + np.cross(W, W @ J.T)
