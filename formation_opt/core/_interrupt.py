"""Ctrl-C that stops a loop of CasADi solves.

CasADi checks for Ctrl-C while IPOPT (or its SQP method) runs and then stops that one solve: the
``KeyboardInterrupt`` raised by Python's handler is caught inside CasADi, which prints a warning
and returns with the status ``NonIpopt_Exception_Thrown``. The exception never reaches Python,
so a multistart (64 solves of a large team, minutes) simply went on with its next start, and a
user could not stop ``formation-opt solve`` short of killing it.

:func:`interruptible` installs, for the duration of a ``with`` block in the main thread, a SIGINT
handler that records the interrupt before raising ``KeyboardInterrupt`` as the default one does
(so CasADi still stops the running solve); :func:`check_interrupt`, called after each solver
call, raises ``KeyboardInterrupt`` when one was recorded. Outside the main thread, or when the
program installed its own SIGINT handler, nothing is changed.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

_pending: type | None = None     # the exception a swallowed signal is to raise


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, SLURM's time limit, ``kill``): stops the run like Ctrl-C, so that
    its output folder is left as it was (staging removed, lock released)."""


def _record(signum, frame):
    global _pending
    _pending = KeyboardInterrupt
    raise KeyboardInterrupt


def _terminate(signum, frame):
    global _pending
    _pending = Terminated
    raise Terminated


def handle_sigterm() -> None:
    """Make SIGTERM raise :class:`Terminated` (main thread only; the command line's entry point
    calls it). Python's default ends the process at once, leaving a staging folder and the lock
    file behind; inside a CasADi solve it is kept for :func:`check_interrupt` like Ctrl-C."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)


@contextmanager
def interruptible():
    """Within the block, a Ctrl-C inside a CasADi solve is kept for :func:`check_interrupt`."""
    global _pending
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield    # (not ours to change, or already installed by an enclosing block)
        return
    _pending = None
    signal.signal(signal.SIGINT, _record)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _pending = None


def check_interrupt() -> None:
    """Raise ``KeyboardInterrupt`` if a Ctrl-C arrived (and was swallowed by a solver) since the
    enclosing :func:`interruptible` block began."""
    global _pending
    if _pending is not None and threading.current_thread() is threading.main_thread():
        exc, _pending = _pending, None   # (a solve in another thread never takes it)
        raise exc
