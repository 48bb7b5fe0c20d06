"""Safe distances without the all-pairs wall: which drone pairs get an NLP row.

Every pair ``(i, j)`` with a positive safe distance ``d_ij`` is a row of the full problem, but
most pairs of a large team are far apart in every sensible formation. The solver keeps an
*active set* of pairs:

* a pair whose attachment points are farther apart than ``l_i + l_j + d_ij`` can never violate
  its safe distance (each drone stays on the sphere of radius ``l_i`` about its attachment, and
  the attachment distance does not depend on the payload pose): it is never a row (the
  *reach* set holds the others);
* the set starts with the reachable pairs whose attachments are closer than ``d_ij``, and
  those closer than ``1.25 d_ij`` in the splayed and the staggered geometric patterns
  (:func:`pattern_positions`, :func:`pattern_start`); for a large team instead those closer
  than ``2 d_ij`` in its spread starts (``_spread.py``; ``FormationSolver`` adds the pairs of
  every start before solving it);
* when a converged solution violates a left-out pair, every left-out reachable pair closer than
  ``1.25 d_ij`` (large teams: ``1.6 d_ij``) in it joins the set, the NLP is rebuilt (once per new set) and that candidate is
  re-solved from where it stopped.

A formation that satisfies every active row and every left-out pair is a KKT point of the
full problem too (the left-out rows are inactive, with zero multipliers), and the answer is
verified against all pairs by ``verify_formation`` as before.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points

PATTERN_TILT_DEG = 35.0  # tilt of the geometric pattern start (typical of optimised formations)
GROW_FACTOR = 1.25       # a left-out pair closer than this times d_ij joins the active set


def _pair_arrays(system: System) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = system.n
    iu, ju = np.triu_indices(n, 1)
    d = system.constraints.safe_distance_m[iu, ju]
    keep = d > 0
    return iu[keep], ju[keep], d[keep]


def reach_pairs(system: System) -> frozenset:
    """Pairs ``(i, j)``, ``i < j``, that can ever come closer than their safe distance."""
    i, j, d = _pair_arrays(system)
    r = np.asarray(system.payload.attachments_m, float)
    L = system.cable_lengths_m
    dist = np.linalg.norm(r[i] - r[j], axis=1)
    ok = dist < L[i] + L[j] + d
    return frozenset(zip(i[ok].tolist(), j[ok].tolist()))


def _azimuths(system: System, p: np.ndarray) -> np.ndarray:
    n = system.n
    h = p[:, :2] - p[:, :2].mean(axis=0)
    if np.all(np.linalg.norm(h, axis=1) > 1e-6):
        return np.arctan2(h[:, 1], h[:, 0])
    return np.arange(n) * 2 * np.pi / n  # point mass: evenly spaced


def pattern_positions(system: System, position_m, rotation, tilt_deg: float = PATTERN_TILT_DEG
                      ) -> np.ndarray:
    """Splayed pattern: each cable tilted ``tilt_deg`` outward along its attachment's azimuth.

    Returns
    -------
    ndarray, shape (n, 3)
    """
    p = attachment_points(system, position_m, rotation)
    az = _azimuths(system, p)
    t = np.radians(tilt_deg)
    u = np.stack([np.sin(t) * np.cos(az), np.sin(t) * np.sin(az), np.full_like(az, np.cos(t))],
                 axis=1)
    return p + system.cable_lengths_m[:, None] * u


def staggered_tilts_deg(system: System) -> np.ndarray:
    """Per-drone tilts of the staggered pattern, shape (n,).

    One ring of drones at ``PATTERN_TILT_DEG`` holds about ``2 pi rho / d`` drones at the safe
    distance ``d`` (``rho``: the ring's radius); a larger team is split, in azimuth order, over
    ``m`` rings of tilts 15-65 degrees (at most 6), each ring at its own radius and height.
    """
    n = system.n
    r = np.asarray(system.payload.attachments_m, float)
    L = system.cable_lengths_m
    d = float(np.max(system.constraints.safe_distance_m, initial=0.0))
    rho = float(np.mean(np.linalg.norm(r[:, :2] - r[:, :2].mean(axis=0), axis=1))
                + np.mean(L) * np.sin(np.radians(PATTERN_TILT_DEG)))
    m = int(min(6, max(1, np.ceil(n * d / (2 * np.pi * max(rho, 1e-6))))))
    if m == 1:
        return np.full(n, PATTERN_TILT_DEG)
    tilts = np.linspace(15.0, 65.0, m)
    order = np.argsort(_azimuths(system, attachment_points(system, np.zeros(3), np.eye(3))))
    out = np.empty(n)
    out[order] = tilts[np.arange(n) % m]
    return out


def pattern_start(system: System, position_m, rotation) -> np.ndarray:
    """The deterministic geometric start ``x = [q (3n), T (n)]`` of a large team.

    Cables splayed outward along their attachments' azimuths, staggered over rings of
    different tilts when one ring cannot hold the team at its safe distances
    (:func:`staggered_tilts_deg`).
    """
    tilt = np.radians(staggered_tilts_deg(system))
    p = attachment_points(system, position_m, rotation)
    az = _azimuths(system, p)
    u = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=1)
    q = p + system.cable_lengths_m[:, None] * u
    n = system.n
    T = np.full(n, max(system.payload.mass_kg * system.gravity / n, 1e-3)) / np.cos(tilt)
    return np.concatenate([q.ravel(), np.maximum(T, system.constraints.min_tension_n)])


def close_left_out(system: System, positions_m, active, reach, factor: float = GROW_FACTOR
                   ) -> set:
    """Reachable pairs not in ``active`` closer than ``factor * d_ij`` at ``positions_m``."""
    i, j, d = _pair_arrays(system)
    q = np.asarray(positions_m, float)
    dist = np.linalg.norm(q[i] - q[j], axis=1)
    idx = np.nonzero(dist < factor * d)[0]
    return {(int(i[k]), int(j[k])) for k in idx
            if (int(i[k]), int(j[k])) in reach and (int(i[k]), int(j[k])) not in active}


def near_pairs(system: System, reach: frozenset) -> set:
    """Pairs whose attachment points are closer than their safe distance."""
    i, j, d = _pair_arrays(system)
    r = np.asarray(system.payload.attachments_m, float)
    near = np.linalg.norm(r[i] - r[j], axis=1) < d
    return {(int(i[k]), int(j[k])) for k in np.nonzero(near)[0]} & reach


def initial_pairs(system: System, reach: frozenset) -> set:
    """The starting active set: near attachments, and pairs close in the splayed patterns."""
    out = near_pairs(system, reach)
    q = pattern_positions(system, np.zeros(3), np.eye(3), PATTERN_TILT_DEG)
    out |= close_left_out(system, q, out, reach)
    q = pattern_start(system, np.zeros(3), np.eye(3))[:3 * system.n].reshape(-1, 3)
    out |= close_left_out(system, q, out, reach)
    return out
