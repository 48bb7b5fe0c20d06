"""Reference trajectories for a solved mission: dense check, files, figures and the report.

:func:`write_trajectories` is the one entry point the ``solve`` command calls. It builds the
references (:mod:`formation_opt.trajectory._build`), samples them at ``rate_hz`` and checks every
sample (README, "Output files"):

- ``safe_distance``: the predicted drone positions ``q_i = r_i(t) + (q_i - r_i)(s)`` (reference
  plus the continuation formations' steady-state offset) keep ``d_s_ij`` (minus
  ``distance_tol``);
- ``cable_length``: those positions are ``l_i`` from the interpolated payload's attachment points
  (within ``cable_tol``): the references describe valid quasi-static formations in between;
- ``thrust``: quasi-static thrust plus ``m_i a_i`` within the thrust limit;
- ``max_speed`` / ``max_accel`` of the references; ``altitude`` / ``equal_altitude`` when the
  system has those constraints (within ``distance_tol``); ``formation`` (a continuation solve
  failed) and ``branch_switch`` (the optimal formation jumps).

The samples are processed in chunks of about :data:`CHUNK_ROWS` rows (samples x drones), and
a mission of more than :data:`~formation_opt.trajectory._options.MAX_SAMPLE_ROWS` rows is refused
before any work, so memory stays bounded.

Only a trajectory that passed every check is written where it would be flown
(``OUTDIR/trajectory.csv``, ``payload_trajectory.csv``, ``crazyswarm/<drone>.csv``); one with
violations goes to ``OUTDIR/rejected/`` (same formats, for diagnosis). The files are staged and
published as one set by :class:`~formation_opt.core.OutputSet`, which removes an earlier run's
trajectory files that this run does not write again, only when the manifest says the project
wrote them and they are unchanged (docs/reliability.md); a failed mission writes none.
"""

from __future__ import annotations

import copy
import functools
import os
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ..core import (
    OutputSet,
    Status,
    atomic_savefig,
    atomic_write,
    check_status,
    deprecated_alias,
    write_csv_columns,
)
from ..formation import (
    FormationSolver,
    MissionResult,
    checked_pairs,
    point_segment_distance,
    segment_segment_distance,
)
from ..model import E_Z, System, check_drone_names, quat_to_matrix
from ._build import Trajectory, build_trajectory
from ._continuation import JUMP_TOL
from ._crazyswarm import piece_warnings, write_crazyswarm
from ._diagnose import diagnose
from ._dynamic import check_inertia, dynamic_points, dynamic_settings
from ._figures import FIGURES, figure_3d, figure_power, figure_time
from ._kinks import spline_problem
from ._options import check_sample_budget, grid_size, parse_options
from ._polynomial import compose_law, law_derivatives

TRAJ_COLUMNS = ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw"]
PAYLOAD_COLUMNS = ["t", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz",
                   "segment", "s"]
CSV_FILES = ("trajectory.csv", "payload_trajectory.csv")
FIGURE_FILES = ("trajectory_3d.png", "trajectory_time.png", "power.png")
REJECTED_DIR = "rejected"
FLOAT_FORMAT = None  # shortest repr that round-trips: the file holds the checked doubles exactly
MAX_VIOLATIONS = 500
CHUNK_ROWS = 100_000       # sample rows (samples x drones) sampled and checked at a time
PLOT_POINTS = 2000         # plotting resolution (the check uses every sample)
QUASI_STATIC_ACCEL = 2.0   # m/s^2: above this (with no max_accel given) a warning is raised
WRENCH_RTOL = 1e-3         # dynamic segments: payload balance residual allowed, x payload weight


