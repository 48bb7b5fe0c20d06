"""Crazyswarm2 export: firmware-sized uploads, the flight script and a crazyflies.yaml fragment.

Reads ``OUTDIR/crazyswarm/<drone>.csv`` (the whole mission per drone, written by ``solve``),
checks it against trajectory.csv (same run), splits it (:mod:`._uploads`) and writes

- ``crazyswarm/parts/<drone>_partNN.csv``: each upload, in the same file format;
- ``crazyswarm/uploads.json``: per part its trajectory id, piece offset, start time, duration
  and pieces per drone;
- ``crazyswarm/crazyflies.yaml``: the ``robots:`` entries with each drone's initial position
  (below its first reference, on the floor);
- ``fly_crazyswarm2.py``: the flight script (:mod:`._flyscript`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core import InputError, atomic_write_json, atomic_write_text
from ..trajectory import read_crazyswarm, write_crazyswarm
from ._config import ExportOptions
from ._flyscript import render
from ._run import Run
from ._uploads import split

MATCH_TOL_M = 1e-5      # crazyswarm files against trajectory.csv (written with 9 digits)
SCRIPT = "fly_crazyswarm2.py"


def crazyswarm_files(run: Run) -> dict[str, Path]:
    """Each drone's whole-mission file, as listed in summary.json (mission order)."""
    listed = [Path(f).name for f in run.summary.get("trajectory", {}).get("files", [])
              if Path(f).parent.name == "crazyswarm" and str(f).endswith(".csv")]
    folder = run.outdir / "crazyswarm"
    if len(listed) == run.n:
        out = {name: folder / f for name, f in zip(run.names, listed)}
    else:
        out = {name: folder / f"{name}.csv" for name in run.names}
    for name, p in out.items():
        if not p.is_file():
            raise InputError(f"no Crazyswarm file for {name} (was the mission solved with "
                             "trajectory.crazyswarm: false?)", source=str(p))
    return out


def check_against_samples(run: Run, polys: dict) -> float:
    """Largest distance between the files' polynomials and trajectory.csv's positions (m).

    Evaluated on both sides of every piece boundary: Crazyswarm2's ``uav_trajectory`` (and the
    firmware) evaluate a boundary time in the piece that *ends* there (the first piece with
    ``t <= end``), scipy in the one that starts there; a sample at a boundary is compared with
    both, so a jump between two pieces is not hidden.
    """
    worst = 0.0
    t = run.t_s - run.t_s[0]
    for i, name in enumerate(run.names):
        p = polys[name]
        dur = float(p.x[-1] - p.x[0])
        if abs(dur - t[-1]) > 1e-6:
            raise InputError(f"lasts {dur:.6f} s but trajectory.csv {t[-1]:.6f} s: files "
                             "of different runs", source=f"crazyswarm/{name}.csv")
        worst = max(worst, float(np.max(np.linalg.norm(
            both_sides(p, t)[..., :3] - run.position_m[:, i][None], axis=-1))))
    if worst > MATCH_TOL_M:
        raise InputError(f"the Crazyswarm files differ from trajectory.csv by up to {worst:.3g} m "
                         "(evaluated on both sides of the piece boundaries, as the Crazyflie "
                         "does; files of different runs?): solve again", source=str(run.outdir))
    return worst


def both_sides(p, t: np.ndarray, nu: int = 0) -> np.ndarray:
    """``p`` (a PPoly) at times ``t`` from its start, evaluated in the piece that starts at
    each time and in the one that ends there (they differ only at boundaries), (2, N, D)."""
    x = p.x - p.x[0]
    right = p(p.x[0] + t, nu=nu)
    k = np.clip(np.searchsorted(x, t, side="left") - 1, 0, len(x) - 2)   # t in (x_k, x_k+1]
    c = p.c[:, k]                                                          # (K, N, D)
    u = (t - x[k])[None, :, None]
    dc = c
    for _ in range(nu):
        K = dc.shape[0]
        dc = dc[:-1] * np.arange(K - 1, 0, -1)[:, None, None]
    left = np.zeros_like(right)
    for row in dc:                                                         # Horner, descending
        left = left * u[0] + row
    return np.stack([right, left])


