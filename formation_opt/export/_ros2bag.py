"""ROS 2 bag of ``trajectory_msgs/msg/MultiDOFJointTrajectory`` messages (rosbags, MCAP).

Written with the pure-Python ``rosbags`` library, so no ROS installation is needed. Topics:

- ``/<drone>/trajectory``: one message per drone, ``joint_names = [drone]``;
- ``/formation/trajectory``: one message with ``joint_names`` = every drone, one transform,
  velocity and acceleration per drone in each point.

Each point is one sample of trajectory.csv: ``transforms[i].translation = (x, y, z)``,
``rotation`` the yaw quaternion ``(0, 0, sin(yaw/2), cos(yaw/2))`` (x, y, z, w),
``velocities[i].linear``, ``accelerations[i].linear``, ``velocities[i].angular.z`` and
``accelerations[i].angular.z`` the yaw rate and yaw acceleration (world z axis: the yaw
polynomial's derivatives, :func:`~._run.yaw_derivatives`), ``time_from_start = t - t[0]``.
``header.stamp`` is zero (by ROS convention: start on receipt) and ``header.frame_id`` the
world frame's name. The messages are stored at bag time 0 (``ros2 bag play`` replays them at
its start). The bag is written to a temporary folder and renamed into place, with
``topics.json`` beside it: each topic's drones and the drones whose names had to be changed to
make a ROS 2 name (:func:`topic_name`: ``cf-1`` -> ``/cf_1/trajectory``, ``2b`` ->
``/d_2b/trajectory``).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ..core import InputError
from ._run import Run, yaw_derivatives

MSGTYPE = "trajectory_msgs/msg/MultiDOFJointTrajectory"
COMBINED_TOPIC = "/formation/trajectory"
BAG_VERSION = 8
TOPICS_FILE = "topics.json"     # topic -> drones, and the renamed drones (not part of the bag)


def topic_name(name: str) -> str:
    """``/<drone>/trajectory`` with the drone name made a valid ROS name token."""
    import re

    tok = re.sub(r"_{2,}", "_", re.sub(r"[^A-Za-z0-9_]", "_", name))   # (no '__' in ROS 2)
    if not tok or tok[0].isdigit():
        tok = f"d_{tok}"
    return f"/{tok}/trajectory"


def renamed_topics(names: list[str]) -> list[str]:
    """The drones whose topic is not ``/<name>/trajectory`` (the name is no ROS 2 token)."""
    return [n for n in names if topic_name(n) != f"/{n}/trajectory"]


def storage_plugin():
    """MCAP when the installed rosbags can write it, else SQLite 3."""
    from rosbags.rosbag2 import StoragePlugin

    return getattr(StoragePlugin, "MCAP", StoragePlugin.SQLITE3)


def _message(ts, run: Run, drones: list[int], frame_id: str, yaw_rates):
    T = ts.types
    Vec, Quat = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    Transform, Twist = T["geometry_msgs/msg/Transform"], T["geometry_msgs/msg/Twist"]
    Point = T["trajectory_msgs/msg/MultiDOFJointTrajectoryPoint"]
    Duration, Time = T["builtin_interfaces/msg/Duration"], T["builtin_interfaces/msg/Time"]
    Header, Msg = T["std_msgs/msg/Header"], T[MSGTYPE]
    rate, yacc = yaw_rates
    rel_ns = np.rint((run.t_s - run.t_s[0]) * 1e9).astype(np.int64)
    points = []
    for k in range(len(run.t_s)):
        tr, vel, acc = [], [], []
        for i in drones:
            p, v, a, yaw = (run.position_m[k, i], run.velocity_mps[k, i], run.accel_mps2[k, i],
                            float(run.yaw_rad[k, i]))
            tr.append(Transform(translation=Vec(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                rotation=Quat(x=0.0, y=0.0, z=float(np.sin(yaw / 2)),
                                              w=float(np.cos(yaw / 2)))))
            vel.append(Twist(linear=Vec(x=float(v[0]), y=float(v[1]), z=float(v[2])),
                             angular=Vec(x=0.0, y=0.0, z=float(rate[k, i]))))
            acc.append(Twist(linear=Vec(x=float(a[0]), y=float(a[1]), z=float(a[2])),
                             angular=Vec(x=0.0, y=0.0, z=float(yacc[k, i]))))
        sec, nsec = divmod(int(rel_ns[k]), 1_000_000_000)
        points.append(Point(transforms=tr, velocities=vel, accelerations=acc,
                            time_from_start=Duration(sec=sec, nanosec=nsec)))
    return Msg(header=Header(stamp=Time(sec=0, nanosec=0), frame_id=frame_id),
               joint_names=[run.names[i] for i in drones], points=points)


def export_ros2bag(run: Run, bag_dir: Path, frame_id: str = "world") -> tuple[list[Path], dict]:
    """Write the bag folder ``bag_dir`` (replacing an earlier one only once the new is whole).

    Returns
    -------
    files : list of Path
        The bag folder's files.
    topics : dict of str -> list of str
        Topic name -> the drones in its message.
    """
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    check_distinct_topics(run.names, run.mission)
    ts = get_typestore(Stores.ROS2_HUMBLE)
    bag_dir = Path(bag_dir)
    bag_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp_root = Path(tempfile.mkdtemp(dir=bag_dir.parent, prefix=f".{bag_dir.name}."))
    tmp = tmp_root / "bag"
    topics: dict[str, list[str]] = {}
    try:
        with Writer(tmp, version=BAG_VERSION, storage_plugin=storage_plugin()) as writer:
            jobs = [(topic_name(name), [i]) for i, name in enumerate(run.names)]
            jobs.append((COMBINED_TOPIC, list(range(run.n))))
            yaw_rates = yaw_derivatives(run)[:2]     # (reads every drone's pieces: once)
            for topic, drones in jobs:
                conn = writer.add_connection(topic, MSGTYPE, typestore=ts)
                msg = _message(ts, run, drones, frame_id, yaw_rates)
                writer.write(conn, 0, ts.serialize_cdr(msg, MSGTYPE))
                topics[topic] = [run.names[i] for i in drones]
        renamed = renamed_topics(run.names)
        (tmp / TOPICS_FILE).write_text(json.dumps(
            {"message": MSGTYPE, "topics": topics, "combined": COMBINED_TOPIC,
             "renamed": {n: topic_name(n) for n in renamed},
             "note": ("drone names that are not ROS 2 name tokens (letters, digits, underscores, "
                      "not starting with a digit) are mapped: other characters to '_', a "
                      "leading digit gets 'd_'")}, indent=2) + "\n", encoding="utf-8")
        old = None
        if bag_dir.exists():
            old = tmp_root / "old"
            os.replace(bag_dir, old)
        os.replace(tmp, bag_dir)
    finally:
        shutil.rmtree(tmp_root, ignore_errors=True)
    return sorted(p for p in bag_dir.iterdir() if p.is_file()), topics


def check_distinct_topics(names, source=None) -> None:
    """Refuse drone names that map to one topic (``cf-1`` and ``cf_1``, or a drone whose topic
    is the combined one): the bag would mix their trajectories (rosbags refused the second
    connection with a traceback)."""
    seen: dict[str, str] = {}
    for name in names:
        topic = topic_name(name)
        if topic == COMBINED_TOPIC:
            raise InputError(f"drone {name!r} would publish on {topic}, the topic of the whole "
                             "formation: rename it", source=source, key="drones")
        if topic in seen:
            raise InputError(f"drones {seen[topic]!r} and {name!r} both map to {topic} (ROS 2 "
                             "names allow letters, digits and underscores only): rename one",
                             source=source, key="drones")
        seen[topic] = name

