"""Read a verified run from OUTDIR: trajectory.csv (and its summary.json) as arrays.

The exporters never re-plan: they convert what ``formation-opt solve`` wrote and verified.
A folder without a verified trajectory (no trajectory.csv, only ``rejected/``, or a summary
whose trajectory failed its dense check) is refused with an :class:`InputError`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core import InputError

TRAJ_COLUMNS = ("t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")


@dataclass(frozen=True, eq=False)
class Run:
    """A verified trajectory read back from OUTDIR.

    Attributes
    ----------
    outdir : Path
    names : list of str
        Drones in mission order.
    t_s : ndarray, shape (N,)
        Mission times of the samples.
    position_m, velocity_mps, accel_mps2 : ndarray, shape (N, n, 3)
        Each drone's reference (world frame, z up).
    yaw_rad : ndarray, shape (N, n)
    summary : dict
        summary.json.
    mission : str or None
        The mission file named in summary.json.
    """

    outdir: Path
    names: list[str]
    t_s: np.ndarray
    position_m: np.ndarray
    velocity_mps: np.ndarray
    accel_mps2: np.ndarray
    yaw_rad: np.ndarray
    summary: dict
    mission: str | None

    @property
    def n(self) -> int:
        return len(self.names)


def read_summary(outdir: Path) -> dict:
    """summary.json of OUTDIR; refuses a run whose trajectory was not verified."""
    path = outdir / "summary.json"
    if not path.is_file():
        raise InputError("no summary.json: run `formation-opt solve MISSION -o OUTDIR` first",
                         source=str(outdir))
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"not a readable summary.json ({exc})", source=str(path)) from None
    traj = summary.get("trajectory") if isinstance(summary, dict) else None
    if not isinstance(traj, dict):
        raise InputError("the run has no trajectory (solved with --no-trajectory, or the mission "
                         "failed): nothing to export", source=str(path))
    if not traj.get("success", False):
        raise InputError(f"the trajectory was not verified (status {traj.get('status')!r}); "
                         "files under rejected/ are for diagnosis only and are not exported",
                         source=str(path), key="trajectory.success")
    return summary


def read_run(outdir: str | Path) -> Run:
    """Read OUTDIR's verified trajectory.csv.

    Raises
    ------
    InputError
        A missing or unverified run, missing columns, non-numeric or non-finite values, drones
        with different sample times.
    """
    import pandas as pd

    outdir = Path(outdir)
    if outdir.is_file():
        raise InputError("is a file, not a folder: OUTDIR is the folder `formation-opt solve "
                         "MISSION -o OUTDIR` wrote", source=str(outdir))
    if not outdir.is_dir():
        raise InputError("no such folder", source=str(outdir))
    summary = read_summary(outdir)
    path = outdir / "trajectory.csv"
    if not path.is_file():
        raise InputError("no trajectory.csv (only a verified trajectory is exported)",
                         source=str(outdir))
    df = pd.read_csv(path)
    missing = [c for c in TRAJ_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"missing columns: {', '.join(missing)}", source=str(path))
    num = df[list(TRAJ_COLUMNS[2:]) + ["t"]]
    bad = ~np.isfinite(num.apply(pd.to_numeric, errors="coerce").to_numpy(float)).all(axis=1)
    if bad.any():
        row = int(np.nonzero(bad)[0][0]) + 2
        raise InputError("expected finite numbers", source=str(path), key=f"line {row}")
    names = list(summary.get("drones") or dict.fromkeys(df["drone"].astype(str)))
    df["drone"] = df["drone"].astype(str)
    found = set(df["drone"])
    if set(names) != found:
        raise InputError(f"drones {sorted(found)} do not match summary.json's {names}",
                         source=str(path), key="drone")
    groups = [df[df["drone"] == name] for name in names]
    t = groups[0]["t"].to_numpy(float)
    for name, g in zip(names, groups):
        if len(g) != len(t) or not np.array_equal(g["t"].to_numpy(float), t):
            raise InputError(f"drone {name} has other sample times than {names[0]}",
                             source=str(path), key="t")
    if len(t) < 2 or not np.all(np.diff(t) > 0):
        raise InputError("expected at least two samples with increasing t", source=str(path),
                         key="t")

    def stack(cols: list[str]) -> np.ndarray:
        return np.stack([g[cols].to_numpy(float) for g in groups], axis=1)

    return Run(outdir=outdir, names=names, t_s=t, position_m=stack(["x", "y", "z"]),
               velocity_mps=stack(["vx", "vy", "vz"]), accel_mps2=stack(["ax", "ay", "az"]),
               yaw_rad=stack(["yaw"])[..., 0], summary=summary,
               mission=summary.get("mission") if isinstance(summary.get("mission"), str) else None)


def yaw_rate(t_s: np.ndarray, yaw_rad: np.ndarray) -> np.ndarray:
    """Yaw rate from sampled yaw (second-order finite differences of the unwrapped angle).

    Parameters
    ----------
    t_s : ndarray, shape (N,)
    yaw_rad : ndarray, shape (N, n)

    Returns
    -------
    ndarray, shape (N, n)
    """
    return np.gradient(np.unwrap(yaw_rad, axis=0), t_s, axis=0, edge_order=2)


def yaw_derivatives(run: Run) -> tuple[np.ndarray, np.ndarray, str]:
    """Each drone's yaw rate and yaw acceleration at the samples (rad/s, rad/s^2).

    From the derivatives of the yaw polynomial in ``crazyswarm/<drone>.csv`` (what the
    Crazyflie flies; the yaw there is continuous, not wrapped) when those files exist and last
    as long as trajectory.csv; otherwise second-order finite differences of the unwrapped
    sampled yaw (:func:`yaw_rate`, applied twice for the acceleration).

    Returns
    -------
    rate, accel : ndarray, shape (N, n)
    source : str
        ``"polynomial"`` or ``"finite differences"``.
    """
    from ..trajectory import read_crazyswarm

    t = run.t_s - run.t_s[0]
    listed = [Path(f).name for f in run.summary.get("trajectory", {}).get("files", [])
              if Path(f).parent.name == "crazyswarm" and str(f).endswith(".csv")]
    files = [run.outdir / "crazyswarm" / f for f in listed]
    if len(files) == run.n and all(f.is_file() for f in files):
        try:
            polys = [read_crazyswarm(f) for f in files]
        except InputError:
            polys = []
        if polys and all(abs(float(p.x[-1] - p.x[0]) - t[-1]) <= 1e-6 for p in polys):
            rate = np.stack([p(p.x[0] + t, nu=1)[:, 3] for p in polys], axis=1)
            acc = np.stack([p(p.x[0] + t, nu=2)[:, 3] for p in polys], axis=1)
            return rate, acc, "polynomial"
    rate = yaw_rate(run.t_s, run.yaw_rad)
    acc = np.gradient(rate, run.t_s, axis=0, edge_order=2)
    return rate, acc, "finite differences"
