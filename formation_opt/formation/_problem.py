"""What is solved and which solver runs it, kept apart (rockit style).

:class:`FormationProblem` is the frozen description of eq. 8.3 (corrected) for one system;
:class:`SolverOptions` says how IPOPT runs it and how the multistart behaves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core import InputError
from ..model import System, skew


@dataclass(frozen=True)
class SolverOptions:
    """How the formation NLP is solved.

    Attributes
    ----------
    starts : int or None
        Random starts on the first waypoint and whenever the warm start fails or lands worse
        than a fresh start. ``None``: ``max(16, 4 n)`` (the problem gets more multimodal
        with n: at n = 8 about one random start in five reaches the best formation).
    refresh_starts : int
        Fresh random starts a warm start is compared with at later waypoints (see
        ``refresh_every``).
    refresh_every, refresh_distance_m, refresh_angle_deg
        When the comparison runs on the default warm path (``solve(warm=...)`` without an
        explicit ``refresh``): always when the payload moved at least ``refresh_distance_m``
        or turned at least ``refresh_angle_deg`` since the pose of the last comparison (or
        multistart), otherwise at every ``refresh_every``-th warm solve. A better branch needs a
        real change of pose to appear, and a cold comparison start costs about six warm solves
        at n = 3 (docs/performance.md, "Large teams"); mission waypoints, which are far apart,
        are always compared. ``refresh_every=1`` compares at every warm solve.
    seed : int
        Seed of every random choice: the multistart and refresh starts of the mission, the
        audit (``seed + 1``) and each trajectory continuation segment's fallback starts (its
        own stream, ``SeedSequence(seed, spawn_key=(segment,))``). ``--seed`` on the command
        line.
    max_tilt_deg : float
        Largest cable tilt from vertical in the random initial guesses.
    tol : float
        IPOPT's convergence tolerance.
    max_iter : int
    same_cost_rtol : float
        Candidates within this relative cost of the best are "equally good"; among them the one
        closest to the previous formation is kept (continuity of drone identities).
    ipopt : dict
        Extra IPOPT options (``{"linear_solver": "mumps"}`` ...), passed through unchanged.
    nlp_solver : {"auto", "ipopt"}
        ``"auto"`` (the default): for teams of at most ``sqp_max_n`` drones every start (cold
        and warm) is first solved by CasADi's SQP method (``sqpmethod``: L-BFGS Hessian,
        dense QPs by DAQP, at most ``sqp_max_iter`` iterations); its answer is kept only when
        the SQP reports success **and** the formation passes the independent verification,
        otherwise IPOPT solves the same start as before. For these small NLPs an SQP
        iteration costs about a fifth of an IPOPT one (docs/performance.md, "SQP first";
        how the answers compare: ``sqp_max_n``). Larger teams, and ``"ipopt"``, use IPOPT
        only.
        The SQP pass has no wall-time limit of its own (``sqp_max_iter`` bounds it: a few
        milliseconds at these sizes); once ``time_limit_s`` is spent it is skipped.
    sqp_max_n : int
        Largest team solved SQP-first with ``nlp_solver="auto"`` (12, the largest team with
        random starts, ``large_team``). Measured on 64 cold multistarts at n = 9-12 (payload
        attitudes within 15 degrees, docs/performance.md, "Deterministic starts carried with
        the payload ..."): the best cost equals SLSQP's from the same starts in 61; against
        IPOPT alone it is higher in 25, lower in 17 and equal in 22, by at most 0.084 %,
        +0.006 % on average; the warm path along a tilted path follows the same formations as
        IPOPT's at n = 10 and 12. Above 12 (the spread starts) the SQP's cold answers are
        higher than IPOPT's more often (n = 14: 7 of 8 cases).
    sqp_max_iter : int
        Iteration cap of the SQP pass (a start that needs more goes to IPOPT).
    safe_pairs : {"auto", "active", "all"}
        Which drone pairs get a safe-distance row in the NLP. ``"all"``: every pair (n (n-1)/2
        rows, a dense position Hessian). ``"active"``: only pairs that can come close (an
        active set grown from the cable reach, a geometric pattern and every solution that
        broke a left-out pair; the answer is still verified against all pairs).
        ``"auto"`` (the default): ``"active"`` for teams larger than ``large_team``, else
        ``"all"`` (measured in ``bench/bench_scale.py``: with the spread starts the active set
        is faster at n = 20 and 50 and lands equal or lower; docs/performance.md, "Large
        teams").
    large_team : int
        Teams larger than this are "large": active safe-distance pairs (``"auto"``), a
        deterministic splayed pattern as the first start and at most ``max_starts`` starts.
    max_starts : int
        Cap of the default multistart size for large teams.
    workers : int
        Processes solving the starts of a multistart (a ``concurrent.futures`` process pool,
        started on first use; ``FormationSolver.close()`` stops it). 1: in-process (the
        default); 0: every core. Results are identical for any value (each start is
        independent and every answer is verified in the calling process).
    fresh_better : {"keep", "multistart"}
        When a fresh comparison start beats the warm one: keep the better candidate
        (``"keep"``) or run the whole multistart (``"multistart"``, the former policy).
    max_growth_rounds : int
        Most rounds of growth of the active set of safe-distance pairs per solve (each a
        rebuild of the NLP and a re-solve of the offending candidates). When it is reached and
        a candidate still breaks a left-out pair, that candidate is dropped; with no verified
        candidate left the result is ``not_converged`` with a message saying so.
    time_limit_s : float or None
        Wall-time budget of one :meth:`FormationSolver.solve` (None: none). The first start is
        always solved; later starts and growth rounds only while time is left, and IPOPT
        stops each run at this budget (``max_wall_time``), so a solve ends within about twice
        it (on a process pool, ``workers > 1``, every start of the multistart runs, each
        bounded by ``max_wall_time``). A solve that ran out of time says so in its message
        (``not_converged`` when nothing verified was found).
    continuation : float or None
        Large teams only, opt-in: solve the multistart first with every safe distance scaled
        by this fraction (e.g. 0.5), then once at the full distances from its best answer
        (cold IPOPT, rows for every pair closer than 2 d there, growth as usual). Measured at
        the n = 100 generated ring (docs/performance.md, "Large teams"): faster and lower than
        the direct multistart from the same starts; None (default): the direct multistart.
    progress : bool
        Report progress of a large team's solves on stderr (``formation_opt.core.Progress``:
        a line at most every 10 s, a tqdm bar on a terminal; silent for quick solves). Only
        when no ``FormationSolver.on_solve`` callback is set (the CLI sets its own).
    """

    starts: int | None = None
    refresh_starts: int = 1
    refresh_every: int = 8
    refresh_distance_m: float = 0.1
    refresh_angle_deg: float = 5.0
    seed: int = 0
    max_tilt_deg: float = 60.0
    tol: float = 1e-9
    max_iter: int = 500
    same_cost_rtol: float = 1e-6
    ipopt: dict = field(default_factory=dict)
    nlp_solver: str = "auto"
    sqp_max_n: int = 12
    sqp_max_iter: int = 100
    safe_pairs: str = "auto"
    large_team: int = 12
    max_starts: int = 64
    fresh_better: str = "keep"
    workers: int = 1
    max_growth_rounds: int = 20
    time_limit_s: float | None = None
    continuation: float | None = None
    progress: bool = True

    def starts_for(self, n: int) -> int:
        """Multistart size for a team of ``n`` drones (``max(16, 4 n)``, at most ``max_starts``
        for a large team)."""
        if self.starts is not None:
            return self.starts
        k = max(16, 4 * n)
        return min(k, self.max_starts) if n > self.large_team else k

    def active_pairs_for(self, n: int) -> bool:
        """Whether a team of ``n`` drones uses the active set of safe-distance pairs."""
        return self.safe_pairs == "active" or (self.safe_pairs == "auto" and n > self.large_team)

    def sqp_first(self, n: int) -> bool:
        """Whether a team of ``n`` drones is solved SQP-first (see ``nlp_solver``)."""
        return self.nlp_solver == "auto" and n <= self.sqp_max_n

    def __post_init__(self) -> None:
        if self.nlp_solver not in ("auto", "ipopt"):
            raise InputError(f"expected nlp_solver 'auto' or 'ipopt', got {self.nlp_solver!r}",
                             key="nlp_solver")
        for key in ("sqp_max_n", "sqp_max_iter"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"expected {key} >= 0, got {v!r}", key=key)
        if self.starts is not None and self.starts < 1:
            raise InputError(f"expected at least 1 start, got {self.starts}", key="starts")
        if self.refresh_starts < 0:
            raise InputError(f"expected refresh_starts >= 0, got {self.refresh_starts}",
                             key="refresh_starts")
        if self.refresh_every < 1 or not self.refresh_distance_m >= 0 \
                or not self.refresh_angle_deg >= 0:
            raise InputError("expected refresh_every >= 1, refresh_distance_m >= 0 and "
                             "refresh_angle_deg >= 0", key="refresh_every")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) \
                or not 0 <= self.seed < 2 ** 32:
            raise InputError(f"expected a seed in [0, 2**32 - 1], got {self.seed!r}", key="seed")
        if self.safe_pairs not in ("auto", "active", "all"):
            raise InputError(f"expected safe_pairs 'auto', 'active' or 'all', got "
                             f"{self.safe_pairs!r}", key="safe_pairs")
        if self.fresh_better not in ("keep", "multistart"):
            raise InputError(f"expected fresh_better 'keep' or 'multistart', got "
                             f"{self.fresh_better!r}", key="fresh_better")
        if isinstance(self.workers, bool) or not isinstance(self.workers, (int, np.integer)) \
                or self.workers < 0:
            raise InputError(f"expected workers >= 0 (0: every core), got {self.workers!r}",
                             key="workers")
        if self.max_starts < 1 or self.large_team < 0:
            raise InputError("expected max_starts >= 1 and large_team >= 0", key="max_starts")
        if isinstance(self.max_growth_rounds, bool) or not isinstance(
                self.max_growth_rounds, (int, np.integer)) or self.max_growth_rounds < 0:
            raise InputError(f"expected max_growth_rounds >= 0, got {self.max_growth_rounds!r}",
                             key="max_growth_rounds")
        if self.time_limit_s is not None and not (np.isfinite(self.time_limit_s)
                                                  and self.time_limit_s > 0):
            raise InputError(f"expected time_limit_s > 0 or None, got {self.time_limit_s!r}",
                             key="time_limit_s")
        if self.continuation is not None and not 0 < self.continuation < 1:
            raise InputError(f"expected 0 < continuation < 1 or None, got "
                             f"{self.continuation!r}", key="continuation")
        if not 0 < self.max_tilt_deg < 90:
            raise InputError(f"expected 0 < max_tilt_deg < 90, got {self.max_tilt_deg}",
                             key="max_tilt_deg")


@dataclass(frozen=True, eq=False)
class FormationProblem:
    """The corrected eq. 8.3 for one system: minimise ``sum xi ||mu_i||^1.5``.

    Decision variables ``x = [q_1, ..., q_n, T_1, ..., T_n]`` (3n + n); parameter
    ``p = [q_L, vec(R_L), a_L, M_b, a_1, ..., a_n]`` (3 + 9 column-major + 3 + 3 + 3n) so one NLP
    serves every waypoint and every point of a moving path (docs/model.md, "In motion"): the
    payload's acceleration ``a_L`` (world), the moment ``M_b = J W' + W x J W`` its rotation needs
    (payload frame) and the drones' accelerations ``a_i``. All zero: the static problem.

    Attributes
    ----------
    system : System
    moment_basis : ndarray, shape (k, 3)
        Rows spanning the body-frame moment directions the cable forces can change once the
        force balance holds. Only these rows enter the NLP.
    pose_basis : ndarray, shape (3 - k, 3)
        The other directions: there the moment depends on the pose alone (all ``r_i`` zero, a
        point mass: always zero; two drones, or collinear attachments: the centre of mass must
        lie in the vertical plane through the attachment line). Checked before solving.
    """

    system: System
    moment_basis: np.ndarray
    pose_basis: np.ndarray

    @classmethod
    def from_system(cls, system: System) -> FormationProblem:
        r = system.payload.attachments_m
        # With the force balance sum_i g_i = F (body frame), the body-frame moment is
        # M = sum_{i<n} (r_i - r_n) x g_i + r_n x F. Its components along the range of
        # [(r_1 - r_n)^x ... (r_{n-1} - r_n)^x] depend on the cable forces (NLP rows); the others
        # are conditions on the pose alone (checked before solving, see _feasibility).
        blocks = np.hstack([skew(ri - r[-1]) for ri in r[:-1]]) if len(r) > 1 else np.zeros((3, 3))
        u, sv, _ = np.linalg.svd(blocks)
        scale = max(1.0, float(np.abs(r).max()))
        k = int(np.sum(sv > 1e-9 * scale))
        return cls(system=system, moment_basis=u[:, :k].T.copy(), pose_basis=u[:, k:].T.copy())

    @property
    def n(self) -> int:
        return self.system.n

    @property
    def n_parameters(self) -> int:
        """Length of the NLP parameter vector, ``18 + 3 n``."""
        return 18 + 3 * self.n

    def parameter(self, position_m, rotation, payload_accel_mps2=None, payload_moment_nm=None,
                  drone_accels_mps2=None) -> np.ndarray:
        """The NLP parameter vector, shape (18 + 3 n,).

        Parameters
        ----------
        position_m : array_like, shape (3,)
        rotation : array_like, shape (3, 3)
        payload_accel_mps2 : array_like, shape (3,), optional
            ``a_L`` (world frame); default zero.
        payload_moment_nm : array_like, shape (3,), optional
            ``M_b = J W' + W x J W`` in the payload frame (about the centre of mass); default zero.
        drone_accels_mps2 : array_like, shape (n, 3), optional
            ``q_i''``; default zero.
        """
        z3 = np.zeros(3)
        aL = z3 if payload_accel_mps2 is None else np.asarray(payload_accel_mps2, float)
        mb = z3 if payload_moment_nm is None else np.asarray(payload_moment_nm, float)
        ad = (np.zeros(3 * self.n) if drone_accels_mps2 is None
              else np.asarray(drone_accels_mps2, float).reshape(-1))
        return np.concatenate([np.asarray(position_m, float),
                               np.asarray(rotation, float).reshape(-1, order="F"), aL, mb, ad])
