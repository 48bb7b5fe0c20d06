"""Export: a verified plan in the formats flight stacks load.

It converts what ``formation-opt solve`` wrote and verified in OUTDIR (trajectory.csv, the
Crazyswarm polynomial files, summary.json) and never re-plans:

- ``ros2bag``: a ROS 2 bag (MCAP) of ``trajectory_msgs/msg/MultiDOFJointTrajectory``, one topic
  per drone and one combined (:mod:`._ros2bag`, written with ``rosbags``);
- ``px4``: per drone a CSV of ``px4_msgs/msg/TrajectorySetpoint`` fields in its local NED frame
  (:mod:`._px4`);
- ``crazyswarm``: the Crazyswarm files split into uploads that fit the Crazyflie's trajectory
  memory, a Crazyswarm2 flight script and a crazyflies.yaml fragment (:mod:`._crazyswarm2`).

It imports ``core``, ``model`` and ``trajectory`` (public API only).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

from ..core import InputError, Status
from ._config import (
    FORMATS,
    MAX_ORIGIN_M,
    ExportOptions,
    bad_ros_names,
    check_export_names,
    parse_export,
    parse_formats,
    parse_origin_args,
)
from ._controller import controller_warning, reference_offsets
from ._px4 import (
    PX4_COLUMNS,
    enu_to_ned_position,
    enu_to_ned_vector,
    enu_to_ned_yaw,
    wrap_pi,
)
from ._report import report_lines
from ._run import Run, read_run
from ._uploads import MAX_PIECES, Part, split, window

BAG_DIR = "ros2bag"
PX4_DIR = "px4"


@dataclass(eq=False)
class ExportResult:
    """What :func:`export_run` wrote (scipy.optimize style fixed fields).

    Attributes
    ----------
    success : bool
    status : Status
    message : str
    formats : list of str
    files : list of str
    warnings : list of str
    details : dict
        Per format: ``ros2bag`` {topics, n_points}; ``px4`` {origins_enu_m}; ``crazyswarm``
        {n_parts, pieces_per_part, match_m, ...}.
    export_time_s : float
    """

    success: bool
    status: Status
    message: str
    formats: list = field(default_factory=list)
    files: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    details: dict = field(default_factory=dict)
    export_time_s: float = 0.0


def _file_names(names: list[str]) -> dict[str, str]:
    import re

    used, out = set(), {}
    for i, n in enumerate(names):
        s = re.sub(r"[^A-Za-z0-9_.-]+", "_", n).strip("._") or "drone"
        s = s if s not in used else f"{s}_{i + 1}"
        used.add(s)
        out[n] = s
    return out


def export_options_for(run: Run, mission: str | Path | None = None) -> ExportOptions:
    """The ``export:`` section of ``mission`` (default: the mission named in summary.json).

    An explicitly given mission must exist; the summary's mission is used when it still
    exists (it may have been given relative to another folder), otherwise defaults apply.
    """
    from ..model import read_yaml

    path = Path(mission) if mission is not None else (Path(run.mission) if run.mission else None)
    if path is None or (mission is None and not path.is_file()):
        return ExportOptions()
    data = read_yaml(path)
    check_same_team(data, str(path), run)
    raw = data.get("export") if isinstance(data, dict) else None
    return parse_export(raw, str(path), run.names)


def _names_txt(names: list[str], most: int = 6) -> str:
    shown = ", ".join(str(n) for n in names[:most])
    return shown + (f", ... ({len(names)} in all)" if len(names) > most else "")


def check_same_team(data, source: str, run: Run) -> None:
    """Refuse a mission file whose ``drones:`` are not the team solved in OUTDIR.

    Its ``export:`` options (PX4 origins, URIs) are per drone: a file for another team would
    give some drones its values and the rest the defaults. A file without ``drones:`` (only an
    ``export:`` section) is not checked here; its per-drone keys still must name solved drones.
    Unnamed drones are ``uav1``, ``uav2``, ... as in the system file.

    Raises
    ------
    InputError
        Naming the file, both drone counts and the names that differ.
    """
    raw = data.get("drones") if isinstance(data, dict) else None
    if not isinstance(raw, list):
        return
    names = [d.get("name", f"uav{i + 1}") if isinstance(d, dict) else None
             for i, d in enumerate(raw)]
    if [str(n) for n in names] == list(run.names):
        return
    solved = list(run.names)
    extra = [str(n) for n in names if str(n) not in solved]
    lacking = [n for n in solved if n not in {str(m) for m in names}]
    diff = []
    if extra:
        diff.append(f"not solved: {_names_txt(extra)}")
    if lacking:
        diff.append(f"not in the file: {_names_txt(lacking)}")
    if not diff:
        diff.append("same names in another order")
    raise InputError(f"the file's {len(names)} drones are not the {len(solved)} drones solved "
                     f"in {run.outdir} ({'; '.join(diff)}): is this the mission that folder was "
                     f"solved from?", source=source, key="drones")


def export_run(outdir: str | Path, formats, *, options: ExportOptions | None = None,
               mission: str | Path | None = None, origins: dict | None = None,
               dest: str | Path | None = None) -> ExportResult:
    """Export OUTDIR's verified trajectory.

    Parameters
    ----------
    outdir : path-like
        A folder written by ``formation-opt solve`` with a verified trajectory.
    formats : str or list of str
        Any of :data:`FORMATS` (``"ros2bag,px4"`` accepted).
    options : ExportOptions, optional
        Default: the mission's ``export:`` section (:func:`export_options_for`).
    mission : path-like, optional
        Where to read the ``export:`` section (default: summary.json's mission).
    origins : dict of str -> array (3,), optional
        PX4 local origins in world ENU (override the mission's).
    dest : path-like, optional
        Where the files are written (default: OUTDIR). ``formation-opt export`` passes the
        staging folder of an :class:`~formation_opt.core.OutputSet` on OUTDIR.

    Returns
    -------
    ExportResult

    Raises
    ------
    InputError
        No verified run in OUTDIR, a bad ``export:`` option, Crazyswarm files that do not
        match trajectory.csv.
    """
    t0 = time.perf_counter()
    fmts = parse_formats(formats)
    run = read_run(outdir)
    check_export_names(fmts, run.names, run.mission)
    opts = options if options is not None else export_options_for(run, mission)
    names = _file_names(run.names)
    dest = Path(dest) if dest is not None else run.outdir
    files, warnings, details = [], [], {}
    for fmt in fmts:
        if fmt == "ros2bag":
            from ._ros2bag import TOPICS_FILE, export_ros2bag, renamed_topics, topic_name

            fl, topics = export_ros2bag(run, dest / BAG_DIR, opts.frame_id)
            renamed = {n: topic_name(n) for n in renamed_topics(run.names)}
            details["ros2bag"] = {"folder": str(run.outdir / BAG_DIR), "topics": topics,
                                  "n_points": len(run.t_s), "frame_id": opts.frame_id,
                                  "renamed": renamed}
            if renamed:
                shown = ", ".join(f"{n} -> {t}" for n, t in list(renamed.items())[:6])
                warnings.append(f"ros2bag: {len(renamed)} drone name(s) are not ROS 2 names "
                                f"(letters, digits, underscores, not starting with a digit), "
                                f"their topics are renamed: {shown}"
                                + (", ..." if len(renamed) > 6 else "")
                                + f" (listed in {BAG_DIR}/{TOPICS_FILE})")
        elif fmt == "px4":
            from ._px4 import export_px4

            org = dict(opts.origins_m)
            org.update(origins or {})
            unknown = [k for k in org if k not in run.names]
            if unknown:
                raise InputError(f"unknown drone {unknown[0]!r}; drones: {', '.join(run.names)}",
                                 key="--origin")
            note = controller_warning(run, "px4")
            fl, w = export_px4(run, dest / PX4_DIR, org, names, notes=[note] if note else [])
            warnings += w + ([note] if note else [])
            details["px4"] = {"folder": str(run.outdir / PX4_DIR),
                              "origins_enu_m": {k: [float(x) for x in v] for k, v in org.items()}}
        else:
            from ._crazyswarm2 import export_crazyswarm

            note = controller_warning(run, "crazyswarm")
            fl, info, w = export_crazyswarm(run, opts, dest, notes=[note] if note else [])
            warnings += w + ([note] if note else [])
            details["crazyswarm"] = info
        files += [str(f) for f in fl]
    msg = f"exported {', '.join(fmts)}: {len(files)} files"
    if "crazyswarm" in details:
        msg += f"; Crazyswarm in {details['crazyswarm']['n_parts']} upload(s)"
    return ExportResult(True, Status.VERIFIED, msg, fmts, files, warnings, details,
                        time.perf_counter() - t0)


def export_outputs(outdir: str | Path) -> list[Path]:
    """Every export file that exists in ``outdir`` (removes nothing).

    For ``solve``: a run that leaves no verified trajectory removes these, so an earlier run's
    exports are never flown with a new plan.
    """
    from ._crazyswarm2 import crazyswarm_outputs

    outdir = Path(outdir)
    out = crazyswarm_outputs(outdir)
    for d in (outdir / BAG_DIR, outdir / PX4_DIR):
        if d.is_dir():
            out += sorted(p for p in d.iterdir() if p.is_file())
    return out


__all__ = [
    "FORMATS", "MAX_ORIGIN_M", "bad_ros_names", "check_export_names", "ExportOptions", "ExportResult", "export_run", "export_outputs",
    "export_options_for", "check_same_team", "parse_export", "parse_formats", "parse_origin_args", "read_run", "Run",
    "PX4_COLUMNS", "enu_to_ned_position", "enu_to_ned_vector", "enu_to_ned_yaw", "wrap_pi",
    "controller_warning", "reference_offsets", "MAX_PIECES", "Part", "split", "window", "report_lines",
]
