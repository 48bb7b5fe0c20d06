"""The multistart on every idle core: a process pool of IPOPT workers.

Each worker process receives the :class:`FormationProblem` and the :class:`SolverOptions` once
(pool initializer) and builds the NLP of a row set (safe-distance and clearance pairs) the
first time a start needs it, then keeps it, so a worker builds each NLP once per system
structure. A task is one cold start: ``(rows key, x0, parameter)`` in, IPOPT's raw answer out.
The main process maps the status and verifies every answer itself (``verify_formation``), as
for a start solved in-process, so the pool changes where IPOPT runs, never what is accepted.

``concurrent.futures.ProcessPoolExecutor`` (standard library) is used rather than Dask here:
the multistart of one waypoint is short-lived and local; Dask is for studies across machines.
The ``fork`` start method is used where available (workers inherit the imported CasADi, so a
pool is ready in tens of milliseconds); elsewhere ``spawn``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from ..core import usable_cores

_WORKER: dict = {}


def _init(problem, options, key) -> None:
    from ._nlp import build_nlp

    # Ctrl-C is the parent's to handle: it stops the pool (StartPool.abort); a worker that
    # took it itself printed a traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER.clear()
    # the NLP of the row set at start-up is built right away, in every worker
    _WORKER.update(problem=problem, options=options,
                   nlps={key: build_nlp(problem, options, key[0], key[1])})


def _solve(key, x0, par) -> dict:
    from ..core import SQP_STATUS, Status
    from ._nlp import build_nlp, raw_answer

    nlps = _WORKER["nlps"]
    if key not in nlps:
        nlps[key] = build_nlp(_WORKER["problem"], _WORKER["options"], key[0], key[1])
    nlp = nlps[key]
    kw = dict(x0=x0, p=par, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    if _WORKER["options"].sqp_first(_WORKER["problem"].n):
        # the SQP pass; any status but a success goes to IPOPT here, on the worker (the caller
        # verifies a success and redoes it with IPOPT if the formation fails verification)
        raw = raw_answer(nlp.sqp(**kw), nlp.sqp.stats(), "sqpmethod")
        if SQP_STATUS.get(raw["return_status"]) is Status.OPTIMAL:
            return {**raw, "pid": os.getpid()}
    return {**raw_answer(nlp.cold(**kw), nlp.cold.stats(), "ipopt"), "pid": os.getpid()}


def _spread(pos, R, h0, pairs) -> np.ndarray:
    from ._spread import spread_start

    return spread_start(_WORKER["problem"].system, pos, R, h0, pairs)


def resolve_workers(workers: int) -> int:
    """``workers`` as a count: 0 means every core this process may use."""
    return usable_cores() if workers == 0 else int(workers)


class StartPool:
    """A lazily started process pool solving cold starts of one problem."""

    def __init__(self, problem, options, workers: int, key):
        self.workers = workers
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        self._ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init,
                                       initargs=(problem, options, key))

    def map(self, key, x0s, par) -> list[dict]:
        """IPOPT's raw answers for the starts ``x0s`` (in order)."""
        return self._results([self._ex.submit(_solve, key, np.asarray(x0, float),
                                              np.asarray(par, float)) for x0 in x0s])

    def spreads(self, pos, R, slopes, pairs) -> list[np.ndarray]:
        """Spread starts (``_spread.spread_start``) from the initial slopes ``slopes``."""
        return self._results([self._ex.submit(_spread, pos, R, h0, pairs) for h0 in slopes])

    def _results(self, futs) -> list:
        try:
            return [f.result() for f in futs]
        except KeyboardInterrupt:
            self.abort()      # the starts still running could take minutes at n = 100
            raise

    def abort(self) -> None:
        """Stop the workers now, without waiting for the starts they are solving."""
        procs = list((getattr(self._ex, "_processes", None) or {}).values())
        self._ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=5)

    def close(self) -> None:
        self._ex.shutdown(wait=True, cancel_futures=True)
