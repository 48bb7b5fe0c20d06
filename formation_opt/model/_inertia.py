"""Payload inertia: ``payload.inertia`` in the system file, and where it is required.

``payload.inertia`` is the inertia about the centre of mass in the payload frame (kg m^2):
three principal values, a symmetric positive-definite 3x3 matrix, or the shorthand
``{box: [a, b, c]}`` for a uniform box of those edges (m) with the payload's mass. A point-mass
payload (every ``r_i`` zero) needs none; a rigid one needs it wherever its rotation is
dynamic (:func:`check_payload_inertia`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core import InputError

if TYPE_CHECKING:
    from ._system import KeyContext, System


# J1 + J2 - J3 = 2 * integral(z^2 dm) >= 0 in the principal frame, with equality for a flat body
# (thin ring, disc, plate). Values written to 4 significant digits carry up to 5e-4 relative
# error each, so a flat body's J1 + J2 may come out up to about 1e-3 * J3 short of J3: accepted
# (and moved onto the limit); a larger shortfall is not rounding and is refused.
TRIANGLE_RTOL = 1e-3


def parse_inertia(ctx: KeyContext, raw: Any, mass: float) -> np.ndarray:
    """``payload.inertia``: 3 principal values, a symmetric 3x3, or ``{box: [a, b, c]}`` (m)."""
    key = "payload.inertia"
    if isinstance(raw, Mapping):
        ctx.mapping(raw, key, ("box",))
        if "box" not in raw:
            raise ctx.fail(f"{key}.box", "missing (the box's dimensions [a, b, c] in m)")
        a, b, c = ctx.array(raw["box"], f"{key}.box", (3,))
        if min(a, b, c) <= 0:
            raise ctx.fail(f"{key}.box", f"expected positive dimensions in m, got {[a, b, c]}")
        # uniform box of the payload's mass, edges along the payload frame's axes
        return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    J = ctx.array(raw, key)
    if J.shape == (3,):
        J = np.diag(J)
    elif J.shape != (3, 3):
        raise ctx.fail(key, "expected 3 principal values, a symmetric 3x3 matrix (kg m^2) or "
                            f"{{box: [a, b, c]}} (m), got shape {J.shape}")
    if np.abs(J - J.T).max() > 1e-9 * max(1e-12, np.abs(J).max()):
        raise ctx.fail(key, "expected a symmetric 3x3 matrix")
    J = 0.5 * (J + J.T)
    ev = np.linalg.eigvalsh(J)
    if ev.min() <= 0:
        raise ctx.fail(key, "expected a positive definite inertia (kg m^2), principal values "
                            f"{np.round(ev, 9).tolist()}")
    deficit = ev[2] - (ev[0] + ev[1])
    if deficit > TRIANGLE_RTOL * ev[2]:
        raise ctx.fail(key, f"principal values {np.round(ev, 9).tolist()} break the triangle "
                            f"inequality J1 + J2 >= J3 by {deficit / ev[2]:.2%} of J3 (more than "
                            f"the {TRIANGLE_RTOL:.1%} that rounding to 4 significant digits "
                            "explains): no rigid body has this inertia")
    if deficit > 0:
        # a flat body (J1 + J2 = J3) written with rounded digits: move J3 onto the flat-body
        # limit, just inside it, so MuJoCo's own check ("A + B >= C") passes too
        vec = np.linalg.eigh(J)[1]
        ev = ev.copy()
        ev[2] = (ev[0] + ev[1]) * (1 - 1e-9)
        J = (vec * ev) @ vec.T
        J = 0.5 * (J + J.T)
    return J


def requires_inertia(system: System) -> bool:
    """Whether the payload's rotation matters: a rigid payload (some ``r_i`` non-zero)."""
    return not system.payload.is_point_mass


def orientation_moves(system: System, tol: float = 1e-9) -> bool:
    """Whether the waypoints ask for more than one payload orientation."""
    if not system.waypoints:
        return False
    R0 = system.waypoints[0].rotation
    return any(np.abs(w.rotation - R0).max() > tol for w in system.waypoints[1:])


def check_payload_inertia(system: System, purpose: str, *, always: bool = False) -> None:
    """Refuse a rigid payload without ``payload.inertia`` where ``purpose`` needs it.

    Parameters
    ----------
    system : System
    purpose : str
        What needs the inertia (named in the message), e.g. ``"the simulation"``.
    always : bool
        Require it for every rigid payload (the simulator); otherwise only when the waypoints
        turn the payload (a moving orientation needs ``J omega' + omega x J omega``).

    Raises
    ------
    InputError
        With the key ``payload.inertia``.
    """
    if system.payload.inertia_kgm2 is not None or not requires_inertia(system):
        return
    if always or orientation_moves(system):
        why = "a rigid payload" if always else "a rigid payload whose orientation changes"
        raise InputError(f"missing (required by {purpose}): {why} needs its inertia about the "
                         "centre of mass (kg m^2, payload frame): three principal values, a "
                         "symmetric 3x3 matrix, or {box: [a, b, c]} (m) for a uniform box",
                         source=system.source, key="payload.inertia")
