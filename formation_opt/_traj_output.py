"""Reference trajectories for a solved mission: dense check, files, figures and the report.

:func:`write_trajectories` is the one entry point the ``solve`` command calls. It builds the
references (:mod:`formation_opt._trajectory`), samples them at ``rate_hz`` and checks every
sample (DESIGN.md §3):

- ``safe_distance``: the predicted drone positions ``q_i = r_i(t) + (q_i - r_i)(s)`` (reference
  plus the continuation formations' steady-state offset) keep ``d_s_ij`` (minus
  ``distance_tol``);
- ``cable_length``: those positions are ``l_i`` from the interpolated payload's attachment points
  (within ``cable_tol``): the references describe valid quasi-static formations in between;
- ``thrust``: quasi-static thrust plus ``m_i a_i`` within the thrust limit;
- ``max_speed`` / ``max_accel`` of the references; ``altitude`` / ``equal_altitude`` when the
  system has those constraints (within ``distance_tol``); ``formation`` (a continuation solve
  failed) and ``branch_switch`` (the optimal formation jumps).

All files are written atomically; a failed mission writes none.
"""

from __future__ import annotations

import copy
import math
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ._config import System
from ._crazyswarm import piece_warnings, safe_name, write_crazyswarm
from ._io import atomic_savefig, atomic_write_text
from ._mission import MissionResult
from ._polynomial import compose_law, law_derivatives, quats_to_matrices
from ._solver import FormationSolver
from ._trajectory import Trajectory, build_trajectory, parse_options

TRAJ_COLUMNS = ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw"]
PAYLOAD_COLUMNS = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz",
                   "segment", "s"]
MAX_VIOLATIONS = 500
QUASI_STATIC_ACCEL = 2.0   # m/s^2: above this (with no max_accel given) a warning is raised


