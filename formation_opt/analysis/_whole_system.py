"""Per waypoint: solve the formation, linearise the whole system about it, exact roots + margin.

``whole_system_stability(system)`` returns one :class:`WaypointStability` per waypoint with the
rightmost characteristic root of the whole system (drones + taut cables + rigid payload, every
drone with its own delay), whether the decay rate alpha holds, and the exact delay margin along
the ray of the drones' delays (all scaled together; the classic margin when they are equal).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from formation_opt.core import InputError
from formation_opt.model import System


@dataclass(frozen=True, eq=False)
class WaypointStability:
    """The whole system about one waypoint's formation (fixed fields, scipy style).

    Attributes
    ----------
    success : bool
        The formation was solved and verified and the roots converged.
    status : str
    message : str
    waypoint : str
    rightmost : complex
        Rightmost characteristic root of the whole system at the drones' delays.
    decay_rate_holds : bool or None
        ``Re(rightmost) < -alpha``; None when the waypoint could not be analysed (its
        formation was not verified).
    delay_margin_s : float or None
        Largest ``max_i T_i`` (delays scaled together) before a root reaches the imaginary axis;
        None when none does up to ``searched_up_to_s`` (delay independent as far as searched).
    searched_up_to_s : float or None
        Largest ``max_i T_i`` searched (multi-delay march); ``inf`` when the crossing-frequency
        method decided (a proof of delay independence when no crossing exists); None when the
        margin was not computed.
    n_states : int
        ``2 (2n + 3 or 2n + 6)``: independent coordinates and their rates (plus the 3n
        integrators of an integral loop).
    rigid : bool
    inertia_assumed : bool
        The payload inertia was not in the file (:data:`lmi._whole_system.DEFAULT_INERTIA_NOTE`).
    equilibrium_residual_n : float
    seconds_root, seconds_margin : float
    ki_per_s : float or None
        The integral loop's ``ki`` whose integrators were in the model; None for a PD loop.
    """

    success: bool
    status: str
    message: str
    waypoint: str
    rightmost: complex
    decay_rate_holds: bool | None
    delay_margin_s: float | None
    searched_up_to_s: float | None
    n_states: int
    rigid: bool
    inertia_assumed: bool
    equilibrium_residual_n: float
    seconds_root: float
    seconds_margin: float
    ki_per_s: float | None = None

    def to_json(self) -> dict:
        return {"waypoint": self.waypoint, "success": self.success, "status": self.status,
                "message": self.message,
                "rightmost_root_real": _num(self.rightmost.real),
                "rightmost_root_imag": _num(abs(self.rightmost.imag)),
                "decay_rate_holds": self.decay_rate_holds,
                "delay_margin_s": self.delay_margin_s,
                "delay_margin_computed": self.searched_up_to_s is not None,
                "delay_margin_searched_up_to_s": (None if self.searched_up_to_s in (None, math.inf)
                                                  else self.searched_up_to_s),
                "n_states": self.n_states, "rigid_payload": self.rigid,
                "inertia_assumed": self.inertia_assumed,
                "equilibrium_residual_n": _num(self.equilibrium_residual_n),
                "integrators": self.ki_per_s is not None, "ki_per_s": self.ki_per_s,
                "seconds": {"root": self.seconds_root, "margin": self.seconds_margin}}


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def payload_inertia(system: System):
    """``(J, assumed)``: the file's ``payload.inertia`` when present, else None (lumped default)."""
    J = getattr(system.payload, "inertia", None)
    if J is None:
        J = getattr(system.payload, "inertia_kgm2", None)
    return (None, True) if J is None else (np.asarray(J, float), False)


def whole_system_stability(system: System, *, alpha: float = 1.0, delays_s=None,
                           margins: bool = True, margin_cap_s: float = 30.0,
                           formations=None, progress: bool = False,
                           ki_per_s: float = 1.0) -> list[WaypointStability]:
    """The whole system about every waypoint's formation.

    Parameters
    ----------
    system : System
        With payload, controller and at least one waypoint.
    alpha : float
        Decay rate asked for.
    delays_s : array_like, shape (n,), optional
        ``T_i`` (default: the controller's).
    margins : bool
        Also the exact delay margin (the march of the rightmost root: the slow part).
    margin_cap_s : float
        Largest ``max_i T_i`` searched for the margin.
    formations : list of FormationResult, optional
        Already solved formations (default: :func:`formation_opt.formation.solve_mission`).
    progress : bool
    ki_per_s : float
        ``controller.model: integral``: ``K_I = ki K_p`` (the simulator's ``--ki``); the
        integrators are states of the linearisation. Ignored for a PD controller.
    """
    from lmi import (
        delay_margin,
        integral_gains,
        linearise,
        multi_delay_margin,
        multi_delay_roots,
        single_blas_thread,
    )

    if not system.waypoints:
        raise InputError("no waypoints: the whole-system analysis linearises about each "
                         "waypoint's formation", source=system.source, key="mission.waypoints")
    if formations is None:
        from formation_opt.formation import solve_mission
        formations = solve_mission(system, progress=progress).formations
    c = system.controller
    T = np.array(c.delay_s if delays_s is None else delays_s, float)
    J, assumed = payload_inertia(system)
    out = []
    with single_blas_thread():  # one BLAS thread: 2-10x on shared cores (lmi._threads)
        for k, (wp, fr) in enumerate(zip(system.waypoints, formations)):
            name = wp.name or f"waypoint {k}"
            if not fr.success:  # no verified formation: nothing to linearise about
                out.append(WaypointStability(False, "not_analysed",
                                             "formation not verified: " + fr.message, name,
                                             complex(math.nan, math.nan), None, None, None, 0,
                                             False, False, math.nan, 0.0, 0.0))
                continue
            t0 = time.perf_counter()
            ws = linearise(system.masses_kg, system.cable_lengths_m, system.payload.mass_kg,
                           system.payload.attachments_m, fr.positions_m, fr.position_m, fr.rotation,
                           fr.tensions_n, c.kp, c.kd, c.kp_coupling, c.kd_coupling, T, inertia=J,
                           gravity=system.gravity, integral_gains=integral_gains(c, ki_per_s))
            roots = multi_delay_roots(ws.A0, ws.As, ws.taus, count=2, N0=4)
            t1 = time.perf_counter()
            dm, cap = None, (margin_cap_s if margins else None)
            if margins and ws.taus:
                if len(ws.taus) == 1:
                    m = delay_margin(ws.A0, ws.As[0])
                    dm = m.delay_s if m.stable_at_zero else 0.0
                    dm = None if not math.isfinite(dm) else float(dm)
                    cap = math.inf
                else:
                    dm = multi_delay_margin(ws.A0, ws.As, ws.taus, h_cap=margin_cap_s)
            elif margins:
                cap = math.inf  # no delayed term at all
            t2 = time.perf_counter()
            r = roots.rightmost
            ok = bool(fr.success and roots.converged)
            msg = "formation verified, roots converged" if ok else "rightmost root did not converge"
            out.append(WaypointStability(ok, "optimal" if ok else "not_converged", msg, name, r,
                                         bool(r.real < -alpha), dm, cap, ws.dim, ws.rigid,
                                         bool(assumed and ws.rigid), ws.equilibrium_residual_n,
                                         t1 - t0, t2 - t1,
                                         ki_per_s if ws.n_integrators else None))
    return out
