"""Initial points of the formation NLP: random, staggered pattern, spreads, the transported warm start.

A mixin of :class:`~formation_opt.formation._solver.FormationSolver` (it uses the solver's
``system``, ``problem``, ``options`` and pair sets); kept apart so that each file stays short.
"""

from __future__ import annotations

import numpy as np

from ..model import attachment_points
from ._pairs import pattern_start, reach_pairs
from ._pool import resolve_workers
from ._result import FormationResult
from ._spread import outward_slopes, spread_start


class StartsMixin:
    """Start construction for :class:`FormationSolver`."""

    # ------------------------------------------------------------------ starts
    def random_start(self, rng: np.random.Generator, position_m, rotation) -> np.ndarray:
        """A random initial point ``x = [q_1..q_n, T_1..T_n]``.

        Most starts splay the cables outward from the payload (each drone's azimuth is its
        attachment's direction from the attachment centroid, or evenly spaced in random order
        for a point mass, perturbed by 20 degrees); the others draw every azimuth uniformly.
        Splayed starts are the better guess for large teams (at n = 50 they converge in about
        half the iterations, to lower costs), so their share grows from 1/2 (n <= 6) to 4/5.
        Tilts are uniform in solid angle up to ``max_tilt_deg``.
        """
        s = self.system
        n = s.n
        p = attachment_points(s, position_m, rotation)
        tilt = np.arccos(rng.uniform(np.cos(np.radians(self.options.max_tilt_deg)), 1.0, n))
        if rng.random() < (0.5 if n <= 6 else 0.8):
            h = p[:, :2] - p[:, :2].mean(axis=0)
            if np.all(np.linalg.norm(h, axis=1) > 1e-6):
                az = np.arctan2(h[:, 1], h[:, 0])
            else:
                az = rng.permutation(n) * 2 * np.pi / n + rng.uniform(0, 2 * np.pi)
            az = az + rng.normal(0.0, np.radians(20.0), n)
        else:
            az = rng.uniform(0.0, 2 * np.pi, n)
        u = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=1)
        q = p + s.cable_lengths_m[:, None] * u
        T = np.full(n, max(s.payload.mass_kg * s.gravity / n, 1e-3)) / np.cos(tilt)
        return np.concatenate([q.ravel(), np.maximum(T, s.constraints.min_tension_n)])

    def pattern_start(self, position_m, rotation) -> np.ndarray:
        """The deterministic splayed pattern of a large team (its first spread start starts here).

        Every cable tilted outward along its attachment's azimuth from the attachment centroid
        (evenly spaced azimuths for a point mass), 35 degrees, or staggered over rings of tilts
        15-65 degrees when one ring cannot hold the team at its safe distances.

        Returns
        -------
        ndarray, shape (4 n,)
        """
        return pattern_start(self.system, position_m, rotation)

    def _deterministic_spreads(self, position_m, rotation) -> list[np.ndarray]:
        """The two deterministic spread starts (from the staggered pattern and from a mild
        outward splay); computed once per payload rotation and moved with the position."""
        s = self.system
        R = np.asarray(rotation, float)
        key = np.round(R, 12).tobytes()
        if key not in self._spreads:
            z = np.zeros(3)
            p = attachment_points(s, z, R)
            c = pattern_start(s, z, R)[:3 * s.n].reshape(-1, 3) - p
            h0 = [c[:, :2] / np.maximum(c[:, 2:3], 1e-3), outward_slopes(s, z, R)]
            self._spreads[key] = [spread_start(s, z, R, h, self._spread_pairs()) for h in h0]
        n = s.n
        shift = np.concatenate([np.tile(np.asarray(position_m, float), n), np.zeros(n)])
        return [x + shift for x in self._spreads[key]]

    def _spread_pairs(self):
        return self.reach_pairs if self.reach_pairs else reach_pairs(self.system)

    def multistart_start(self, k: int, rng: np.random.Generator, position_m, rotation
                         ) -> np.ndarray:
        """The ``k``-th start of the multistart, shape (4 n,).

        Small teams (``n <= options.large_team``): a random start (:meth:`random_start`).
        Large teams: spread starts (``formation/_spread.py``): cables tilted just enough to keep
        every pair apart, found from the staggered pattern (``k = 0``), from a mild outward
        splay (``k = 1``) and from that splay with random slopes added (``k >= 2``, ``rng``).
        """
        s = self.system
        if s.n <= self.options.large_team:
            return self.random_start(rng, position_m, rotation)
        if k < 2:
            return self._deterministic_spreads(position_m, rotation)[k]
        return spread_start(s, position_m, rotation, self._random_slopes(rng, position_m, rotation),
                            self._spread_pairs())

    def _random_slopes(self, rng, position_m, rotation) -> np.ndarray:
        n = self.system.n
        return outward_slopes(self.system, position_m, rotation) + rng.normal(0.0, 0.3, (n, 2))

    def _multistart_starts(self, starts: int, rng, pos, R) -> list[np.ndarray]:
        """The starts ``multistart_start(k)`` for ``k < starts``; a large team's random spread
        starts are computed on the pool when there is one (same draws, same order)."""
        w = min(resolve_workers(self.options.workers), starts)
        if self.system.n <= self.options.large_team or starts <= 2 or w <= 1:
            out = []
            for k in range(starts):   # (a big team's spread starts take a while each)
                if out and self._out_of_time():
                    self._limits.append(f"time limit ({self.options.time_limit_s:g} s) reached "
                                        f"after {len(out)} of {starts} starts")
                    break
                out.append(self.multistart_start(k, rng, pos, R))
            return out
        slopes = [self._random_slopes(rng, pos, R) for _ in range(2, starts)]
        return (self._deterministic_spreads(pos, R)
                + self._get_pool(w).spreads(pos, R, slopes, self._spread_pairs()))

    def transported(self, previous: FormationResult, position_m, rotation) -> np.ndarray:
        """``previous``'s solution moved rigidly with the payload to a new pose.

        Drone positions follow the payload, ``q' = q_L' + R' R^T (q - q_L)``, so every cable
        keeps its length and its direction in the payload frame; tensions are kept. This is the
        warm start (and the reference for continuity) at the next waypoint.

        Returns
        -------
        ndarray, shape (4 n,)
        """
        n = self.system.n
        q = previous.x[:3 * n].reshape(n, 3)
        Rn = np.asarray(rotation, float) @ previous.rotation.T
        q_new = np.asarray(position_m, float)[None, :] + (q - previous.position_m[None, :]) @ Rn.T
        return np.concatenate([q_new.ravel(), previous.x[3 * n:]])