@dataclass(eq=False)
class TrajectoryReport:
    """What :func:`write_trajectories` did and found.

    Attributes
    ----------
    success : bool
        References built and every dense sample passed every check: the files in OUTDIR can
        be flown. When False no flyable file is left in OUTDIR (see ``files``).
    status : Status
        ``VERIFIED``; ``VERIFICATION_FAILED`` (the dense check found violations; files under
        ``OUTDIR/rejected/``) or ``UPSTREAM_FAILED`` (the mission failed: nothing built).
    message : str
    files : list of str
        Every file written (under ``rejected/`` when the check failed).
    removed_files : list of str
        Trajectory files of an earlier run that were removed because they would no longer
        match (flyable files after a failed check or mission, ``rejected/`` after a verified
        run, Crazyswarm files of drones not written this time).
    stretched_segments : list of dict
        ``segment``, ``from_waypoint``, ``to_waypoint``, ``original_duration_s``,
        ``new_duration_s``, ``limit`` ("max_speed", "max_accel" or "max_thrust").
    replaced_waypoints : list of dict
        Waypoints whose mission formation was on another branch than the continuation arrived
        at and was replaced by the arrival (``waypoint``, ``cost_w``, ``mission_cost_w``; the
        replaced formations are in ``trajectory.waypoint_formations`` and, through the CLI, in
        formations.csv).
    smoothed_segments : list of dict
        Quasi-static segments whose spline through the solved formations left the safe
        distance or a cable length (``spline_shortfall_m``, ``spline_cable_error_m``): with
        ``smooth`` true their references follow a smooth balanced path instead (``degree`` of
        its internal forces, its ``shortfall_m``, its ``max_deviation_m`` from the solved
        formations), else ``reason``.
    violations : list of dict
        ``check``, ``drones`` (names), ``t`` (worst sample), ``t_start``, ``t_end``, ``value``,
        ``limit``; consecutive violating samples are merged; at most :data:`MAX_VIOLATIONS`.
    n_violations : int
        All violations found (``violations`` may hold fewer).
    min_distance_m : float
        Smallest predicted inter-drone distance (``min_distance_pair`` the drones).
    max_thrust_n, max_speed_mps, max_accel_mps2 : float
        Largest ``||mu_i + m_i a_i||``, reference speed and reference acceleration.
    max_cable_error_m, max_fit_error_m : float
    diagnosis : list of dict
        Per failed check: where it starts to bind and an intermediate waypoint to insert
        (:mod:`._diagnose`).
    thrust_fraction : dict
        Per drone, the largest ``||mu_i + m_i a_i|| / max_thrust_i`` (full max_thrust, whatever
        the thrust_margin).
    min_cable_clearance_m : float
        Least cable-cable distance, or cable-drone distance minus the rotor radius.
    n_pieces : dict
        Polynomial pieces per drone.
    n_samples : int
        Dense samples (times); trajectory.csv has ``n_samples x n`` rows.
    n_continuation_solves : int
        Intermediate formations solved along the path.
    warnings : list of str
    duration_s : float
    waypoint_times_s : list of float
        After stretching.
    timings_s : dict
        "continuation", "fitting", "checking", "writing" (of which "writing_figures": starting
        the figures, which are drawn in a child process while the files are written; the
        output set waits for them before it publishes), and "dynamic" with
        ``trajectory.dynamic``.
    dynamic : dict
        With ``trajectory.dynamic``: the feed-forward the references assume, the dynamic solves
        and iterations, the residuals of the payload's dynamic balance, the largest change of a
        reference against the quasi-static one (empty when off).
    """

    success: bool
    status: Status
    message: str
    files: list[str] = field(default_factory=list)
    removed_files: list[str] = field(default_factory=list)
    stretched_segments: list[dict] = field(default_factory=list)
    smoothed_segments: list[dict] = field(default_factory=list)
    replaced_waypoints: list[dict] = field(default_factory=list)
    violations: list[dict] = field(default_factory=list)
    n_violations: int = 0
    min_distance_m: float = float("nan")
    min_distance_pair: list[str] = field(default_factory=list)
    safe_distance_m: float = float("nan")
    max_thrust_n: float = float("nan")
    max_speed_mps: float = float("nan")
    max_accel_mps2: float = float("nan")
    max_cable_error_m: float = float("nan")
    max_fit_error_m: float = float("nan")
    thrust_fraction: dict = field(default_factory=dict)
    diagnosis: list = field(default_factory=list)
    min_cable_clearance_m: float = float("nan")
    n_pieces: dict = field(default_factory=dict)
    n_samples: int = 0
    warnings: list[str] = field(default_factory=list)
    duration_s: float = float("nan")
    waypoint_times_s: list[float] = field(default_factory=list)
    n_continuation_solves: int = 0
    shape: str = ""
    rate_hz: float = float("nan")
    timings_s: dict = field(default_factory=dict)
    dynamic: dict = field(default_factory=dict)
    trajectory: Trajectory | None = field(default=None, repr=False)

    continuation_solves = deprecated_alias("n_continuation_solves", "continuation_solves")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly content for summary.json (without the trajectory object).

        ``success``, ``status`` (the enum's value) and ``message`` come first;
        ``continuation_solves`` repeats ``n_continuation_solves`` (deprecated, one version).
        """
        out = {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self)
               if f.name != "trajectory"}
        out["status"] = self.status.value
        out["continuation_solves"] = self.n_continuation_solves
        return out


# --------------------------------------------------------------------------- sampling
def sample(traj: Trajectory, t, *, prev_quat: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Everything along the mission at mission times ``t``.

    Parameters
    ----------
    traj : Trajectory
    t : array_like, shape (N,)
        Increasing mission times.
    prev_quat : ndarray, shape (4,), optional
        Payload quaternion of the sample just before ``t[0]`` (chunked sampling): the signs
        continue from it. Without it the first quaternion has ``w >= 0``.

    Returns
    -------
    dict
        ``ref``, ``vel``, ``acc`` (N, n, 3) and ``yaw`` (N, n) from the polynomial pieces (what
        the files hold); ``q`` (N, n, 3) predicted drone positions; ``acc_q`` their
        acceleration; ``mu`` (N, n, 3) thrust ``mu_i(s) + m_i acc_q``; payload ``pos``, ``quat``
        (one sign along the mission), ``pvel``, ``omega``, ``seg``, ``s``; ``wrench`` (N, 2):
        how far the interpolated cable forces of a dynamic segment are from the payload's
        inertial force (N) and moment (N m), zero elsewhere. On a dynamic segment ``q``,
        ``acc_q`` and the cable forces in ``mu`` are the dynamic formation's.
    """
    t = np.asarray(t, float)
    N, n = len(t), traj.system.n
    tt = np.clip(t - traj.t0, 0.0, traj.duration)
    ev = [traj.references(tt, m) for m in range(3)]                      # (N, n, 4) each
    out = {"ref": ev[0][..., :3], "vel": ev[1][..., :3], "acc": ev[2][..., :3], "yaw": ev[0][..., 3]}
    starts = np.array([f.t_start for f in traj.segments])
    seg = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 1)
    off, off_acc, mu_qs = np.zeros((N, n, 3)), np.zeros((N, n, 3)), np.zeros((N, n, 3))
    pos, quat = np.zeros((N, 3)), np.zeros((N, 4))
    pvel, omega, svals = np.zeros((N, 3)), np.zeros((N, 3)), np.zeros(N)
    wrench = np.zeros((N, 2))      # payload balance residuals (N, N m) of dynamic segments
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
        if f.dynamic is not None:      # the dynamic formation: planned drones and cable forces
            dv = f.dynamic.evaluate(traj.system, pose, tau, law, f.T, _inertia(traj))
            off[m], off_acc[m] = dv["q"] - out["ref"][m], dv["qdd"] - out["acc"][m]
            mu_qs[m] = dv["f"] + traj.system.masses_kg[:, None] * traj.system.gravity * E_Z
            wrench[m] = np.stack([dv["force_err"], dv["moment_err"]], axis=1)
        pos[m], quat[m] = pose.position(law[0]), pose.quaternion(law[0])
        sdot = law[1] / f.T
        pvel[m] = sdot[:, None] * (pose.p1 - pose.p0)
        omega[m] = pose.angular_velocity(sdot)
        svals[m] = law[0]
    if N > 1:                      # one quaternion sign along the whole mission
        flips = np.sum(quat[1:] * quat[:-1], axis=1) < 0
        quat[1:] *= np.cumprod(np.where(flips, -1.0, 1.0))[:, None]
    if N and (quat[0, 0] < 0 if prev_quat is None else float(np.dot(quat[0], prev_quat)) < 0):
        quat *= -1.0
    acc_q = out["acc"] + off_acc
    out.update(q=out["ref"] + off, acc_q=acc_q,
               mu=mu_qs + traj.system.masses_kg[None, :, None] * acc_q,
               pos=pos, quat=quat, pvel=pvel, omega=omega, seg=seg, s=svals, wrench=wrench)
    return out


