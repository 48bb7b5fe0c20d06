"""What the simulated drones are commanded: references read from a ``solve`` output folder.

``trajectory.csv`` gives each drone's reference (position, velocity, acceleration) in long
format, ``payload_trajectory.csv`` the planned payload pose and ``formations.csv`` the
formations at the waypoints (predicted drone positions, the start and the settled end).
:func:`hold_references` instead holds one waypoint's references from ``formations.csv``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import InputError
from ..model import System, matrix_to_quat, rpy_to_matrix

TRAJ_COLS = ("t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az")
PAYLOAD_COLS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz")
FORMATION_COLS = ("waypoint", "drone", "x", "y", "z", "x_ref", "y_ref", "z_ref",
                  "thrust_x", "thrust_y", "thrust_z", "tension",
                  "payload_x", "payload_y", "payload_z", "payload_roll_deg",
                  "payload_pitch_deg", "payload_yaw_deg")


@dataclass(frozen=True, eq=False)
class References:
    """Sampled references of every drone and the planned payload pose.

    Attributes
    ----------
    names : tuple of str
        Drone names, in the system's order.
    t_s : ndarray, shape (N,)
        Increasing sample times of the drone references.
    position_m, velocity_mps, accel_mps2 : ndarray, shape (N, n, 3)
        The commanded reference and its derivatives (world frame, z up).
    payload_t_s : ndarray, shape (M,)
    payload_position_m : ndarray, shape (M, 3)
    payload_quat : ndarray, shape (M, 4)
        Planned payload pose, quaternion ``[w, x, y, z]`` (body to world).
    payload_velocity_mps : ndarray, shape (M, 3), or None
        Planned payload velocity (for the cubic Hermite between samples; None: linear).
    start_drones_m, final_drones_m : ndarray, shape (n, 3)
        Formation drone positions (steady state) at the first and the last waypoint.
    start_payload_m, final_payload_m : ndarray, shape (3,)
    start_payload_quat, final_payload_quat : ndarray, shape (4,)
    start_thrust_n : ndarray, shape (n, 3)
        The first formation's thrust vectors ``mu_i`` (the integral state of an integral
        controller starts there, so a flight starts in equilibrium).
    final_tension_n : ndarray, shape (n,) or None
        The last formation's cable tensions (compared with the settled simulation).
    source : str
        Where the references came from (named in messages).
    ground_z_m : float or None
        A floor at this height (a flight with the planned lift-off / set-down starts and ends
        with the payload on it; ``OUTDIR/liftoff.json``).
    slack_allowed_s : tuple of (float, float)
        Intervals in which slack cables are planned (on the floor), not judged.
    """

    names: tuple[str, ...]
    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray
    payload_t_s: np.ndarray
    payload_position_m: np.ndarray
    payload_quat: np.ndarray
    start_drones_m: np.ndarray
    final_drones_m: np.ndarray
    start_payload_m: np.ndarray
    final_payload_m: np.ndarray
    start_payload_quat: np.ndarray
    final_payload_quat: np.ndarray
    start_thrust_n: np.ndarray
    final_tension_n: np.ndarray | None = None
    payload_velocity_mps: np.ndarray | None = None
    source: str = "<references>"
    ground_z_m: float | None = None
    slack_allowed_s: tuple = ()

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    def drones_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """References at times ``t`` (shape (K,)): position, velocity, acceleration (K, n, 3).

        Position is a cubic Hermite through the samples' positions and velocities, velocity
        one through velocities and accelerations, acceleration is linear; outside the samples
        the first/last position is held at rest.
        """
        from scipy.interpolate import CubicHermiteSpline

        t = np.asarray(t, float)
        K, n = len(t), len(self.names)
        if len(self.t_s) == 1:
            q = np.broadcast_to(self.position_m[0], (K, n, 3)).copy()
            return q, np.zeros_like(q), np.zeros_like(q)
        tc = np.clip(t, self.t_s[0], self.t_s[-1])
        flat = (len(self.t_s), n * 3)
        q = CubicHermiteSpline(self.t_s, self.position_m.reshape(flat),
                               self.velocity_mps.reshape(flat))(tc).reshape(K, n, 3)
        v = CubicHermiteSpline(self.t_s, self.velocity_mps.reshape(flat),
                               self.accel_mps2.reshape(flat))(tc).reshape(K, n, 3)
        a = np.stack([np.interp(tc, self.t_s, col) for col in self.accel_mps2.reshape(flat).T],
                     axis=1).reshape(K, n, 3)
        outside = (t < self.t_s[0]) | (t > self.t_s[-1])
        v[outside] = 0.0
        a[outside] = 0.0
        return q, v, a

    def payload_at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Planned payload position (K, 3) and rotation matrices (K, 3, 3) at times ``t``.

        Position: cubic Hermite through the samples' positions and velocities (linear without
        velocities); orientation: slerp between the samples.
        """
        from scipy.interpolate import CubicHermiteSpline
        from scipy.spatial.transform import Rotation, Slerp

        t = np.clip(np.asarray(t, float), self.payload_t_s[0], self.payload_t_s[-1])
        xyzw = self.payload_quat[:, [1, 2, 3, 0]]
        if len(self.payload_t_s) == 1:
            R = np.broadcast_to(Rotation.from_quat(xyzw[0]).as_matrix(), (len(t), 3, 3))
            return np.broadcast_to(self.payload_position_m[0], (len(t), 3)).copy(), R.copy()
        if self.payload_velocity_mps is not None:
            p = CubicHermiteSpline(self.payload_t_s, self.payload_position_m,
                                   self.payload_velocity_mps)(t)
        else:
            p = np.stack([np.interp(t, self.payload_t_s, c) for c in self.payload_position_m.T], axis=1)
        R = Slerp(self.payload_t_s, Rotation.from_quat(xyzw))(t).as_matrix()
        return p, R


