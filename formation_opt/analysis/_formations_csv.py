"""The formations a ``formation-opt solve`` run wrote (``formations.csv``), read and re-verified.

``certify --formations`` / ``tune --formations`` analyse the formations actually written (and
flown) instead of solving the waypoints again: a payload with a circle of equal-cost optimal
formations (a point mass under anisotropic gains) has one whole-system decay rate per
formation, and the solve's ``--seed`` picks one of them. Every formation read is checked
against the physics (:func:`formation_opt.formation.verify_formation`: force balance, cable
lengths, thrust limits, distances and the references of eq. 8.2 for the file's gains) before
it is linearised, as every solved formation is.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from formation_opt.core import InputError
from formation_opt.model import System, rpy_to_matrix

COLUMNS = ("waypoint", "drone", "status", "x", "y", "z", "x_ref", "y_ref", "z_ref", "tension",
           "thrust_x", "thrust_y", "thrust_z", "payload_x", "payload_y", "payload_z",
           "payload_roll_deg", "payload_pitch_deg", "payload_yaw_deg")
SUCCESS = ("optimal", "optimal_inaccurate", "verified")
POSE_TOL_M = 1e-6      # the file's payload pose against the mission's waypoint
POSE_TOL_DEG = 1e-4


@dataclass(frozen=True, eq=False)
class ReadFormation:
    """One waypoint's formation from ``formations.csv`` (the fields the analysis uses).

    Attributes
    ----------
    success : bool
        solve's status was a success (the physics check then passed here too: a formation
        that fails it is an InputError).
    message : str
    positions_m, references_m, thrusts_n : ndarray, shape (n, 3)
    tensions_n : ndarray, shape (n,)
    position_m : ndarray, shape (3,)
    rotation : ndarray, shape (3, 3)
    """

    success: bool
    message: str
    positions_m: np.ndarray
    references_m: np.ndarray
    thrusts_n: np.ndarray
    tensions_n: np.ndarray
    position_m: np.ndarray
    rotation: np.ndarray


def read_formations(system: System, path: str | Path) -> list[ReadFormation]:
    """The formations of ``path`` (a ``formations.csv`` or the folder holding it), one per
    waypoint of ``system``, each verified against the physics.

    Raises
    ------
    InputError
        Missing file or column, a non-numeric value, drones or waypoints that are not the
        mission's (another mission's output), a formation solve marked verified that fails the
        physics check here (force balance, cables, limits, the references of the file's gains).
    """
    import pandas as pd

    from formation_opt.formation import verify_formation

    p = Path(path)
    if p.is_dir():
        p = p / "formations.csv"
    if not p.is_file():
        raise InputError("file not found (expected formations.csv written by `formation-opt "
                         "solve`, or its output folder)", source=str(p), key="--formations")
    try:
        df = pd.read_csv(p)
    except (ValueError, UnicodeDecodeError, pd.errors.ParserError) as exc:
        raise InputError(f"not a readable CSV ({exc})", source=str(p)) from None
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)} (expected formations.csv of "
                         "`formation-opt solve`)", source=str(p))
    num = [c for c in COLUMNS if c not in ("drone", "status")]
    vals = df[num].apply(pd.to_numeric, errors="coerce")
    solved = df["status"].astype(str).str.lower().isin(SUCCESS).to_numpy()
    bad = vals.isna().any(axis=1).to_numpy() & solved   # a failed waypoint's rows may be NaN
    if bad.any() or vals["waypoint"].isna().any():
        r = int(np.flatnonzero(bad | vals["waypoint"].isna().to_numpy())[0])
        raise InputError("expected numbers in every column of a solved formation",
                         source=str(p), key=f"row {r + 2}")
    wps = sorted(int(k) for k in vals["waypoint"].unique())
    if wps != list(range(len(system.waypoints))):
        raise InputError(f"waypoints {wps} but the mission has {len(system.waypoints)} "
                         "(0-based): is this the output of the same mission?", source=str(p),
                         key="column waypoint")
    vals["drone"] = df["drone"].astype(str)
    vals["status"] = df["status"].astype(str).str.lower()
    out = []
    for k, w in enumerate(system.waypoints):
        v = vals[vals["waypoint"] == k]
        names = v["drone"].tolist()
        if sorted(names) != sorted(system.names) or len(names) != system.n:
            raise InputError(f"waypoint {k}: drones {names}, the mission's are "
                             f"{list(system.names)}: is this the output of the same mission?",
                             source=str(p), key="column drone")
        v = v.set_index("drone").loc[list(system.names)]
        status = v["status"].tolist()
        q = v[["x", "y", "z"]].to_numpy(float)
        refs = v[["x_ref", "y_ref", "z_ref"]].to_numpy(float)
        thr = v[["thrust_x", "thrust_y", "thrust_z"]].to_numpy(float)
        ten = v["tension"].to_numpy(float)
        pos = v[["payload_x", "payload_y", "payload_z"]].to_numpy(float)[0]
        rpy = v[["payload_roll_deg", "payload_pitch_deg", "payload_yaw_deg"]].to_numpy(float)[0]
        if not all(s in SUCCESS for s in status):
            out.append(ReadFormation(False, f"solve did not verify this formation (status "
                                     f"{status[0]})", q, refs, thr, ten, pos, np.eye(3)))
            continue
        R = rpy_to_matrix(rpy)
        if (np.abs(pos - w.position_m).max() > POSE_TOL_M
                or np.abs(R - w.rotation).max() > np.radians(POSE_TOL_DEG)):
            raise InputError(f"the payload pose {pos.tolist()}, rpy "
                             f"{rpy.tolist()} deg is not the mission's: is this the output of "
                             "the same mission?", source=str(p), key=f"waypoint {k}")
        chk = verify_formation(system, w.position_m, w.rotation, q, ten, refs)
        if not chk.success:   # solve said verified: the file was edited or is another run's
            raise InputError(f"the formation fails the physics check here "
                             f"({chk.message}): edited, or written for other gains?",
                             source=str(p), key=f"waypoint {k}")
        out.append(ReadFormation(True, f"formation read from {p}, verified", q, refs, thr, ten,
                                 np.asarray(w.position_m, float), np.asarray(w.rotation, float)))
    return out
