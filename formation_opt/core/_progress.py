"""Progress of long work: a tqdm bar on a terminal, plain lines in a log, an early estimate.

Every command that can run for more than a few seconds reports through :class:`Progress`:

- on a terminal (``stream.isatty()``): a tqdm bar;
- otherwise (a log file, CI): one plain line every :data:`LINE_EVERY_S` seconds, such as
  ``solve: formations: 120/800 solves, 35 s, about 3.2 min left``;
- in both cases, once the first :data:`ESTIMATE_AFTER_S` seconds have been measured and an item
  has finished after the first one (whose time includes the setup), one line with the estimated
  total time when the work will take more than :data:`ANNOUNCE_OVER_S` seconds, so that a user
  can stop a run that will take minutes early;
- while one item runs long (a 100-drone IPOPT run can take minutes), a heartbeat thread says so
  every :data:`HEARTBEAT_S` seconds in a log (``..., still working: nothing finished for
  45 s``) and keeps a terminal bar's clock running. It only reads the counters and prints
  (CasADi releases the GIL while IPOPT runs, so it is not starved).
"""

from __future__ import annotations

import os
import sys
import threading
import time
import weakref
from typing import TextIO

LINE_EVERY_S = 10.0       # plain progress lines in a log, at most this often
ESTIMATE_AFTER_S = 3.0    # measure this long before estimating
ANNOUNCE_OVER_S = 60.0    # print the estimate when the work will take longer than this
HEARTBEAT_S = 30.0        # nothing finished for this long: a line saying the work goes on

# Held while a heartbeat prints. A fork (the formation solver's process pool, the background
# figure writer) waits for it, so a child never inherits the stream or tqdm lock of a heartbeat
# caught mid-print (a child that wrote to stderr would have hung on it).
_PRINTING = threading.Lock()
if hasattr(os, "register_at_fork"):
    os.register_at_fork(before=_PRINTING.acquire, after_in_parent=_PRINTING.release,
                        after_in_child=_PRINTING.release)


def _heartbeat(ref, stop: threading.Event) -> None:
    """The heartbeat thread of a :class:`Progress` (``ref`` a weak reference to it): until
    ``stop`` is set or the Progress is gone. It keeps its own clock (``time.monotonic``), so it
    never moves the counters' (``perf_counter``)."""
    last_line = time.monotonic()
    while True:
        p = ref()
        if p is None:
            return
        wait = min(1.0, p.heartbeat_s)
        del p
        if stop.wait(wait):
            return
        p = ref()
        if p is None:
            return
        last_line = p._beat_once(last_line)
        del p


