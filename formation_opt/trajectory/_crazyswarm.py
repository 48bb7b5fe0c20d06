"""The Crazyswarm piecewise-polynomial trajectory format (README, "Crazyswarm").

One CSV per drone, header ``Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7``, one
row per piece: its duration in seconds, then 8 ascending coefficients per axis in *local* piece
time (seconds from the start of the piece). Yaw is in radians. The files hold the *reference*
each drone is commanded (like trajectory.csv), in absolute world coordinates: start them with
``startTrajectory(..., relative=False)``.

Loaders in that ecosystem read columns by position and fail on a one-row file, so at least two
pieces are always written; the Crazyflie firmware holds about 31 pieces per drone, so a longer
file gets a warning.

This module is the only polynomial code of the package besides scipy: it maps a
``scipy.interpolate.PPoly`` (descending powers of the local time) to the file's rows (ascending
powers) and back.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
from scipy.interpolate import PPoly

from ..core import InputError, atomic_write, write_csv_columns

AXES = ("x", "y", "z", "yaw")
DEGREE = 7
HEADER = ["Duration"] + [f"{a}^{k}" for a in AXES for k in range(DEGREE + 1)]
MAX_PIECES = 31
MIN_PIECES = 2


def safe_name(name: str) -> str:
    """A file-name-safe version of a drone name (letters, digits, ``-``, ``_``, ``.``)."""
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", str(name)).strip("._")
    return s or "drone"


def _table(poly: PPoly) -> np.ndarray:
    """One drone's file as numbers, shape (P, 1 + 4 * 8): duration, then x, y, z, yaw
    coefficients in ascending powers, one row per piece (columns :data:`HEADER`)."""
    K, P, D = poly.c.shape if poly.c.ndim == 3 else (0, 0, 0)
    if D != 4 or K > DEGREE + 1:
        raise ValueError(f"expected 4 axes of degree <= 7, got coefficients of shape {poly.c.shape}")
    c = np.zeros((P, 4, DEGREE + 1))
    c[:, :, :K] = np.moveaxis(poly.c[::-1], 0, -1)   # (P, 4, K) ascending powers
    return np.column_stack([np.diff(poly.x), c.reshape(P, -1)])


def write_crazyswarm(path: str | os.PathLike, poly: PPoly) -> Path:
    """Write one drone's file atomically (at least :data:`MIN_PIECES` rows).

    Raises
    ------
    ValueError
        For fewer than two pieces (the one-piece trap) or a non-positive duration.
    """
    n_pieces = len(poly.x) - 1
    if n_pieces < MIN_PIECES:
        raise ValueError(f"a Crazyswarm file needs at least {MIN_PIECES} pieces, got {n_pieces}")
    if not np.all(np.diff(poly.x) > 0):
        raise ValueError("every piece needs a positive duration")
    data = _table(poly)

    def write(tmp: str) -> None:            # the text of pandas' to_csv, without pandas
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            write_csv_columns(fh, HEADER, list(data.T), float_format="%.17g")  # round-trip exact
    return atomic_write(path, write)


def read_crazyswarm(path: str | os.PathLike) -> PPoly:
    """Read a file in this format back (columns by name; yaw may be missing).

    Returns
    -------
    scipy.interpolate.PPoly
        Coefficients (8, P, 4), axes (x, y, z, yaw), time in seconds from the file's start.

    Raises
    ------
    InputError
        A missing file or column, or a non-positive duration.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("file not found", source=str(path))
    import pandas as pd

    df = pd.read_csv(p)
    missing = [c for c in HEADER[:25] if c not in df.columns]
    if missing:
        raise InputError(f"missing columns: {', '.join(missing)}", source=str(path))
    dur = df["Duration"].to_numpy(float)
    if not np.all(dur > 0):
        raise InputError("every Duration must be positive", source=str(path), key="Duration")
    c = np.zeros((len(df), 4, DEGREE + 1))
    for a, ax in enumerate(AXES):
        for k in range(DEGREE + 1):
            col = f"{ax}^{k}"
            if col in df.columns:
                c[:, a, k] = df[col].to_numpy(float)
    return PPoly(np.moveaxis(c, -1, 0)[::-1], np.concatenate([[0.0], np.cumsum(dur)]))


def piece_warnings(names: list[str], n_pieces: list[int], most: int = 3) -> list[str]:
    """One warning line for the drones whose files exceed the firmware's ~31 pieces.

    Parameters
    ----------
    names : list of str, length n
    n_pieces : list of int, length n
    most : int
        How many of those drones are named (the longest files first).

    Returns
    -------
    list of str
        Empty, or one line with the number of drones, the largest piece count and the names of
        the first ``most`` drones.
    """
    over = [(k, name) for name, k in zip(names, n_pieces) if k > MAX_PIECES]
    if not over:
        return []
    over.sort(key=lambda kn: -kn[0])          # stable: mission order among equal counts
    tail = ("splits a verified plan into uploads that fit")
    if len(over) == 1:
        k, name = over[0]
        return [f"{name}: {k} polynomial pieces; the Crazyflie firmware holds about "
                f"{MAX_PIECES} per drone: `formation-opt export OUTDIR --format crazyswarm` "
                f"{tail}"]
    shown = ", ".join(f"{name} {k}" for k, name in over[:most])
    more = f", ... ({len(over)} in all)" if len(over) > most else ""
    return [f"{len(over)} drones have more polynomial pieces than the Crazyflie firmware holds "
            f"(about {MAX_PIECES} per drone), up to {over[0][0]} ({shown}{more}): "
            f"`formation-opt export OUTDIR --format crazyswarm` {tail}"]
