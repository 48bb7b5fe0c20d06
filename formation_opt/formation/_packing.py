"""The packing (volume) bound: a team too tightly packed for its cables, refused before solving.

Drone ``i`` hangs on a taut cable, ``||q_i - p_i|| = l_i`` (the NLP's ``cable_length`` rows),
and every pair keeps its safe distance, ``||q_i - q_j|| >= d_ij``. With radii
``r_i = min_j d_ij / 2`` the balls ``B(q_i, r_i)`` are pairwise disjoint (``r_i + r_j <= d_ij``),
and by the triangle inequality ball ``i`` lies in the shell
``l_i - r_i <= ||x - p_i|| <= l_i + r_i`` around its attachment point (and, with altitude
bounds, in the slab ``min_altitude - r_i <= z <= max_altitude + r_i``). Disjoint sets inside a
region have at most its volume, so

    sum_i 4/3 pi r_i^3  <=  vol( union_i shell_i  intersected with the slab )

is necessary for any formation (density 1: no packing density is assumed). Thinner shells
``l_i - t <= ||x - p_i|| <= l_i + t`` (``t < r_i``) give more conditions of the same kind: the
part of ball ``i`` inside its shell has a volume independent of where ``q_i`` sits on its cable
sphere (two-ball lenses), and those parts are disjoint too; drones sharing one hook are caught
by thin shells (the cap bound ``n pi r^2 <= 4 pi l^2`` in the limit). The right-hand side is
bounded from above column by column (:func:`room_upper_bound_m3`; exact for one attachment
point), and lengths get the verifier's tolerance, so the test only refuses teams that have no
formation. docs/model.md, "Feasibility pre-checks", has the derivation.
"""

from __future__ import annotations

import numpy as np

from ..model import System, attachment_points
from ._verify import TOL_LENGTH_M

_LENGTH_TOL_M = TOL_LENGTH_M   # a formation the verifier accepts may miss cable lengths, safe
                               # distances and altitude bounds by this much: the bound allows it
_CELLS = 160            # grid cells per side of the column integration


def packing_radii_m(system: System) -> np.ndarray:
    """Radii ``r_i = min_{j != i} d_ij / 2`` of pairwise disjoint balls around the drones, (n,)."""
    d = np.triu(np.array(system.constraints.safe_distance_m, float), 1)
    if system.n < 2:
        return np.zeros(system.n)
    d = d + d.T                   # (the upper triangle, as the verifier reads it)
    np.fill_diagonal(d, np.inf)
    return np.maximum(d.min(axis=1) - _LENGTH_TOL_M, 0.0) / 2.0


def _slab(system: System, r: np.ndarray) -> tuple[float, float]:
    c = system.constraints
    lo = -np.inf if c.min_altitude_m is None else c.min_altitude_m - float(r.max()) - _LENGTH_TOL_M
    hi = np.inf if c.max_altitude_m is None else c.max_altitude_m + float(r.max()) + _LENGTH_TOL_M
    return lo, hi