def _read_csv(path: Path, columns: tuple[str, ...]):
    import pandas as pd

    if not path.is_file():
        raise InputError("file not found (expected the output folder of `formation-opt solve`)",
                         source=str(path))
    try:
        df = pd.read_csv(path)
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read as CSV: {str(exc).splitlines()[0]}", source=str(path)) from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", source=str(path))
    for c in columns:
        if c == "drone":
            continue
        vals = pd.to_numeric(df[c], errors="coerce").to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise InputError(f"expected a finite number, got {df[c].iloc[bad[0]]!r}",
                             source=str(path), key=f"row {bad[0] + 2}, column {c}")
        df[c] = vals
    if df.empty:
        raise InputError("no rows", source=str(path))
    return df


def _by_drone(df, names: list[str], path: Path, what: str):
    """Split long-format rows per drone, in the system's order; every drone on one time grid."""
    drones = df["drone"].astype(str)
    unknown = sorted(set(drones) - set(names))
    if unknown:
        raise InputError(f"drone(s) {', '.join(unknown)} not in the mission (drones: "
                         f"{', '.join(names)}): is this the output of the same mission?",
                         source=str(path), key="column drone")
    groups = []
    for name in names:
        g = df[drones == name]
        if g.empty:
            raise InputError(f"no {what} rows for drone {name}", source=str(path))
        groups.append(g)
    return groups


def _formations(system: System, outdir: Path):
    path = outdir / "formations.csv"
    df = _read_csv(path, FORMATION_COLS)
    out = {}
    for k in sorted(df["waypoint"].astype(int).unique()):
        rows = _by_drone(df[df["waypoint"].astype(int) == k], system.names, path, f"waypoint {k}")
        rows = [r.iloc[0] for r in rows]
        r0 = rows[0]
        R = rpy_to_matrix([r0["payload_roll_deg"], r0["payload_pitch_deg"], r0["payload_yaw_deg"]])
        out[int(k)] = {
            "drones": np.array([[r["x"], r["y"], r["z"]] for r in rows]),
            "refs": np.array([[r["x_ref"], r["y_ref"], r["z_ref"]] for r in rows]),
            "thrust": np.array([[r["thrust_x"], r["thrust_y"], r["thrust_z"]] for r in rows]),
            "tension": np.array([r["tension"] for r in rows]),
            "payload": np.array([r0["payload_x"], r0["payload_y"], r0["payload_z"]]),
            "quat": matrix_to_quat(R),
        }
    if not out:
        raise InputError("no formations", source=str(path))
    return out


def load_references(system: System, outdir: str | Path) -> References:
    """Read the references that ``formation-opt solve`` wrote to ``outdir``.

    Raises
    ------
    InputError
        A missing or malformed file (named), drones that do not match the mission, a
        trajectory that was rejected by the dense check (it sits in ``outdir/rejected/``).
    """
    outdir = Path(outdir)
    if not outdir.is_dir():
        raise InputError("not a folder (expected the output folder of `formation-opt solve`)",
                         source=str(outdir))
    if not (outdir / "trajectory.csv").is_file() and (outdir / "rejected" / "trajectory.csv").is_file():
        raise InputError("the trajectory of this solve was rejected by its dense check "
                         "(rejected/trajectory.csv): fix the mission, or simulate one waypoint "
                         "with --waypoint K", source=str(outdir))
    forms = _formations(system, outdir)
    path = outdir / "trajectory.csv"
    df = _read_csv(path, TRAJ_COLS)
    groups = _by_drone(df, system.names, path, "reference")
    t = groups[0]["t"].to_numpy(float)
    for name, g in zip(system.names, groups):
        tg = g["t"].to_numpy(float)
        if len(tg) != len(t) or np.abs(tg - t).max() > 1e-9:
            raise InputError(f"drone {name} has other sample times than drone {system.names[0]}",
                             source=str(path))
    if len(t) > 1 and np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise InputError(f"sample times must increase, {t[k + 1]} follows {t[k]}", source=str(path))
    stack = lambda cols: np.stack([g[list(cols)].to_numpy(float) for g in groups], axis=1)  # noqa: E731
    ppath = outdir / "payload_trajectory.csv"
    pl = _read_csv(ppath, PAYLOAD_COLS)
    pt = pl["t"].to_numpy(float)
    if len(pt) > 1 and np.any(np.diff(pt) <= 0):
        raise InputError("sample times must increase", source=str(ppath))
    quat = pl[["qw", "qx", "qy", "qz"]].to_numpy(float)
    norms = np.linalg.norm(quat, axis=1)
    if np.any(norms < 1e-9):
        raise InputError("a zero quaternion", source=str(ppath),
                         key=f"row {int(np.argmax(norms < 1e-9)) + 2}")
    first, last = forms[min(forms)], forms[max(forms)]
    refs = References(
        names=tuple(system.names), t_s=t, position_m=stack("xyz"),
        velocity_mps=stack(("vx", "vy", "vz")), accel_mps2=stack(("ax", "ay", "az")),
        payload_t_s=pt, payload_position_m=pl[["x", "y", "z"]].to_numpy(float),
        payload_quat=quat / norms[:, None],
        start_drones_m=first["drones"], final_drones_m=last["drones"],
        start_payload_m=first["payload"], final_payload_m=last["payload"],
        start_payload_quat=first["quat"], final_payload_quat=last["quat"],
        start_thrust_n=first["thrust"], final_tension_n=last["tension"],
        payload_velocity_mps=pl[["vx", "vy", "vz"]].to_numpy(float), source=str(outdir))
    return _on_the_floor(system, outdir, refs)


