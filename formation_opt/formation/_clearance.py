"""Cable clearance: cable against cable, and cable against another drone's rotor disc.

Cables are straight segments from the payload attachment ``p_i`` to the drone ``q_i``. Two
checks, both with ``c = constraints.cable_clearance``:

- **cable-drone**: the distance from drone i's centre to cable j (j != i) is at least
  ``rho_i + c``, with ``rho_i`` drone i's rotor radius;
- **cable-cable**: the distance between cables i and j is at least ``c``. Pairs whose
  attachment points are closer than ``c`` (cables that share a hook, a point-mass payload) meet
  at the payload by construction and are not checked.

The distances are exact (clamped closest points, Ericson, *Real-Time Collision Detection*,
§5.1.2 and §5.1.9). The NLP uses the same closest points in CasADi: the minimum of a strictly
convex quadratic over a box is continuously differentiable (Danskin), so IPOPT gets correct
first derivatives. Only pairs that come close are added to the NLP (:func:`close_pairs`).
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points

_EPS = 1e-12


def point_segment_param(x, a, b) -> np.ndarray:
    """The closest point of segment ``[a, b]`` to ``x`` as ``a + t (b - a)``: ``t`` in [0, 1],
    broadcast over leading dims (..., 3) -> (...)."""
    x, a, b = (np.asarray(v, float) for v in (x, a, b))
    d = b - a
    return np.clip(np.sum((x - a) * d, -1) / np.maximum(np.sum(d * d, -1), _EPS), 0.0, 1.0)


def point_segment_distance(x, a, b) -> np.ndarray:
    """Distance from points ``x`` to segments ``[a, b]``, broadcast over leading dims (..., 3)."""
    x, a, b = (np.asarray(v, float) for v in (x, a, b))
    t = point_segment_param(x, a, b)
    return np.linalg.norm(a + t[..., None] * (b - a) - x, axis=-1)


def segment_segment_params(p1, q1, p2, q2) -> tuple[np.ndarray, np.ndarray]:
    """The closest points of segments ``[p1, q1]`` and ``[p2, q2]`` as ``p1 + s (q1 - p1)``
    and ``p2 + t (q2 - p2)``: ``(s, t)``, each in [0, 1], broadcast (..., 3) -> (...)."""
    p1, q1, p2, q2 = (np.asarray(v, float) for v in (p1, q1, p2, q2))
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.sum(d1 * d1, -1), np.sum(d2 * d2, -1)
    b, c, f = np.sum(d1 * d2, -1), np.sum(d1 * r, -1), np.sum(d2 * r, -1)
    den = a * e - b * b
    s = np.where(den > _EPS * np.maximum(a * e, _EPS),
                 np.clip((b * f - c * e) / np.where(den > 0, den, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / np.maximum(e, _EPS)
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where(t == t_c, s, np.clip((b * t_c - c) / np.maximum(a, _EPS), 0.0, 1.0))
    return s, t_c


def segment_segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Distance between segments ``[p1, q1]`` and ``[p2, q2]``, broadcast (..., 3)."""
    p1, q1, p2, q2 = (np.asarray(v, float) for v in (p1, q1, p2, q2))
    s, t = segment_segment_params(p1, q1, p2, q2)
    return np.linalg.norm(p1 + s[..., None] * (q1 - p1) - (p2 + t[..., None] * (q2 - p2)), axis=-1)


