"""Verified formations along a segment's payload path (continuation).

Between waypoints the payload pose follows :class:`~formation_opt.trajectory._polynomial.PosePath`;
straight interpolation of two formations is not a valid formation in between (cable lengths,
safe distance), so formations are solved along the path, each warm started from the previous
one without a fresh-start comparison (it stays on the branch it follows), bisected where a
cable turns by more than :data:`JUMP_TOL`, and, when the path arrives at the next waypoint on
another branch than the mission's formation there, ended at the formation it arrives at
(:attr:`SegmentPath.arrival`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..formation import FormationResult, FormationSolver
from ..model import System, attachment_points
from ._polynomial import PosePath

JUMP_TOL = 0.25          # largest change of a cable's unit vector between continuation samples
REFINE_DEPTH = 3         # bisection levels tried on a jump before calling it a branch switch


# --------------------------------------------------------------------------- continuation
@dataclass(eq=False)
class SegmentPath:
    """Verified formations along one segment's path parameter.

    Attributes
    ----------
    index : int
    pose : PosePath
    s : ndarray, shape (M,)
        Path parameters of the kept formations (0 and 1 included).
    formations : list of FormationResult
        Verified formations at ``s`` (the mission's at 0 and 1).
    failed_s : list of float
        Path parameters where no verified formation was found.
    switches : list of dict
        Jumps between neighbouring formations that refinement did not resolve.
    solves : int
    arrival : FormationResult or None
        The formation the continuation arrived at when it replaced the mission's formation at
        the segment's end (which was on another branch).
    samples : dict or None
        What the references are fitted to when not the formations themselves (a quasi-static
        segment whose formations kink, :mod:`._kinks`): ``s`` (K,), ``positions_m``,
        ``references_m`` and ``thrusts_n`` (K, n, 3).
    """

    index: int
    pose: PosePath
    s: np.ndarray
    formations: list[FormationResult]
    failed_s: list[float] = field(default_factory=list)
    switches: list[dict] = field(default_factory=list)
    solves: int = 0
    samples: dict | None = None
    arrival: FormationResult | None = None

    @property
    def fit_s(self) -> np.ndarray:
        """Path parameters of the samples the references are fitted to, shape (K,)."""
        return self.s if self.samples is None else self.samples["s"]

    def fit_samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(references_m, positions_m, thrusts_n)`` at :attr:`fit_s`, each (K, n, 3)."""
        if self.samples is not None:
            return (self.samples["references_m"], self.samples["positions_m"],
                    self.samples["thrusts_n"])
        return tuple(np.stack([getattr(f, k) for f in self.formations])
                     for k in ("references_m", "positions_m", "thrusts_n"))


def _cable_dirs(system: System, f: FormationResult) -> np.ndarray:
    p = attachment_points(system, f.position_m, f.rotation)
    return (f.positions_m - p) / system.cable_lengths_m[:, None]


def _jump(system: System, a: FormationResult, b: FormationResult) -> np.ndarray:
    """Per-drone change of the cable unit vector between two formations, shape (n,)."""
    return np.linalg.norm(_cable_dirs(system, b) - _cable_dirs(system, a), axis=1)


def continue_segment(solver: FormationSolver, index: int, f0: FormationResult,
                     f1: FormationResult, intermediate: int) -> SegmentPath:
    """Warm-started formations along the payload path from ``f0`` to ``f1``.

    Parameters
    ----------
    solver : FormationSolver
    index : int
        Segment index (for messages).
    f0, f1 : FormationResult
        Verified formations at the segment's ends (the mission's).
    intermediate : int
        Interior samples, equally spaced in ``s``; pairs whose cables turn by more than
        ``JUMP_TOL`` are bisected up to ``REFINE_DEPTH`` times.

    Returns
    -------
    SegmentPath
    """
    system = solver.system
    pose = PosePath.between(f0.position_m, f0.rotation, f1.position_m, f1.rotation)
    path = SegmentPath(index, pose, np.zeros(0), [])
    # the run's seed (``--seed`` -> SolverOptions.seed) and the segment index: reproducible,
    # independent per segment, and a different seed gives different fallback starts
    rng = np.random.default_rng(np.random.SeedSequence(solver.options.seed, spawn_key=(index,)))

    def solve_at(s: float, warm: FormationResult, record: bool = True) -> FormationResult | None:
        path.solves += 1
        if s == 1.0:        # the waypoint's own pose (the path's can be an ulp off)
            pos, R = f1.position_m, f1.rotation
        else:
            pos, R = pose.position(s), pose.rotation(s)[0]
        # refresh=0: stay on the branch being followed (no fresh-start comparison); a failed
        # warm start still falls back to the solver's multistart
        r = solver.solve(pos, R, warm=warm, rng=rng, previous_positions_m=warm.positions_m,
                         refresh=0)
        if r.success:
            return r
        if record:
            path.failed_s.append(float(s))
        return None

    pts: list[tuple[float, FormationResult]] = [(0.0, f0)]
    prev = f0
    for s in np.linspace(0.0, 1.0, intermediate + 2)[1:-1]:
        r = solve_at(float(s), prev)
        if r is not None:
            pts.append((float(s), r))
            prev = r
    pts.append((1.0, f1))

    # refine jumps by bisection, warm starting from the left neighbour
    for _depth in range(REFINE_DEPTH):
        out = [pts[0]]
        changed = False
        for (sa, fa), (sb, fb) in zip(pts[:-1], pts[1:]):
            if _jump(system, fa, fb).max() > JUMP_TOL and sb - sa > 1e-4:
                sm = 0.5 * (sa + sb)
                r = solve_at(sm, fa)
                if r is not None:
                    out.append((sm, r))
                    changed = True
            out.append((sb, fb))
        pts = out
        if not changed:
            break
    # the continuation arrives on another branch than the mission's formation at the next
    # waypoint (that one was solved from the previous waypoint, not along the path): the
    # formation it arrives at replaces it, when verified and continuous with the path
    (sa, fa), (_, fb) = pts[-2], pts[-1]
    if len(pts) > 2 and _jump(system, fa, fb).max() > JUMP_TOL:
        arrival = solve_at(1.0, fa, record=False)
        if arrival is not None and _jump(system, fa, arrival).max() <= JUMP_TOL:
            pts[-1] = (1.0, arrival)
            path.arrival = arrival
    for (sa, fa), (sb, fb) in zip(pts[:-1], pts[1:]):
        j = _jump(system, fa, fb)
        if j.max() > JUMP_TOL:
            path.switches.append({"s": (sa, sb), "drones": [int(i) for i in np.flatnonzero(j > JUMP_TOL)],
                                  "value": float(j.max())})
    path.s = np.array([p[0] for p in pts])
    path.formations = [p[1] for p in pts]
    return path


def hold_path(f0: FormationResult) -> SegmentPath:
    """The degenerate 'segment' of a one-waypoint mission: the formation held."""
    pose = PosePath.between(f0.position_m, f0.rotation, f0.position_m, f0.rotation)
    return SegmentPath(0, pose, np.array([0.0, 1.0]), [f0, f0])
