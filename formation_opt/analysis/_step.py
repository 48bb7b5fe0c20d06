"""The simulated response to a step of the payload reference (MuJoCo closed loop).

A step of the payload reference by ``step_m`` along one axis at a formation: the new static
formation of a payload translated at a level pose is the old one translated by the same offset
(gravity is uniform, so the forces, tensions and the eq. 8.2 offsets are unchanged), so every
drone's reference moves by the step. The flight starts in the formation's equilibrium, holds
it for ``settle_s`` (the start transient of the simulator's cable contacts dies out), then the
references jump by the step between two control steps and are held for ``hold_s``.

Reported, on the payload's displacement along the step divided by the step (``y``, 1 = the
new position): rise time (10 % to 90 %, linear interpolation between samples), settling time
(from the step to the last time ``|y - 1| > 2 %``), overshoot (``max y - 1``), and the largest
cable tension after the step against the formation's static one.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from formation_opt.core import InputError

SETTLE_BAND = 0.02


@dataclass(frozen=True, eq=False)
class StepResponse:
    """One simulated step of the payload reference.

    Attributes
    ----------
    t_s : ndarray, shape (K,)
        Time since the step.
    response : ndarray, shape (K,)
        Payload displacement along the step divided by the step (0 before, 1 at the new
        position).
    max_tension_n : ndarray, shape (K,)
        Largest cable tension at each sample.
    step_m : float
    axis : int
        0, 1, 2 for x, y, z.
    rise_time_s, settling_time_s : float or None
        None when not reached within the run.
    overshoot_pct : float
    peak_tension_n : float
        Largest cable tension after the step.
    static_tension_n : float
        Largest cable tension of the formation (the value before the step).
    """

    t_s: np.ndarray
    response: np.ndarray
    max_tension_n: np.ndarray
    step_m: float
    axis: int
    rise_time_s: float | None
    settling_time_s: float | None
    overshoot_pct: float
    peak_tension_n: float
    static_tension_n: float

    def as_dict(self) -> dict:
        return {"step_m": self.step_m, "axis": "xyz"[self.axis],
                "rise_time_s": self.rise_time_s, "settling_time_s": self.settling_time_s,
                "overshoot_pct": self.overshoot_pct, "peak_tension_n": self.peak_tension_n,
                "static_tension_n": self.static_tension_n}


def _crossing(t, y, level: float) -> float | None:
    k = np.flatnonzero(y >= level)
    if k.size == 0:
        return None
    k = int(k[0])
    if k == 0:
        return float(t[0])
    a, b = y[k - 1], y[k]
    return float(t[k - 1] + (level - a) / (b - a) * (t[k] - t[k - 1]))


def step_metrics(t_s, response, band: float = SETTLE_BAND) -> tuple:
    """``(rise_time_s, settling_time_s, overshoot_pct)`` of a unit step response (module doc)."""
    t, y = np.asarray(t_s, float), np.asarray(response, float)
    t10, t90 = _crossing(t, y, 0.1), _crossing(t, y, 0.9)
    rise = None if t10 is None or t90 is None else t90 - t10
    out = np.flatnonzero(np.abs(y - 1.0) > band)
    if out.size and out[-1] == len(y) - 1:
        settle = None  # still outside the band at the end of the run
    else:
        settle = float(t[out[-1] + 1] - t[0]) if out.size else 0.0
    return rise, settle, float(max(0.0, y.max() - 1.0) * 100.0)


def formation_for_gains(system, controller, formation):
    """The first waypoint's formation flown with ``controller``.

    ``formation`` itself when ``controller`` is the file's; otherwise the *same* formation
    (drone positions, tensions: the equilibrium does not depend on the gains) with the
    references of eq. 8.2 for ``controller``
    (:func:`formation_opt.model.reference_offsets`), re-verified against the physics. So the
    file's and the tuned gains fly the formation that was analysed, also where equal-cost
    optimal formations exist. None when that check fails.
    """
    if controller is system.controller:
        return formation
    from formation_opt.formation import verify_formation
    from formation_opt.model import attachment_points, cable_forces, reference_offsets

    sysm = replace(system, controller=controller)
    pts = attachment_points(sysm, formation.position_m, formation.rotation)
    f = cable_forces(sysm, formation.positions_m, formation.tensions_n, pts)
    qref = np.asarray(formation.positions_m, float) - reference_offsets(controller, f)
    chk = verify_formation(sysm, formation.position_m, formation.rotation, formation.positions_m,
                           formation.tensions_n, qref)
    return replace(formation, references_m=qref) if chk.success else None


def simulated_step(system, controller, formation, step_m: float = 0.05, axis: int = 0,
                   settle_s: float = 1.0, hold_s: float = 8.0,
                   ki_per_s: float = 1.0) -> StepResponse | None:
    """Step of the payload reference in the MuJoCo closed loop with ``controller``.

    Parameters
    ----------
    system : System
    controller : Controller
        The gains flown (the formation's references follow them: eq. 8.2 offsets).
    formation : formation result
        The formation of the file's gains at the waypoint (re-solved when ``controller`` is
        not the file's, as the references depend on the gains).
    step_m : float
        Step of the payload reference (m), along ``axis``.
    ki_per_s : float
        ``model: integral``: ``K_I = ki K_p`` (the simulator's ``--ki``).

    Returns
    -------
    StepResponse or None
        None when the simulator is unavailable or the run does not complete.
    """
    try:
        from formation_opt.model import matrix_to_quat
        from formation_opt.simulation import References, SimOptions, simulate
    except ImportError:
        return None
    sysm = replace(system, controller=controller)
    fr = formation_for_gains(system, controller, formation)
    if fr is None:
        return None
    n = sysm.n
    e = np.zeros(3)
    e[axis] = step_m
    dt = 1.0 / SimOptions().rate_hz
    ts = np.array([0.0, settle_s, settle_s + dt])
    pos = np.stack([fr.references_m, fr.references_m, fr.references_m + e])
    zero = np.zeros((3, n, 3))
    q = matrix_to_quat(fr.rotation)
    pay = np.stack([fr.position_m, fr.position_m, fr.position_m + e])
    refs = References(tuple(sysm.names), ts, pos, zero, zero.copy(), ts, pay,
                      np.stack([q, q, q]), fr.positions_m, fr.positions_m + e, fr.position_m,
                      fr.position_m + e, q, q, fr.thrusts_n, fr.tensions_n)
    try:
        run = simulate(sysm, refs, SimOptions(hold_s=hold_s, ki_per_s=ki_per_s))
    except (InputError, ValueError):
        return None
    if not run.completed:
        return None
    after = run.t_s >= settle_s + 0.5 * dt
    t = run.t_s[after] - settle_s
    y = (run.payload_m[after, axis] - fr.position_m[axis]) / step_m
    ten = run.tension_n[after].max(axis=1)
    rise, settle, over = step_metrics(t, y)
    return StepResponse(t, y, ten, float(step_m), int(axis), rise, settle, over,
                        float(ten.max()), float(np.max(fr.tensions_n)))


def step_figure(path, seed: StepResponse, tuned: StepResponse) -> None:
    """Payload response and largest cable tension, file's gains against the tuned ones."""
    from matplotlib.figure import Figure

    from formation_opt.core import atomic_savefig

    fig = Figure(figsize=(8, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    ax = "xyz"[seed.axis]
    for r, lab, c in ((seed, "file's gains", "tab:blue"), (tuned, "tuned", "tab:red")):
        ax1.plot(r.t_s, 100 * r.step_m * r.response, color=c, label=lab)
        ax2.plot(r.t_s, r.max_tension_n, color=c, label=lab)
    s = 100 * seed.step_m
    for v in (1 - SETTLE_BAND, 1 + SETTLE_BAND):
        ax1.axhline(s * v, color="0.6", lw=0.8, ls=":")
    ax2.axhline(seed.static_tension_n, color="0.6", lw=0.8, ls=":", label="static (file)")
    ax1.set_ylabel(f"payload {ax} displacement (cm)")
    ax1.set_title(f"{s:g} cm step of the payload reference along {ax} (MuJoCo closed loop)")
    ax2.set_ylabel("largest cable tension (N)")
    ax2.set_xlabel("time since the step (s)")
    ax1.legend()
    ax2.legend()
    fig.tight_layout()
    atomic_savefig(path, fig, dpi=100)
