"""The bundled examples by name: ``data/NAME.yaml`` from any folder, as the README writes them.

The examples ship inside the package (``formation_opt/data``; a checkout's top-level ``data/``
is a link to it). A user of the wheel who types the README's ``formation-opt solve
data/crazyflie_3.yaml`` in another folder has no ``data/`` there: every command that reads a
mission, system, study or log file passes its path through :func:`example_path`, which
resolves such a missing name to the bundled example and says so. A path that exists always
wins.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..core import InputError, note

EXAMPLES_FOLDER = "data"


def bundled_folder() -> Path:
    """Where the bundled examples are (``formation_opt/data`` of this installation)."""
    from importlib.resources import files

    return Path(str(files("formation_opt").joinpath(EXAMPLES_FOLDER)))


def bundled_examples() -> list[str]:
    """Names of the bundled example files (sorted)."""
    folder = bundled_folder()
    return sorted(p.name for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))


def example_path(path: str | os.PathLike, *, quiet: bool = False,
                 command: str = "formation-opt") -> Path:
    """``path``, or the bundled example it names when there is no such file.

    Parameters
    ----------
    path : path-like
        As given by the user. An existing path is returned unchanged. A missing relative path
        ``NAME`` or ``data/NAME`` (no other folders) that names a bundled example resolves to
        it, with a one-line note on stderr.
    quiet : bool
        No note.
    command : str
        Prefix of the note (``formation-opt solve``).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        No such file, nor a bundled example of that name (the message lists them).
    """
    p = Path(path)
    if p.exists():
        return p
    bundled = bundled_file(p)
    if bundled is None:
        raise InputError(f"file not found (bundled examples, usable by name from any folder: "
                         f"{', '.join(bundled_examples())})", source=os.fspath(path))
    if not quiet:
        note(f"{command}: using the bundled example {bundled.name} ({bundled}): there is no "
             f"{os.fspath(path)} here")
    return bundled


def bundled_file(path: str | os.PathLike) -> Path | None:
    """The bundled example a relative ``NAME`` or ``data/NAME`` names, or None (another
    path, or no such example)."""
    p = Path(path)
    parts = p.parts
    if p.is_absolute() or not (len(parts) == 1 or (len(parts) == 2 and parts[0] == EXAMPLES_FOLDER)):
        return None
    bundled = bundled_folder() / parts[-1]
    return bundled if bundled.is_file() else None
