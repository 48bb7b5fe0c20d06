"""``formation-opt tune``: search controller gains for the whole system's exact decay rate.

Parametrisation: the file's gains scaled entry-wise, per axis for ``K_p``, ``K_d`` (the same
factor for every drone, so heterogeneous teams keep their ratios) and one factor each for the
coupling gains ``K_p_ij``, ``K_d_ij``: 8 factors, searched in ``[lo, hi]`` (the user's bounds) in
log space with bounded Nelder-Mead (scipy). ``family`` picks which factors move (the others stay
at 1, i.e. the file's gains): ``all`` (default, the 8), ``stabilising`` (the 6 per-axis factors
of ``K_p``, ``K_d``; the coupling gains are kept), ``coupling`` (the 2 factors of ``K_p_ij``,
``K_d_ij``; the per-drone gains are kept). Objective ``decay``: the worst waypoint's exact
decay rate ``-max Re(s)`` of the whole system (drones + cables + payload, every drone's own
delay) at the given delay; ``delay_margin``: the worst waypoint's exact delay margin. Condition
7.16 must hold (a penalty outside it). The formations do not depend on the gains (the
equilibrium is the minimum-power formation; only the references move), so they are solved once.

The proposal is accepted only with a numpy-verified LMI certificate of the drone subsystem at
the delay and decay rate alpha (the least conservative affordable method, see
``lmi.best_method``); otherwise the search falls back along the segment towards the file's
gains to the last certified point.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from formation_opt.core import InputError, Status
from formation_opt.model import System

from ._step import formation_for_gains, simulated_step

#: which of the 8 factors (kp x, y, z; kd x, y, z; kp_ij; kd_ij) each ``family`` searches
FAMILIES = {"all": tuple(range(8)), "stabilising": tuple(range(6)), "coupling": (6, 7)}


@dataclass(eq=False)
class TuneResult:
    """Outcome of :func:`tune` (fixed fields, scipy style)."""

    success: bool
    status: Status
    message: str
    factors: np.ndarray
    seed: dict
    tuned: dict
    controller: dict
    evaluations: int
    seconds: float
    history: list = field(default_factory=list)
    family: str = "all"
    simulated_decay_seed: float | None = None
    simulated_decay_tuned: float | None = None
    step_seed: object | None = None
    step_tuned: object | None = None
    simulated_delay_s: list | None = None
    formations_source: str = ""
    ki_per_s: float | None = None


def _scaled(c, f):
    # per-axis factors act symmetrically: D K D with D = diag(sqrt(f)) keeps K symmetric
    s_p, s_d = np.sqrt(f[:3]), np.sqrt(f[3:6])
    kp = s_p[None, :, None] * c.kp * s_p[None, None, :]
    kd = s_d[None, :, None] * c.kd * s_d[None, None, :]
    return replace(c, kp=kp, kd=kd, kp_coupling=c.kp_coupling * f[6], kd_coupling=c.kd_coupling * f[7])


def _evaluate(system: System, c, forms, T, objective: str, ki_per_s: float = 1.0) -> dict:
    from lmi import (
        condition_716,
        gains_from_system,
        integral_gains,
        linearise,
        multi_delay_margin,
        multi_delay_roots,
    )

    from ._whole_system import payload_inertia

    J, _ = payload_inertia(system)
    worst_re, worst_dm = -math.inf, math.inf
    roots = []
    for fr in forms:
        ws = linearise(system.masses_kg, system.cable_lengths_m, system.payload.mass_kg,
                       system.payload.attachments_m, fr.positions_m, fr.position_m, fr.rotation,
                       fr.tensions_n, c.kp, c.kd, c.kp_coupling, c.kd_coupling, T, inertia=J,
                       gravity=system.gravity, integral_gains=integral_gains(c, ki_per_s))
        r = multi_delay_roots(ws.A0, ws.As, ws.taus, count=1, N0=4).rightmost
        roots.append(r)
        worst_re = max(worst_re, r.real)
        if objective == "delay_margin" and ws.taus:
            dm = multi_delay_margin(ws.A0, ws.As, ws.taus, h_cap=10.0, steps=12)
            worst_dm = min(worst_dm, math.inf if dm is None else dm)
    g = gains_from_system(replace(system, controller=c), None)
    cond = condition_716(g, T)
    return {"decay_rate": -worst_re,
            "delay_margin_s": worst_dm if objective == "delay_margin" else None,
            "rightmost": [complex(r) for r in roots],
            "condition_716_min_eig": float(cond.min_eigenvalues.min()),
            "condition_716": bool(cond.success)}


def _certificate(system: System, c, T, alpha: float) -> tuple[bool, str]:
    from lmi import best_method, decompose, gains_from_system, make_problem

    g = gains_from_system(replace(system, controller=replace(c, delay_s=np.array(T, float))), None)
    dec = decompose(g)
    m, o = best_method(dec)
    r = make_problem(dec, m, o, dpp=False).solve(float(np.max(T)), alpha)
    return bool(r.success), f"{m}" + ("" if o is None else f":{o}")


def tune(system: System, *, delay_s: float | None = None, objective: str = "decay",
         alpha: float = 1.0, bounds: tuple[float, float] = (0.25, 4.0), max_evals: int = 400,
         time_limit_s: float = 45.0, formations=None, progress: bool = False,
         simulate_push: bool = True, family: str = "all", step_m: float = 0.05,
         ki_per_s: float = 1.0) -> TuneResult:
    """Search the gain factors (module docstring). Returns a :class:`TuneResult`.

    Everything (the exact roots, the certificate, the simulated push and step) is evaluated at
    the analysed delays ``delay_s`` (default: the file's). For ``controller.model: integral``
    the whole system's roots include the integrators (``K_I = ki_per_s K_p`` with the scaled
    ``K_p``, :func:`lmi.linearise`) and the simulations fly the integral loop; condition 7.16
    and the LMI certificate are for the PD part (law 7.8) only.

    With ``simulate_push`` the report also gets, for the file's and the tuned gains in the
    MuJoCo closed loop at the first waypoint, the decay of a 2 cm payload push
    (:func:`simulated_push_decay`) and the response to a ``step_m`` step of the payload
    reference along x (:func:`formation_opt.analysis._step.simulated_step`: rise and settling
    time, overshoot, peak cable tension).
    """
    from scipy.optimize import minimize

    if family not in FAMILIES:
        raise InputError(f"expected one of {', '.join(FAMILIES)}, got {family!r}", key="--family")
    free = np.array(FAMILIES[family])
    if objective not in ("decay", "delay_margin"):
        raise InputError(f"expected decay or delay_margin, got {objective!r}", key="--objective")
    lo, hi = bounds
    if not (0 < lo <= 1 <= hi and math.isfinite(hi)):
        raise InputError(f"expected 0 < lo <= 1 <= hi, got {lo}, {hi}", key="--scale-range")
    if not system.waypoints:
        raise InputError("no waypoints to linearise about", source=system.source,
                         key="mission.waypoints")
    if formations is None:
        from formation_opt.formation import solve_mission
        formations = solve_mission(system).formations
    T = np.array(system.controller.delay_s if delay_s is None
                 else np.full(system.n, float(delay_s)), float)
    # every evaluation and simulation at the analysed delays (the equilibrium formations do
    # not depend on the delays, only on the gains)
    system = replace(system, controller=replace(system.controller, delay_s=T))
    c0 = system.controller
    ki = float(ki_per_s)
    t0 = time.perf_counter()
    hist: list = []

    def score(ev):
        val = ev["decay_rate"] if objective == "decay" else min(ev["delay_margin_s"], 1e3)
        pen = 0.0 if ev["condition_716"] else 10.0 * (1.0 - ev["condition_716_min_eig"])
        return -val + pen

    class _Stop(Exception):
        pass

    def fun(y):
        if len(hist) >= max_evals or time.perf_counter() - t0 > time_limit_s:
            raise _Stop
        x = np.zeros(8)
        x[free] = y
        f = np.exp(x)
        ev = _evaluate(system, _scaled(c0, f), formations, T, objective, ki)
        s = score(ev)
        hist.append((f.copy(), s, ev))
        return s

    from lmi import single_blas_thread

    with single_blas_thread():  # one BLAS thread: 2-10x on shared cores (lmi._threads)
        seed_ev = _evaluate(system, c0, formations, T, objective, ki)
        k = len(free)
        x0 = np.zeros(k)
        try:
            minimize(fun, x0, method="Nelder-Mead",
                     bounds=[(math.log(lo), math.log(hi))] * k,
                     options={"initial_simplex": np.vstack([x0] + [0.4 * np.eye(k)[i] for i in range(k)]),
                              "xatol": 1e-3, "fatol": 1e-5, "maxfev": max_evals})
        except _Stop:
            pass
        feas = [h for h in hist if h[2]["condition_716"]]
        best = min(feas, key=lambda h: h[1]) if feas else (np.ones(8), score(seed_ev), seed_ev)
        f_best = best[0]
        cert_ok, meth = False, ""
        for w in (1.0, 0.75, 0.5, 0.25, 0.0):  # towards the file's gains until certified
            f = np.exp(w * np.log(f_best))
            c = _scaled(c0, f)
            ev = _evaluate(system, c, formations, T, objective, ki) if w != 1.0 else best[2]
            if not ev["condition_716"]:
                continue
            cert_ok, meth = _certificate(system, c, T, alpha)
            if cert_ok:
                f_best, best_ev = f, ev
                break
        else:
            best_ev = seed_ev
            f_best = np.ones(8)
        c = _scaled(c0, f_best)
        better = best_ev["decay_rate"] > seed_ev["decay_rate"] if objective == "decay" else \
            best_ev["delay_margin_s"] > seed_ev["delay_margin_s"]
        ok = bool(cert_ok and better)
        part = " for the PD part (law 7.8)" if c0.model == "integral" else ""
        msg = (f"tuned gains improve the {objective} and are certified ({meth}{part})" if ok else
               "no certified improvement found" if not cert_ok else
               "certified, but no improvement over the file's gains")
        ctrl = {"model": c.model, "kp": _gain_txt(c.kp, system.names),
                "kd": _gain_txt(c.kd, system.names),
                "kp_coupling": _pair_txt(c.kp_coupling, c.graph),
                "kd_coupling": _pair_txt(c.kd_coupling, c.graph),
                "delay": T.tolist() if len(set(T.tolist())) > 1 else float(T[0])}
        if not np.allclose(c.graph + np.eye(system.n), 1.0):
            ctrl["graph"] = c.graph.tolist()
        res = TuneResult(ok, Status.OPTIMAL if ok else Status.NOT_CONVERGED, msg, f_best, seed_ev, best_ev,
                         ctrl, len(hist), 0.0, [(h[0].tolist(), h[1]) for h in hist], family=family,
                         ki_per_s=ki if c0.model == "integral" else None)
        res.simulated_delay_s = T.tolist()  # the analysed delays: of every number
        if simulate_push:  # independent check in the nonlinear simulator (first waypoint)
            res.simulated_decay_seed = simulated_push_decay(system, c0, formations[0],
                                                            ki_per_s=ki)
            res.step_seed = simulated_step(system, c0, formations[0], step_m=step_m, ki_per_s=ki)
            f_tuned = formation_for_gains(system, c, formations[0])  # the same formation
            if f_tuned is not None:
                sys_tuned = replace(system, controller=c)
                res.simulated_decay_tuned = simulated_push_decay(sys_tuned, c, f_tuned,
                                                                 ki_per_s=ki)
                res.step_tuned = simulated_step(sys_tuned, c, f_tuned, step_m=step_m,
                                                ki_per_s=ki)
        res.seconds = time.perf_counter() - t0
        return res


def _gain_txt(k, names):
    """Per-drone gains in the file's forms: one gain for all, or a mapping ``{drone: gain}``
    (a diagonal 3-vector, or the full matrix)."""
    def one(m):
        m = np.round(m, 6)
        return np.diag(m).tolist() if np.allclose(m, np.diag(np.diag(m))) else m.tolist()
    if all(np.allclose(m, k[0]) for m in k):
        return one(k[0])
    return {str(nm): one(m) for nm, m in zip(names, k)}


def _pair_txt(k, graph):
    """The coupling gain per unit graph weight (the file's ``kp_coupling``: one for all pairs)."""
    n = k.shape[0]
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j and graph[i, j] != 0]
    if not pairs:
        return 0.0
    i, j = pairs[0]
    m = k[i, j] / graph[i, j]
    if np.allclose(m, np.diag(np.diag(m))):
        return np.round(np.diag(m), 6).tolist()
    return np.round(m, 6).tolist()