def _inertia(traj: Trajectory):
    J = traj.dynamic.get("inertia_kgm2")
    return None if J is None else np.asarray(J, float)


def time_grid(traj: Trajectory) -> np.ndarray:
    """Sample times at ``rate_hz`` from the first to the last waypoint (both included)."""
    dt = 1.0 / traj.options.rate_hz
    N = grid_size(traj.duration, traj.options.rate_hz)
    t = traj.t0 + dt * np.arange(N)
    t[-1] = min(t[-1], traj.t0 + traj.duration)      # the last waypoint exactly
    return t


def iter_samples(traj: Trajectory, t: np.ndarray) -> Iterator[tuple[slice, dict[str, np.ndarray]]]:
    """:func:`sample` over ``t`` in chunks of about :data:`CHUNK_ROWS` rows.

    Yields
    ------
    slice, dict
        The chunk's indices into ``t`` and its samples (quaternion signs continuous across
        chunks).
    """
    size = max(1, CHUNK_ROWS // traj.system.n)
    prev = None
    for a in range(0, len(t), size):
        sl = slice(a, min(a + size, len(t)))
        smp = sample(traj, t[sl], prev_quat=prev)
        prev = smp["quat"][-1]
        yield sl, smp


def attachment_points_along(system: System, position_m: np.ndarray,
                            rotation: np.ndarray) -> np.ndarray:
    """:func:`formation_opt._model.attachment_points` at N poses at once, shape (N, n, 3).

    ``p_i(k) = q_L(k) + R_L(k) r_i`` for ``position_m`` (N, 3) and ``rotation`` (N, 3, 3).
    """
    r = system.payload.attachments_m
    return np.asarray(position_m, float)[:, None, :] + np.einsum("kab,ib->kia", rotation, r)


# --------------------------------------------------------------------------- checking
def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _tau_of_s(shape: str, s: float) -> float:
    """Normalised time at path parameter ``s``: the law is continuous and increasing on [0, 1]."""
    return float(brentq(lambda x: law_derivatives(shape, [x])[0, 0] - s, 0.0, 1.0, xtol=1e-15))


class DenseCheck:
    """The dense check (module docstring), fed chunk by chunk in time order.

    Violating samples are merged into runs across chunk boundaries; per checked series at most
    :data:`MAX_VIOLATIONS` runs are kept (enough for the first ``MAX_VIOLATIONS`` overall),
    so memory does not grow with the number of samples.
    """

    def __init__(self, traj: Trajectory):
        self.traj = traj
        self.names = traj.system.names
        self._open: dict[tuple, dict] = {}       # series -> run still open at the chunk end
        self._kept: list[tuple[int, dict]] = []
        self._per_series: dict[tuple, int] = {}
        self._order: dict[tuple, int] = {}
        self.n_violations = 0
        self.n_samples = 0
        self._dmin, self._pair = np.inf, []
        self.wrench_max = np.zeros(2)            # dynamic segments: force (N), moment (N m)
        self._max = {"max_thrust_n": 0.0, "max_speed_mps": 0.0, "max_accel_mps2": 0.0,
                     "max_cable_error_m": 0.0}
        self.thrust_fraction = np.zeros(traj.system.n)   # worst ||mu|| / max_thrust per drone
        self.min_clearance_m = np.inf                     # least cable clearance seen

    def _close(self, series: tuple, v: dict) -> None:
        self.n_violations += 1
        k = self._per_series.get(series, 0)
        if k < MAX_VIOLATIONS:
            self._per_series[series] = k + 1
            self._kept.append((self._order[series], v))

    def _flag(self, series: tuple, check_name: str, drones: list[int], t: np.ndarray,
              excess: np.ndarray, value: np.ndarray, limit: float) -> None:
        self._order.setdefault(series, len(self._order))
        prev = self._open.pop(series, None)
        runs = _runs(excess)
        if prev is not None and not (runs and runs[0][0] == 0):
            self._close(series, prev)                # ended with the previous chunk
            prev = None
        for a, b in runs:
            w = a + int(np.argmax(np.abs(value[a:b] - limit)))
            v = {"check": check_name, "drones": [self.names[i] for i in drones],
                 "t": round(float(t[w]), 9), "t_start": round(float(t[a]), 9),
                 "t_end": round(float(t[b - 1]), 9), "value": float(value[w]),
                 "limit": float(limit)}
            if a == 0 and prev is not None:          # continues the previous chunk's run
                if abs(prev["value"] - limit) >= abs(v["value"] - limit):
                    v["t"], v["value"] = prev["t"], prev["value"]
                v["t_start"] = prev["t_start"]
                prev = None
            if b == len(t):
                self._open[series] = v
            else:
                self._close(series, v)

    def update(self, t: np.ndarray, smp: dict[str, np.ndarray]) -> None:
        """Check one chunk (times ``t``, samples from :func:`sample`)."""
        sysm, opts = self.traj.system, self.traj.options
        n, names, flag = sysm.n, self.names, self._flag
        self.n_samples += len(t)
        R = quat_to_matrix(smp["quat"])
        p_att = attachment_points_along(sysm, smp["pos"], R)
        cerr = np.abs(np.linalg.norm(smp["q"] - p_att, axis=-1) - sysm.cable_lengths_m[None, :])
        for i in range(n):
            flag(("cable", i), "cable_length", [i], t, cerr[:, i] > opts.cable_tol, cerr[:, i],
                 opts.cable_tol)
        ds = sysm.constraints.safe_distance_m
        for i in range(n):
            for j in range(i + 1, n):
                d = np.linalg.norm(smp["q"][:, i] - smp["q"][:, j], axis=-1)
                if d.min() < self._dmin:
                    self._dmin, self._pair = float(d.min()), [names[i], names[j]]
                flag(("distance", i, j), "safe_distance", [i, j], t,
                     d < ds[i, j] - opts.distance_tol, d, ds[i, j])
        cons, z = sysm.constraints, smp["q"][..., 2]
        for i in range(n):
            if cons.min_altitude_m is not None:
                flag(("min_altitude", i), "altitude", [i], t,
                     z[:, i] < cons.min_altitude_m - opts.distance_tol, z[:, i], cons.min_altitude_m)
            if cons.max_altitude_m is not None:
                flag(("max_altitude", i), "altitude", [i], t,
                     z[:, i] > cons.max_altitude_m + opts.distance_tol, z[:, i], cons.max_altitude_m)
        if cons.equal_altitude:
            spread = np.ptp(z, axis=1)
            flag(("equal_altitude",), "equal_altitude", list(range(n)), t,
                 spread > opts.distance_tol, spread, 0.0)
        self._check_clearance(t, smp["q"], p_att)
        thrust = np.linalg.norm(smp["mu"], axis=-1)
        frac = thrust / sysm.max_thrusts_n[None, :]
        self.thrust_fraction = np.maximum(self.thrust_fraction, frac.max(axis=0))
        for i in range(n):
            lim = float(opts.max_thrust_n[i])
            flag(("thrust", i), "thrust", [i], t, thrust[:, i] > lim * (1 + 1e-9), thrust[:, i], lim)
        speed = np.linalg.norm(smp["vel"], axis=-1)
        accel = np.linalg.norm(smp["acc"], axis=-1)
        for name, val, lim in (("max_speed", speed, opts.max_speed),
                               ("max_accel", accel, opts.max_accel)):
            if lim is not None:
                for i in range(n):
                    flag((name, i), name, [i], t, val[:, i] > lim * (1 + 1e-6), val[:, i], lim)
        if self.traj.dynamic:
            w = smp["wrench"]
            weight = max(sysm.payload.mass_kg * sysm.gravity, 1e-9)
            flag(("payload_force",), "payload_dynamics", list(range(n)), t,
                 w[:, 0] > WRENCH_RTOL * weight, w[:, 0], WRENCH_RTOL * weight)
            flag(("payload_moment",), "payload_dynamics", list(range(n)), t,
                 w[:, 1] > WRENCH_RTOL * weight, w[:, 1], WRENCH_RTOL * weight)
            self.wrench_max = np.maximum(self.wrench_max, w.max(axis=0))
        for key, val in (("max_thrust_n", thrust), ("max_speed_mps", speed),
                         ("max_accel_mps2", accel), ("max_cable_error_m", cerr)):
            self._max[key] = max(self._max[key], float(val.max()))

    def _check_clearance(self, t: np.ndarray, q: np.ndarray, p_att: np.ndarray) -> None:
        """Cable against cable and against other drones' rotor discs (issue 11)."""
        sysm, tol = self.traj.system, self.traj.options.distance_tol
        c, rho = sysm.constraints.cable_clearance_m, sysm.rotor_radii_m
        drone, cable = checked_pairs(sysm)
        for i, j in drone:
            d = point_segment_distance(q[:, i], p_att[:, j], q[:, j])
            self.min_clearance_m = min(self.min_clearance_m, float((d - rho[i]).min()))
            self._flag(("cable_drone", i, j), "cable_clearance", [i, j], t,
                       d < rho[i] + c - tol, d, float(rho[i] + c))
        for i, j in cable:
            d = segment_segment_distance(p_att[:, i], q[:, i], p_att[:, j], q[:, j])
            self.min_clearance_m = min(self.min_clearance_m, float(d.min()))
            self._flag(("cable_cable", i, j), "cable_clearance", [i, j], t, d < c - tol, d, c)

    def finish(self) -> tuple[list[dict], dict]:
        """Close the open runs and add the continuation's findings.

        Returns
        -------
        violations : list of dict
            Sorted by start time; at most :data:`MAX_VIOLATIONS` (``n_violations`` counts all).
        metrics : dict
        """
        for series, v in list(self._open.items()):
            self._close(series, v)
        self._open.clear()
        traj, names = self.traj, self.names
        shape = traj.options.shape
        extra = []
        for f in traj.segments:
            dyn_failed = f.dynamic.failed_s if f.dynamic is not None else []
            for s in list(f.path.failed_s) + list(dyn_failed):
                tt = f.t_start + f.T * _tau_of_s(shape, s)
                extra.append({"check": "formation", "drones": list(names), "t": tt, "t_start": tt,
                              "t_end": tt, "value": float("nan"), "limit": float("nan")})
            for sw in f.path.switches:
                ta, tb = (f.t_start + f.T * _tau_of_s(shape, x) for x in sw["s"])
                extra.append({"check": "branch_switch", "drones": [names[i] for i in sw["drones"]],
                              "t": 0.5 * (ta + tb), "t_start": ta, "t_end": tb,
                              "value": sw["value"], "limit": JUMP_TOL})
        self.n_violations += len(extra)
        order = len(self._order)
        kept = self._kept + [(order, v) for v in extra]
        kept.sort(key=lambda kv: (kv[1]["t_start"], kv[1]["check"], kv[0]))
        viol = [v for _, v in kept[:MAX_VIOLATIONS]]
        ds = traj.system.constraints.safe_distance_m
        metrics = {"min_distance_m": self._dmin, "min_distance_pair": self._pair,
                   "safe_distance_m": float(ds[np.triu_indices(traj.system.n, 1)].min()),
                   **self._max,
                   "thrust_fraction": {nm: float(f) for nm, f in zip(names, self.thrust_fraction)},
                   "min_cable_clearance_m": float(self.min_clearance_m)}
        return viol, metrics


# --------------------------------------------------------------------------- files
def json_clean(v: np.ndarray) -> np.ndarray:
    return np.where(np.abs(v) < 1e-12, 0.0, v)


def _trajectory_frame(traj: Trajectory, t: np.ndarray, smp: dict) -> dict[str, np.ndarray]:
    """trajectory.csv's columns (:data:`TRAJ_COLUMNS`) of one chunk of samples."""
    N, n = len(t), traj.system.n
    cols = {"t": np.repeat(t, n), "drone": np.tile(np.array(traj.system.names, dtype=object), N)}
    for name, key in (("", "ref"), ("v", "vel"), ("a", "acc")):
        for k, ax in enumerate("xyz"):
            cols[f"{name}{ax}"] = json_clean(smp[key][..., k].ravel())
    cols["yaw"] = json_clean(smp["yaw"].ravel())
    return {c: cols[c] for c in TRAJ_COLUMNS}


def _payload_frame(t: np.ndarray, smp: dict) -> dict[str, np.ndarray]:
    """payload_trajectory.csv's columns (:data:`PAYLOAD_COLUMNS`) of one chunk of samples."""
    data = json_clean(np.column_stack([t, smp["pos"], smp["quat"], smp["pvel"], smp["omega"]]))
    cols = {c: data[:, k] for k, c in enumerate(PAYLOAD_COLUMNS[:-2])}
    cols["segment"] = np.asarray(smp["seg"])
    cols["s"] = json_clean(smp["s"])
    return cols


def _write_csv(path: Path, frames: Iterable[dict[str, np.ndarray]]) -> Path:
    """Atomically write chunks of columns (same names) as one CSV, one chunk in memory at a time.

    The text is what ``pandas.DataFrame.to_csv(index=False)`` writes (``core.write_csv_columns``).
    """
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            for k, cols in enumerate(frames):
                write_csv_columns(fh, list(cols), list(cols.values()), header=k == 0,
                                  float_format=FLOAT_FORMAT)
    return atomic_write(path, write)


def _flyable_files(folder: Path) -> list[Path]:
    """trajectory.csv, payload_trajectory.csv and crazyswarm/*.csv that exist in ``folder``."""
    out = [folder / f for f in CSV_FILES if (folder / f).is_file()]
    cs = folder / "crazyswarm"
    if cs.is_dir():
        out += sorted(p for p in cs.glob("*.csv") if p.is_file())
    return out


def stale_trajectory_outputs(outdir: str | os.PathLike) -> list[Path]:
    """Every trajectory output file that exists in ``outdir``; removes nothing.

    That is ``trajectory.csv``, ``payload_trajectory.csv``, ``crazyswarm/*.csv``, the figures
    (:data:`FIGURE_FILES`) and the same CSV files under ``rejected/``. Files only (the
    ``crazyswarm/`` and ``rejected/`` folders are not listed). For a caller that builds no
    trajectory (a failed mission) and must not leave an earlier run's files to be flown.
    """
    outdir = Path(outdir)
    return (_flyable_files(outdir) + [outdir / f for f in FIGURE_FILES if (outdir / f).is_file()]
            + _flyable_files(outdir / REJECTED_DIR))


def is_trajectory_output(rel: str) -> bool:
    """Whether a file name relative to OUTDIR is one of this module's outputs."""
    return (rel in CSV_FILES or rel in FIGURE_FILES or rel.startswith("crazyswarm/")
            or rel.startswith(f"{REJECTED_DIR}/"))


def planned_solves(opts, n_segments: int) -> int | None:
    """Formation solves a trajectory run of ``n_segments`` segments plans (before refinement):
    the continuation's, and the interior dynamic ones with ``opts.dynamic`` (for progress)."""
    per = max(opts.intermediate, 1) + (dynamic_points(opts.intermediate) - 2 if opts.dynamic else 0)
    return n_segments * per or None


def planned_files(system: System, opts) -> list[str]:
    """Every name (relative to OUTDIR) a trajectory run of ``system`` may write."""
    names = []
    for dest in ("", f"{REJECTED_DIR}/"):
        names += [dest + f for f in CSV_FILES]
        if opts.crazyswarm:
            names += [f"{dest}crazyswarm/{name}.csv" for name in system.names]
    return names + list(FIGURE_FILES)


def _figures(traj: Trajectory, pl: dict[str, np.ndarray], rejected: bool, path_3d: Path,
             path_time: Path, path_power: Path) -> None:
    """Draw the three trajectory figures (:data:`FIGURES`, built in
    :mod:`~formation_opt.trajectory._figures`) into the given paths; ``rejected`` marks their
    titles."""
    atomic_savefig(path_3d, figure_3d(traj, pl, rejected=rejected), dpi=100)
    atomic_savefig(path_time, figure_time(traj, pl, rejected=rejected), dpi=100)
    atomic_savefig(path_power, figure_power(traj, pl, rejected=rejected), dpi=100)


# --------------------------------------------------------------------------- entry point
def _count(n: int, noun: str) -> str:
    """``"1 segment"``, ``"3 segments"``: a count with its noun in agreement."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _unstretched_text(traj: Trajectory) -> str:
    """The segments not stretched because a branch switch breaks them (:mod:`._build`)."""
    broken = [] if traj.hold else [f.path.index for f in traj.segments if f.path.switches]
    if not broken:
        return ""
    return (f"; segment{'s' if len(broken) > 1 else ''} {', '.join(map(str, broken))} not "
            f"stretched (no stretching tried: the path is broken by a branch switch)")


def _smoothed_text(smoothed: list[dict]) -> str:
    done = [d for d in smoothed if d["smooth"]]
    if not done:
        return ""
    segs = ", ".join(str(d["segment"]) for d in done)
    worst = max(done, key=lambda d: (d["spline_shortfall_m"], d["spline_cable_error_m"]))
    dev = max(d["max_deviation_m"] for d in done)
    return (f"; segment{'s' if len(done) > 1 else ''} {segs}: the spline through the formations "
            f"{spline_problem(worst)} (the formations kink where a pair starts to bind), so the "
            f"references follow a smooth balanced path instead (at most {dev * 100:.3g} cm from "
            f"the formations)")


def write_trajectories(system: System, mission: MissionResult,
                       outdir: str | os.PathLike | OutputSet, *,
                       solver: FormationSolver | None = None, progress: bool = False,
                       plot: bool = True, dynamic=None) -> TrajectoryReport:
    """Build, check and write the reference trajectories of a solved mission.

    Parameters
    ----------
    system : System
        Its ``trajectory:`` section (``system.extra``) is validated here.
    mission : MissionResult
        From :func:`~formation_opt.solve_mission`; one waypoint gives a hold trajectory.
    outdir : path-like or OutputSet
        Receives trajectory.csv, payload_trajectory.csv and crazyswarm/<drone>.csv when every
        sample passed the dense check, else the same files under ``outdir/rejected/``; and
        trajectory_3d.png, trajectory_time.png and power.png in both cases (unless ``plot`` is
        False). A folder is written as one locked, atomic set
        (:class:`~formation_opt.core.OutputSet`): trajectory files an earlier run wrote there
        and this run does not write again (flyable files after a failed check or mission,
        ``rejected/`` after a verified run, Crazyswarm files of drones no longer in the
        system) are removed, when unchanged since; other files are never touched. Given an
        ``OutputSet`` (as ``formation-opt solve`` does), the files are only staged in it and
        the caller publishes.
    solver : FormationSolver, optional
        Reused for the intermediate formations (built when None).
    progress : bool
        Progress bar for the continuation.
    plot : bool
        Write the figures (the CLI's ``--no-plot`` turns them off).
    dynamic : DynamicSettings, optional
        With ``trajectory.dynamic``: the payload inertia and controller feed-forward to use
        (default: ``payload.inertia`` and ``controller.feedforward`` of the system).

    Returns
    -------
    TrajectoryReport

    Raises
    ------
    InputError
        A bad ``trajectory:`` option (names the file and ``trajectory.<key>``), or more than
        :data:`~formation_opt.trajectory._options.MAX_SAMPLE_ROWS` dense sample rows (key
        ``trajectory.rate_hz``), refused before anything is built or written (for a mission
        lengthened by stretching: once the stretching is known, before sampling); drone names
        that are not safe file names; an output folder in use by another run.
    """
    if isinstance(outdir, OutputSet):
        return _write_trajectories(system, mission, outdir, solver, progress, plot, dynamic)
    opts = parse_options(system)
    check_drone_names(system.names, system.source)
    with OutputSet(outdir, "outdir", command="write_trajectories", scope=is_trajectory_output,
                   inputs=[(system.source, "the mission file")]) as out:
        out.check_targets(planned_files(system, opts))
        rep = _write_trajectories(system, mission, out, solver, progress, plot, dynamic)
        res = out.publish()
    rep.removed_files = [str(p) for p in res.removed]
    if res.kept:
        rep.warnings.append("kept (changed since formation-opt wrote them): "
                            + ", ".join(str(p) for p in res.kept))
    if rep.status is Status.UPSTREAM_FAILED and res.removed:
        rep.message += f"; removed {len(res.removed)} trajectory files of an earlier run"
    return rep


def _write_trajectories(system: System, mission: MissionResult, out: OutputSet,
                        solver: FormationSolver | None, progress: bool,
                        plot: bool, dynamic=None) -> TrajectoryReport:
    opts = parse_options(system)
    check_drone_names(system.names, system.source)
    outdir = out.outdir
    if not mission.success:
        msg = f"no trajectory: the mission failed ({mission.message})"
        return TrajectoryReport(False, Status.UPSTREAM_FAILED, msg, shape=opts.shape,
                                rate_hz=opts.rate_hz)
    n = system.n
    times = np.asarray(mission.times_s, float)
    planned = float(times[-1] - times[0]) if len(times) > 1 else opts.hold_s
    check_sample_budget(system.source, planned, opts, n)
    if opts.dynamic and len(mission.formations) > 1:
        dynamic = dynamic if dynamic is not None else dynamic_settings(system)
        check_inertia(system, dynamic, [f.rotation for f in mission.formations])
    solver = solver if solver is not None else FormationSolver(system)
    traj = build_trajectory(system, mission, solver, opts, progress=progress,
                            dynamic=dynamic)  # checks it again

    # dense check, chunk by chunk; the plotted subset is kept
    t0 = time.perf_counter()
    t = time_grid(traj)
    dc = DenseCheck(traj)
    step = max(1, len(t) // PLOT_POINTS)
    plot_parts: list[dict[str, np.ndarray]] = []
    whole = None                                     # the samples, when they are one chunk
    for sl, smp in iter_samples(traj, t):
        dc.update(t[sl], smp)
        if plot:
            idx = np.arange((-sl.start) % step, sl.stop - sl.start, step)
            part = {k: smp[k][idx] for k in ("pos", "ref", "q", "vel", "yaw")}
            part.update(t=t[sl][idx], thrust=np.linalg.norm(smp["mu"][idx], axis=-1))
            plot_parts.append(part)
        whole = smp if sl.stop - sl.start == len(t) else None
    viol, met = dc.finish()
    total = dc.n_violations
    dyn = copy.deepcopy(traj.dynamic)
    if dyn:
        dyn["dense_force_residual_n"], dyn["dense_moment_residual_nm"] = map(float, dc.wrench_max)
    diagnosis = diagnose(traj, viol, sample)          # where it binds, a waypoint to insert
    t1 = time.perf_counter()

    def samples() -> Iterable[tuple[np.ndarray, dict]]:
        if whole is not None:                        # one chunk: reuse it
            return [(t, whole)]
        return ((t[sl], smp) for sl, smp in iter_samples(traj, t))

    n_pieces = {name: len(p.x) - 1 for name, p in zip(system.names, traj.drones)}
    warnings = list(traj.warnings) + piece_warnings(system.names, list(n_pieces.values()))
    # (quasi-static references only: dynamic ones carry the payload's inertia and the drones'
    # accelerations, and the dense check judges them with it)
    if opts.max_accel is None and not traj.dynamic and met["max_accel_mps2"] > QUASI_STATIC_ACCEL:
        warnings.append(f"references accelerate up to {met['max_accel_mps2']:.2g} m/s^2: the "
                        "formations are quasi-static (the payload swings under fast motion); "
                        "consider trajectory.max_accel")
    if total > MAX_VIOLATIONS:
        warnings.append(f"{total} violations; the first {MAX_VIOLATIONS} are listed")
    ok = total == 0

    # files: flyable only when verified (the publisher removes what an earlier run left). The
    # figures are drawn in a child process (core.BackgroundWriter) while the CSVs are written.
    dest = "" if ok else f"{REJECTED_DIR}/"
    t_fig = time.perf_counter()
    if plot:
        pl = {k: np.concatenate([p[k] for p in plot_parts]) for k in plot_parts[0]}
        out.stage_later(FIGURES, functools.partial(_figures, traj, pl, not ok))
    figures_s = time.perf_counter() - t_fig
    for name, frames in (("trajectory.csv", (_trajectory_frame(traj, tc, smp)
                                             for tc, smp in samples())),
                         ("payload_trajectory.csv", (_payload_frame(tc, smp)
                                                     for tc, smp in samples()))):
        _write_csv(out.stage(dest + name), frames)
    files = [out.final(dest + f) for f in CSV_FILES]
    if opts.crazyswarm:
        for name, p in zip(system.names, traj.drones):   # names are checked: one file each
            rel = f"{dest}crazyswarm/{name}.csv"
            write_crazyswarm(out.stage(rel), p)
            files.append(out.final(rel))
    if plot:
        files += [out.final(f) for f in FIGURES]
    t2 = time.perf_counter()

    n_solves = sum(f.path.solves for f in traj.segments)
    checks = sorted({v["check"] for v in viol})
    msg = ((f"one waypoint: a {traj.duration:.3g} s hold at the formation; " if traj.hold else
            f"{_count(len(traj.segments), 'segment')}, {traj.duration:.3g} s, "
            f"{_count(n_solves, 'intermediate formation')}; ") +
           ("verified at every sample" if ok else
            f"{_count(total, 'violation')} ({', '.join(checks)})") +
           (f"; {_count(len(traj.stretched), 'segment')} stretched" if traj.stretched else "") +
           _unstretched_text(traj) +
           _smoothed_text(traj.smoothed))
    if diagnosis:
        msg += "; " + "; ".join(d["text"] for d in diagnosis[:3])
    if not ok:
        msg += (f"; NOT FLYABLE: the trajectory files were written to {outdir / REJECTED_DIR}/ "
                f"for diagnosis only, no trajectory.csv or crazyswarm/ files are left in "
                f"{outdir}/")
    return TrajectoryReport(
        success=ok, status=check_status(ok), message=msg,
        files=[str(f) for f in files],
        stretched_segments=traj.stretched, smoothed_segments=traj.smoothed,
        replaced_waypoints=traj.replaced_waypoints, violations=viol, n_violations=total,
        diagnosis=diagnosis,
        max_fit_error_m=float(max(f.fit_error for f in traj.segments)), n_pieces=n_pieces,
        n_samples=len(t), warnings=warnings, duration_s=traj.duration,
        waypoint_times_s=[float(x) for x in traj.waypoint_times], n_continuation_solves=n_solves,
        shape=opts.shape, rate_hz=opts.rate_hz,
        timings_s={**traj.timings, "checking": t1 - t0, "writing": t2 - t1,
                   "writing_figures": figures_s},
        dynamic=dyn, trajectory=traj, **met)