def _on_the_floor(system: System, outdir: Path, refs: References) -> References:
    """With ``OUTDIR/liftoff.json`` (solve's ``liftoff: {enabled: true}``) the flight starts,
    and with a set-down ends, on the floor: cables slack, payload resting, drones not lifting."""
    import dataclasses
    import json

    path = outdir / "liftoff.json"
    if not path.is_file():
        return refs
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
        span = info["setdown_s"] or info["mission_s"]

        def pose(d):
            return (np.array([d["drones_m"][n] for n in system.names], float),
                    np.array(d["payload_m"], float), np.array(d["payload_quat"], float))
        start = pose(info["start"])
        end = pose(info["end"]) if info.get("end") else None
        ground = float(info["ground_z_m"])
        slack = tuple((float(a), np.inf if b is None else float(b))
                      for a, b in info["slack_allowed_s"])
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise InputError(f"not a readable lift-off description ({exc!r})", source=str(path)) from None
    if abs(float(span[1]) - refs.t_s[-1]) > 1e-6:
        raise InputError(f"ends at {span[1]} s but trajectory.csv at {refs.t_s[-1]} s: files of "
                         "different runs", source=str(path))
    hover = system.masses_kg[:, None] * system.gravity * np.array([0.0, 0.0, 1.0])
    kw = dict(start_drones_m=start[0], start_payload_m=start[1], start_payload_quat=start[2],
              start_thrust_n=hover, ground_z_m=ground, slack_allowed_s=slack)
    if end is not None:
        kw.update(final_drones_m=end[0], final_payload_m=end[1], final_payload_quat=end[2],
                  final_tension_n=np.zeros(system.n))
    return dataclasses.replace(refs, **kw)


def hold_references(system: System, outdir: str | Path, waypoint: int) -> References:
    """Hold waypoint ``waypoint``'s references (``formations.csv``), starting in its formation."""
    outdir = Path(outdir)
    if not outdir.is_dir():
        raise InputError("not a folder (expected the output folder of `formation-opt solve`)",
                         source=str(outdir))
    forms = _formations(system, outdir)
    if waypoint not in forms:
        raise InputError(f"no waypoint {waypoint} in formations.csv (waypoints: "
                         f"{', '.join(str(k) for k in sorted(forms))})", key="--waypoint")
    f = forms[waypoint]
    return static_hold(system, f["refs"], f["drones"], f["payload"], f["quat"], f["thrust"],
                       f["tension"], source=f"{outdir / 'formations.csv'} (waypoint {waypoint})")


def static_hold(system: System, references_m, drones_m, payload_m, payload_quat, thrust_n,
                tension_n, source: str = "<references>") -> References:
    """References that hold one formation, starting in it.

    Parameters
    ----------
    references_m, drones_m : (n, 3) arrays
        The commanded references and the drones' rest positions.
    payload_m : (3,) array; payload_quat : (4,) array (scalar last)
        The payload's rest pose.
    thrust_n : (n, 3) array; tension_n : (n,) array
        The drones' thrust vectors and cable tensions at rest.
    """
    zero = np.zeros((1, system.n, 3))
    payload_m = np.asarray(payload_m, float)
    payload_quat = np.asarray(payload_quat, float)
    return References(
        names=tuple(system.names), t_s=np.array([0.0]),
        position_m=np.asarray(references_m, float)[None].copy(),
        velocity_mps=zero, accel_mps2=zero.copy(), payload_t_s=np.array([0.0]),
        payload_position_m=payload_m[None].copy(), payload_quat=payload_quat[None].copy(),
        start_drones_m=drones_m, final_drones_m=drones_m, start_payload_m=payload_m,
        final_payload_m=payload_m, start_payload_quat=payload_quat,
        final_payload_quat=payload_quat, start_thrust_n=thrust_n, final_tension_n=tension_n,
        source=source)
