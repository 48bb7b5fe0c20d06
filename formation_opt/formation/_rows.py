"""Which safe-distance and clearance rows the NLP carries: covering the starts, growing the active set.

A mixin of :class:`~formation_opt.formation._solver.FormationSolver` (it rebuilds the solver's
``nlp`` when rows are added); kept apart so that each file stays short.
"""

from __future__ import annotations

import numpy as np

from ..model import attachment_points
from ._clearance import clearance_arrays, clearances, close_pairs
from ._pairs import GROW_FACTOR, close_left_out
from ._spread import SPREAD_PAIR_FACTOR

# a large team's attempt that broke a left-out pair is re-solved warm (from where it stopped)
# when every such pair kept at least this fraction of its safe distance, else from its start:
# warm re-solves through deep overlaps (0.1 d) took 150-500 IPOPT iterations at the n = 100
# ring, from 0.83 d 18 iterations
WARM_REGROW_RATIO = 0.5
# rounds of cable-clearance rows of a small team before the whole multistart is solved again
# with them (the 12-drone ring of docs/performance.md needed 10-12)
CLEARANCE_ROUNDS = 40
# a large team's cable pairs closer than this times their clearance in a start get their rows
# before the multistart (ring n = 50, 64 starts: 1.4x less CPU and a lower best than adding them
# after every start broke one; 3 added too many rows and was slower; docs/performance.md)
CLEARANCE_COVER_FACTOR = 2.0


def carry_multipliers(old_nlp, new_nlp, lam_g: np.ndarray) -> np.ndarray:
    """``lam_g`` of ``old_nlp``'s rows placed on the same rows (group name and drones) of
    ``new_nlp``; rows new in ``new_nlp`` get 0. Shape ``(new_nlp.lbg.size,)``."""
    def keys(nlp):      # (group, drones, repeat): the force rows share their drones
        for g in nlp.groups:
            seen: dict = {}
            for k, d in enumerate(g.drones):
                seen[d] = seen.get(d, -1) + 1
                yield (g.name, d, seen[d]), g.rows.start + k

    if np.size(lam_g) != old_nlp.lbg.size:
        raise ValueError(f"lam_g has {np.size(lam_g)} rows, old_nlp {old_nlp.lbg.size}")
    where = dict(keys(old_nlp))
    out = np.zeros(new_nlp.lbg.size)
    for key, row in keys(new_nlp):
        if key in where:
            out[row] = lam_g[where[key]]
    return out


