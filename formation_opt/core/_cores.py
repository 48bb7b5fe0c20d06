"""How many processes a local pool should use: the cores this process may run on."""

from __future__ import annotations

import os


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the platform has one, so a
    ``taskset`` or a batch system's CPU set counts, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def cap_workers(workers: int, key: str) -> tuple[int, str | None]:
    """``workers`` local processes capped at :func:`usable_cores` (0 means every core).

    Returns
    -------
    count : int
        The processes to start.
    note : str or None
        Why the request was lowered, naming ``key`` (the option), or None when it was not.
    """
    cores = usable_cores()
    if workers == 0:
        return cores, None
    if workers > cores:
        return cores, (f"{key} {workers}: this machine lets the run use {cores} "
                       f"core{'s' if cores > 1 else ''}, so {cores} worker"
                       f"{'s' if cores > 1 else ''} (more would only share them)")
    return workers, None
