"""How an attempt becomes a :class:`FormationResult`: its physics checked independently, the
best verified candidate picked (ties by distance to the previous formation), or the failure
reported with its least-infeasible point and the cause to act on.

A mixin of :class:`~formation_opt.formation._solver.FormationSolver` (it uses the solver's
``system``, ``options``, ``nlp``, ``lower_bound_w`` and the current solve's ``_limits``); kept
apart so that each file stays short.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..core import Status
from ..model import attachment_points, cable_forces, hover_power, reference_offsets, thrust_vectors
from ._cause import crowding_cause, thrust_cause
from ._dynamic import Motion
from ._nlp import describe_violations, violations
from ._result import FormationResult, _Attempt, _Physics
from ._verify import verify_formation


class ResultMixin:
    """Result assembly of :class:`~formation_opt.formation._solver.FormationSolver`."""


    def _physics(self, x: np.ndarray, par: np.ndarray) -> _Physics:
        """Thrusts, eq. 8.2 references and the independent verification of ``x``.

        In motion (``par`` carries a :class:`Motion`) the thrust includes ``m_i a_i`` and the
        balance checked is the dynamic one; the references are the quasi-static eq. 8.2 ones
        (the trajectory module computes the references that fly the motion).
        """
        s = self.system
        n = s.n
        pos, R = par[:3], par[3:12].reshape(3, 3, order="F")
        acc = par[18:].reshape(n, 3)
        q = x[:3 * n].reshape(n, 3)
        T = x[3 * n:]
        f = cable_forces(s, q, T, attachment_points(s, pos, R))
        qref = q - reference_offsets(s.controller, f)
        ver = verify_formation(s, pos, R, q, T, qref, payload_accel_mps2=par[12:15],
                               payload_moment_nm=par[15:18], drone_accels_mps2=acc)
        return _Physics(q, T, thrust_vectors(s, f) + s.masses_kg[:, None] * acc, qref, ver)

    def _pick(self, attempts, pos, R, par, prev, t0) -> FormationResult:
        good = [a for a in attempts if a.good]
        n = self.system.n
        if good:
            best_cost = min(a.cost for a in good)
            tied = [a for a in good if a.cost <= best_cost * (1 + self.options.same_cost_rtol) + 1e-12]
            if prev is not None:
                prev = np.asarray(prev, float)
                tied.sort(key=lambda a: float(np.sum((a.x[:3 * n].reshape(n, 3) - prev) ** 2)))
            else:
                tied.sort(key=lambda a: a.cost)
            res = self._result(tied[0], pos, R, par, len(attempts), t0)
            if self._limits:
                res = replace(res, message=res.message + "; " + "; ".join(self._limits))
            return res
        # No verified candidate: report the least-infeasible point and what it violates.
        claimed = [a for a in attempts if a.status.success]
        if claimed:
            a = min(claimed, key=lambda a: a.verification.worst_residual)
            msg = (f"IPOPT reported {a.backend_status} but the formation failed verification: "
                   f"{a.verification.describe()}")
            res = self._result(a, pos, R, par, len(attempts), t0)
            if self._limits:   # stopped by a bound, not a wrong answer
                return replace(res, success=False, status=Status.NOT_CONVERGED,
                               message="; ".join(self._limits) + "; " + msg)
            return replace(res, success=False, status=Status.VERIFICATION_FAILED, message=msg)
        scored = [(violations(self.nlp, a.x, par), a) for a in attempts]
        viol, a = min(scored, key=lambda va: sum(v for v, _, _ in va[0]))
        status = Status.INFEASIBLE if all(x.status is Status.INFEASIBLE for x in attempts) else a.status
        lead = (thrust_cause(self.system, a.x, par, viol)   # the cause to act on, first
                or crowding_cause(self.system, a.x, par, viol))
        msg = (f"{lead}; " if lead else "") + (f"no feasible formation found from {len(attempts)} starts "
               f"(IPOPT: {a.backend_status}); at the least-infeasible point: "
               + describe_violations(viol, self.system.names))
        if self._limits:
            status = Status.NOT_CONVERGED
            msg = "; ".join(self._limits) + "; " + msg
        return self._failure(pos, R, status, msg, viol, len(attempts), t0, a.origin, a)

    def _result(self, a: _Attempt, pos, R, par, tried: int, t0: float) -> FormationResult:
        ph = a.physics if a.physics is not None else self._physics(a.x, par)
        q, T, mu, qref, ver = ph.positions_m, ph.tensions_n, ph.thrusts_n, ph.references_m, ph.verification
        power = hover_power(self.system, mu)
        ok = a.status.success and ver.success
        status = a.status if ok else Status.VERIFICATION_FAILED
        msg = f"{a.backend_status}; {ver.describe()}" if ok else f"verification failed: {ver.describe()}"
        return FormationResult(
            success=ok, status=status, message=msg, position_m=pos, rotation=R, positions_m=q,
            references_m=qref, tensions_n=T, thrusts_n=mu, power_w=power, cost_w=float(power.sum()),
            lower_bound_w=self.lower_bound_w, verification=ver,
            solve_time_s=time.perf_counter() - t0, n_starts=tried, n_iterations=a.iterations,
            backend_status=a.backend_status, origin=a.origin, nlp_solver=a.solver, x=a.x,
            lam_g=a.lam_g, lam_x=a.lam_x, motion=self._motion(par))

    def _motion(self, par: np.ndarray) -> Motion | None:
        if not np.any(par[12:]):
            return None
        return Motion(par[12:15].copy(), par[15:18].copy(), par[18:].reshape(-1, 3).copy())

    def _failure(self, pos, R, status, msg, viol, tried, t0, origin, a: _Attempt | None = None) -> FormationResult:
        n = self.system.n
        nan3 = np.full((n, 3), np.nan)
        return FormationResult(
            success=False, status=status, message=msg, position_m=pos, rotation=R, positions_m=nan3,
            references_m=nan3, tensions_n=np.full(n, np.nan), thrusts_n=nan3, power_w=np.full(n, np.nan),
            cost_w=float("nan"), lower_bound_w=self.lower_bound_w, verification=None,
            solve_time_s=time.perf_counter() - t0, n_starts=tried,
            n_iterations=a.iterations if a else 0, backend_status=a.backend_status if a else "",
            origin=origin, violated=viol, nlp_solver=a.solver if a else "", x=None)
