"""The one atomic publisher of an output folder (``formation-opt solve``), with its manifest.

The output-path check is :mod:`._paths`, the folder lock :mod:`._lock`.

:class:`OutputSet` writes a whole run (``formation-opt solve``) into a folder OUTDIR so that a
reader never mixes two runs:

1. **Lock.** ``OUTDIR/.formation-opt.lock`` is locked with ``fcntl.flock`` for the whole run; a
   second run into the same OUTDIR is refused at once (exit 2) with a message naming the other
   process. The kernel drops the lock when a process dies, so a crash never leaves a stale lock;
   a run removes the file when it ends (after a crash the file stays, unlocked and harmless).
2. **Staging.** Every file is written into ``OUTDIR/.formation-opt-staging-XXXX/`` (same file
   system, so the final renames are atomic); nothing in OUTDIR changes while the run computes,
   plots or fails.
3. **Publish.** When the set is complete, a journal (the new manifest with ``"state":
   "publishing"``) is written atomically, each staged file is renamed onto its place (a few
   milliseconds in all), files of the previous set that this run no longer writes are removed,
   and the manifest is rewritten with ``"state": "complete"``. An exception during the renames
   rolls the folder back to the old set (hard-linked backups). A process killed inside that
   window leaves the journal: the next run into OUTDIR (or :func:`recover_output_set`) first
   finishes the publish from the staging folder, so the folder again holds one complete set.
   :func:`verify_output_set` tells a reader whether OUTDIR holds a complete, unmodified set.
4. **Manifest.** ``OUTDIR/.formation-opt-manifest.json`` lists every file the project wrote
   there with its size and SHA-256. A later run removes only files listed there, and only when
   they are unchanged since (a file the user edited is kept and reported), never a user's own
   file (for example their own ``crazyswarm/*.csv``).
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from ._errors import InputError
from ._io import atomic_write_text
from ._lock import LOCK_NAME, _Lock
from ._paths import check_output_file

MANIFEST_NAME = ".formation-opt-manifest.json"
STAGING_PREFIX = ".formation-opt-staging-"
BACKUP_DIR = ".old"          # inside the staging folder: hard links of the replaced files
MANIFEST_VERSION = 1


# --------------------------------------------------------------------------- manifest
def _sha256(path: Path) -> str:
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entry(rel: str, path: Path) -> dict:
    return {"path": rel, "bytes": path.stat().st_size, "sha256": _sha256(path)}


def read_manifest(outdir: str | os.PathLike) -> dict | None:
    """The manifest of ``outdir`` (None when there is none or it cannot be read)."""
    p = Path(outdir) / MANIFEST_NAME
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files"), list):
        return None
    return data


def _unchanged(outdir: Path, entry: dict) -> bool:
    """The file is a regular file whose content still equals what the project wrote."""
    p = outdir / entry["path"]
    try:
        st = os.lstat(p)
    except OSError:
        return False
    if not stat.S_ISREG(st.st_mode) or st.st_size != entry.get("bytes"):
        return False
    try:
        return _sha256(p) == entry.get("sha256")
    except OSError:
        return False


def verify_output_set(outdir: str | os.PathLike) -> list[str]:
    """Problems that keep ``outdir`` from holding one complete, unmodified output set.

    Returns
    -------
    list of str
        Empty when the manifest says ``complete`` and every listed file exists with the size
        and SHA-256 it was written with.
    """
    outdir = Path(outdir)
    man = read_manifest(outdir)
    if man is None:
        return [f"no readable {MANIFEST_NAME} in {outdir}"]
    out = []
    if man.get("state") != "complete":
        out.append(f"the manifest's state is {man.get('state')!r}: a publish was interrupted "
                   "(the next run into this folder, or recover_output_set, finishes it)")
    for e in man["files"]:
        if not _unchanged(outdir, e):
            out.append(f"{e['path']}: missing or changed since it was written")
    return out


# --------------------------------------------------------------------------- publishing
class PublishResult:
    """What :meth:`OutputSet.publish` did.

    Attributes
    ----------
    files : list of Path
        Every file of the new set, at its final place.
    removed : list of Path
        Files of the previous set (listed in the manifest, unchanged since) that this run no
        longer writes.
    kept : list of Path
        Files of the previous set that this run does not write but that were changed since
        the project wrote them: they are the user's now, and kept.
    recovered : str
        Non-empty when an interrupted publish of an earlier run was finished first.
    """

    def __init__(self, files=None, removed=None, kept=None, recovered: str = ""):
        self.files: list[Path] = list(files or [])
        self.removed: list[Path] = list(removed or [])
        self.kept: list[Path] = list(kept or [])
        self.recovered = recovered

    def __repr__(self) -> str:
        return (f"PublishResult(files={len(self.files)}, removed={len(self.removed)}, "
                f"kept={len(self.kept)})")


def _roll_forward(outdir: Path, man: dict) -> str:
    """Finish an interrupted publish described by the journal ``man``."""
    staging = outdir / str(man.get("staging", ""))
    moved = 0
    for e in man["files"]:
        src = staging / e["path"]
        if man.get("staging") and src.is_file():
            dst = outdir / e["path"]
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(src, dst)
            moved += 1
    for e in man.get("remove", []):
        if _unchanged(outdir, e):
            (outdir / e["path"]).unlink()
    _prune(outdir, [e["path"] for e in man.get("remove", [])])
    final = {k: v for k, v in man.items() if k not in ("remove", "staging")}
    missing = [e["path"] for e in man["files"] if not _unchanged(outdir, e)]
    final["state"] = "complete" if not missing else "incomplete"
    if missing:
        final["missing"] = missing
    atomic_write_text(outdir / MANIFEST_NAME, json.dumps(final, indent=2) + "\n")
    return (f"finished the interrupted publish of {man.get('command', 'a run')} started "
            f"{man.get('written', '?')} ({moved} files moved into place)")


def _prune(outdir: Path, rels: Iterable[str]) -> None:
    """Remove folders under ``outdir`` left empty by removed files (never ``outdir`` itself)."""
    dirs = set()
    for rel in rels:
        parent = Path(rel).parent
        while str(parent) not in ("", "."):
            dirs.add(parent)
            parent = parent.parent
    for d in sorted(dirs, key=lambda x: len(x.parts), reverse=True):
        try:
            (outdir / d).rmdir()
        except OSError:  # not empty, or missing
            pass


def _clean_staging(outdir: Path, keep: Path | None = None) -> None:
    for p in outdir.glob(STAGING_PREFIX + "*"):
        if p.is_dir() and not p.is_symlink() and p != keep:
            shutil.rmtree(p, ignore_errors=True)


def recover_output_set(outdir: str | os.PathLike, option: str = "outdir") -> str:
    """Finish an interrupted publish in ``outdir`` (under the lock); returns what was done."""
    outdir = Path(outdir)
    if not outdir.is_dir():
        return ""
    lock = _Lock(outdir, option)
    lock.acquire("recover")
    try:
        man = read_manifest(outdir)
        msg = _roll_forward(outdir, man) if man and man.get("state") == "publishing" else ""
        _clean_staging(outdir)
        return msg
    finally:
        lock.release()


class OutputSet:
    """Write a run's files into OUTDIR as one atomic, locked, manifest-tracked set.

    Parameters
    ----------
    outdir : path-like
        The output folder (created when missing).
    option : str
        The option that named it, for messages.
    command : str
        Written into the manifest and the lock file.
    scope : callable, optional
        ``scope(rel_path) -> bool``: the previous set's files this publisher is responsible for
        (default: all). Files of the previous manifest outside the scope are left alone and stay
        listed, e.g. :func:`~formation_opt.write_trajectories` called on its own does not remove
        an earlier ``formations.csv``.
    inputs : iterable of (path, description), optional
        Input files no output may replace.

    Notes
    -----
    Use as a context manager: entering takes the lock, finishes an interrupted publish and
    creates the staging folder; :meth:`stage` gives the staging path of an output;
    :meth:`publish` puts the set in place. Leaving without publishing (an exception, Ctrl-C)
    removes the staging folder and leaves OUTDIR as it was.
    """

    def __init__(self, outdir: str | os.PathLike, option: str = "-o/--outdir", *,
                 command: str = "solve", scope: Callable[[str], bool] | None = None,
                 inputs: Iterable[tuple[str | os.PathLike, str]] | None = None):
        self.outdir = Path(outdir)
        self.option = option
        self.command = command
        self.scope = scope or (lambda rel: True)
        self.inputs = [(p, w) for p, w in (inputs or ()) if p is not None]
        self.staging: Path | None = None
        self.recovered = ""
        self._files: dict[str, Path] = {}
        self._lock: _Lock | None = None
        self._created_outdir = False
        self._pending: list = []          # BackgroundWriter of outputs still being drawn
        self.published: PublishResult | None = None

    # ------------------------------------------------------------------ context
    def __enter__(self) -> OutputSet:
        d = self.outdir
        if d.exists() and not d.is_dir():
            raise InputError("expected a folder, but a file of that name exists", source=str(d),
                             key=self.option)
        try:
            if not d.exists():
                d.mkdir(parents=True)
                self._created_outdir = True
            self._lock = _Lock(d, self.option)
            self._lock.acquire(self.command)
        except OSError as exc:
            raise InputError(f"cannot write here ({exc.strerror or exc})", source=str(d),
                             key=self.option) from None
        try:
            man = read_manifest(d)
            if man is not None and man.get("state") == "publishing":
                self.recovered = _roll_forward(d, man)
            _clean_staging(d)
            self.staging = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=d))
        except BaseException:
            self._release()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        for w in self._pending:           # abandoned: stop children before the folder goes
            w.cancel()
        self._pending.clear()
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None
        self._release()

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None
        if self._created_outdir and self.published is None:
            try:  # a run that published nothing leaves no folder it created
                self.outdir.rmdir()
            except OSError:
                pass

    # ------------------------------------------------------------------ files
    def stage(self, rel: str | os.PathLike) -> Path:
        """Staging path of the output ``rel`` (relative to OUTDIR); its folder is created."""
        if self.staging is None:
            raise RuntimeError("OutputSet.stage() outside its 'with' block")
        rel = Path(rel).as_posix()
        if rel.startswith(("/", "../")) or "/../" in rel or rel in ("", ".") \
                or rel in (MANIFEST_NAME, LOCK_NAME) or rel.startswith(STAGING_PREFIX):
            raise ValueError(f"not a relative output name: {rel!r}")
        p = self.staging / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        self._files[rel] = p
        return p

    def stage_later(self, rels: Iterable[str | os.PathLike], fn: Callable[..., object]) -> None:
        """Stage the outputs ``rels``, written by ``fn(*paths)`` while the run goes on.

        ``fn`` runs in a forked child process (:class:`~formation_opt.core._background.
        BackgroundWriter`; in this process where that is not possible) and gets the staging
        paths of ``rels`` in order. :meth:`wait` (called by :meth:`publish`) makes sure every
        file exists, drawing it here if the child failed; leaving the block without publishing
        stops the child.
        """
        from ._background import BackgroundWriter

        paths = [self.stage(r) for r in rels]
        lock_fd = self._lock.fd if self._lock is not None else None
        self._pending.append(BackgroundWriter(
            fn, *paths, paths=paths, close_fds=() if lock_fd is None else (lock_fd,)))

    def wait(self) -> None:
        """Wait until every output of :meth:`stage_later` is written (before reading them)."""
        while self._pending:
            self._pending[0].wait()   # (still listed while it runs: __exit__ can stop it)
            self._pending.pop(0)

    def adopt(self, rel_dir: str | os.PathLike) -> list[str]:
        """Add every file another writer put under ``staging/rel_dir`` to the set."""
        if self.staging is None:
            raise RuntimeError("OutputSet.adopt() outside its 'with' block")
        root = self.staging / rel_dir
        added = []
        for p in sorted(root.rglob("*")) if root.is_dir() else []:
            if p.is_file() and not p.name.startswith("."):
                rel = p.relative_to(self.staging).as_posix()
                self._files[rel] = p
                added.append(rel)
        return added

    def final(self, rel: str | os.PathLike) -> Path:
        """Where ``rel`` will be once published."""
        return self.outdir / Path(rel)

    @property
    def names(self) -> list[str]:
        """Relative names of the files staged so far."""
        return sorted(self._files)

    def check_targets(self, rels: Iterable[str]) -> None:
        """Refuse (exit 2) targets in OUTDIR that a publish could not or must not replace."""
        for rel in rels:
            target = self.outdir / rel
            parent = Path(rel).parent
            while str(parent) not in ("", "."):
                q = self.outdir / parent
                if q.exists() and not q.is_dir():
                    raise InputError(f"{parent} must be a folder for {rel}, but a file of that "
                                     "name exists", source=str(q), key=self.option)
                parent = parent.parent
            check_output_file(target, self.option, inputs=self.inputs)

    def plan(self, extra: Iterable[str] = ()) -> tuple[list[str], list[str]]:
        """Files of the previous set that publishing now (plus ``extra`` names) would remove.

        Returns
        -------
        removed, kept : list of str
            Relative names: unchanged files of the previous set that this run does not write
            (removed), and changed ones (kept, they are the user's now).
        """
        new = set(self._files) | set(extra)
        man = read_manifest(self.outdir)
        removed, kept = [], []
        for e in (man or {}).get("files", []):
            rel = e.get("path")
            if not isinstance(rel, str) or rel in new or not self.scope(rel):
                continue
            if _unchanged(self.outdir, e):
                removed.append(rel)
            elif (self.outdir / rel).exists():
                kept.append(rel)
        return sorted(removed), sorted(kept)

    def publish(self, meta: dict | None = None) -> PublishResult:
        """Put the staged set in place (see the module notes) and write the manifest."""
        if self.staging is None:
            raise RuntimeError("OutputSet.publish() outside its 'with' block")
        self.wait()
        d = self.outdir
        rels = self.names
        self.check_targets(rels)
        old = read_manifest(d)
        had_manifest = old is not None
        old = old or {"files": []}
        removed, kept = self.plan()
        old_entries = {e["path"]: e for e in old.get("files", []) if isinstance(e.get("path"), str)}
        new_entries = [_entry(rel, self._files[rel]) for rel in rels]
        carried = [e for rel, e in old_entries.items()
                   if not self.scope(rel) and rel not in self._files]
        manifest = {
            "tool": "formation-opt", "manifest_version": MANIFEST_VERSION,
            "command": self.command, "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            **(meta or {}),
            "files": sorted(carried + new_entries, key=lambda e: e["path"]),
        }
        # hard-linked backups of what is replaced, for a rollback on an exception
        backup = self.staging / BACKUP_DIR
        backups: dict[str, Path] = {}
        for rel in rels:
            t = d / rel
            if t.is_file():
                b = backup / rel
                b.parent.mkdir(parents=True, exist_ok=True)
                try:
                    os.link(t, b, follow_symlinks=False)
                    backups[rel] = b
                except OSError:
                    pass  # no hard links here: no rollback for this file
        journal = {**manifest, "state": "publishing", "staging": self.staging.name,
                   "remove": [old_entries[r] for r in removed]}
        atomic_write_text(d / MANIFEST_NAME, json.dumps(journal, indent=2) + "\n")
        done: list[str] = []
        try:
            for rel in rels:
                t = d / rel
                t.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self._files[rel], t)
                done.append(rel)
        except BaseException:
            for rel in reversed(done):  # roll back to the old set
                try:
                    if rel in backups:
                        os.replace(backups[rel], d / rel)
                    else:
                        (d / rel).unlink()
                except OSError:
                    pass
            _prune(d, done)
            if had_manifest:
                atomic_write_text(d / MANIFEST_NAME, json.dumps(old, indent=2) + "\n")
            else:
                (d / MANIFEST_NAME).unlink(missing_ok=True)
            raise
        for rel in removed:
            try:
                (d / rel).unlink()
            except FileNotFoundError:
                pass
        _prune(d, removed)
        if manifest["files"]:
            atomic_write_text(d / MANIFEST_NAME, json.dumps({**manifest, "state": "complete"},
                                                            indent=2) + "\n")
        else:  # nothing of ours is left here
            (d / MANIFEST_NAME).unlink(missing_ok=True)
        shutil.rmtree(self.staging, ignore_errors=True)
        self.staging = None
        self.published = PublishResult(files=[d / r for r in rels],
                                       removed=[d / r for r in removed],
                                       kept=[d / r for r in kept], recovered=self.recovered)
        return self.published
