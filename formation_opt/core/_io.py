"""Atomic output: write to a temporary file in the target folder, then rename.

A crash or a refused input never leaves a half-written file behind.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path

PNG_COMPRESS_LEVEL = 3


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> Path:
    """Call ``write(tmp_path)`` and rename the temporary file onto ``path``.

    Parameters
    ----------
    path : path-like
        Final destination; its folder is created if missing.
    write : callable
        Receives the temporary file's path (same folder, same suffix) and writes it.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode  # follows a symlink: a link to a device is a device
    except OSError:
        mode = None
    if mode is not None and not stat.S_ISREG(mode):
        from ._errors import InputError

        raise InputError("exists and is not a regular file (a folder, device, FIFO or socket); "
                         "refusing to replace it", source=str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) atomically."""
    def _w(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
    return atomic_write(path, _w)


def atomic_write_json(path: str | os.PathLike, obj) -> Path:
    """Write ``obj`` as indented JSON atomically (NaN is written as null)."""
    return atomic_write_text(path, json.dumps(json_clean(obj), indent=2) + "\n")


def atomic_write_csv(path: str | os.PathLike, frame, **kwargs) -> Path:
    """Write a pandas DataFrame as CSV atomically (no index by default)."""
    kwargs.setdefault("index", False)
    return atomic_write(path, lambda tmp: frame.to_csv(tmp, **kwargs))


def atomic_savefig(path: str | os.PathLike, fig, **kwargs) -> Path:
    """Save a matplotlib figure atomically.

    PNGs are compressed at zlib level 3 instead of Pillow's 6: the same pixels (lossless), about
    10 % larger files, written in about half the time (figures were a large part of ``solve``).
    """
    kwargs.setdefault("dpi", 120)
    fmt = Path(path).suffix.lstrip(".") or "png"
    if fmt == "png":
        kwargs.setdefault("pil_kwargs", {"compress_level": PNG_COMPRESS_LEVEL})
    return atomic_write(path, lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))


def json_clean(obj):
    """Make numpy scalars/arrays and NaN JSON-friendly."""
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): json_clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_clean(obj.tolist())
    if isinstance(obj, np.generic):
        return json_clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if hasattr(obj, "value") and hasattr(obj, "name"):  # Enum
        return obj.value
    return obj


def check_writable_dir(path: str | os.PathLike, option: str) -> Path:
    """Make sure ``path`` is (or can be created as) a writable folder, before any work.

    Raises
    ------
    InputError
        Naming ``option`` and the path.
    """
    from ._errors import InputError

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError("expected a folder, but a file of that name exists", source=str(p), key=option)
    try:
        p.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p, prefix=".write-test.")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write here ({exc.strerror or exc})", source=str(p), key=option) from None
    return p


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and missing ancestors; return the ones created (outermost first)."""
    missing = []
    d = folder
    while not d.exists():
        missing.append(d)
        d = d.parent
    for d in reversed(missing):
        d.mkdir()
    return list(reversed(missing))


def atomic_write_set(files: list[tuple[str | os.PathLike, str | bytes, str | None]]) -> list[Path]:
    """Write several files (text or bytes) as one set: either every file is replaced, or none is.

    Phase 1 writes every file to a temporary file next to its target (creating missing
    folders); a failure there removes the temporaries and the folders it created, and no
    target has changed. Phase 2 renames the temporaries onto the targets; an existing target
    is first hard-linked to a backup name, so if a later rename fails the earlier targets are
    put back (or removed, when they did not exist before).

    Parameters
    ----------
    files : list of (path, text or bytes, key)
        ``key`` names the option in the error message (may be None).

    Returns
    -------
    list of Path

    Raises
    ------
    InputError
        When a file cannot be written (naming the option and the path); nothing is left
        changed.
    """
    import secrets

    from ._errors import InputError

    items = [(Path(p), text, key) for p, text, key in files]
    umask = os.umask(0)
    os.umask(umask)
    created: list[Path] = []
    temps: list[str] = []

    def _undo_phase1() -> None:
        for tmp in temps:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        for d in reversed(created):
            try:
                d.rmdir()
            except OSError:
                pass

    def _fail(path: Path, key, exc: OSError):
        return InputError(f"cannot write: {exc.strerror or exc}", source=str(path), key=key)

    for path, text, key in items:
        try:
            created += _make_parents(path.parent)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            temps.append(tmp)
            if isinstance(text, bytes):
                with os.fdopen(fd, "wb") as fh:
                    fh.write(text)
            else:
                with os.fdopen(fd, "w", encoding="utf-8") as fh:
                    fh.write(text)
            os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600
        except OSError as exc:
            _undo_phase1()
            raise _fail(path, key, exc) from None
        except BaseException:
            _undo_phase1()
            raise
    done: list[tuple[Path, str | None]] = []     # (target, backup or None)
    for (path, _, key), tmp in zip(items, temps):
        backup = None
        try:
            if path.exists():
                backup = str(path.parent / f".{path.name}.{secrets.token_hex(4)}.bak")
                try:
                    os.link(path, backup)
                except OSError:  # no hard links here: the old file cannot be restored
                    backup = None
            os.replace(tmp, path)
            done.append((path, backup))
        except BaseException as exc:
            if backup is not None:
                try:
                    os.unlink(backup)
                except OSError:
                    pass
            for target, bak in reversed(done):
                try:
                    if bak is not None:
                        os.replace(bak, target)
                    else:
                        os.unlink(target)
                except OSError:  # pragma: no cover - nothing more can be done
                    pass
            temps_left = [t for t in temps if os.path.exists(t)]
            temps[:] = temps_left
            _undo_phase1()
            if isinstance(exc, OSError):
                raise _fail(path, key, exc) from None
            raise
    for _, bak in done:
        if bak is not None:
            try:
                os.unlink(bak)
            except OSError:  # pragma: no cover
                pass
    return [p for p, _, _ in items]