def _yaml_fragment(run: Run, opts: ExportOptions, initial: dict) -> str:
    lines = ["# crazyflies.yaml fragment written by `formation-opt export --format crazyswarm`.",
             "# Merge these robots into crazyflie/config/crazyflies.yaml (fileversion 3); the",
             "# names must stay as they are (fly_crazyswarm2.py uses crazyfliesByName).",
             "# initial_position: below each drone's first reference, on the floor (ground_z).",
             "robots:"]
    for name in run.names:
        uri = opts.uris.get(name)
        x, y, z = initial[name]
        lines += [f"  {name}:", "    enabled: true",
                  f"    uri: {uri}" if uri else
                  "    uri: SET_ME  # this drone's radio://<radio>/<channel>/<rate>/<address>",
                  f"    initial_position: [{x:.4f}, {y:.4f}, {z:.4f}]", "    type: cf21"]
    return "\n".join(lines) + "\n"


def close_start(run: Run, initial: dict, first: dict) -> str | None:
    """One warning line when two initial positions are closer than the safe distance.

    The flight script takes off straight up from ``initial_position`` to the first reference's
    height, all drones together, so two drones are closest on the floor: their distance there
    is the closest they come before the plan starts. The safe distance is summary.json's
    ``trajectory.safe_distance_m`` (the smallest over the pairs); no check without it.

    Returns
    -------
    str or None
        Naming the closest pair, their floor and first-reference distances, and how many pairs
        are inside the safe distance.
    """
    ds = run.summary.get("trajectory", {}).get("safe_distance_m")
    if not isinstance(ds, (int, float)) or not np.isfinite(ds) or ds <= 0 or run.n < 2:
        return None
    p0 = np.array([initial[n] for n in run.names], float)
    p1 = np.array([first[n][:3] for n in run.names], float)
    i, j = np.triu_indices(run.n, 1)
    d0 = np.linalg.norm(p0[i] - p0[j], axis=1)
    inside = d0 < ds * (1 - 1e-6)
    if not inside.any():
        return None
    k = int(np.argmin(d0))
    a, b = run.names[i[k]], run.names[j[k]]
    d1 = float(np.linalg.norm(p1[i[k]] - p1[j[k]]))
    n_in = int(inside.sum())
    return (f"crazyswarm: initial positions closer than the safe distance {ds:g} m: {a} and "
            f"{b} {d0[k]:.3f} m apart on the floor (first references {d1:.3f} m apart)"
            + (f", {n_in} pairs in all" if n_in > 1 else "")
            + "; fly_crazyswarm2.py takes them off straight up from there, all at once")


def fixed_timescale(run: Run) -> str | None:
    """Why this plan must be flown at ``timescale`` 1, or None when it may be stretched.

    The firmware's ``startTrajectory(timescale)`` stretches the references in time only. That
    keeps the path of references that do not depend on the speed (the quasi-static ones: the
    eq. 8.2 offsets of formations at rest). Dynamic references (``trajectory.dynamic``) invert
    the controller law for the planned velocities and accelerations, and so do the planned
    lift-off and set-down: flown slower, the drones leave the planned path (rigid_plate_4 at
    timescale 2 in the closed-loop simulation: the payload 247 mm off, against 0.5 mm at 1).
    """
    tr = run.summary.get("trajectory", {})
    dyn = tr.get("dynamic")
    lift = run.summary.get("liftoff") if isinstance(run.summary.get("liftoff"), dict) else {}
    why = []
    if isinstance(dyn, dict) and dyn:     # quasi-static runs write an empty section
        shift = dyn.get("max_reference_shift_m")
        why.append("its references are dynamic (trajectory.dynamic: true): they invert the "
                   "controller for the planned speeds and accelerations"
                   + (f" (up to {shift:.3f} m from the quasi-static references)"
                      if isinstance(shift, (int, float)) else ""))
    if lift.get("enabled"):
        why.append("its planned lift-off and set-down invert the controller for their timing")
    if not why:
        return None
    vmax = tr.get("max_speed_mps")
    return ("; ".join(why) + ". The firmware's timescale only stretches time, so flown slower "
            "the drones would leave the planned path. To fly slower, plan slower: lower "
            "trajectory.max_speed" + (f" (the plan peaks at {vmax:.3g} m/s)"
                                      if isinstance(vmax, (int, float)) else "")
            + " or trajectory.max_accel, or move the waypoint times (t:) apart in the mission"
            + ("; for the lift-off and set-down, lengthen the liftoff: durations (rise_s, "
               "spacing_s, pretension_s, lift_s)" if lift.get("enabled") else "")
            + ", then solve and export again.")


