"""Outputs of ``formation-opt solve``: formations.csv, summary.json, a figure, a terminal table.

The files are written as one set through :class:`~formation_opt.core.OutputSet` (staged, then
published in one step; see ``docs/reliability.md``). Numbers are written as the shortest text
that reads back as the same double, so the file reproduces the verified formation exactly (also
at UTM-like coordinates).
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from ..core import (
    OutputSet,
    atomic_savefig,
    atomic_write,
    atomic_write_json,
    format_duration,
    write_csv_columns,
)
from ..model import System, attachment_points, matrix_to_rpy
from ._mission import MissionResult
from ._plot import plot_formations  # noqa: F401 (formations.png; re-exported)

FORMATION_FILES = ("formations.csv", "summary.json", "formations.png")
FLOAT_FORMAT = None  # shortest round-trip repr (at 4.5e6 m, %.9g lost millimetres)
FORMATION_COLUMNS = [
    "waypoint", "t", "t_flown", "drone", "status", "x", "y", "z", "x_ref", "y_ref", "z_ref", "tension",
    "thrust_x", "thrust_y", "thrust_z", "thrust_norm", "power", "cable_tilt_deg",
    "payload_x", "payload_y", "payload_z", "payload_roll_deg", "payload_pitch_deg",
    "payload_yaw_deg",
]


def formations_columns(system: System, mission: MissionResult,
                       flown_times_s=None) -> dict[str, np.ndarray]:
    """formations.csv's columns (:data:`FORMATION_COLUMNS`): one row per waypoint and drone.

    ``t`` is the planned waypoint time, ``t_flown`` the time it is reached on the trajectory
    after time stretching (``flown_times_s``; empty when no trajectory was built).
    """
    flown = (np.full(len(system.waypoints), np.nan) if flown_times_s is None
             else np.asarray(flown_times_s, float))
    rows = []
    for k, (w, f) in enumerate(zip(system.waypoints, mission.formations)):
        p = attachment_points(system, w.position_m, w.rotation)
        rpy = matrix_to_rpy(w.rotation)
        for i, name in enumerate(system.names):
            c = f.positions_m[i] - p[i]
            tilt = np.degrees(np.arccos(np.clip(c[2] / np.linalg.norm(c), -1, 1))) \
                if np.all(np.isfinite(c)) else np.nan
            rows.append([
                k, w.t_s, flown[k], name, f.status.value, *f.positions_m[i], *f.references_m[i],
                f.tensions_n[i], *f.thrusts_n[i], float(np.linalg.norm(f.thrusts_n[i])),
                f.power_w[i], tilt, *w.position_m, *rpy,
            ])
    cols = list(zip(*rows)) if rows else [()] * len(FORMATION_COLUMNS)
    return {name: np.asarray(col, dtype=object if name in ("drone", "status") else None)
            for name, col in zip(FORMATION_COLUMNS, cols)}


def summary_dict(system: System, mission: MissionResult, extra: dict | None = None) -> dict:
    """The content of summary.json."""
    wps = []
    for k, (w, f) in enumerate(zip(system.waypoints, mission.formations)):
        item = {
            "success": f.success, "status": f.status.value, "message": f.message,
            "waypoint": k, "t_s": w.t_s, "cost_w": f.cost_w, "lower_bound_w": f.lower_bound_w,
            "gap_to_lower_bound": f.gap,
            "worst_residual": f.verification.worst_residual if f.verification else None,
            "residuals": f.verification.residuals if f.verification else None,
            "solve_time_s": f.solve_time_s, "n_starts": f.n_starts,
            "n_ipopt_iterations": f.n_iterations, "ipopt_status": f.backend_status,
            "nlp_solver": f.nlp_solver, "origin": f.origin,
            # deprecated (kept for one version): the same values under their old names
            "t": w.t_s, "starts_tried": f.n_starts, "ipopt_iterations": f.n_iterations,
        }
        if f.violated:
            item["violated_constraints"] = [
                {"constraint": name, "drones": [system.names[d] for d in dr], "violation": v}
                for v, name, dr in f.violated[:10]]
        if mission.audit is not None:
            item["audit"] = mission.audit[k]
        wps.append(item)
    out = {
        "success": mission.success, "status": mission.status.value, "message": mission.message,
        "mission": system.source, "drones": system.names, "controller_model": system.controller.model,
        "solve_time_s": mission.solve_time_s, "waypoints": wps,
    }
    if mission.audit is not None:
        m = sum(a["matches"] for a in mission.audit)
        k = mission.audit[0]["n_starts"] if mission.audit else 0
        out["audit"] = {"n_starts": k, "n_waypoints_matching_best": m,
                        "n_waypoints": len(mission.audit),
                        # deprecated (kept for one version): the same values, old names
                        "starts": k, "waypoints_matching_best": m, "waypoints": len(mission.audit)}
    if extra:
        out.update(extra)
    return out


def write_outputs(system: System, mission: MissionResult, outdir: str | os.PathLike | OutputSet,
                  *, plot: bool = True, extra: dict | None = None,
                  flown_times_s=None, figure_staged: bool = False) -> list[Path]:
    """Write formations.csv, summary.json and (optionally) formations.png.

    Parameters
    ----------
    outdir : path-like or OutputSet
        A folder: the three files are published there as one locked, atomic set (an earlier
        run's formations.png is removed when ``plot`` is False and it is unchanged). An
        ``OutputSet``: the files are only staged in it, and the caller publishes.
    flown_times_s : array_like, shape (n_waypoints,), optional
        The stretched waypoint times of the trajectory (``t_flown`` in formations.csv).
    figure_staged : bool
        ``formations.png`` of this mission is already staged in the ``OutputSet``
        (:func:`stage_formations_figure`, as ``formation-opt solve`` does): not drawn again.

    Returns
    -------
    list of Path
        The files at their final places.
    """
    if isinstance(outdir, OutputSet):
        return _stage_outputs(system, mission, outdir, plot, extra, flown_times_s, figure_staged)
    with OutputSet(outdir, "outdir", command="write_outputs",
                   scope=lambda rel: rel in FORMATION_FILES,
                   inputs=[(system.source, "the mission file")]) as out:
        out.check_targets(FORMATION_FILES)
        files = _stage_outputs(system, mission, out, plot, extra, flown_times_s)
        out.publish()
    return files


def _save_formations(system: System, mission: MissionResult, path: Path) -> None:
    atomic_savefig(path, plot_formations(system, mission))


def stage_formations_figure(system: System, mission: MissionResult, out: OutputSet) -> None:
    """Stage ``formations.png``, drawn in a child process while the run goes on.

    ``formation-opt solve`` calls this right after the formations are solved, so the figure is
    drawn while the trajectory is computed (:meth:`OutputSet.stage_later`); its later
    :func:`write_outputs` into the same set passes ``figure_staged=True``.
    """
    out.stage_later(["formations.png"], functools.partial(_save_formations, system, mission))


def _stage_outputs(system: System, mission: MissionResult, out: OutputSet, plot: bool,
                   extra: dict | None, flown_times_s=None,
                   figure_staged: bool = False) -> list[Path]:
    cols = formations_columns(system, mission, flown_times_s)
    atomic_write_csv(out.stage("formations.csv"), cols, float_format=FLOAT_FORMAT)
    check_written(out.stage("formations.csv"), cols)
    files = [out.final("formations.csv")]
    if plot:
        if not figure_staged:                      # (solve stages it as soon as it can)
            stage_formations_figure(system, mission, out)
        files.append(out.final("formations.png"))
    atomic_write_json(out.stage("summary.json"), summary_dict(system, mission, extra))
    files.append(out.final("summary.json"))
    return files


def atomic_write_csv(path: Path, columns: dict, float_format: str | None = None) -> Path:
    """Write ``columns`` (name -> array) as a CSV atomically: the text pandas' ``to_csv`` writes
    (``core.write_csv_columns``), without importing pandas."""
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            write_csv_columns(fh, list(columns), list(columns.values()), float_format=float_format)
    return atomic_write(path, write)


def check_written(path: Path, columns) -> None:
    """Read a written CSV back: its numbers must be the verified doubles, bit for bit.

    The numeric fields are parsed with Python's correctly rounded ``float`` (what pandas >= 3
    reads too); ``columns`` maps names to arrays (a DataFrame works as well).

    Raises
    ------
    RuntimeError
        When the file does not reproduce ``columns`` (a writer that lost digits).
    """
    import csv

    num = [c for c in columns if np.asarray(columns[c]).dtype.kind in "fiu"]
    a = np.column_stack([np.asarray(columns[c], float) for c in num]) if num else np.zeros((0, 0))
    with open(path, encoding="utf-8", newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = (rows[0], rows[1:]) if rows else ([], [])
    try:
        idx = [head.index(c) for c in num]
        b = np.array([[float(r[j]) if r[j] != "" else np.nan for j in idx] for r in body],
                     dtype=float).reshape(len(body), len(idx))
    except (ValueError, IndexError):
        b = np.zeros((0, 0))
    if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
        worst = float(np.nanmax(np.abs(a - b))) if a.shape == b.shape else float("nan")
        raise RuntimeError(f"{path.name} does not reproduce the verified numbers (worst "
                           f"difference {worst:.4g}); nothing was published")


def _duration(seconds: float) -> str:
    """A solve's time at a readable precision: ``0.8 ms``, ``231.4 ms``, ``28.07 s``, ``2.2 min``."""
    if seconds < 1.0:
        return f"{1e3 * seconds:.1f} ms"
    return f"{seconds:.2f} s" if seconds < 90 else format_duration(seconds)