@dataclass(eq=False)
class TrajectoryReport:
    """What :func:`write_trajectories` did and found.

    Attributes
    ----------
    success : bool
        References built and every dense sample passed every check.
    status : str
        "verified", "violations" or "mission_failed".
    message : str
    files : list of str
    stretched_segments : list of dict
        ``segment``, ``from_waypoint``, ``to_waypoint``, ``original_duration_s``,
        ``new_duration_s``, ``limit`` ("max_speed", "max_accel" or "max_thrust").
    violations : list of dict
        ``check``, ``drones`` (names), ``t`` (worst sample), ``t_start``, ``t_end``, ``value``,
        ``limit``; consecutive violating samples are merged.
    min_distance_m : float
        Smallest predicted inter-drone distance (``min_distance_pair`` the drones).
    max_thrust_n, max_speed_mps, max_accel_mps2 : float
        Largest ``||mu_i + m_i a_i||``, reference speed and reference acceleration.
    max_cable_error_m, max_fit_error_m : float
    n_pieces : dict
        Polynomial pieces per drone.
    warnings : list of str
    duration_s : float
    waypoint_times_s : list of float
        After stretching.
    timings_s : dict
        "continuation", "fitting", "checking", "writing" (of which "writing_figures").
    """

    success: bool
    status: str
    message: str
    files: list[str] = field(default_factory=list)
    stretched_segments: list[dict] = field(default_factory=list)
    violations: list[dict] = field(default_factory=list)
    min_distance_m: float = float("nan")
    min_distance_pair: list[str] = field(default_factory=list)
    safe_distance_m: float = float("nan")
    max_thrust_n: float = float("nan")
    max_speed_mps: float = float("nan")
    max_accel_mps2: float = float("nan")
    max_cable_error_m: float = float("nan")
    max_fit_error_m: float = float("nan")
    n_pieces: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    duration_s: float = float("nan")
    waypoint_times_s: list[float] = field(default_factory=list)
    continuation_solves: int = 0
    shape: str = ""
    rate_hz: float = float("nan")
    timings_s: dict = field(default_factory=dict)
    trajectory: Trajectory | None = field(default=None, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly content for summary.json (without the trajectory object)."""
        return {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self)
                if f.name != "trajectory"}


# --------------------------------------------------------------------------- sampling
def sample(traj: Trajectory, t) -> dict[str, np.ndarray]:
    """Everything along the mission at mission times ``t``.

    Returns
    -------
    dict
        ``ref``, ``vel``, ``acc`` (N, n, 3) and ``yaw`` (N, n) from the polynomial pieces (what
        the files hold); ``q`` (N, n, 3) predicted drone positions; ``acc_q`` their
        acceleration; ``mu`` (N, n, 3) thrust ``mu_i(s) + m_i acc_q``; payload ``pos``, ``quat``,
        ``pvel``, ``omega``, ``seg``, ``s``.
    """
    t = np.asarray(t, float)
    N, n = len(t), traj.system.n
    ev = [np.stack([p.evaluate(t - traj.t0, m) for p in traj.drones], axis=1) for m in range(3)]
    out = {"ref": ev[0][..., :3], "vel": ev[1][..., :3], "acc": ev[2][..., :3], "yaw": ev[0][..., 3]}
    starts = np.array([f.t_start for f in traj.segments])
    seg = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
    off, off_acc, mu_qs = np.zeros((N, n, 3)), np.zeros((N, n, 3)), np.zeros((N, n, 3))
    pos, quat = np.zeros((N, 3)), np.zeros((N, 4))
    pvel, omega, svals = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros(N)
    for k, f in enumerate(traj.segments):
        m = seg == k
        if not m.any():
            continue
        tau = np.clip((t[m] - f.t_start) / f.T, 0.0, 1.0)
        law = law_derivatives(traj.options.shape, tau)
        g = compose_law(f.off_spl, law)
        off[m], off_acc[m] = g[0], g[2] / f.T ** 2
        mu_qs[m] = f.mu_spl(law[0])
        pose = f.path.pose
        pos[m], quat[m] = pose.position(law[0]), pose.quaternion(law[0])
        sdot = law[1] / f.T
        pvel[m] = sdot[:, None] * (pose.p1 - pose.p0)
        omega[m] = pose.angular_velocity(sdot)
        svals[m] = law[0]
    if N > 1:                      # one quaternion sign along the whole mission
        flips = np.sum(quat[1:] * quat[:-1], axis=1) < 0
        quat[1:] *= np.cumprod(np.where(flips, -1.0, 1.0))[:, None]
    if N and quat[0, 0] < 0:
        quat *= -1.0
    acc_q = out["acc"] + off_acc
    out.update(q=out["ref"] + off, acc_q=acc_q,
               mu=mu_qs + traj.system.masses_kg[None, :, None] * acc_q,
               pos=pos, quat=quat, pvel=pvel, omega=omega, seg=seg, s=svals)
    return out


def time_grid(traj: Trajectory) -> np.ndarray:
    """Sample times at ``rate_hz`` from the first to the last waypoint (both included)."""
    dt = 1.0 / traj.options.rate_hz
    k = int(math.floor(traj.duration / dt + 1e-9))
    t = traj.t0 + dt * np.arange(k + 1)
    if traj.t0 + traj.duration - t[-1] > 1e-9:
        t = np.append(t, traj.t0 + traj.duration)
    return t


# --------------------------------------------------------------------------- checking
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _tau_of_s(shape: str, s: float) -> float:
    lo, hi = 0.0, 1.0
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if law_derivatives(shape, [mid])[0, 0] < s else (lo, mid)
    return 0.5 * (lo + hi)


def check(traj: Trajectory, t: np.ndarray, smp: dict[str, np.ndarray]) -> tuple[list[dict], dict]:
    """Dense check of the sampled references (see the module docstring).

    Returns
    -------
    violations : list of dict
    metrics : dict
    """
    sysm, opts = traj.system, traj.options
    n, names = sysm.n, sysm.names
    viol: list[dict] = []

    def flag(check_name: str, drones: list[int], excess: np.ndarray, value: np.ndarray,
             limit: float) -> None:
        for a, b in _runs(excess):
            w = a + int(np.argmax(np.abs(value[a:b] - limit)))
            viol.append({"check": check_name, "drones": [names[i] for i in drones],
                         "t": round(float(t[w]), 9), "t_start": round(float(t[a]), 9),
                         "t_end": round(float(t[b - 1]), 9),
                         "value": float(value[w]), "limit": float(limit)})

    R = quats_to_matrices(smp["quat"])
    p_att = smp["pos"][:, None, :] + np.einsum("nij,kj->nki", R, sysm.payload.attachments_m)
    clen = np.linalg.norm(smp["q"] - p_att, axis=-1)
    cerr = np.abs(clen - sysm.cable_lengths_m[None, :])
    for i in range(n):
        flag("cable_length", [i], cerr[:, i] > opts.cable_tol, cerr[:, i], opts.cable_tol)
    ds = sysm.constraints.safe_distance_m
    dmin, pair = math.inf, []
    for i in range(n):
        for j in range(i + 1, n):
            d = np.linalg.norm(smp["q"][:, i] - smp["q"][:, j], axis=-1)
            if d.min() < dmin:
                dmin, pair = float(d.min()), [names[i], names[j]]
            flag("safe_distance", [i, j], d < ds[i, j] - opts.distance_tol, d, ds[i, j])
    cons, z = sysm.constraints, smp["q"][..., 2]
    for i in range(n):
        if cons.min_altitude_m is not None:
            flag("altitude", [i], z[:, i] < cons.min_altitude_m - opts.distance_tol, z[:, i],
                 cons.min_altitude_m)
        if cons.max_altitude_m is not None:
            flag("altitude", [i], z[:, i] > cons.max_altitude_m + opts.distance_tol, z[:, i],
                 cons.max_altitude_m)
    if cons.equal_altitude:
        spread = np.ptp(z, axis=1)
        flag("equal_altitude", list(range(n)), spread > opts.distance_tol, spread, 0.0)
    thrust = np.linalg.norm(smp["mu"], axis=-1)
    for i in range(n):
        lim = float(opts.max_thrust_n[i])
        flag("thrust", [i], thrust[:, i] > lim * (1 + 1e-9), thrust[:, i], lim)
    speed = np.linalg.norm(smp["vel"], axis=-1)
    accel = np.linalg.norm(smp["acc"], axis=-1)
    for name, val, lim in (("max_speed", speed, opts.max_speed), ("max_accel", accel, opts.max_accel)):
        if lim is not None:
            for i in range(n):
                flag(name, [i], val[:, i] > lim * (1 + 1e-6), val[:, i], lim)
    for f in traj.segments:
        for s in f.path.failed_s:
            tt = f.t_start + f.T * _tau_of_s(opts.shape, s)
            viol.append({"check": "formation", "drones": list(names), "t": tt, "t_start": tt,
                         "t_end": tt, "value": float("nan"), "limit": float("nan")})
        for sw in f.path.switches:
            ta, tb = (f.t_start + f.T * _tau_of_s(opts.shape, x) for x in sw["s"])
            viol.append({"check": "branch_switch", "drones": [names[i] for i in sw["drones"]],
                         "t": 0.5 * (ta + tb), "t_start": ta, "t_end": tb, "value": sw["value"],
                         "limit": 0.25})
    viol.sort(key=lambda v: (v["t_start"], v["check"]))
    metrics = {"min_distance_m": dmin, "min_distance_pair": pair,
               "safe_distance_m": float(ds[np.triu_indices(n, 1)].min()),
               "max_thrust_n": float(thrust.max()), "max_speed_mps": float(speed.max()),
               "max_accel_mps2": float(accel.max()), "max_cable_error_m": float(cerr.max()),
               "thrust": thrust}
    return viol, metrics


# --------------------------------------------------------------------------- files
def _csv_text(df: pd.DataFrame, digits: int = 9) -> str:
    """CSV text of a frame of float, integer and string columns (4x faster than to_csv)."""
    cols, fmts = [], []
    for name in df.columns:
        v = df[name].to_numpy()
        if v.dtype.kind == "f":
            v = np.where(np.abs(v) < 1e-12, 0.0, v)
            fmts.append(f"%.{digits}g")
        else:
            fmts.append("%d" if v.dtype.kind in "iu" else "%s")
        cols.append(v.tolist())
    fmt = ",".join(fmts)
    body = "\n".join(fmt % row for row in zip(*cols))
    return ",".join(df.columns) + "\n" + body + ("\n" if len(df) else "")


def _trajectory_frame(traj: Trajectory, t: np.ndarray, smp: dict) -> pd.DataFrame:
    N, n = len(t), traj.system.n
    cols = {"t": np.repeat(t, n), "drone": np.tile(np.array(traj.system.names, dtype=object), N)}
    for k, ax in enumerate("xyz"):
        cols[ax] = smp["ref"][..., k].ravel()
    for k, ax in enumerate("xyz"):
        cols[f"v{ax}"] = smp["vel"][..., k].ravel()
    for k, ax in enumerate("xyz"):
        cols[f"a{ax}"] = smp["acc"][..., k].ravel()
    cols["yaw"] = smp["yaw"].ravel()
    return pd.DataFrame(cols, columns=TRAJ_COLUMNS)


def _payload_frame(t: np.ndarray, smp: dict) -> pd.DataFrame:
    data = np.column_stack([t, smp["pos"], smp["quat"], smp["pvel"], smp["omega"]])
    df = pd.DataFrame(data, columns=PAYLOAD_COLUMNS[:-2])
    df["segment"] = smp["seg"]
    df["s"] = smp["s"]
    return df


def _figures(traj: Trajectory, t: np.ndarray, smp: dict, thrust: np.ndarray,
             outdir: Path) -> list[Path]:
    from matplotlib.figure import Figure

    sysm = traj.system
    names = sysm.names
    step = max(1, len(t) // 2000)          # plotting resolution, not the check's
    t, thrust = t[::step], thrust[::step]
    smp = {k: smp[k][::step] for k in ("pos", "ref", "q", "vel")}
    colors = [f"C{i % 10}" for i in range(sysm.n)]
    wt = traj.waypoint_times
    files = []

    fig = Figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    ax.plot(*smp["pos"].T, color="k", lw=2, label="payload")
    for i, name in enumerate(names):
        ax.plot(*smp["ref"][:, i].T, color=colors[i], lw=1.2, label=f"{name} reference")
        ax.plot(*smp["q"][:, i].T, color=colors[i], lw=0.8, ls="--")
    forms = [traj.segments[0].path.formations[0]] + [f.path.formations[-1] for f in traj.segments]
    cables = []                                   # one NaN-separated line: fast to draw
    for form in forms:
        p = form.position_m + sysm.payload.attachments_m @ form.rotation.T
        for i in range(sysm.n):
            cables += [p[i], form.positions_m[i], np.full(3, np.nan)]
    ax.plot(*np.array(cables).T, color="0.6", lw=0.6)
    ax.scatter(*np.concatenate([f.references_m for f in forms]).T, c=colors * len(forms), s=12)
    ax.scatter(*np.concatenate([f.positions_m for f in forms]).T, c=colors * len(forms), s=14,
               marker="x")
    allp = np.concatenate([smp["pos"], smp["ref"].reshape(-1, 3)])
    ax.set_box_aspect(np.maximum(np.ptp(allp, axis=0), 0.2))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title("References (solid, dots), predicted drones (dashed, x), cables at waypoints")
    ax.legend(fontsize=7, loc="upper left")
    files.append(atomic_savefig(outdir / "trajectory_3d.png", fig, dpi=100))

    fig = Figure(figsize=(12, 6.5))
    fig.subplots_adjust(left=0.07, right=0.98, top=0.92, bottom=0.09, wspace=0.3, hspace=0.12)
    axs = fig.subplots(2, 3, sharex=True)
    for k, ax_name in enumerate("xyz"):
        for i, name in enumerate(names):
            axs[0, k].plot(t, smp["ref"][:, i, k], color=colors[i], label=name)
            axs[1, k].plot(t, smp["vel"][:, i, k], color=colors[i])
        axs[0, k].set_ylabel(f"{ax_name} reference [m]")
        axs[1, k].set_ylabel(f"v{ax_name} [m/s]")
        axs[1, k].set_xlabel("t [s]")
        for r in range(2):
            for w in wt:
                axs[r, k].axvline(w, color="0.8", lw=0.6, zorder=0)
    axs[0, 0].legend(fontsize=7)
    fig.suptitle("Drone references: position and velocity (waypoints: grey lines)")
    files.append(atomic_savefig(outdir / "trajectory_time.png", fig, dpi=100))

    fig = Figure(figsize=(9, 6))
    fig.subplots_adjust(left=0.1, right=0.98, top=0.93, bottom=0.09, hspace=0.08)
    ax_tot, ax = fig.subplots(2, 1, sharex=True)
    power = sysm.power_coeffs[None, :] * thrust ** 1.5
    ax_tot.plot(t, power.sum(axis=1), color="k", lw=1.5, label="total")
    for i, name in enumerate(names):
        ax.plot(t, power[:, i], color=colors[i], lw=1, label=name)
    for a in (ax_tot, ax):
        for w in wt:
            a.axvline(w, color="0.8", lw=0.6, zorder=0)
        a.legend(fontsize=7, ncol=2)
    ax_tot.set_ylabel("total [W]")
    ax.set_ylabel("per drone [W]")
    ax.set_xlabel("t [s]")
    ax_tot.set_title(r"Power along the mission, $\xi_i\,\|\mu_i + m_i a_i\|^{1.5}$ "
                     "(quasi-static thrust plus m a)")
    files.append(atomic_savefig(outdir / "power.png", fig, dpi=100))
    return files


# --------------------------------------------------------------------------- entry point
def write_trajectories(system: System, mission: MissionResult, outdir: str | os.PathLike, *,
                       solver: FormationSolver | None = None,
                       progress: bool = False) -> TrajectoryReport:
    """Build, check and write the reference trajectories of a solved mission.

    Parameters
    ----------
    system : System
        Its ``trajectory:`` section (``system.extra``) is validated here.
    mission : MissionResult
        From :func:`~formation_opt.solve_mission`; one waypoint gives a hold trajectory.
    outdir : path-like
        Receives trajectory.csv, payload_trajectory.csv, crazyswarm/<drone>.csv,
        trajectory_3d.png, trajectory_time.png and power.png.
    solver : FormationSolver, optional
        Reused for the intermediate formations (built when None).
    progress : bool
        Progress bar for the continuation.

    Returns
    -------
    TrajectoryReport

    Raises
    ------
    InputError
        A bad ``trajectory:`` option (names the file and ``trajectory.<key>``).
    """
    opts = parse_options(system)
    outdir = Path(outdir)
    if not mission.success:
        return TrajectoryReport(False, "mission_failed",
                                f"no trajectory: the mission failed ({mission.message})",
                                shape=opts.shape, rate_hz=opts.rate_hz)
    solver = solver if solver is not None else FormationSolver(system)
    traj = build_trajectory(system, mission, solver, opts, progress=progress)
    t0 = time.perf_counter()
    t = time_grid(traj)
    smp = sample(traj, t)
    viol, met = check(traj, t, smp)
    t1 = time.perf_counter()
    n_pieces = {name: p.n_pieces for name, p in zip(system.names, traj.drones)}
    warnings = list(traj.warnings) + piece_warnings(system.names, list(n_pieces.values()))
    if opts.max_accel is None and met["max_accel_mps2"] > QUASI_STATIC_ACCEL:
        warnings.append(f"references accelerate up to {met['max_accel_mps2']:.2g} m/s^2: the "
                        "formations are quasi-static (the payload swings under fast motion); "
                        "consider trajectory.max_accel")
    files = [atomic_write_text(outdir / "trajectory.csv", _csv_text(_trajectory_frame(traj, t, smp))),
             atomic_write_text(outdir / "payload_trajectory.csv", _csv_text(_payload_frame(t, smp)))]
    if opts.crazyswarm:
        used: set[str] = set()
        for i, (name, p) in enumerate(zip(system.names, traj.drones)):
            fname = safe_name(name)
            fname = fname if fname not in used else f"{fname}_{i + 1}"
            used.add(fname)
            files.append(write_crazyswarm(outdir / "crazyswarm" / f"{fname}.csv", p))
    t_fig = time.perf_counter()
    files += _figures(traj, t, smp, met.pop("thrust"), outdir)
    t2 = time.perf_counter()
    n_solves = sum(f.path.solves for f in traj.segments)
    kept = len(viol)
    if kept > MAX_VIOLATIONS:
        warnings.append(f"{kept} violations; the first {MAX_VIOLATIONS} are listed")
        viol = viol[:MAX_VIOLATIONS]
    ok = kept == 0
    checks = sorted({v["check"] for v in viol})
    msg = ((f"one waypoint: a {traj.duration:.3g} s hold at the formation; " if traj.hold else
            f"{len(traj.segments)} segments, {traj.duration:.3g} s, "
            f"{n_solves} intermediate formations; ") +
           ("verified at every sample" if ok else f"{kept} violations ({', '.join(checks)})") +
           (f"; {len(traj.stretched)} segments stretched" if traj.stretched else ""))
    return TrajectoryReport(
        success=ok, status="verified" if ok else "violations", message=msg,
        files=[str(f) for f in files], stretched_segments=traj.stretched, violations=viol,
        max_fit_error_m=float(max(f.fit_error for f in traj.segments)), n_pieces=n_pieces,
        warnings=warnings, duration_s=traj.duration,
        waypoint_times_s=[float(x) for x in traj.waypoint_times], continuation_solves=n_solves,
        shape=opts.shape, rate_hz=opts.rate_hz,
        timings_s={**traj.timings, "checking": t1 - t0, "writing": t2 - t1,
                   "writing_figures": t2 - t_fig},
        trajectory=traj, **met)