def room_upper_bound_m3(centres_m, outer_m, inner_m, z_lo: float = -np.inf,
                        z_hi: float = np.inf, cells: int = _CELLS) -> float:
    """Upper bound on ``vol(union_i {outer_i >= ||x - c_i|| >= inner_i}, z_lo <= z <= z_hi)``.

    The xy bounding box is cut into ``cells x cells`` columns. Over a column each shell covers
    at most the z-intervals ``c_z +- [h_in, h_out]`` with ``h_out`` the outer half-chord at the
    column point nearest to ``c_i`` and ``h_in`` the inner half-chord at the farthest one; the
    measure of the union of these intervals (clipped to the slab) times the column's area bounds
    the true volume in that column from above.

    Parameters
    ----------
    centres_m : array_like, shape (n, 3)
    outer_m, inner_m : array_like, shape (n,)
        Outer and inner radii (``inner < outer``; ``inner <= 0``: a full ball).
    z_lo, z_hi : float
        The slab (infinite: none).
    cells : int

    Returns
    -------
    float
        The bound in m^3.
    """
    c = np.asarray(centres_m, float).reshape(-1, 3)
    R = np.asarray(outer_m, float)
    rho = np.maximum(np.asarray(inner_m, float), 0.0)
    lo_xy = (c[:, :2] - R[:, None]).min(axis=0)
    hi_xy = (c[:, :2] + R[:, None]).max(axis=0)
    h = (hi_xy - lo_xy) / cells
    ex = lo_xy[0] + h[0] * np.arange(cells + 1)
    ey = lo_xy[1] + h[1] * np.arange(cells + 1)
    X0, Y0 = np.meshgrid(ex[:-1], ey[:-1], indexing="ij")
    X0, Y0 = X0.ravel()[:, None], Y0.ravel()[:, None]        # cell corners (m, 1)
    X1, Y1 = X0 + h[0], Y0 + h[1]
    cx, cy = c[None, :, 0], c[None, :, 1]
    dx_near = np.maximum(np.maximum(X0 - cx, cx - X1), 0.0)
    dy_near = np.maximum(np.maximum(Y0 - cy, cy - Y1), 0.0)
    dx_far = np.maximum(np.abs(X0 - cx), np.abs(X1 - cx))
    dy_far = np.maximum(np.abs(Y0 - cy), np.abs(Y1 - cy))
    near2 = dx_near ** 2 + dy_near ** 2
    far2 = dx_far ** 2 + dy_far ** 2
    h_out = np.sqrt(np.maximum(R[None] ** 2 - near2, 0.0))
    h_in = np.sqrt(np.maximum(rho[None] ** 2 - far2, 0.0))
    hit = R[None] ** 2 > near2
    cz = c[None, :, 2]
    starts = np.concatenate([cz - h_out, cz + h_in], axis=1)
    ends = np.concatenate([cz - h_in, cz + h_out], axis=1)
    keep = np.concatenate([hit, hit], axis=1)
    starts = np.clip(starts, z_lo, z_hi)
    ends = np.clip(ends, z_lo, z_hi)
    starts = np.where(keep, starts, 0.0)
    ends = np.where(keep, ends, 0.0)                        # empty intervals [0, 0]
    order = np.argsort(starts, axis=1)
    s = np.take_along_axis(starts, order, axis=1)
    e = np.take_along_axis(ends, order, axis=1)
    reach = np.maximum.accumulate(e, axis=1)
    prev = np.concatenate([np.full((e.shape[0], 1), -np.inf), reach[:, :-1]], axis=1)
    length = np.maximum(e - np.maximum(s, prev), 0.0).sum(axis=1)
    return float(length.sum() * h[0] * h[1])


