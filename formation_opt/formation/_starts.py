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

# the level payload's deterministic starts are carried to a pose whose payload tilt (the angle of
# its z axis from the vertical) is at most CARRY_MAX_TILT_DEG, when every carried cable then still
# points at least CARRY_MIN_ELEVATION_DEG above the horizontal (bench/bench_carry.py: at tilts up
# to 10 degrees as low as the pose's own spread starts on average, above it more often higher)
CARRY_MAX_TILT_DEG = 10.0
CARRY_MIN_ELEVATION_DEG = 0.0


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
        outward splay), shape (4 n,) each.

        They are computed once, for the level payload, and carried rigidly with the payload to
        its pose (``q = q_L + R q_level``; tensions ``w / cos(tilt)`` of the carried cables, as
        in :func:`~formation_opt.formation._spread.spread_start`). A rigid motion keeps every
        pair's distance, so the carried starts keep every pair apart and need no new
        safe-distance rows, and up to the tilt bound below they change continuously with the
        payload's rotation (spread starts computed at each rotation did not: over six attitudes
        within 0.25 degrees of level the best of two starts varied by up to 0.17 % in power at
        n = 50, carried by 0.006 %; bench/bench_carry.py, docs/performance.md, "Deterministic
        starts carried with the payload"). Above a payload tilt of ``CARRY_MAX_TILT_DEG`` (the
        angle of its z axis from the vertical; yaw does not count), or when a carried cable
        would point less than ``CARRY_MIN_ELEVATION_DEG`` above the horizontal, a start is
        computed at the pose's rotation instead (once per rotation): the starts jump there.
        """
        s = self.system
        n = s.n
        R = np.asarray(rotation, float)
        shift = np.tile(np.asarray(position_m, float), n)
        if R[2, 2] < np.cos(np.radians(CARRY_MAX_TILT_DEG)):
            return [np.concatenate([x[:3 * n] + shift, x[3 * n:]]) for x in self._spreads_at(R)]
        L = s.cable_lengths_m
        p_level = np.asarray(s.payload.attachments_m, float)
        out = []
        for k, x in enumerate(self._spreads_at(np.eye(3))):
            q0 = x[:3 * n].reshape(n, 3)
            c0 = q0 - p_level
            c = c0 @ R.T                                         # the carried cables
            if np.all(c[:, 2] >= np.sin(np.radians(CARRY_MIN_ELEVATION_DEG)) * L):
                q = (q0 @ R.T).ravel()
                # w / cos(tilt) at the carried tilt (exactly the level start's at R = I)
                T = np.maximum(x[3 * n:] * (c0[:, 2] / np.maximum(c[:, 2], 1e-3 * L)),
                               s.constraints.min_tension_n)
            else:
                q, T = np.split(self._spreads_at(R)[k], [3 * n])
            out.append(np.concatenate([q + shift, T]))
        return out

    def _spreads_at(self, R: np.ndarray) -> list[np.ndarray]:
        """The two deterministic spread starts computed at rotation ``R`` and position 0
        (cached per rotation)."""
        key = np.round(R, 12).tobytes()
        if key not in self._spreads:
            s = self.system
            z = np.zeros(3)
            p = attachment_points(s, z, R)
            c = pattern_start(s, z, R)[:3 * s.n].reshape(-1, 3) - p
            h0 = [c[:, :2] / np.maximum(c[:, 2:3], 1e-3), outward_slopes(s, z, R)]
            self._spreads[key] = [spread_start(s, z, R, h, self._spread_pairs()) for h in h0]
        return self._spreads[key]

    def _spread_pairs(self):
        return self.reach_pairs if self.reach_pairs else reach_pairs(self.system)

    def multistart_start(self, k: int, rng: np.random.Generator, position_m, rotation
                         ) -> np.ndarray:
        """The ``k``-th start of the multistart, shape (4 n,).

        Small teams (``n <= options.large_team``): a random start (:meth:`random_start`).
        Large teams: spread starts (``formation/_spread.py``): cables tilted just enough to keep
        every pair apart, found from the staggered pattern (``k = 0``), from a mild outward
        splay (``k = 1``) and from that splay with random slopes added (``k >= 2``, ``rng``).
        The first two are the level payload's, carried with the payload
        (:meth:`_deterministic_spreads`); the others are computed at the pose.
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