def terminal_summary(system: System, mission: MissionResult) -> str:
    """A one-screen table of the mission's waypoints."""
    lines = [f"{system.source}: {system.n} drones, {len(mission.formations)} waypoint(s), "
             f"controller model '{system.controller.model}'",
             f"{'wp':>3} {'t[s]':>7} {'status':<20} {'power[W]':>9} {'bound[W]':>9} {'gap':>7} "
             f"{'resid':>8} {'time':>9} {'starts':>6}"]
    for k, f in enumerate(mission.formations):
        t = system.waypoints[k].t_s
        resid = f"{f.verification.worst_residual:.1e}" if f.verification else "-"
        gap = f"{100 * f.gap:.2f}%" if f.success else "-"
        cost = f"{f.cost_w:.3f}" if f.success else "-"
        lines.append(f"{k:>3} {t:>7.2f} {f.status.value:<20} {cost:>9} {f.lower_bound_w:>9.3f} "
                     f"{gap:>7} {resid:>8} {_duration(f.solve_time_s):>9} {f.n_starts:>6}")
    if len(mission.formations) > 20:  # two header lines, then 10 first and 8 last waypoints
        hidden = len(mission.formations) - 18
        lines = lines[:12] + [f"   ... ({hidden} more)"] + lines[-8:]
    if mission.audit is not None:
        m = sum(a["matches"] for a in mission.audit)
        lines.append(f"audit: {m}/{len(mission.audit)} waypoints equal the best of "
                     f"{mission.audit[0]['n_starts']} random starts")
    if mission.success:
        lines.append(mission.message)
    else:                                   # the reasons follow once, aggregated (CLI: stderr)
        lines.append(f"{len(mission.failed)} of {len(mission.formations)} waypoints failed")
    return "\n".join(lines)
