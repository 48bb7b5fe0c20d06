"""PX4 offboard setpoints: one CSV of ``px4_msgs/msg/TrajectorySetpoint`` fields per drone.

The package's world frame is taken as ENU (x east, y north, z up); PX4's local frame is NED
(x north, y east, z down) with its origin where the drone's estimator put it. Each drone's
origin is given in world coordinates (``export.px4.origins`` or ``--origin``; default the world
origin), and the local axes are taken parallel to the world's (north = world y):

- ``x_NED = y_ENU - o_y``, ``y_NED = x_ENU - o_x``, ``z_NED = -(z_ENU - o_z)``;
- velocities and accelerations: ``(v_y, v_x, -v_z)``;
- ``yaw_NED = pi/2 - yaw_ENU`` wrapped to ``(-pi, pi]``, ``yawspeed_NED = -yawspeed_ENU``.

Columns are named like ``ulog2csv`` names the message's fields (``position[0]`` ...);
``timestamp`` is microseconds from the start of trajectory.csv (its t = 0: the first waypoint,
or the start of the planned lift-off when the mission has one; set the message's own timestamp
to the time of publishing, and use this column to schedule). The rows are trajectory.csv's
samples: every ``1 / rate_hz`` except the last, which is the trajectory's end (manifest.json
gives that last interval). PX4 carries the positions as float32: a local position beyond
:data:`~._config.MAX_ORIGIN_M` is refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import InputError, atomic_write_csv, atomic_write_json
from ._config import MAX_ORIGIN_M
from ._run import Run, yaw_rate

PX4_COLUMNS = ["timestamp", "position[0]", "position[1]", "position[2]", "velocity[0]",
               "velocity[1]", "velocity[2]", "acceleration[0]", "acceleration[1]",
               "acceleration[2]", "yaw", "yawspeed"]


def wrap_pi(angle) -> np.ndarray:
    """Angles wrapped to ``(-pi, pi]``."""
    a = np.asarray(angle, float)
    w = np.mod(a + np.pi, 2 * np.pi) - np.pi        # [-pi, pi)
    return np.where(w <= -np.pi + 1e-15, np.pi, w)


def enu_to_ned_vector(v) -> np.ndarray:
    """A free vector (velocity, acceleration) from ENU to NED, shape (..., 3)."""
    v = np.asarray(v, float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def enu_to_ned_position(p, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A world (ENU) position to a local NED position about ``origin`` (world ENU), (..., 3)."""
    return enu_to_ned_vector(np.asarray(p, float) - np.asarray(origin, float))


def enu_to_ned_yaw(yaw_enu) -> np.ndarray:
    """Heading from ENU (from east, counter-clockwise) to NED (from north, clockwise)."""
    return wrap_pi(np.pi / 2 - np.asarray(yaw_enu, float))


def setpoints(run: Run, i: int, origin) -> np.ndarray:
    """Drone ``i``'s setpoint table, shape (N, 12), columns :data:`PX4_COLUMNS`."""
    ts = np.rint((run.t_s - run.t_s[0]) * 1e6)
    pos = enu_to_ned_position(run.position_m[:, i], origin)
    vel = enu_to_ned_vector(run.velocity_mps[:, i])
    acc = enu_to_ned_vector(run.accel_mps2[:, i])
    yaw = enu_to_ned_yaw(run.yaw_rad[:, i])
    rate = -yaw_rate(run.t_s, run.yaw_rad)[:, i]
    return np.column_stack([ts, pos, vel, acc, yaw, rate])


def export_px4(run: Run, folder: Path, origins: dict, file_names: dict,
               notes: list[str] | None = None) -> tuple[list[Path], list[str]]:
    """Write ``px4/<drone>.csv`` and ``px4/manifest.json``.

    ``notes`` (warnings about the plan, e.g. its controller model) go into the manifest.

    Raises
    ------
    InputError
        A local position farther than :data:`~._config.MAX_ORIGIN_M` from its origin.

    Returns
    -------
    files : list of Path
    warnings : list of str
    """
    import pandas as pd

    files, warn = [], []
    missing = [n for n in run.names if n not in origins]
    if missing:
        if len(missing) == run.n and run.n > 3:
            who = f"any of the {run.n} drones"
        elif len(missing) > 3:
            who = f"{len(missing)} of the {run.n} drones ({', '.join(missing[:3])}, ...)"
        else:
            who = ", ".join(missing)
        warn.append(f"px4: no local origin given for {who}: the world origin is "
                    "used (set export.px4.origins or --origin NAME=X,Y,Z when each vehicle's "
                    "estimator has its own origin)")
    tables = {}
    for i, name in enumerate(run.names):
        tables[name] = setpoints(run, i, origins.get(name, np.zeros(3)))
        far = float(np.max(np.abs(tables[name][:, 1:4])))
        if far > MAX_ORIGIN_M:
            raise InputError(f"{name}'s local NED positions reach {far:.6g} m from its origin, "
                             f"beyond {MAX_ORIGIN_M:g} m: PX4's float32 positions are "
                             f"{float(np.spacing(np.float32(far))):.3g} m apart there; give "
                             "its local origin near the plan", key="--origin")
    for name, table in tables.items():
        df = pd.DataFrame(table, columns=PX4_COLUMNS)
        df["timestamp"] = df["timestamp"].astype(np.int64)
        files.append(atomic_write_csv(folder / f"{file_names[name]}.csv", df, float_format="%.9g"))
    dts = np.diff(run.t_s)
    dt = float(np.median(dts))
    wt = run.summary.get("trajectory", {}).get("waypoint_times_s") or [0.0]
    lift = run.summary.get("liftoff") if isinstance(run.summary.get("liftoff"), dict) else {}
    first_wp = float(wt[0]) + (float(lift.get("mission_offset_s", 0.0))
                               if lift.get("enabled") else 0.0) - float(run.t_s[0])
    files.append(atomic_write_json(folder / "manifest.json", {
        "message": "px4_msgs/msg/TrajectorySetpoint",
        "frame": "local NED per drone; world frame taken as ENU, local axes parallel to it",
        "timestamp": ("microseconds from the start of trajectory.csv (t = 0: the start of the "
                      "planned lift-off when there is one, else the first waypoint)"),
        "first_waypoint_us": int(round(first_wp * 1e6)),
        "rate_hz": round(1.0 / dt, 6) if dt > 0 else None,
        "last_interval_s": round(float(dts[-1]), 9),
        "controller_model": run.summary.get("controller_model"),
        "warnings": list(notes or []),
        "origins_enu_m": {n: [float(x) for x in origins.get(n, np.zeros(3))] for n in run.names},
        "origin_given": {n: n in origins for n in run.names},
        "files": {n: f"{file_names[n]}.csv" for n in run.names},
    }))
    return files, warn
