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
``FORMATION_OPT_BACKGROUND`` is ``0``, or in a daemonic process (a ``multiprocessing`` pool
worker may not have children), the writer runs at once in this process.

The child closes the descriptors it is given (the output folder's lock) before it starts, asks
the kernel to stop it when the parent dies (``prctl(PR_SET_PDEATHSIG)``), and is stopped by
:meth:`BackgroundWriter.wait` after ``timeout_s`` (its file is then drawn in this process).
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

ENV_SWITCH = "FORMATION_OPT_BACKGROUND"
WAIT_TIMEOUT_S = 300.0     # a child still drawing after this long is stopped; drawn here


def background_enabled() -> bool:
    """Whether writers may run in a forked child (Linux, and not switched off)."""
    return sys.platform.startswith("linux") and os.environ.get(ENV_SWITCH, "1") != "0"


def _die_with_parent(parent: int) -> None:
    """Linux: the kernel sends this child SIGTERM when the parent dies (``prctl``), so a killed
    run leaves no child behind that still draws or holds the folder lock."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:          # the parent died before prctl took effect
        os._exit(1)


def _child(fn: Callable[..., object], args: tuple, parent: int, close_fds: tuple) -> None:
    """Body of the child: run the writer, then leave at once with its verdict as exit code.

    The inherited descriptors ``close_fds`` (the output folder's lock) are closed first, so the
    lock is never held by the child alone. ``os._exit`` skips the parent's atexit handlers and
    buffers the child inherited; an error is not printed here: the parent runs the writer again
    in-process and reports it there.
    """
    code = 1
    try:
        _die_with_parent(parent)
        for fd in close_fds:
            try:
                os.close(fd)
            except OSError:
                pass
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
    close_fds : sequence of int
        Descriptors the child closes before it starts (the output folder's lock).
    timeout_s : float
        How long :meth:`wait` waits for the child before it stops it and draws here (a child
        that hangs, e.g. on a lock another thread held at the fork, costs time, not the run).

    Attributes
    ----------
    forked : bool
        True when the writer runs in a child process (False: it already ran in this one).
    """

    def __init__(self, fn: Callable[..., object], *args, paths: Sequence[str | os.PathLike] = (),
                 close_fds: Sequence[int] = (), timeout_s: float = WAIT_TIMEOUT_S):
        self._fn, self._args = fn, args
        self.paths = [Path(p) for p in paths]
        self.timeout_s = float(timeout_s)
        self._proc = None
        if background_enabled():
            import multiprocessing

            try:
                if multiprocessing.current_process().daemon:   # (may not have children)
                    raise ValueError("a daemonic process")
                proc = multiprocessing.get_context("fork").Process(
                    target=_child, args=(fn, args, os.getpid(), tuple(close_fds)), daemon=True,
                    name="formation-opt-writer")
                with warnings.catch_warnings():   # (3.12+: fork of a threaded process warns)
                    warnings.simplefilter("ignore", DeprecationWarning)
                    proc.start()
                self._proc = proc
            except (OSError, ValueError, AssertionError):  # no child possible: draw here
                self._proc = None
        self.forked = self._proc is not None
        if not self.forked:
            fn(*args)

    def wait(self) -> None:
        """Wait for the child; if it did not write every file, run the writer here.

        An exception during the wait (Ctrl-C) stops the child before it propagates.
        """
        proc = self._proc
        if proc is None:
            return
        try:
            proc.join(self.timeout_s)
        except BaseException:
            self.cancel()
            raise
        self._proc = None
        if proc.is_alive():                       # hung: stop it, draw here
            proc.terminate()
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