def export_crazyswarm(run: Run, opts: ExportOptions, dest: Path | None = None,
                      notes: list[str] | None = None) -> tuple[list[Path], dict, list[str]]:
    """Write the uploads, the plan, the yaml fragment and the flight script.

    ``notes`` (warnings about the plan, e.g. its controller model) go into uploads.json.

    Returns
    -------
    files : list of Path
    info : dict
        ``n_parts``, ``max_pieces``, ``pieces_per_part`` (per part, per drone), ``match_m``.
    warnings : list of str
    """
    src = crazyswarm_files(run)
    polys = {name: read_crazyswarm(p) for name, p in src.items()}
    match = check_against_samples(run, polys)
    wt = np.asarray(run.summary.get("trajectory", {}).get("waypoint_times_s") or [], float)
    lift = run.summary.get("liftoff") if isinstance(run.summary.get("liftoff"), dict) else None
    if lift and lift.get("enabled"):   # one clock from the lift-off: shift, add its rests
        wt = np.concatenate([wt + float(lift["mission_offset_s"]),
                             np.asarray(lift.get("rest_s") or [], float)])
    parts = split(polys, opts.max_pieces, wt - run.t_s[0] if wt.size else None)
    outdir = Path(dest) if dest is not None else run.outdir   # where the files are written
    pdir = outdir / "crazyswarm" / "parts"
    files: list[Path] = []
    plan_parts = []
    for part in parts:
        rel = {}
        for name in run.names:
            f = pdir / f"{src[name].stem}_part{part.index:02d}.csv"
            files.append(write_crazyswarm(f, part.polys[name]))
            rel[name] = str(f.relative_to(outdir))
        plan_parts.append({"part": part.index, "trajectory_id": part.trajectory_id,
                           "piece_offset": part.piece_offset, "start_s": round(part.start_s, 9),
                           "duration_s": round(part.duration_s, 9), "n_pieces": part.n_pieces,
                           "files": rel})
    written = {f.resolve() for f in files}
    stale = [p for p in pdir.glob("*.csv") if p.resolve() not in written]
    for p in stale:
        p.unlink()
    first = {n: [float(v) for v in (*run.position_m[0, i], run.yaw_rad[0, i])]
             for i, n in enumerate(run.names)}
    from_floor = bool(lift and lift.get("enabled"))
    to_floor = bool(from_floor and lift.get("setdown_s"))
    # with the lift-off the first reference is the drone on the floor: no take-off
    initial = {n: ([first[n][0], first[n][1], first[n][2]] if from_floor else
                   [first[n][0], first[n][1], opts.ground_z_m]) for n in run.names}
    plan = {"drones": list(run.names), "duration_s": round(float(run.t_s[-1] - run.t_s[0]), 9),
            "max_pieces": opts.max_pieces, "first": first, "initial_position": initial,
            "takeoff_duration_s": opts.takeoff_duration_s, "goto_duration_s": opts.goto_duration_s,
            "settle_s": opts.settle_s, "land_height_m": opts.ground_z_m + opts.land_height_m,
            "land_duration_s": opts.land_duration_s, "parts": plan_parts,
            "fixed_timescale": fixed_timescale(run), "warnings": list(notes or [])}
    if from_floor:
        plan.update(from_floor=True, to_floor=to_floor, floor_z_m=float(lift["ground_z_m"]))
    files.append(atomic_write_json(outdir / "crazyswarm" / "uploads.json", plan))
    files.append(atomic_write_text(outdir / "crazyswarm" / "crazyflies.yaml",
                                   _yaml_fragment(run, opts, initial)))
    mission = (run.mission or str(run.outdir)).replace('"', "'").replace("\\", "/")
    files.append(atomic_write_text(outdir / SCRIPT, render(plan, mission, opts.settle_s)))
    warn = []
    if not opts.uris:
        warn.append("crazyswarm: no URIs given (export.crazyswarm.uris): fill in the uri: lines "
                    "of crazyswarm/crazyflies.yaml")
    low = [] if from_floor else [n for n in run.names if first[n][2] - opts.ground_z_m < 0.2]
    if low:
        warn.append(f"crazyswarm: first reference less than 0.2 m above the floor for "
                    f"{', '.join(low)}")
    close = close_start(run, initial, first)
    if close:
        warn.append(close)
    info = {"n_parts": len(parts), "max_pieces": opts.max_pieces,
            "pieces_per_part": [p.n_pieces for p in parts], "match_m": match,
            "pieces": {n: len(p.x) - 1 for n, p in polys.items()}}
    return files, info, warn


def crazyswarm_outputs(outdir: Path) -> list[Path]:
    """The export's files that exist (for removal when a later run is not flyable)."""
    out = [outdir / SCRIPT, outdir / "crazyswarm" / "uploads.json",
           outdir / "crazyswarm" / "crazyflies.yaml"]
    out = [p for p in out if p.is_file()]
    pdir = outdir / "crazyswarm" / "parts"
    if pdir.is_dir():
        out += sorted(pdir.glob("*.csv"))
    return out
