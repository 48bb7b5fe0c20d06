"""The terminal report of an export (used by `export` and by `solve --export`)."""

from __future__ import annotations

import shlex
from pathlib import Path


def report_lines(res, outdir: Path) -> str:
    """A short terminal report of an export."""
    lines = [res.message]
    d = res.details

    def folder(fmt: str) -> Path:   # in OUTDIR (solve --export writes into its staging folder)
        return Path(outdir) / Path(d[fmt]["folder"]).name

    if "ros2bag" in d:
        lines.append(f"ros2bag: {folder('ros2bag')}/ ({len(d['ros2bag']['topics'])} topics, "
                     f"{d['ros2bag']['n_points']} points each): ros2 bag play "
                     f"{shlex.quote(str(folder('ros2bag')))}")
    if "px4" in d:
        lines.append(f"px4: {folder('px4')}/<drone>.csv (TrajectorySetpoint, local NED)")
    if "crazyswarm" in d:
        c = d["crazyswarm"]
        worst = max(max(p.values()) for p in c["pieces_per_part"])
        lines.append(f"crazyswarm: {c['n_parts']} upload(s) of at most {worst} pieces per drone "
                     f"(memory {c['max_pieces']}); files match trajectory.csv to "
                     f"{c['match_m']:.1e} m (both sides of every piece boundary); fly with python3 "
                     f"{shlex.quote(str(Path(outdir) / 'fly_crazyswarm2.py'))}")
    lines += [f"warning: {w}" for w in res.warnings]
    return "\n".join(lines)
