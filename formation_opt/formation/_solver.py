"""Which solver runs the formation problem: IPOPT through CasADi, warm starts and multistart.

:class:`FormationSolver` builds the NLP once per system and solves it for any payload pose.
Every returned formation has been re-checked by :func:`~formation_opt._verify.verify_formation`;
a formation that fails the check has a failing status whatever IPOPT said.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from ..core import (
    IPOPT_STATUS,
    SQP_STATUS,
    InputError,
    Progress,
    Status,
    check_interrupt,
    interruptible,
    map_status,
    note,
)
from ..model import System, vertical_lower_bound
from ._assemble import ResultMixin
from ._dynamic import Motion
from ._feasibility import necessary_conditions
from ._nlp import CompiledNLP, build_nlp, raw_answer
from ._pairs import (
    close_left_out,
    initial_pairs,
    near_pairs,
    reach_pairs,
)
from ._pool import StartPool, resolve_workers
from ._problem import FormationProblem, SolverOptions
from ._result import FormationResult, _Attempt  # noqa: F401  (FormationResult re-exported)
from ._rows import RowsMixin
from ._spread import SPREAD_PAIR_FACTOR
from ._starts import StartsMixin

REFRESH_RTOL = 1e-9    # a move or turn within this (relative) of refresh_distance_m /
                       # refresh_angle_deg counts as reaching it


class FormationSolver(StartsMixin, RowsMixin, ResultMixin):
    """Solve the corrected eq. 8.3 for one system at any payload pose.

    Parameters
    ----------
    system : System
    options : SolverOptions, optional

    Notes
    -----
    The NLP (and its IPOPT instances) is built once here; :meth:`solve` only changes the
    parameter (payload pose), the initial point and the multipliers.
    """

    def __init__(self, system: System, options: SolverOptions | None = None):
        if not isinstance(system, System):
            raise InputError(f"expected a System (formation_opt.load_system), got "
                             f"{type(system).__name__}", key="system")
        if options is not None and not isinstance(options, SolverOptions):
            raise InputError(f"expected SolverOptions or None, got {type(options).__name__}",
                             key="options")
        self._pool = None     # process pool of the multistart (options.workers > 1)
        self.on_solve = None  # optional callable, called after every IPOPT run (progress)
        self.on_plan = None   # optional callable(k): k more IPOPT runs planned (growth rounds)
        self.system = system
        self.options = options or SolverOptions()
        self.problem = FormationProblem.from_system(system)
        self.clearance_pairs: set = set()   # cable pairs that came close: NLP rows (issue 11)
        # safe-distance pairs with an NLP row: None = all pairs; else the active set (_pairs)
        self.safe_pairs: set | None = None
        self.reach_pairs: frozenset = frozenset()
        self._compared: tuple | None = None  # (position, rotation, warm solves since) of the
        # last comparison with fresh starts (the refresh policy, SolverOptions.refresh_every)
        self._spreads: dict = {}   # deterministic spread starts per payload rotation (_spreads_at)
        self._deadline: float | None = None   # perf_counter() end of the current solve's budget
        self._limits: list[str] = []          # limits the current solve ran into (its message)
        t_build = time.perf_counter()
        if self._announce():
            note(f"formation: {system.n} drones: preparing the spread starts and the NLP ...")
        if self.options.active_pairs_for(system.n):
            self.reach_pairs = reach_pairs(system)
            if system.n <= self.options.large_team:
                self.safe_pairs = initial_pairs(system, self.reach_pairs)
            else:
                self.safe_pairs = near_pairs(system, self.reach_pairs)
                # rows for every pair close in the two deterministic spread starts (level
                # payload; carried to a pose tilted up to 10 degrees they keep every pair's
                # distance), so that their solves need no growth round
                for x0 in self._deterministic_spreads(np.zeros(3), np.eye(3)):
                    self.safe_pairs |= close_left_out(system, x0[:3 * system.n].reshape(-1, 3),
                                                      self.safe_pairs, self.reach_pairs,
                                                      SPREAD_PAIR_FACTOR)
        self._nlps: dict = {}
        self._graphs: dict = {}   # the rows other than safe distances, with derivatives (_nlp)
        self.nlp: CompiledNLP = self._build()
        if self.options.sqp_first(system.n):
            _ = self.nlp.sqp   # built with the NLP, like IPOPT's cold solver (3-14 ms at n = 3-10)
        self._relaxed = None   # the solver at scaled safe distances (options.continuation)
        if self.options.continuation is not None and system.n > self.options.large_team:
            c = system.constraints
            scaled = replace(system, constraints=replace(
                c, safe_distance_m=c.safe_distance_m * self.options.continuation))
            self._relaxed = FormationSolver(scaled, replace(
                self.options, continuation=None, progress=False))
        self.lower_bound_w, _ = vertical_lower_bound(system)
        if self._announce():
            note(f"formation: {system.n} drones: NLP built ({self.n_safe_rows} safe-distance "
                 f"rows) in {time.perf_counter() - t_build:.1f} s")

    def _announce(self) -> bool:
        """Notes on stderr for the slow set-up of big teams (``options.progress``, n > 50)."""
        return self.options.progress and self.system.n > 50

    def _out_of_time(self) -> bool:
        return self._deadline is not None and time.perf_counter() >= self._deadline

    def _build(self) -> CompiledNLP:
        """The NLP for the current clearance and safe-distance rows (built once per row set)."""
        key = self._rows_key()
        if key not in self._nlps:
            self._nlps[key] = build_nlp(self.problem, self.options, key[0], key[1],
                                        cache=self._graphs)
        return self._nlps[key]

    def set_safe_pairs(self, pairs) -> None:
        """Start the active set of safe-distance pairs from ``pairs`` (``(i, j)``, ``i < j``).

        Only for a solver using the active set (``SolverOptions.safe_pairs``); unreachable
        pairs are dropped. The set still grows when a solution breaks a left-out pair.
        """
        if self.safe_pairs is None:
            raise InputError("this solver puts every pair in the NLP (safe_pairs='all'); "
                             "use SolverOptions(safe_pairs='active')", key="safe_pairs")
        self.safe_pairs = {(min(i, j), max(i, j)) for i, j in pairs} & self.reach_pairs
        self.nlp = self._build()

    @property
    def n_safe_rows(self) -> int:
        """Safe-distance rows in the NLP now."""
        return sum(g.rows.stop - g.rows.start for g in self.nlp.groups if g.name == "safe_distance")

    def _run(self, which: str, x0, par, lam_g=None, lam_x=None, origin: str = "") -> _Attempt:
        """One start: SQP first for small teams (kept only if verified), else/then IPOPT."""
        if self.options.sqp_first(self.system.n) and not self._out_of_time():
            att = self._run_sqp(x0, par, lam_g, lam_x, origin)
            if att is not None:
                return att
        return self._run_ipopt(which, x0, par, lam_g, lam_x, origin)

    def _solver_kw(self, x0, par, lam_g, lam_x) -> dict:
        kw = dict(x0=x0, p=par, lbx=self.nlp.lbx, ubx=self.nlp.ubx, lbg=self.nlp.lbg, ubg=self.nlp.ubg)
        if lam_g is not None and np.size(lam_g) == self.nlp.lbg.size:  # (clearance rows added)
            kw.update(lam_g0=lam_g, lam_x0=lam_x)
        return kw

    def _run_sqp(self, x0, par, lam_g, lam_x, origin: str) -> _Attempt | None:
        """The SQP pass: its answer if the SQP succeeded and it passes verification, else None."""
        att = self._call(self.nlp.sqp, "sqpmethod", x0, par, lam_g, lam_x, origin)
        return att if att.good else None   # (any other status, known or not: IPOPT decides)

    def _run_ipopt(self, which: str, x0, par, lam_g=None, lam_x=None, origin: str = "") -> _Attempt:
        solver = self.nlp.warm if which == "warm" else self.nlp.cold
        return self._call(solver, "ipopt", x0, par, lam_g, lam_x, origin)

    def _call(self, solver, name: str, x0, par, lam_g, lam_x, origin: str) -> _Attempt:
        sol = solver(**self._solver_kw(x0, par, lam_g, lam_x))
        check_interrupt()   # (a Ctrl-C stops the solve inside CasADi without raising)
        return self._attempt(raw_answer(sol, solver.stats(), name), par, origin, x0)

    def _attempt(self, raw: dict, par, origin: str, x0=None) -> _Attempt:
        """An attempt from a solver's raw answer (in-process or from a pool worker) for the
        start ``x0``, verified."""
        backend = raw["return_status"]
        solver = raw.get("solver", "ipopt")
        if solver == "ipopt":
            status = map_status(IPOPT_STATUS, backend, "IPOPT")
        else:   # (not a result of its own: an unlisted status only sends the start to IPOPT)
            status = SQP_STATUS.get(backend, Status.NOT_CONVERGED)
        att = _Attempt(x=raw["x"], lam_g=raw["lam_g"], lam_x=raw["lam_x"], cost=raw["f"],
                       status=status, backend_status=backend, iterations=raw["iter_count"],
                       verification=None, origin=origin, solver=solver,
                       x0=None if x0 is None else np.asarray(x0, float), nlp=self.nlp)
        if status.success:
            att.physics = self._physics(att.x, par)
            att.verification = att.physics.verification
        if self.on_solve is not None and (solver == "ipopt" or att.good):
            self.on_solve()   # once per start: an SQP answer that is not kept is redone by IPOPT
        return att

    def _run_cold_many(self, x0s, par, origin: str) -> list[_Attempt]:
        """Cold starts, on the process pool when ``options.workers`` asks for more than one."""
        w = min(resolve_workers(self.options.workers), len(x0s))
        if w <= 1:
            out = []
            for x0 in x0s:
                if out and self._out_of_time():
                    self._limits.append(f"time limit ({self.options.time_limit_s:g} s) reached "
                                        f"after {len(out)} of {len(x0s)} starts")
                    break
                out.append(self._run("cold", x0, par, origin=origin))
            return out
        pool = self._get_pool(w)
        out = [self._attempt(raw, par, origin, x0)
               for raw, x0 in zip(pool.map(self._rows_key(), x0s, par), x0s)]
        for k, (a, x0) in enumerate(zip(out, x0s)):
            if a.solver != "ipopt" and not a.good:      # the SQP pass failed: IPOPT, here
                out[k] = self._run_ipopt("cold", x0, par, origin=origin)
        return out

    def _rows_key(self) -> tuple:
        return (frozenset(self.clearance_pairs),
                None if self.safe_pairs is None else frozenset(self.safe_pairs))

    def _get_pool(self, w: int) -> StartPool:
        if self._pool is None or self._pool.workers < w:
            self.close()
            self._pool = StartPool(self.problem, self.options, w, self._rows_key())
        return self._pool

    def close(self, abort: bool = False) -> None:
        """Stop the process pool of the multistart, if one was started (``abort``: without
        waiting for the starts it is solving)."""
        if getattr(self, "_pool", None) is not None:
            self._pool.abort() if abort else self._pool.close()
            self._pool = None
        if getattr(self, "_relaxed", None) is not None:
            self._relaxed.close(abort)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        self.close(abort=exc_type is not None and issubclass(exc_type, KeyboardInterrupt))

    def __del__(self):
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    # ------------------------------------------------------------------ solve
    def solve(self, position_m, rotation=None, *, warm: FormationResult | None = None,
              starts: int | None = None, rng: np.random.Generator | None = None,
              previous_positions_m=None, refresh: int | None = None,
              motion: Motion | None = None) -> FormationResult:
        """Minimum-power formation at payload pose ``(position_m, rotation)``.

        Bounded work: at most ``starts`` starts, ``options.max_growth_rounds`` growth rounds of
        the active pair set and ``options.time_limit_s`` of wall time; a solve stopped by one
        of them says so in its message (``not_converged`` when nothing verified was found).
        Large teams report progress on stderr (``options.progress``).

        Parameters
        ----------
        position_m : array_like, shape (3,)
        rotation : array_like, shape (3, 3), optional
            Payload orientation (identity by default).
        warm : FormationResult, optional
            A previous (nearby) solution: warm start from it, moved rigidly with the payload
            (:meth:`transported`). It is compared with ``options.refresh_starts`` fresh starts
            (when the pose moved far enough since the last comparison, or at every
            ``options.refresh_every``-th warm solve); the best verified candidate is kept, and a
            full multistart runs only when the warm start fails (or, with
            ``options.fresh_better="multistart"``, also when a fresh start lands lower).
        starts : int, optional
            Number of random starts of the multistart (default ``options.starts``).
        rng : numpy.random.Generator, optional
            Default: seeded with ``options.seed``.
        previous_positions_m : array_like, shape (n, 3), optional
            Among equally good candidates keep the one closest to these (default: ``warm``'s
            positions moved rigidly with the payload, i.e. the closest in payload coordinates).
        refresh : int, optional
            Fresh starts to compare a warm start with, always (default: the policy above);
            0 for pure continuation along a densely sampled path.
        motion : Motion, optional
            The payload's acceleration and inertial moment and the drones' accelerations the
            formation must carry (docs/model.md, "In motion"); default: at rest.

        Returns
        -------
        FormationResult
        """
        o = self.options
        self._deadline = None if o.time_limit_s is None else time.perf_counter() + o.time_limit_s
        self._limits = []
        prog = None
        if self.on_solve is None and o.progress and self.system.n > o.large_team:
            k = o.starts_for(self.system.n) if starts is None else int(starts)
            prog = Progress(f"formation ({self.system.n} drones)", k if warm is None else None,
                            unit="IPOPT runs")
            self.on_solve, self.on_plan = prog.update, prog.extend
        try:
            with interruptible():
                return self._solve_once(position_m, rotation, warm=warm, starts=starts, rng=rng,
                                        previous_positions_m=previous_positions_m,
                                        refresh=refresh, motion=motion)
        finally:
            self._deadline = None
            if prog is not None:
                prog.close()
                self.on_solve = self.on_plan = None

    def _solve_once(self, position_m, rotation=None, *, warm=None, starts=None, rng=None,
                    previous_positions_m=None, refresh=None, motion=None) -> FormationResult:
        """The body of :meth:`solve` (called again when cable-clearance rows were added)."""
        t0 = time.perf_counter()
        pos = np.asarray(position_m, float)
        R = np.eye(3) if rotation is None else np.asarray(rotation, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InputError(f"expected a finite payload position of shape (3,), got {position_m!r}",
                             key="position")
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-8) or np.linalg.det(R) < 0:
            raise InputError("expected a proper rotation matrix (orthonormal, det +1)", key="rotation")
        starts = self.options.starts_for(self.system.n) if starts is None else int(starts)
        rng = rng if rng is not None else np.random.default_rng(self.options.seed)
        if motion is not None and motion.is_rest:
            motion = None
        par = (self.problem.parameter(pos, R) if motion is None else self.problem.parameter(
            pos, R, motion.payload_accel_mps2, motion.payload_moment_nm, motion.drone_accels_mps2))
        warm_x = None
        if warm is not None and warm.x is not None:
            warm_x = self.transported(warm, pos, R)
        if previous_positions_m is not None:
            prev = np.asarray(previous_positions_m, float)
        else:
            prev = None if warm_x is None else warm_x[:3 * self.system.n].reshape(-1, 3)

        reasons = necessary_conditions(self.system, pos, R, self.problem, motion=motion)
        if reasons:
            return self._failure(pos, R, Status.INFEASIBLE, "; ".join(reasons), [], 0, t0, "precheck")

        attempts: list[_Attempt] = []
        need_multistart = warm_x is None
        if not need_multistart:
            a = self._run("warm", warm_x, par, warm.lam_g, warm.lam_x, origin="warm")
            attempts.append(a)
            n_fresh = self._refresh_count(pos, R) if refresh is None else refresh
            if n_fresh and self._out_of_time():
                self._limits.append(f"time limit ({self.options.time_limit_s:g} s) reached: "
                                    "no fresh comparison start")
                n_fresh = 0
            fresh = [self._run("cold", self.random_start(rng, pos, R), par, origin="fresh")
                     for _ in range(n_fresh)]
            attempts.extend(fresh)
            better = [f for f in fresh if f.good and f.cost < a.cost * (1 - self.options.same_cost_rtol)]
            if not a.good and motion is not None:
                # in motion, along a path: a failed warm start (a flat optimum, e.g. a point
                # mass's symmetry) is retried cold from the same point before a multistart
                # could jump to another branch
                b = self._run("cold", warm_x, par, origin="warm_cold")
                attempts.append(b)
                a = b if b.good else a
            # a fresh start that beats the warm one is kept (policy "keep"); only a failed warm
            # start (or the former policy) runs the whole multistart
            if not a.good or (better and self.options.fresh_better == "multistart"):
                need_multistart = True
        if need_multistart:
            self._compared = (pos, R, 0)
            cont = self._continued(starts, rng, pos, R, par, motion)
            if cont is not None:
                attempts.append(cont)
            else:
                x0s = self._multistart_starts(starts, rng, pos, R)
                self._cover_starts(x0s, pos, R)
                attempts.extend(self._run_cold_many(x0s, par, "multistart"))
        self._complete_safe_pairs(attempts, par, pos, R, self.options.max_growth_rounds)
        if not self._out_of_time() and self._add_clearance_rows(attempts, pos, R):
            # a cable came too close: re-solve (bounded: the clearance rows only grow)
            return self._solve_once(position_m, rotation, warm=warm, starts=starts, rng=rng,
                                    previous_positions_m=previous_positions_m, refresh=refresh,
                                    motion=motion)
        return self._pick(attempts, pos, R, par, prev, t0)

    def _continued(self, starts, rng, pos, R, par, motion) -> _Attempt | None:
        """``options.continuation``: the multistart at scaled safe distances, then one cold
        solve at the full ones from its answer (None: off, or the scaled solve failed)."""
        if self._relaxed is None:
            return None
        self._relaxed.on_solve, self._relaxed.on_plan = self.on_solve, self.on_plan
        self._relaxed._deadline = self._deadline
        self._relaxed._limits = self._limits
        try:
            r = self._relaxed._solve_once(pos, R, starts=starts, rng=rng, motion=motion)
        finally:
            self._relaxed.on_solve = self._relaxed.on_plan = None
            self._relaxed._deadline = None
        if not r.success:
            return None
        new = close_left_out(self.system, r.positions_m, self.safe_pairs, self.reach_pairs, 2.0)
        if new:
            self.safe_pairs |= new
            self.nlp = self._build()
        return self._run("cold", r.x, par, origin="continuation")

    def _refresh_count(self, pos, R) -> int:
        """Fresh comparison starts of a default warm solve (SolverOptions.refresh_every)."""
        o = self.options
        if self._compared is not None and o.refresh_every > 1:
            p0, R0, since = self._compared
            # "at least 5 degrees" holds for a pose given as 5 degrees: arccos of the trace
            # lost it to rounding (4.9999999999998 degrees for rpy [0, 5, 0]); scipy's rotation
            # magnitude is accurate near zero, and a relative 1e-9 absorbs what is left
            turn = float(np.degrees(Rotation.from_matrix(R @ R0.T).magnitude()))
            near = 1.0 - REFRESH_RTOL
            if (np.linalg.norm(pos - p0) < o.refresh_distance_m * near
                    and turn < o.refresh_angle_deg * near and since + 1 < o.refresh_every):
                self._compared = (p0, R0, since + 1)
                return 0
        self._compared = (pos, R, 0)
        return o.refresh_starts


def solve_formation(system: System, position_m, rotation=None, options: SolverOptions | None = None,
                    **kwargs) -> FormationResult:
    """One-shot convenience: build a :class:`FormationSolver` and solve one pose."""
    return FormationSolver(system, options).solve(position_m, rotation, **kwargs)
