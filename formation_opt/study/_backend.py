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

    def close(self) -> None:
        """Nothing to release (the pool lives inside :meth:`run`)."""

    def __enter__(self) -> LocalBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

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
        It must exist and hold the scheduler's address (Dask itself would wait for the file to
        appear, for ever): refused at once otherwise.
    client : distributed.Client, optional
        An existing client (tests pass one connected to a ``LocalCluster``); the caller closes it.

    Notes
    -----
    A client this backend connects itself stays open across :meth:`run` calls (a study calls
    :meth:`describe` after its tasks) and is closed by :meth:`close`, or on leaving a
    ``with DaskBackend(...) as backend:`` block.
    """

    name = "dask"

    def __init__(self, scheduler: str | None = None, scheduler_file: str | None = None,
                 client=None, timeout_s: float = 30.0):
        self._owns = False
        self.option = "--scheduler-file" if scheduler_file else "--scheduler"
        if client is None:
            if scheduler_file is not None:
                check_scheduler_file(scheduler_file)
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
        self.client = client
        self._info = {"backend": self.name, "scheduler": None, "workers": 0}
        self.describe()

    def _live(self) -> bool:
        return getattr(self.client, "status", "closed") == "running"

    def describe(self) -> dict:
        """Scheduler address and workers (the last known ones once the client is closed)."""
        if self._live():
            info = self.client.scheduler_info()
            self._info = {"backend": self.name, "scheduler": info.get("address"),
                          "workers": len(info.get("workers", {}))}
        return dict(self._info)

    def n_workers(self) -> int:
        """Workers connected now (at least 1; workers that join later still get tasks)."""
        return max(1, self.describe()["workers"])

    def run(self, fn: Callable, tasks: list[tuple]) -> Iterator[tuple[int, object]]:
        """Yield ``(task index, result)`` as tasks finish on the cluster.

        Losing the scheduler (it stopped, the network broke) is an ``InputError`` naming the
        option: the tasks finished so far are kept by the caller, and the same command resumes.
        An exception raised by a task itself propagates unchanged.
        """
        from concurrent.futures import CancelledError

        from distributed import as_completed

        futures = [self.client.submit(fn, *args, pure=False) for args in tasks]
        index = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                try:
                    result = fut.result()
                except (CancelledError, OSError) as exc:   # (CommClosedError is an OSError)
                    if fut.status == "error":   # the task's own exception (a PermissionError
                        raise                   # of a worker's file): unchanged
                    where = self._info.get("scheduler") or "the scheduler"
                    raise InputError(f"lost the Dask scheduler at {where} ({exc}); the tasks "
                                     "finished so far are kept: run the same command again to "
                                     "resume", key=self.option) from None
                yield index[fut.key], result
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        """Close the client this backend connected (a client passed in is the caller's)."""
        if not self._owns or getattr(self.client, "status", "closed") == "closed":
            return
        if self._live():
            self.describe()                 # (kept for describe() after closing)
            self.client.close()
            return
        import logging  # the scheduler is gone: Dask would log a traceback
        log = logging.getLogger("distributed.client")   # of its reconnection, cancelled here
        level = log.level
        log.setLevel(logging.CRITICAL)
        try:
            self.client.close(timeout=5)
        except Exception:  # noqa: BLE001 - closing a client whose scheduler is gone
            pass
        finally:
            log.setLevel(level)

    def __enter__(self) -> DaskBackend:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def check_scheduler_file(path: str) -> dict:
    """The content of a Dask scheduler file, refused at once when unusable.

    ``distributed.Client(scheduler_file=...)`` waits (without a limit) for a missing file to
    appear and fails with a traceback on a broken one: a missing, unreadable or non-JSON file,
    or one without an ``address``, is an ``InputError`` naming ``--scheduler-file``.
    """
    import json
    import os

    key = "--scheduler-file"
    if not os.path.exists(path):
        raise InputError("no such scheduler file (start the scheduler with "
                         "`dask scheduler --scheduler-file FILE`, or give --scheduler ADDRESS)",
                         source=str(path), key=key)
    if os.path.isdir(path):
        raise InputError("expected a scheduler file, got a folder", source=str(path), key=key)
    try:
        with open(path, encoding="utf-8") as fh:
            content = json.load(fh)
    except OSError as exc:
        raise InputError(f"cannot read the scheduler file ({exc.strerror or exc})",
                         source=str(path), key=key) from None
    except ValueError as exc:          # (JSONDecodeError and UnicodeDecodeError)
        raise InputError(f"expected a Dask scheduler file (JSON), but it is not valid JSON "
                         f"({exc})", source=str(path), key=key) from None
    address = content.get("address") if isinstance(content, dict) else None
    if not isinstance(address, str) or not address:
        raise InputError("expected a Dask scheduler file with an 'address' "
                         "(as written by `dask scheduler --scheduler-file`)",
                         source=str(path), key=key)
    return content