def simulated_push_decay(system: System, controller, formation, push_m: float = 0.02,
                         hold_s: float = 8.0, ki_per_s: float = 1.0) -> float | None:
    """Decay rate (1/s) of a ``push_m`` payload displacement in the MuJoCo closed loop.

    The payload starts ``push_m`` off its formation position along x, the drones hold the
    formation's references with ``controller`` (its delays; an integral loop with
    ``K_I = ki_per_s K_p``); the rate is the slope of the log of the
    deviation's envelope (``max`` over the future) between 30 % and 0.01 % of the push. None
    when the simulator is unavailable or the run does not complete.
    """
    try:
        from formation_opt.model import matrix_to_quat
        from formation_opt.simulation import SimOptions, simulate, static_hold
    except ImportError:
        return None
    sysm = replace(system, controller=controller)
    fr = formation_for_gains(system, controller, formation)  # references follow the gains
    if fr is None:
        return None
    refs = static_hold(sysm, fr.references_m, fr.positions_m, fr.position_m,
                       matrix_to_quat(fr.rotation), fr.thrusts_n, fr.tensions_n)
    try:
        run = simulate(sysm, refs, SimOptions(hold_s=hold_s, ki_per_s=ki_per_s),
                       initial_payload_m=fr.position_m + np.array([push_m, 0.0, 0.0]))
    except (InputError, ValueError):
        return None
    if not run.completed:
        return None
    dev = np.linalg.norm(run.payload_m - fr.position_m, axis=1)
    env = np.maximum.accumulate(dev[::-1])[::-1]
    m = (env < 0.3 * push_m) & (env > 1e-4 * push_m)
    if m.sum() < 10:
        return None
    return float(np.polyfit(run.t_s[m], np.log(env[m]), 1)[0])
