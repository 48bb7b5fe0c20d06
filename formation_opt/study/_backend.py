"""Which machine runs a study's tasks: local processes, or a Dask distributed cluster.

Both backends take the same task functions and arguments and yield results as tasks complete,
so a study gives the same rows either way (each case's randomness is its own, see
``_cases``). Local: ``concurrent.futures.ProcessPoolExecutor`` (``workers=1`` runs in this
process, which is what a debugger wants). Dask: a ``distributed.Client`` connected to a running
scheduler (``tcp://HOST:8786`` or a scheduler file); the library is imported only here.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

from ..core import InputError, usable_cores

MAX_WORKERS = 512


def default_workers() -> int:
    """Every core this process may use."""
    return usable_cores()


def _context():
    """A fork server where the platform has one (children fork from a clean process that has
    already imported the task code: fast to start, and no threads of the caller are inherited);
    spawn elsewhere."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["formation_opt.study._evaluate"])
        return ctx
    return multiprocessing.get_context("spawn")  # pragma: no cover - not POSIX


class LocalBackend:
    """Tasks in ``workers`` local processes (no state inherited from the caller)."""

    name = "local"

    def __init__(self, workers: int | None = None):
        workers = default_workers() if workers is None else workers
        if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
            raise InputError(f"expected 1 to {MAX_WORKERS} workers, got {workers!r}", key="--workers")
        self.workers = workers

    def describe(self) -> dict:
        return {"backend": self.name, "workers": self.workers}

    def n_workers(self) -> int:
        """Processes the tasks are shared between (sizes the tasks of a grid study)."""
        return self.workers

    def run(self, fn: Callable, tasks: list[tuple]) -> Iterator[tuple[int, object]]:
        """Yield ``(task index, result)`` as tasks finish (in this process for one worker)."""
        if self.workers == 1 or len(tasks) <= 1:
            for i, args in enumerate(tasks):
                yield i, fn(*args)
            return
        with ProcessPoolExecutor(max_workers=min(self.workers, len(tasks)),
                                 mp_context=_context()) as pool:
            pending = {pool.submit(fn, *args): i for i, args in enumerate(tasks)}
            try:
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in done:
                        yield pending.pop(fut), fut.result()
            finally:
                for fut in pending:
                    fut.cancel()


class DaskBackend:
    """Tasks on a Dask distributed cluster.

    Parameters
    ----------
    scheduler : str, optional
        Scheduler address, ``tcp://HOST:8786``.
    scheduler_file : str, optional
        A scheduler file written by ``dask scheduler --scheduler-file`` (shared file system).
    client : distributed.Client, optional
        An existing client (tests pass one connected to a ``LocalCluster``).
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, scheduler_file: str | None = None,
                 client=None, timeout_s: float = 30.0):
        if client is None:
            try:
                from distributed import Client
            except ImportError:  # pragma: no cover - a declared dependency
                raise InputError("the Dask backend needs the 'distributed' package",
                                 key="--scheduler") from None
            try:
                client = Client(address=scheduler, scheduler_file=scheduler_file,
                                timeout=timeout_s)
            except (OSError, TimeoutError, ValueError) as exc:
                where = scheduler or scheduler_file
                raise InputError(f"cannot reach the Dask scheduler at {where}: {exc}",
                                 key="--scheduler-file" if scheduler_file else "--scheduler") from None
            self._owns = True
        else:
            self._owns = False
        self.client = client

    def describe(self) -> dict:
        info = self.client.scheduler_info()
        return {"backend": self.name, "scheduler": info.get("address"),
                "workers": len(info.get("workers", {}))}

    def n_workers(self) -> int:
        """Workers connected now (at least 1; workers that join later still get tasks)."""
        return max(1, len(self.client.scheduler_info().get("workers", {})))

    def run(self, fn: Callable, tasks: list[tuple]) -> Iterator[tuple[int, object]]:
        from distributed import as_completed

        futures = [self.client.submit(fn, *args, pure=False) for args in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                yield index[fut.key], fut.result()
        finally:
            for f in futures:
                f.cancel()
            if self._owns:
                self.client.close()
