"""Split each drone's Crazyswarm polynomial file into uploads that fit the firmware.

The Crazyflie's high-level commander keeps every uploaded polynomial piece in one trajectory
memory of 4 KB; a degree-7 x, y, z, yaw piece takes 132 bytes, so about 31 pieces fit
(``max_pieces``). A longer mission is flown as a sequence of *parts*, all drones switching at
the same mission times. When the whole mission fits it is one upload (trajectory id 0, piece
offset 0). Otherwise the memory is used as two buffers of ``max_pieces // 2`` pieces: part k
goes to trajectory id ``k % 2`` at piece offset ``(k % 2) * (max_pieces // 2)``, so part k + 1
can be uploaded while part k flies, into the buffer part k - 1 has finished with.

Parts end, where possible, at times where every drone's file has a piece boundary (the
waypoints, where the references are at rest: a part started a little late then only holds a
waypoint a little longer). Only a stretch between two such times that does not fit one buffer
is cut in between, splitting pieces exactly (the polynomial re-expanded about the cut). Every
part has at least two pieces per drone (the loaders read by position and fail on a one-row
file; a single piece is split in two halves).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial

import numpy as np
from scipy.interpolate import PPoly

from ..core import InputError

MAX_PIECES = 31          # 4096-byte trajectory memory / 132 bytes per piece
MIN_PIECES = 2
_TOL_S = 1e-9


@dataclass(frozen=True)
class Part:
    """One upload: the same mission-time window for every drone.

    Attributes
    ----------
    index : int
    trajectory_id : int
    piece_offset : int
        Index of the first piece in the trajectory memory.
    start_s, duration_s : float
        Start (from the start of the trajectory, t = 0 of trajectory.csv) and length of the
        window.
    polys : dict of str -> scipy.interpolate.PPoly
        Each drone's pieces in this window (time from the window's start, world coordinates).
    """

    index: int
    trajectory_id: int
    piece_offset: int
    start_s: float
    duration_s: float
    polys: dict

    @property
    def n_pieces(self) -> dict[str, int]:
        return {name: n_pieces(p) for name, p in self.polys.items()}


def n_pieces(pp: PPoly) -> int:
    return len(pp.x) - 1


def duration(pp: PPoly) -> float:
    return float(pp.x[-1] - pp.x[0])


def taylor(pp: PPoly, t: float, k: int) -> np.ndarray:
    """Descending coefficients (k, D) of the piece at ``t``, re-expanded about ``t``.

    A polynomial equals its Taylor expansion, so the coefficient of ``(x - t)^m`` is
    ``pp(t, nu=m) / m!`` (evaluated in the piece that starts at or contains ``t``).
    """
    return np.stack([np.asarray(pp(t, nu=m)) / factorial(m) for m in range(k - 1, -1, -1)])


def window(pp: PPoly, t0: float, t1: float) -> PPoly:
    """The pieces of ``pp`` covering ``[t0, t1]`` (times from its start), cut exactly; the
    result's time starts at 0."""
    x = pp.x - pp.x[0]
    inner = x[(x > t0 + _TOL_S) & (x < t1 - _TOL_S)]
    knots = np.concatenate([[t0], inner, [t1]])
    K = pp.c.shape[0]
    cols = []
    for a in knots[:-1]:
        at = np.flatnonzero(np.abs(x[:-1] - a) <= _TOL_S)
        cols.append(pp.c[:, at[0]] if at.size else taylor(pp, pp.x[0] + a, K))  # exact, or cut
    return PPoly(np.stack(cols, axis=1), knots - t0)                           # (K, P, D)


def at_least_two(pp: PPoly) -> PPoly:
    """Split the longest piece in halves until there are :data:`MIN_PIECES` pieces."""
    while n_pieces(pp) < MIN_PIECES:
        h = np.diff(pp.x)
        p = int(np.argmax(h))
        mid = pp.x[p] + h[p] / 2
        c_mid = taylor(pp, mid, pp.c.shape[0])
        c = np.concatenate([pp.c[:, :p + 1], c_mid[:, None], pp.c[:, p + 1:]], axis=1)
        pp = PPoly(c, np.insert(pp.x, p + 1, mid))
    return pp


def _merge(times: np.ndarray) -> np.ndarray:
    times = np.sort(times)
    keep = np.concatenate([[True], np.diff(times) > _TOL_S])
    return times[keep]


def _count(breaks: np.ndarray, a: float, b: float) -> int:
    """Pieces in ``(a, b)`` after cutting at a and b."""
    inner = np.sum((breaks > a + _TOL_S) & (breaks < b - _TOL_S))
    return int(inner) + 1


def split(polys: dict, max_pieces: int = MAX_PIECES, rest_s=None) -> list[Part]:
    """Split every drone's trajectory into parts that fit the trajectory memory.

    Parameters
    ----------
    polys : dict of str -> scipy.interpolate.PPoly
        Each drone's whole trajectory (the ``crazyswarm/<drone>.csv`` files); equal durations.
    max_pieces : int
        Pieces the trajectory memory holds (at least 4: two buffers of two pieces).
    rest_s : array_like, optional
        Times (from the start) where the references are at rest (the waypoints): preferred
        cuts, then times where every drone has a piece boundary, then any piece boundary.

    Returns
    -------
    list of Part
        In flight order, contiguous in time.

    Raises
    ------
    InputError
        Trajectories of different durations, or ``max_pieces`` below 4.
    """
    if max_pieces < 2 * MIN_PIECES:
        raise InputError(f"expected max_pieces >= {2 * MIN_PIECES}, got {max_pieces}",
                         key="export.crazyswarm.max_pieces")
    names = list(polys)
    T = duration(polys[names[0]])
    for name in names:
        if abs(duration(polys[name]) - T) > 1e-6:
            raise InputError(f"crazyswarm/{name}.csv lasts {duration(polys[name]):.6f} s but "
                             f"{names[0]}'s lasts {T:.6f} s (files of different runs?)",
                             key="Duration")
    if max(n_pieces(p) for p in polys.values()) <= max_pieces:
        return [Part(0, 0, 0, 0.0, T, {n: at_least_two(PPoly(p.c, p.x - p.x[0]))
                                        for n, p in polys.items()})]
    cap = max_pieces // 2
    breaks = {n: p.x - p.x[0] for n, p in polys.items()}
    union = _merge(np.concatenate(list(breaks.values())))
    common = [t for t in union if all(np.min(np.abs(b - t)) <= _TOL_S for b in breaks.values())]
    common = np.array(common)
    rest = np.array([common[np.argmin(np.abs(common - t))]          # snapped to the breaks
                     for t in np.atleast_1d(rest_s if rest_s is not None else [])
                     if np.any(np.abs(common - t) <= 1e-6)], float)
    cuts = [0.0]
    while cuts[-1] < T - _TOL_S:
        a = cuts[-1]

        def fits(b: float, a: float = a) -> bool:
            return max(_count(breaks[n], a, b) for n in names) <= cap

        nxt = None
        for cand in (rest, common, union):
            ok = [b for b in cand if b > a + _TOL_S and fits(b)]
            if ok:
                nxt = max(ok)
                break
        cuts.append(float(min(nxt, T)))
    cuts[-1] = T
    parts = []
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        part_polys = {n: at_least_two(window(polys[n], a, b)) for n in names}
        parts.append(Part(k, k % 2, (k % 2) * cap, a, b - a, part_polys))
    return parts