class RowsMixin:
    """Active-set row management for :class:`FormationSolver`."""

    # ------------------------------------------------------------------ active safe pairs
    def _cover_starts(self, x0s, pos, R) -> None:
        """Large teams: give every pair close in any start a row before solving (one rebuild
        at most), so that IPOPT does not run through a left-out pair on its way; the same for
        the cable pairs closer than :data:`CLEARANCE_COVER_FACTOR` times their clearance in a
        start (at the ring n = 50 every one of 64 starts broke a clearance without them, and
        each was solved again)."""
        if self.safe_pairs is None or self.system.n <= self.options.large_team:
            return
        check_clearance = (self.system.constraints.cable_clearance_m > 0
                           or np.any(self.system.rotor_radii_m))
        new: set = set()
        new_clr: set = set()
        p_att = attachment_points(self.system, pos, R)
        for x0 in x0s:
            q = x0[:3 * self.system.n].reshape(-1, 3)
            new |= close_left_out(self.system, q, self.safe_pairs | new, self.reach_pairs,
                                  SPREAD_PAIR_FACTOR)
            if check_clearance:   # (close_pairs on arrays: 64 starts of 100 drones 1.27 -> 0.15 s)
                kind, i, j, d, req = clearance_arrays(self.system, q, p_att)
                near = d < CLEARANCE_COVER_FACTOR * req
                new_clr |= set(zip(kind[near].tolist(), i[near].tolist(), j[near].tolist()))
        new_clr -= self.clearance_pairs
        if new or new_clr:
            self.safe_pairs |= new
            self.clearance_pairs |= new_clr
            self.nlp = self._build()

    def _complete_safe_pairs(self, attempts, par, pos, R, max_rounds: int = 20) -> None:
        """Grow the active set until no converged attempt violates a left-out pair.

        An attempt whose solution breaks a safe distance that has no row gets the rows of every
        left-out pair that came close in it (the NLP is rebuilt once per new set) and is solved
        again: a large team's warm from where it stopped, with its multipliers carried over
        (the new rows' are zero; at the generated n = 100 ring 18 IPOPT iterations instead of
        about 80 from its own start, and lower; docs/performance.md) when the broken pairs are
        still at least ``WARM_REGROW_RATIO`` of their distance apart, else (or if the warm
        solve fails) from its own start; a small team's cold from where it stopped (from its
        own start if that fails). The others are kept as they are. An attempt whose cables came too close gets the cable-clearance
        rows of the pairs that came close in it the same way, for every team size (a 12-drone
        ring needed 12 such rounds, and each had re-run the whole 48-start multistart: 21 s
        for one waypoint, docs/performance.md).
        """
        large = self.system.n > self.options.large_team
        check_clearance = (self.system.constraints.cable_clearance_m > 0
                           or np.any(self.system.rotor_radii_m))
        if self.safe_pairs is None and not check_clearance:
            return
        for rnd in range(max_rounds + 1):
            redo, new, new_clr, close = [], set(), set(), {}
            for k, a in enumerate(attempts):
                if a.physics is None:
                    continue
                add, add_clr = set(), set()
                if self.safe_pairs is not None and "safe_distance" in a.verification.failed:
                    # large teams: a wider margin, so that fewer rounds (rebuilds) are needed
                    add = close_left_out(self.system, a.physics.positions_m, self.safe_pairs,
                                         self.reach_pairs, 1.6 if large else GROW_FACTOR)
                if check_clearance and "cable_clearance" in a.verification.failed:
                    # large teams: cable pairs that came close are added here too, and only the
                    # offending candidate is solved again (not the whole multistart)
                    add_clr = close_pairs(clearances(self.system, pos, R, a.physics.positions_m)
                                          ) - self.clearance_pairs
                if add or add_clr:
                    redo.append(k)
                    # (a clearance row added: from its own start, as before; not measured)
                    close[k] = 0.0 if add_clr else self._closest_ratio(a.physics.positions_m, add)
                    new |= add
                    new_clr |= add_clr
            if not new and not new_clr:
                return
            # a small team (all safe pairs) has only clearance rounds, which max_growth_rounds
            # (the active set's cap) never bounded; past CLEARANCE_ROUNDS the caller's clearance
            # re-solve takes over, as before
            small = self.safe_pairs is None
            if small and rnd == CLEARANCE_ROUNDS and not self._out_of_time():
                return
            if (not small and rnd == max_rounds) or self._out_of_time():
                why = (f"time limit ({self.options.time_limit_s:g} s) reached"
                       if rnd < max_rounds else f"max_growth_rounds={max_rounds} reached")
                note = (f"{why} while {len(redo)} of {len(attempts)} candidates still broke a "
                        f"safe distance or cable clearance without an NLP row")
                if note not in self._limits:     # (a clearance re-solve repeats the rounds)
                    self._limits.append(note)
                return
            if new:
                self.safe_pairs |= new
            self.clearance_pairs |= new_clr
            self.nlp = self._build()
            if self.on_plan is not None:
                self.on_plan(len(redo))      # the re-solves of this growth round
            for k in redo:
                a = attempts[k]
                b = None
                if not large:
                    b = self._run("cold", a.x, par, origin=a.origin)
                elif close[k] >= WARM_REGROW_RATIO or a.x0 is None:
                    # (its multipliers belong to the NLP it was solved with: an attempt made
                    # before a rebuild, e.g. the warm start before _cover_starts, has fewer rows)
                    b = self._run("warm", a.x, par,
                                  carry_multipliers(a.nlp, self.nlp, a.lam_g),
                                  a.lam_x, origin=a.origin)
                # from its own start, with the rows, when that failed (where it stopped can be
                # degenerate for the new rows, e.g. a drone exactly on another cable)
                if (b is None or not b.status.success) and a.x0 is not None:
                    if b is not None and self.on_plan is not None:
                        self.on_plan(1)      # a second run for this candidate
                    b = self._run("cold", a.x0, par, origin=a.origin)
                if a.x0 is not None:     # its own start stays its start
                    b.x0 = a.x0
                attempts[k] = b

    def _closest_ratio(self, positions_m, pairs) -> float:
        """Smallest ``|q_i - q_j| / d_ij`` over ``pairs`` (1 when there are none)."""
        if not pairs:
            return 1.0
        i, j = np.array(sorted(pairs), dtype=int).T
        q = np.asarray(positions_m, float)
        d = self.system.constraints.safe_distance_m[i, j]
        return float(np.min(np.linalg.norm(q[i] - q[j], axis=1) / d))

    # ------------------------------------------------------------------ cable clearance
    def _add_clearance_rows(self, attempts, pos, R, max_pairs: int = 400) -> bool:
        """Add the NLP rows of cable pairs that came close in a converged attempt.

        Only when a converged attempt violates the clearance; then every pair closer than
        1.5 times its required distance in it gets a row, the NLP is rebuilt, and the caller
        solves again. Returns whether rows were added.
        """
        if self.system.constraints.cable_clearance_m <= 0 and not np.any(self.system.rotor_radii_m):
            return False
        new: set = set()
        for a in attempts:
            if a.physics is None or "cable_clearance" not in a.verification.failed:
                continue
            table = clearances(self.system, pos, R, a.physics.positions_m)
            new |= close_pairs(table) - self.clearance_pairs
        if not new or len(self.clearance_pairs) >= max_pairs:
            return False
        self.clearance_pairs |= new
        self.nlp = self._build()
        return True