def _ball_slab_m3(R: np.ndarray, cz: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Exact volume of balls (radius ``R``, centre height ``cz``) inside ``lo <= z <= hi``."""
    a = np.clip(lo - cz, -R, R)
    b = np.clip(hi - cz, -R, R)
    def prim(t):   # integral of pi (R^2 - t^2) dt
        return np.pi * (R ** 2 * t - t ** 3 / 3.0)
    return prim(b) - prim(a)



def lens_m3(R, r, dist) -> np.ndarray:
    """Exact volume of the intersection of balls of radii ``R``, ``r`` whose centres are ``dist``
    apart (broadcast; a radius ``<= 0`` is an empty ball)."""
    R, r, dist = np.broadcast_arrays(*(np.asarray(v, float) for v in (R, r, dist)))
    R, r = np.maximum(R, 0.0), np.maximum(r, 0.0)
    small = np.minimum(R, r)
    inside = dist <= np.abs(R - r)
    apart = dist >= R + r
    dd = np.where(inside | apart, 1.0, dist)
    cap = np.pi * (R + r - dd) ** 2 * (dd ** 2 + 2 * dd * r - 3 * r ** 2 + 2 * dd * R
                                       + 6 * r * R - 3 * R ** 2) / (12 * dd)
    return np.where(apart, 0.0, np.where(inside, 4.0 / 3.0 * np.pi * small ** 3, cap))


def _set_volumes_m3(L: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Volume of ``B(q, r) ∩ {l - t <= ||x - p|| <= l + t}`` with ``||q - p|| = l``, the smaller
    of ``l = L -+ tolerance`` (the cable length as far as the verifier holds it), shape (n,)."""
    def vol(ell):
        return lens_m3(ell + t, r, ell) - lens_m3(ell - t, r, ell)
    return np.minimum(vol(L - _LENGTH_TOL_M), vol(L + _LENGTH_TOL_M))


SHELL_FRACTIONS = (1.0, 0.75, 0.5, 0.25)   # half-thicknesses t = fraction x r_i tried: thin
# shells suit drones that share (nearly) one cable sphere, thick ones spread attachments


def packing_volumes(system: System, position_m, rotation, scale: float = 1.0,
                    fraction: float = 1.0, cells: int = _CELLS, fast: bool = True
                    ) -> tuple[float, float]:
    """What the drones' disjoint sets need and an upper bound on the room they have, in m^3.

    With ``t_i = fraction * r_i`` drone i's set is its ball ``B(q_i, r_i)`` cut to the shell
    ``l_i - t_i <= ||x - p_i|| <= l_i + t_i`` (the whole ball for ``fraction = 1``); its volume
    is the same wherever ``q_i`` sits on the cable sphere (two-ball lenses, exact).

    Parameters
    ----------
    system : System
    position_m : array_like, shape (3,)
    rotation : array_like, shape (3, 3)
    scale : float
        Safe distances multiplied by this (the threshold in the message).
    fraction : float
        Shell half-thickness as a fraction of ``r_i`` (``0 < fraction <= 1``).
    cells : int
        Columns per side of :func:`room_upper_bound_m3`.
    fast : bool
        Skip the union (``room = inf``) when the largest single shell holds ``need``.

    Returns
    -------
    need_m3, room_m3 : float
        ``sum_i vol(set_i)`` and the bound on the union of the shells (``inf``: not computed,
        because one shell alone holds every set).
    """
    r = packing_radii_m(system) * scale
    L = system.cable_lengths_m
    t = fraction * r
    need = float(_set_volumes_m3(L, r, t).sum())
    if need == 0.0:
        return 0.0, float("inf")
    p = attachment_points(system, position_m, rotation)
    R = L + t + _LENGTH_TOL_M
    rho = np.maximum(L - t - _LENGTH_TOL_M, 0.0)
    lo, hi = _slab(system, r)
    # fast path: the union holds at least the largest single shell (exact volume)
    one = _ball_slab_m3(R, p[:, 2], lo, hi) - _ball_slab_m3(rho, p[:, 2], lo, hi)
    if fast and need <= float(one.max()):
        return need, float("inf")
    if float(np.linalg.norm(p - p[0], axis=1).max()) <= _LENGTH_TOL_M:
        # one attachment point (a point-mass payload): concentric shells, the union exactly
        return need, _concentric_m3(R + _LENGTH_TOL_M, np.maximum(rho - _LENGTH_TOL_M, 0.0),
                                    p[0, 2], lo, hi)
    return need, room_upper_bound_m3(p, R, rho, lo, hi, cells)


def _concentric_m3(R: np.ndarray, rho: np.ndarray, cz: float, lo: float, hi: float) -> float:
    """Volume of a union of concentric shells ``[rho_i, R_i]`` inside the slab (exact)."""
    total, top = 0.0, 0.0
    for a, b in sorted(zip(rho.tolist(), R.tolist())):
        a = max(a, top)
        if b > a:
            total += float(_ball_slab_m3(np.array(b), cz, lo, hi) - _ball_slab_m3(np.array(a), cz, lo, hi))
            top = b
    return total


def _assess(system: System, pos, Rm, scale: float, cells: int | None,
            fractions=SHELL_FRACTIONS, fast: bool = True) -> list[tuple]:
    """``(fraction, need, room)`` for every shell thickness; ``cells=None``: 64 columns a side,
    refined to ``_CELLS`` where the coarse bound is within 10 % of deciding."""
    out = []
    for f in fractions:
        need, room = packing_volumes(system, pos, Rm, scale, f, cells or 64, fast)
        if cells is None and 0.9 * room < need <= room:
            need, room = packing_volumes(system, pos, Rm, scale, f, _CELLS, fast)
        out.append((f, need, room))
    return out


def packing_condition(system: System, position_m, rotation) -> str | None:
    """The sentence refusing an over-packed team at this pose, or None when the bound holds.

    Every shell thickness of ``SHELL_FRACTIONS`` gives a necessary condition; the message
    reports the most violated one, the number of drones the bound leaves room for and the
    safe distance from which it refuses (bisected on the coarse grid). Without altitude bounds
    the union's volume is the same at every pose: one answer per system, computed in the
    payload frame. Where altitude bounds cut a shell the room is smaller: that pose is bounded
    with them too, when the volumes without them are within a factor 2 (skipping it only ever
    forgoes a refusal).
    """
    msg, ratios = _free(system)
    near = tuple(f for f, q in zip(SHELL_FRACTIONS, ratios) if q >= 0.5)
    if msg is not None or not near or not _slab_cuts(system, position_m, rotation):
        return msg
    key = (tuple(np.asarray(position_m, float).tolist()),
           tuple(np.asarray(rotation, float).ravel().tolist()))
    hit = _POSE.get(id(system))
    if hit is not None and hit[0] is system and hit[1] == key:
        return hit[2]
    msg = _verdict(system, position_m, rotation, near)[0]
    _remember(_POSE, system, (system, key, msg))
    return msg


def packing_fill(system: System, position_m, rotation) -> float:
    """The largest ``need / room`` of the bound at this pose (refused above 1)."""
    ratios = _free(system)[1]
    if _slab_cuts(system, position_m, rotation):
        ratios = _verdict(system, position_m, rotation, SHELL_FRACTIONS, fast=False)[1]
    return float(max(ratios))


_FREE: dict = {}   # id(system) -> (system, message, need / room per fraction) without altitude bounds
_POSE: dict = {}   # id(system) -> (system, pose, message) of the last pose the bounds cut


def _remember(cache: dict, system: System, entry: tuple) -> None:
    if len(cache) > 64:
        cache.clear()
    cache[id(system)] = entry


def _free(system: System) -> tuple[str | None, list[float]]:
    hit = _FREE.get(id(system))
    if hit is not None and hit[0] is system:
        return hit[1], hit[2]
    from dataclasses import replace

    c = system.constraints
    free = replace(system, constraints=replace(c, min_altitude_m=None, max_altitude_m=None)) \
        if c.min_altitude_m is not None or c.max_altitude_m is not None else system
    cheap = _single_shell_ratios(free)
    if max(cheap) < 0.5:
        # the union holds at least the largest shell, so need / room <= these < 0.5: neither a
        # refusal nor a near case, and the column bound (12-37 ms a system, paid by every case
        # of a grid study) is not needed
        msg, ratios = None, cheap
    else:
        msg, ratios = _verdict(free, np.zeros(3), np.eye(3), SHELL_FRACTIONS, fast=False)
    _remember(_FREE, system, (system, msg, ratios))
    return msg, ratios


def _single_shell_ratios(system: System) -> list[float]:
    """Upper bounds on ``need / room`` per shell fraction without altitude bounds: ``need``
    over the largest single shell's volume (the union's room is at least that)."""
    r = packing_radii_m(system)
    L = system.cable_lengths_m
    out = []
    for f in SHELL_FRACTIONS:
        t = f * r
        need = float(_set_volumes_m3(L, r, t).sum())
        R = L + t + _LENGTH_TOL_M
        rho = np.maximum(L - t - _LENGTH_TOL_M, 0.0)
        z = np.zeros_like(R)
        one = float((_ball_slab_m3(R, z, -np.inf, np.inf)
                     - _ball_slab_m3(rho, z, -np.inf, np.inf)).max())
        out.append(need / one if one > 0 else (0.0 if need == 0 else np.inf))
    return out


def _slab_cuts(system: System, position_m, rotation) -> bool:
    r = packing_radii_m(system)
    lo, hi = _slab(system, r)
    z = attachment_points(system, position_m, rotation)[:, 2]
    reach = system.cable_lengths_m + r + 2 * _LENGTH_TOL_M
    return float(np.min(z - reach)) < lo or float(np.max(z + reach)) > hi


def _verdict(system: System, pos, Rm, fractions, fast: bool = True
             ) -> tuple[str | None, list[float]]:
    """The message (None: not refused) and need / room per fraction at this pose."""
    res = _assess(system, pos, Rm, 1.0, None, fractions, fast)
    ratios = [need / room if room > 0 else np.inf for _, need, room in res]
    worst = int(np.argmax(ratios))
    msg = _message(system, pos, Rm, res, res[worst]) if ratios[worst] > 1.0 else None
    return msg, [float(q) for q in ratios]


def _message(system: System, pos, Rm, res: list[tuple], worst: tuple) -> str:
    f, need, room = worst
    lo_s, hi_s = 0.0, 1.0
    for _ in range(12):
        mid = 0.5 * (lo_s + hi_s)
        refused = any(n_m > r_m for _, n_m, r_m in _assess(system, pos, Rm, mid, 64))
        lo_s, hi_s = (mid, hi_s) if not refused else (lo_s, mid)
    r = packing_radii_m(system)
    L = system.cable_lengths_m
    k = system.n
    for fr, _, rm in res:       # room for at most k drones: the smallest sets first
        per = np.sort(_set_volumes_m3(L, r, fr * r))
        k = min(k, int(np.searchsorted(np.cumsum(per), rm * (1 + 1e-12), side="right")))
    d = np.asarray(system.constraints.safe_distance_m, float)[np.triu_indices(system.n, 1)]
    uniform = np.ptp(d) <= 1e-12 * max(d.max(), 1.0)
    at = f"at safe distance {d.max():.4g} m" if uniform else \
        f"at safe distances up to {d.max():.4g} m"
    fix = (f"reduce safe_distance below {_floor3(hi_s * d.max())} m" if uniform else
           f"scale the safe distances by less than {_floor3(hi_s)}")
    what = ("(disjoint balls of radius d_s/2 around them); within their cables' reach there is"
            if f == 1.0 else
            f"(the parts of disjoint balls of radius d_s/2 around them within {f:g} d_s/2 of "
            f"each drone's cable sphere); those shells hold")
    return (f"packing: {system.n} drones {at} need {need:.4g} m^3 of room {what} at most "
            f"{room:.4g} m^3 (room for the balls of {k} of them): {fix}, lengthen the cables "
            f"or use fewer drones (a volume bound: docs/model.md, "
            f"\"Feasibility pre-checks\")")


def _floor3(x: float) -> str:
    """``x`` rounded down to 3 significant digits (a threshold to stay below)."""
    e = 10.0 ** (np.floor(np.log10(abs(x))) - 2) if x > 0 else 1.0
    return f"{np.floor(x / e) * e:.3g}"
