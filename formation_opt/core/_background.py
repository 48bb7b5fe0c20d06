"""Output files drawn in a forked child process while the run goes on (the second core).

``formation-opt solve`` spends about a second on matplotlib figures, which depend on nothing
computed after them. :class:`BackgroundWriter` draws them in a child process created with
``fork`` (Linux): the child shares the parent's memory copy-on-write, so nothing is pickled and
the figure code runs unchanged, while the parent writes its CSV files or computes the
trajectory. The standard library's ``multiprocessing`` does the process handling (start, join,
exit codes, terminate), rather than raw ``os.fork``.

The result never depends on the child: :meth:`BackgroundWriter.wait` checks that the child
exited cleanly and that every file it was to write exists; otherwise (an exception in the
child, a signal, a missing file) it runs the writer in this process, so the files and any error
are exactly those of a serial run. Where ``fork`` is unavailable (macOS and Windows use other
start methods, which would have to pickle the data), or when the environment variable
``FORMATION_OPT_BACKGROUND`` is ``0``, the writer runs at once in this process.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

ENV_SWITCH = "FORMATION_OPT_BACKGROUND"


def background_enabled() -> bool:
    """Whether writers may run in a forked child (Linux, and not switched off)."""
    return sys.platform.startswith("linux") and os.environ.get(ENV_SWITCH, "1") != "0"


def _child(fn: Callable[..., object], args: tuple) -> None:
    """Body of the child: run the writer, then leave at once with its verdict as exit code.

    ``os._exit`` skips the parent's atexit handlers and buffers the child inherited; an error is
    not printed here: the parent runs the writer again in-process and reports it there.
    """
    code = 1
    try:
        fn(*args)
        code = 0
    except BaseException:  # noqa: BLE001 - the parent redoes the work and reports the error
        code = 1
    finally:
        try:
            sys.stderr.flush()
        except Exception:  # noqa: BLE001
            pass
        os._exit(code)


class BackgroundWriter:
    """Run ``fn(*args)`` in a forked child; :meth:`wait` guarantees its files afterwards.

    Parameters
    ----------
    fn : callable
        Writes the files ``paths`` (atomically, e.g. :func:`atomic_savefig`) and returns.
    *args
        Its arguments (shared with the child, not copied).
    paths : sequence of path-like
        The files ``fn`` writes; a child that exits cleanly without all of them counts as failed.

    Attributes
    ----------
    forked : bool
        True when the writer runs in a child process (False: it already ran in this one).
    """

    def __init__(self, fn: Callable[..., object], *args, paths: Sequence[str | os.PathLike] = ()):
        self._fn, self._args = fn, args
        self.paths = [Path(p) for p in paths]
        self._proc = None
        if background_enabled():
            import multiprocessing

            try:
                proc = multiprocessing.get_context("fork").Process(
                    target=_child, args=(fn, args), daemon=True, name="formation-opt-writer")
                with warnings.catch_warnings():   # (3.12+: fork of a threaded process warns)
                    warnings.simplefilter("ignore", DeprecationWarning)
                    proc.start()
                self._proc = proc
            except (OSError, ValueError):         # no fork (resources): draw here instead
                self._proc = None
        self.forked = self._proc is not None
        if not self.forked:
            fn(*args)

    def wait(self) -> None:
        """Wait for the child; if it did not write every file, run the writer here."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        proc.join()
        ok = proc.exitcode == 0 and all(p.is_file() for p in self.paths)
        proc.close()
        if not ok:
            self._fn(*self._args)

    def cancel(self) -> None:
        """Stop the child (the run is abandoned: its staging folder is about to go)."""
        proc, self._proc = self._proc, None
        if proc is not None:
            proc.terminate()
            proc.join()
            proc.close()
