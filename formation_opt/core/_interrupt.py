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

_pending = False


def _record(signum, frame):
    global _pending
    _pending = True
    raise KeyboardInterrupt


@contextmanager
def interruptible():
    """Within the block, a Ctrl-C inside a CasADi solve is kept for :func:`check_interrupt`."""
    global _pending
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield    # (not ours to change, or already installed by an enclosing block)
        return
    _pending = False
    signal.signal(signal.SIGINT, _record)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _pending = False


def check_interrupt() -> None:
    """Raise ``KeyboardInterrupt`` if a Ctrl-C arrived (and was swallowed by a solver) since the
    enclosing :func:`interruptible` block began."""
    global _pending
    if _pending and threading.current_thread() is threading.main_thread():
        _pending = False      # (a solve in another thread never takes the main thread's)
        raise KeyboardInterrupt