def format_duration(seconds: float) -> str:
    """``42 s``, ``3.2 min``, ``1.5 h``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"


def note(message: str, stream: TextIO | None = None) -> None:
    """One line on stderr (through tqdm when a bar may be showing, so it is not garbled)."""
    stream = stream or sys.stderr
    try:
        from tqdm import tqdm

        tqdm.write(message, file=stream)
    except ImportError:  # pragma: no cover
        print(message, file=stream)


class Progress:
    """Count finished items of a long loop and report them.

    Parameters
    ----------
    desc : str
        What is counted, e.g. ``"solve: formations"``.
    total : int, optional
        Expected number of items (an estimate is fine; None: unknown, no estimate).
    enabled : bool
        False: silent (``--quiet``).
    unit : str
    stream : file, optional
        Default ``sys.stderr``.
    initial : int
        Items already finished before this run (a resumed study).
    heartbeat_s : float
        Nothing finished for this long: a "still working" line (in a log), then one every
        ``heartbeat_s``; 0 turns the heartbeat off.
    """

    def __init__(self, desc: str, total: int | None = None, *, enabled: bool = True,
                 unit: str = "solves", stream: TextIO | None = None, initial: int = 0,
                 heartbeat_s: float = HEARTBEAT_S):
        self.desc = desc
        self.total = total
        self.unit = unit
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.done = initial
        self.initial = initial
        self.failed = 0
        self.t0 = time.perf_counter()
        self._last_line = self.t0
        self.announced = False
        self._t_first: float | None = None    # when the first item(s) finished
        self._first_k = 0
        self._bar = None
        if enabled and _isatty(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit=unit.rstrip("s") or unit, leave=False,
                             file=self.stream, initial=initial)
        self._t0_mono = self._last_item = time.monotonic()   # the heartbeat's clock
        self.heartbeat_s = float(heartbeat_s)
        self._stop = threading.Event()
        self._beat = None
        if enabled and self.heartbeat_s > 0:
            # the thread holds only a weak reference: a Progress that is never closed (an
            # exception past its loop) is still collected, and its heartbeat then stops
            self._beat = threading.Thread(target=_heartbeat, args=(weakref.ref(self), self._stop),
                                          daemon=True, name=f"progress heartbeat ({desc})")
            self._beat.start()

    def _beat_once(self, last_line: float) -> float:
        """One heartbeat: a terminal bar's clock ticks; a log gets a line once nothing has
        finished for ``heartbeat_s``. Returns when the last line was printed."""
        with _PRINTING:            # (a fork waits for it: no child inherits a held stream lock)
            bar = self._bar
            if bar is not None:
                bar.refresh()
                return last_line
            now = time.monotonic()
            idle = now - self._last_item
            if idle >= self.heartbeat_s and now - last_line >= self.heartbeat_s:
                note(f"{self.desc}: {self._count()}, {format_duration(now - self._t0_mono)}, "
                     f"still working: nothing finished for {format_duration(idle)}",
                     self.stream)
                return now
        return last_line

    def _count(self) -> str:
        count = f"{self.done}/{self.total} {self.unit}" if self.total else f"{self.done} {self.unit}"
        if self.total and self.done > self.total:
            # the plan was low (growth rounds, refinements): say so instead of "130/64"
            count = f"{self.done} {self.unit} (about {self.total} planned)"
        return count + (f", {self.failed} failed" if self.failed else "")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def estimate_s(self) -> float | None:
        """Estimated total seconds (None before two items or with an unknown total).

        The rate is measured from the first finished item on: the first one also pays for
        the setup (a 20-drone multistart generates its 64 starts, 2.5 s, before the first of
        its 96 IPOPT runs ends, 6.1 s in all), and a rate that includes it overestimated
        such a run 20-fold.
        """
        new = self.done - self.initial
        if not self.total or self._t_first is None or new <= self._first_k:
            return None
        now = time.perf_counter()
        rate = (now - self._t_first) / (new - self._first_k)
        return (now - self.t0) + rate * max(self.total - self.done, 0)

    def extend(self, k: int) -> None:
        """``k`` more items were planned (re-solves of growth rounds): the total grows."""
        if self.total is None:
            return
        self.total += int(k)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def update(self, k: int = 1, failed: int = 0) -> None:
        """``k`` more items are finished, ``failed`` of them unsuccessfully."""
        self.done += k
        self.failed += failed
        self._last_item = time.monotonic()
        if self._t_first is None:
            self._t_first, self._first_k = time.perf_counter(), self.done - self.initial
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.t0
        if self._bar is not None:
            if self.total and self.done > self.total:   # more than planned (re-solves): grow
                self._bar.total = self.done
            self._bar.update(k)
            if self.failed:
                self._bar.set_postfix(failed=self.failed)
        if not self.announced and elapsed >= ESTIMATE_AFTER_S \
                and self.done - self.initial > self._first_k:
            self.announced = True
            est = self.estimate_s()
            if est is not None and est > ANNOUNCE_OVER_S:
                note(f"{self.desc}: estimated {format_duration(est)} in all "
                     f"({self.done} of about {self.total} {self.unit} in "
                     f"{format_duration(elapsed)})", self.stream)
        if self._bar is None and now - self._last_line >= LINE_EVERY_S:
            self._last_line = now
            left = ""
            est = self.estimate_s()
            if est is not None and self.done < self.total:
                left = f", about {format_duration(max(est - elapsed, 0.0))} left"
            note(f"{self.desc}: {self._count()}, {format_duration(elapsed)}{left}", self.stream)

    def close(self) -> None:
        self._stop.set()
        if self._beat is not None and self._beat is not threading.current_thread():
            self._beat.join(timeout=5.0)
            self._beat = None
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
