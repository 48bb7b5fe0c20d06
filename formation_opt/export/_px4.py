"""PX4 offboard setpoints: one CSV of ``px4_msgs/msg/TrajectorySetpoint`` fields per drone.

The package's world frame is taken as ENU (x east, y north, z up); PX4's local frame is NED
(x north, y east, z down) with its origin where the drone's estimator put it. Each drone's
origin is given in world coordinates (``export.px4.origins`` or ``--origin``; default the world
origin), and the local axes are taken parallel to the world's (north = world y):

- ``x_NED = y_ENU - o_y``, ``y_NED = x_ENU - o_x``, ``z_NED = -(z_ENU - o_z)``;
- velocities and accelerations: ``(v_y, v_x, -v_z)``;
- ``yaw_NED = pi/2 - yaw_ENU`` wrapped to ``(-pi, pi]``, ``yawspeed_NED = -yawspeed_ENU``.

Columns are named like ``ulog2csv`` names the message's fields (``position[0]`` ...);
``timestamp`` is microseconds from the first waypoint (set the message's own timestamp to the
time of publishing, and use this column to schedule).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import atomic_write_csv, atomic_write_json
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


def export_px4(run: Run, folder: Path, origins: dict, file_names: dict) -> tuple[list[Path], list[str]]:
    """Write ``px4/<drone>.csv`` and ``px4/manifest.json``.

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
    for i, name in enumerate(run.names):
        table = setpoints(run, i, origins.get(name, np.zeros(3)))
        df = pd.DataFrame(table, columns=PX4_COLUMNS)
        df["timestamp"] = df["timestamp"].astype(np.int64)
        files.append(atomic_write_csv(folder / f"{file_names[name]}.csv", df, float_format="%.9g"))
    dt = float(np.median(np.diff(run.t_s)))
    files.append(atomic_write_json(folder / "manifest.json", {
        "message": "px4_msgs/msg/TrajectorySetpoint",
        "frame": "local NED per drone; world frame taken as ENU, local axes parallel to it",
        "timestamp": "microseconds from the first waypoint",
        "rate_hz": 1.0 / dt if dt > 0 else None,
        "origins_enu_m": {n: [float(x) for x in origins.get(n, np.zeros(3))] for n in run.names},
        "origin_given": {n: n in origins for n in run.names},
        "files": {n: f"{file_names[n]}.csv" for n in run.names},
    }))
    return files, warn