def _pair_index(system: System) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays (P, 2) of the drone-cable and cable-cable pairs (cached per system)."""
    key = (id(system), system.n, system.constraints.cable_clearance_m)
    hit = _PAIR_CACHE.get(key)
    if hit is not None and hit[0] is system:
        return hit[1], hit[2]
    n = system.n
    r = np.asarray(system.payload.attachments_m, float)
    c = system.constraints.cable_clearance_m
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    off = ii != jj
    drone = np.stack([ii[off], jj[off]], axis=1)
    iu, ju = np.triu_indices(n, 1)
    far = np.linalg.norm(r[iu] - r[ju], axis=1) >= max(c, 1e-9)
    cable = np.stack([iu[far], ju[far]], axis=1)
    if len(_PAIR_CACHE) > 32:
        _PAIR_CACHE.clear()
    _PAIR_CACHE[key] = (system, drone, cable)
    return drone, cable


_PAIR_CACHE: dict = {}


def checked_pairs(system: System, position_m=None, rotation=None):
    """The pairs the clearance applies to.

    Returns
    -------
    drone_pairs : list of (i, j)
        Drone i against cable j, i != j.
    cable_pairs : list of (i, j)
        Cables i < j whose attachment points are at least the clearance apart (in the
        payload frame: the same at every pose).
    """
    drone, cable = _pair_index(system)
    return [tuple(map(int, x)) for x in drone], [tuple(map(int, x)) for x in cable]


def clearance_arrays(system: System, positions_m, attach_m):
    """Distances and required distances of every checked pair, as arrays.

    Returns
    -------
    kind : ndarray of str, shape (P,)
    i, j : ndarray of int, shape (P,)
    distance_m, required_m : ndarray, shape (P,)
    """
    q = np.asarray(positions_m, float)
    p = np.asarray(attach_m, float)
    c = system.constraints.cable_clearance_m
    rho = system.rotor_radii_m
    drone, cable = _pair_index(system)
    di, dj = drone.T
    ci, cj = cable.T
    d_drone = point_segment_distance(q[di], p[dj], q[dj]) if len(di) else np.zeros(0)
    d_cable = segment_segment_distance(p[ci], q[ci], p[cj], q[cj]) if len(ci) else np.zeros(0)
    kind = np.array(["cable_drone"] * len(di) + ["cable_cable"] * len(ci), dtype=object)
    return (kind, np.concatenate([di, ci]), np.concatenate([dj, cj]),
            np.concatenate([d_drone, d_cable]),
            np.concatenate([rho[di] + c, np.full(len(ci), c)]))


def clearances(system: System, position_m, rotation, positions_m, attach_m=None) -> list[dict]:
    """Every checked pair's distance and required distance.

    Parameters
    ----------
    positions_m : array_like, shape (n, 3)
    attach_m : array_like, shape (n, 3), optional
        Attachment points (default: from the pose).

    Returns
    -------
    list of dict
        ``kind`` ("cable_drone": drone i, cable j; or "cable_cable"), ``drones`` (i, j),
        ``distance_m``, ``required_m``.
    """
    p = attachment_points(system, position_m, rotation) if attach_m is None else attach_m
    kind, i, j, d, req = clearance_arrays(system, positions_m, p)
    return [{"kind": str(k), "drones": (int(a), int(b)), "distance_m": float(x),
             "required_m": float(r)} for k, a, b, x, r in zip(kind, i, j, d, req)]


def close_pairs(table: list[dict], factor: float = 1.5) -> set[tuple[str, int, int]]:
    """Pairs closer than ``factor`` times their required distance (candidates for the NLP)."""
    return {(e["kind"], *e["drones"]) for e in table if e["distance_m"] < factor * e["required_m"]}


# --------------------------------------------------------------------------- CasADi
def casadi_point_segment_sq(ca, x, a, b):
    """Squared distance from ``x`` to segment ``[a, b]`` (CasADi expressions, C^1)."""
    d = b - a
    t = ca.fmin(ca.fmax(ca.dot(x - a, d) / (ca.dot(d, d) + _EPS), 0.0), 1.0)
    v = a + t * d - x
    return ca.dot(v, v)


def casadi_segment_segment_sq(ca, p1, q1, p2, q2):
    """Squared distance between two segments (CasADi; clamped closest points)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = ca.dot(d1, d1), ca.dot(d2, d2)
    b, c, f = ca.dot(d1, d2), ca.dot(d1, r), ca.dot(d2, r)
    den = a * e - b * b
    s = ca.if_else(den > 1e-9 * (a * e + _EPS),
                   ca.fmin(ca.fmax((b * f - c * e) / (den + _EPS), 0.0), 1.0), 0.0)
    t = (b * s + f) / (e + _EPS)
    t_c = ca.fmin(ca.fmax(t, 0.0), 1.0)
    s = ca.if_else(t == t_c, s, ca.fmin(ca.fmax((b * t_c - c) / (a + _EPS), 0.0), 1.0))
    v = p1 + s * d1 - (p2 + t_c * d2)
    return ca.dot(v, v)
