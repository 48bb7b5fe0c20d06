"""Gain certification: condition 7.16, Theorem 4 (verified), the exact answer and the margins.

:func:`certify` runs everything and returns a :class:`Certification` whose ``to_json()`` is the
JSON contract of docs/lmi.md. Certified means: condition 7.16 holds for every drone *and* a
Theorem 4 certificate (Q free) at the given delay and decay rate was verified in numpy.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from formation_opt.core import Status, deprecated_alias

from ._bessel_legendre import (
    best_method,
    block_problems,
    blockwise_delay_margin,
    blockwise_max_alpha,
    blockwise_solve,
    make_problem,
    method_label,
    sweep_solver_mode,
)
from ._condition import Condition716, condition_716
from ._exact import delay_margin
from ._exact_limits import (
    EXACT_ALPHA_CAP,
    _alpha_limit_on_grid,
    _exact,
    _exact_blocks,
    exact_alpha_margin,
)
from ._matrices import PHYSICAL, UNIT_MASS, Gains
from ._solve import BlockLmiResult, LmiProblem, lmi_delay_margin, lmi_max_alpha
from ._structure import Decomposition, decompose
from ._theorem4 import CertificateCheck, verify_certificate
from ._threads import single_blas_thread
from ._verdict import _set_integral, _verdict

INTEGRAL_NOTE = ("controller.model integral: condition 7.16, the delay LMIs, their margins and "
                 "the drones-only exact roots without integrators are derived for the PD law 7.8 "
                 "and describe the PD part only; the integral loop (K_I = ki K_p) is judged by "
                 "the exact rightmost roots with its integrators (drones only, and the whole "
                 "system per waypoint): no LMI certificate covers the integral law")
H_CAP = 100.0  # largest delay searched when no exact delay margin bounds the LMI sweep


@dataclass(eq=False)
class Certification:
    """Everything the report shows (see :func:`certify`).

    Attributes
    ----------
    success : bool
        Certified: condition 7.16 holds for every drone *and* a Theorem 4 certificate (Q free,
        or the user's in verify-only mode) was verified in numpy.
    status : Status
        ``VERIFIED`` when certified; otherwise the first failing part's status: the
        condition's (``VERIFICATION_FAILED``), then the Q-free LMI's (``INFEASIBLE``,
        ``VERIFICATION_FAILED``, ``NUMERICAL_ERROR``, ...), then the whole system's decay-rate
        check (``VERIFICATION_FAILED`` when the LMI certificate holds but the whole system's
        exact decay rate is below alpha at a waypoint, see :meth:`set_whole_system`).
    message : str
    gains : Gains
    convention : str
        ``"physical"`` or ``"unit_mass"``.
    delay_s : float
        The worst-case delay ``h`` used.
    alpha : float
        Decay rate certified (1/s).
    condition : Condition716
    lmi, lmi_q_identity : BlockLmiResult
        Theorem 4 with Q free and with the seed's ``Q = I``.
    user : CertificateCheck or None
        Verify-only mode: the check of the given certificate.
    delays_per_drone_s : ndarray, shape (n,)
        The per-drone delays ``T_i`` used by condition 7.16.
    ki_per_s : float or None
        ``controller.model: integral`` (``K_I = ki K_p``); None for a PD controller. Condition
        7.16, the LMIs, their sweeps and ``rightmost`` are then the PD part's (law 7.8, the law
        they are derived for); the integral loop is judged by its exact roots with the
        integrators: ``rightmost_integral`` (drones only) and the whole system's.
    rightmost_integral : complex or None
        Rightmost root of the drone subsystem with the integrators at delay h.
    timings_s : dict
        Wall time per stage.
    """

    success: bool
    status: Status
    message: str
    gains: Gains
    convention: str
    delay_s: float
    alpha: float
    decomposition: Decomposition
    condition: Condition716
    lmi: BlockLmiResult
    lmi_q_identity: BlockLmiResult
    rightmost: complex
    roots_converged: bool
    exact_margin_s: float
    stable_at_zero: bool
    crossings: list
    lmi_margin_s: float | None = None
    lmi_margin_alpha0_s: float | None = None
    lmi_max_alpha: float | None = None
    exact_alpha_margin_s: float | None = None
    exact_alpha_cap_s: float | None = None
    sweep_rel_tol: float | None = None
    delays_per_drone_s: np.ndarray | None = None
    user: CertificateCheck | None = None
    curve: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    method: str = "theorem4"
    order: int | None = None
    best_lmi_margin_s: float | None = None
    best_method: tuple | None = None
    whole_system: list | None = None
    whole_system_note: str = ""
    sweep_solver: str | None = None
    whole_system_source: str = ""
    ki_per_s: float | None = None
    rightmost_integral: complex | None = None
    integral_converged: bool | None = None

    certified = deprecated_alias("success", "certified")
    seconds = deprecated_alias("timings_s", "seconds")
    delays_per_drone = deprecated_alias("delays_per_drone_s", "delays_per_drone")

    @property
    def integral(self) -> bool:
        """An integral controller: the LMI parts are for its PD part only."""
        return self.ki_per_s is not None

    @property
    def decay_rate_holds(self) -> bool:
        """Whole system (every waypoint) when analysed, else the drones-only model (with the
        integrators of an integral loop)."""
        done = [w for w in self.whole_system or [] if w["decay_rate_holds"] is not None]
        if done:
            return all(w["decay_rate_holds"] for w in done)
        r = self.rightmost_integral if self.integral else self.rightmost
        return bool(r.real < -self.alpha)

    def set_whole_system(self, entries: list | None, note: str = "", source: str = "") -> None:
        """Attach the whole-system analysis (one dict per waypoint); the verdict then also
        needs the whole system's exact decay rate at every waypoint. ``source`` says which
        formations were linearised (solved here with which seed, or read from a file)."""
        self.whole_system, self.whole_system_note = entries, note
        self.whole_system_source = source
        if self.success and entries and not self.decay_rate_holds:
            bad = [w["waypoint"] for w in entries if w["decay_rate_holds"] is False]
            # a check failed (README: verification_failed), not "the LMI has no certificate"
            self.success, self.status = False, Status.VERIFICATION_FAILED
            part = ("the PD part of the drone subsystem" if self.integral else "drone subsystem")
            what = " (with the integrators)" if self.integral else ""
            self.message = (f"not certified: the LMI certificate ({part}) holds, but the "
                            f"whole system's exact decay rate{what} is below alpha = "
                            f"{self.alpha:g} at " + ", ".join(bad))

    @property
    def exact_decay_rate(self) -> float:
        return -self.rightmost.real

    @property
    def delay_independent(self) -> bool:
        return self.stable_at_zero and not math.isfinite(self.exact_margin_s)

    def to_json(self) -> dict:
        """The JSON contract of docs/lmi.md (plus details)."""
        def lmi_dict(r: BlockLmiResult) -> dict:
            w = r.worst_verification()
            return {"success": r.success, "status": r.status.value, "message": r.message,
                    "margin": r.margin, "verified": r.verified,
                    "solver": r.solver, "solver_status": r.solver_status,
                    "max_eig_s_star": None if w is None else w.s_max_eig,
                    "solve_time_s": r.solve_time_s,
                    # deprecated (kept for one version): the same values under the old names
                    "certified": r.success, "seconds": r.solve_time_s}
        c = self.condition
        out = {
            "success": self.success,
            "status": self.status.value,
            "message": self.message,
            "certified": self.success,  # deprecated (kept for one version): use "success"
            "convention": self.convention,
            "delay_s": self.delay_s,
            "alpha": self.alpha,
            "n_drones": self.gains.n,
            "drones": list(self.gains.names),
            "condition_716": {
                "success": c.success,
                "status": c.status.value,
                "message": c.message,
                "min_eigenvalue_per_drone": c.min_eigenvalues.tolist(),
                "success_per_drone": c.success_per_drone.tolist(),
                # deprecated (kept for one version): the same values under the old names
                "passed": c.success,
                "passed_per_drone": c.success_per_drone.tolist(),
                "delays_s": (self.gains.delay_s if self.delays_per_drone_s is None
                             else self.delays_per_drone_s).tolist(),
                "matrices": c.matrices.tolist(),
            },
            "lmi": {**lmi_dict(self.lmi), "q": "free", "method": self.method, "order": self.order,
                    "method_label": method_label(self.method, self.order),
                    "normalisation": ("max t s.t. tI <= P <= I, tI <= Q <= I, S* <= -tI"
                                      if self.method == "theorem4" else
                                      "max t s.t. tI <= P, S, R <= I, Phi <= -tI")},
            "lmi_q_identity": {**lmi_dict(self.lmi_q_identity), "q": "identity",
                               "normalisation": "Q = I, max t s.t. P >= tI, S* <= -tI"},
            "exact": {
                "rightmost_root_real": self.rightmost.real,
                "rightmost_root_imag": abs(self.rightmost.imag),
                "decay_rate": self.exact_decay_rate,
                "decay_rate_holds": bool(self.rightmost.real < -self.alpha),
                "converged": self.roots_converged,
            },
            "delay_margin": {
                "lmi_s": self.lmi_margin_s,
                "best_lmi_s": self.best_lmi_margin_s,
                "best_lmi_method": (None if self.best_method is None else
                                    {"method": self.best_method[0], "order": self.best_method[1],
                                     "label": method_label(*self.best_method)}),
                "lmi_alpha0_s": self.lmi_margin_alpha0_s,
                "exact_alpha_s": self.exact_alpha_margin_s,
                "exact_alpha_searched_up_to_s": self.exact_alpha_cap_s,
                "exact_s": self.exact_margin_s if math.isfinite(self.exact_margin_s) else None,
                "delay_independent": self.delay_independent,
                "stable_without_delay": self.stable_at_zero,
                "crossings": [{"omega_rad_s": w, "delay_s": h} for w, h in self.crossings],
            },
            "decay_rate": {"lmi_max_alpha": self.lmi_max_alpha, "exact": self.exact_decay_rate},
            "sweep_relative_tolerance": self.sweep_rel_tol,
            "sweep_solver": self.sweep_solver,
            "structure": {"kind": self.decomposition.kind, "blocks": len(self.decomposition.blocks),
                          "block_sizes": sorted({b.A1.shape[0] for b in self.decomposition.blocks})},
            "timings_s": self.timings_s,
            "seconds": self.timings_s,  # deprecated (kept for one version): use "timings_s"
        }
        out["exact"]["model"] = "drones only (eqs. 7.22-7.25, single delay max_i T_i)"
        out["decay_rate_holds"] = self.decay_rate_holds
        out["whole_system"] = self.whole_system
        if self.whole_system_note:
            out["whole_system_note"] = self.whole_system_note
        if self.whole_system_source:
            out["whole_system_formations"] = self.whole_system_source
        if self.user is not None:
            out["user_certificate"] = self.user.as_dict()
        out["controller_model"] = "integral" if self.integral else "pd"
        if self.integral:
            r = self.rightmost_integral
            out["exact"]["model"] += ": the PD part (law 7.8) of the integral controller"
            out["integral"] = {
                "ki_per_s": self.ki_per_s,
                "note": INTEGRAL_NOTE,
                "exact_drones_only": {"rightmost_root_real": r.real,
                                      "rightmost_root_imag": abs(r.imag),
                                      "decay_rate": -r.real,
                                      "decay_rate_holds": bool(r.real < -self.alpha),
                                      "converged": self.integral_converged}}
        return out


SWEEP_SOLVES = 36  # about: three bracket-and-bisect sweeps of ~12 LMI solves each


def certify(gains: Gains, *, unit_mass: bool = False, delay_s: float | None = None,
            alpha: float = 1.0, sweeps: bool = True, curve_points: int = 41,
            user_P: np.ndarray | None = None, user_Q: np.ndarray | None = None,
            structured: bool = True, progress: bool = False, method: str = "theorem4",
            order: int | None = None, best: bool = True,
            sweep_solver: str = "auto", ki_per_s: float | None = None) -> Certification:
    """Certify controller gains against a communication delay.

    Parameters
    ----------
    gains : Gains
    unit_mass : bool
        The seed's matrices without masses (default: physical, velocity rows / m_i).
    delay_s : float, optional
        One delay for every drone (default: the gains' per-drone delays; the LMI and the exact
        analysis use ``max_i T_i``).
    alpha : float
        Decay rate to certify (> 0).
    sweeps : bool
        Also compute the LMI delay margin (at alpha and at alpha = 0), the largest certified
        decay rate, and the rightmost-root curve for the plot.
    curve_points : int
        Delays on the plot's curve.
    user_P, user_Q : ndarray, shape (6n, 6n), optional
        Verify-only mode: check a given certificate (Q defaults to I).
    structured : bool
        Use the exact axis/mode decomposition when the gains allow it.
    progress : bool
        tqdm bars on the sweeps.
    method, order : str, int
        The LMI of the verdict and of the sweeps: ``theorem4`` (seed eq. 7.2), ``wirtinger``
        (order 1) or ``bessel-legendre`` (order N; 0 is Jensen), see :mod:`lmi._bessel_legendre`.
    best : bool
        With the sweeps, also the largest delay certified by the least conservative method
        affordable at this block size (:func:`lmi._bessel_legendre.best_method`), so the report
        always shows the best bound available.
    sweep_solver : {"auto", "clarabel"}
        Solvers of the sweeps' block problems (:func:`lmi._bessel_legendre.sweep_solver_mode`):
        ``auto`` uses warm-started SCS for blocks above 12 states (the verdict at the given
        delay keeps Clarabel first); ``clarabel`` keeps Clarabel first everywhere. Every
        certificate is verified in numpy either way.
    ki_per_s : float, optional
        For ``controller.model: integral`` (``K_I = ki K_p``, the simulator's law): the
        drone subsystem's exact rightmost root with the integrators is computed and the
        verdict also needs its decay rate (condition 7.16 and the LMIs certify the PD part
        only). Ignored for a PD controller.
    """
    if gains.controller.model != "integral":
        ki_per_s = None
    elif ki_per_s is None or not (math.isfinite(ki_per_s) and ki_per_s > 0):
        raise ValueError(f"an integral controller needs ki_per_s > 0, got {ki_per_s!r}")
    with single_blas_thread():  # see lmi._threads: 2-10x on shared cores, same when idle
        cert = _certify(gains, unit_mass, delay_s, alpha, sweeps, curve_points, user_P, user_Q,
                        structured, progress, method, order, best, sweep_solver)
        if ki_per_s is not None:
            _set_integral(cert, gains, unit_mass, float(ki_per_s))
    return cert


def _certify(gains, unit_mass, delay_s, alpha, sweeps, curve_points, user_P, user_Q,
             structured, progress, method, order, best, sweep_solver) -> Certification:
    secs: dict = {}
    t0 = time.perf_counter()
    T = gains.delay_s if delay_s is None else np.full(gains.n, float(delay_s))
    h = float(np.max(T))
    cond = condition_716(gains, T)
    dec = decompose(gains, unit_mass, use_axes=structured, use_modes=structured)
    secs["condition_and_structure"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    if method == "wirtinger":
        order = 1
    sw_solvers, fast = sweep_solver_mode(dec, sweep_solver)
    probs = None
    if fast and method == "theorem4" and h > 0:
        # blocks of 13-30 states: the verdict block by block, warm-started SCS first (the
        # sweeps then reuse these compiled problems and their answers) and Clarabel for a
        # block whose SCS answer fails the numpy check; the verdict is that check's alone
        probs = block_problems(dec, method, order, False, sw_solvers, fast)
        lmi = blockwise_solve(probs, h, alpha)
        lmi_i = blockwise_solve(block_problems(dec, method, order, False, sw_solvers,
                                               q_mode="identity"), h, alpha)
        prob, order = None, None
    else:
        prob = make_problem(dec, method, order, dpp=None if sweeps else False)
        order = getattr(prob, "order", None)
        lmi = prob.solve(h, alpha)
        lmi_i = LmiProblem(dec, "identity", dpp=False).solve(h, alpha)
    secs["lmi"] = time.perf_counter() - t1

    t2 = time.perf_counter()
    roots_h = _exact_blocks(dec, h)
    kr = int(np.argmax([r.rightmost.real for r in roots_h]))
    right, conv = roots_h[kr].rightmost, all(r.converged for r in roots_h)
    margins = [delay_margin(b.A1, b.A2) for b in dec.blocks]
    stable0 = all(m.stable_at_zero for m in margins)
    hmarg = 0.0 if not stable0 else min(m.delay_s for m in margins)
    cross = sorted({c for m in margins for c in m.crossings}, key=lambda c: c[1])
    secs["exact"] = time.perf_counter() - t2

    user = None
    if user_P is not None:
        from ._matrices import delay_system
        full = delay_system(gains, unit_mass, h)
        user = verify_certificate(user_P, user_Q, full, alpha)

    success, status, message = _verdict(cond, lmi, user, h, alpha)
    if method != "theorem4":
        message = message.replace("Theorem 4 (Q free)", method_label(method, order)).replace(
            "the Theorem 4 certificate (Q free)", f"the {method_label(method, order)} certificate")
    cert = Certification(success, status, message, gains, UNIT_MASS if unit_mass else PHYSICAL,
                         h, float(alpha), dec, cond, lmi, lmi_i, right, conv, float(hmarg),
                         stable0, cross, user=user, delays_per_drone_s=np.array(T, float),
                         method=method, order=order)
    if sweeps:
        if progress and not fast:
            # the first LMI solves were measured: say what the sweeps will cost
            from formation_opt.core import format_duration, note
            per = secs["lmi"] / 2
            if SWEEP_SOLVES * per > 60:
                note(f"certify: the sweeps need about {SWEEP_SOLVES} LMI solves of ~{per:.2g} s "
                     f"each: estimated {format_duration(SWEEP_SOLVES * per)} (--no-sweep skips "
                     "them)")
        t3 = time.perf_counter()
        cap = hmarg if math.isfinite(hmarg) and hmarg > 0 else H_CAP
        start = h if h > 0 else 0.01
        rt = 1e-3 if prob is not None and prob.dpp else 1e-2  # else each solve recompiles
        cert.sweep_rel_tol = rt
        cert.sweep_solver = sweep_solver
        big = max(b.A1.shape[0] for b in dec.blocks) > 8 and len(dec.blocks) > 1
        if fast:  # SCS, warm-started, on one compiled problem per block (also for one block)
            big = True
        if big and probs is None:
            probs = block_problems(dec, method, order, False, sw_solvers, fast)

        def margin(meth, ordr, a, problem=None, lo=None):
            h0 = min(max(start, lo or 0.0), cap)
            if big:  # independent blocks one at a time: fewer solves of smaller problems
                same = (meth, ordr) == (method, order)
                return blockwise_delay_margin(dec, meth, ordr, a, h_start=h0, h_cap=cap,
                                              rel_tol=rt, progress=progress, dpp=False,
                                              solvers=sw_solvers, fast=fast,
                                              problems=probs if same else None)
            return lmi_delay_margin(problem or make_problem(dec, meth, ordr), a, h_start=h0,
                                    h_cap=cap, rel_tol=rt, progress=progress)

        cert.lmi_margin_s = margin(method, order, alpha, prob)
        # blockwise (large blocks): start where the alpha search ended (saves doubling solves)
        cert.lmi_margin_alpha0_s = margin(method, order, 0.0, prob,
                                          lo=cert.lmi_margin_s if big else None)
        bm = best_method(dec)
        cert.best_lmi_margin_s, cert.best_method = cert.lmi_margin_s, (method, order)
        if best and (bm[0], bm[1]) != (method, order):
            hb = margin(*bm, alpha, lo=cert.lmi_margin_s)
            if hb > cert.lmi_margin_s:  # else the chosen (more expensive) method did better
                cert.best_lmi_margin_s, cert.best_method = hb, bm
        cap_a = max(-right.real, 0.0)
        if cap_a <= 0:
            cert.lmi_max_alpha = 0.0
        elif big:
            cert.lmi_max_alpha = blockwise_max_alpha(
                dec, method, order, h, alpha_cap=cap_a, rel_tol=rt, progress=progress,
                dpp=False, solvers=sw_solvers, fast=fast, problems=probs,
                block_caps=[max(-r.rightmost.real, 0.0) for r in roots_h], alpha_known=alpha)
        else:
            cert.lmi_max_alpha = lmi_max_alpha(prob, h, alpha_cap=cap_a, rel_tol=rt,
                                               progress=progress)
        secs["sweeps"] = time.perf_counter() - t3
        t4 = time.perf_counter()
        top = max(2.0 * h, 1.5 * (cert.lmi_margin_alpha0_s or 0.0), 0.1)
        if math.isfinite(hmarg) and hmarg > 0:
            top = max(top, 1.5 * hmarg)
        small = max(b.A1.shape[0] for b in dec.blocks) <= 12
        if small:
            cert.exact_alpha_cap_s = cap_e = min(hmarg, EXACT_ALPHA_CAP)
            cert.exact_alpha_margin_s = exact_alpha_margin(dec, alpha, top, cap_e, 10)
            if cert.exact_alpha_margin_s:
                top = max(top, 1.3 * cert.exact_alpha_margin_s)
            if math.isfinite(hmarg) and hmarg > 0:
                top = min(top, 3.0 * hmarg)
            hs = np.linspace(0.0, top, curve_points)
            hints: dict = {}
            re = [_exact(dec, float(x), hints, tol=1e-6)[0].real for x in hs]
        else:
            # ~0.1-1 s per rightmost root of a 20-state block: the plot's curve (11 delays up
            # to ``top``) is computed first and doubles as the march of the exact "decay rate
            # alpha" limit, whose first bracket is then refined with Brent's method
            cert.exact_alpha_cap_s = top
            if math.isfinite(hmarg) and hmarg > 0:
                top = min(top, 3.0 * hmarg)
            hs = np.linspace(0.0, top, min(curve_points, 11))
            hints = {}
            from formation_opt.core import Progress
            bar = Progress("certify: exact rightmost roots (curve)", len(hs), enabled=progress,
                           unit="delays") if progress else None
            re = []
            try:
                for x in hs:
                    re.append(_exact(dec, float(x), hints, tol=1e-6)[0].real)
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
            cert.exact_alpha_margin_s = _alpha_limit_on_grid(dec, alpha, hs, re)
        cert.curve = {"delay_s": hs.tolist(), "rightmost_real": re}
        secs["curve"] = time.perf_counter() - t4
    secs["total"] = time.perf_counter() - t0
    cert.timings_s = secs
    return cert
