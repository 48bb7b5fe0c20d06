"""Running a study: tasks, resumable parts, consolidation into Parquet and a summary.

A study folder holds ``study.json`` (what was asked, with its fingerprint), ``parts/`` (one
Parquet file per finished task, written atomically as it finishes) and, at the end,
``results.parquet``, ``summary.json`` and the figures. Interrupted and started again with the
same STUDY.yaml, a study skips every task whose part exists; a different study in the same folder
is refused unless ``fresh=True``, which clears the parts first.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import (
    InputError,
    Progress,
    Status,
    atomic_write,
    atomic_write_json,
    atomic_write_set,
    json_clean,
)
from ..model import check_statically_determinate, system_from_dict
from . import _evaluate
from ._cases import case_id, failure_mission, grid_mission
from ._spec import StudySpec

GRID_TASKS_PER_WORKER = 16    # grid tasks per worker: a balanced tail, little per-task overhead
GRID_MAX_CASES_PER_TASK = 64  # ... and at most this many cases lost by an interrupted task
MC_CASES_PER_TASK = 500
FINAL_FILES = ("results.parquet", "summary.json", "study.png")  # written as one set


@dataclass(frozen=True)
class StudyResult:
    """Outcome of :func:`run_study` (fixed fields, like every result of the toolkit).

    Attributes
    ----------
    success : bool
        Every task ran (individual infeasible cases are results, not failures).
    status : Status
    message : str
    kind : str
    n_tasks, n_tasks_resumed : int
        Tasks of the study, and how many were found finished in the folder.
    n_rows : int
        Rows of ``results.parquet``.
    n_failed_cases : int
        Rows whose ``success`` is false (infeasible formation, unsettled rest state...).
    elapsed_s : float
    backend : dict
    files : list of Path
    summary : dict
    """

    success: bool
    status: Status
    message: str
    kind: str
    n_tasks: int
    n_tasks_resumed: int
    n_rows: int
    n_failed_cases: int
    elapsed_s: float
    backend: dict
    files: list = field(default_factory=list)
    summary: dict = field(default_factory=dict)


def fingerprint(spec: StudySpec) -> str:
    text = json.dumps({"kind": spec.kind, "mission": spec.mission_raw, "waypoints": spec.waypoints,
                       "grid": spec.grid, "n": spec.n_cases, "seed": spec.seed,
                       "sigma": spec.sigma, "failed": spec.failed_drone, "solver": spec.solver,
                       "distance_tol": spec.distance_tol_m if spec.kind == "failure" else None},
                      sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def _nominal(spec: StudySpec):
    system, results = _evaluate.solve_waypoints(spec.mission_raw, spec.mission_source,
                                                spec.waypoints, spec.solver)
    bad = [k for k, r in results if not r.success]
    if bad:
        r = dict(results)[bad[0]]
        raise InputError(f"the nominal formation of waypoint {bad[0]} failed ({r.status.value}: "
                         f"{r.message}); a study needs a feasible nominal mission",
                         source=spec.mission_source)
    return system, results


def grid_cases_per_task(n_cases: int, n_workers: int) -> int:
    """Cases per grid task: about :data:`GRID_TASKS_PER_WORKER` tasks per worker.

    Larger tasks amortise the per-task cost (scheduling, pickling, one Parquet part each: it was
    500 tasks of 2 cases for 1,000 cases); enough of them per worker keeps the last ones from
    leaving a worker idle. At most :data:`GRID_MAX_CASES_PER_TASK`.
    """
    per = math.ceil(max(n_cases, 1) / (max(n_workers, 1) * GRID_TASKS_PER_WORKER))
    return max(1, min(GRID_MAX_CASES_PER_TASK, per))


def build_tasks(spec: StudySpec, n_workers: int = 1, done: frozenset = frozenset()) -> tuple:
    """``(task function, [args...], [task keys], [cases per task])`` of a study.

    Grid studies: only the cases whose ``case_id`` is not in ``done`` (found in the folder's
    parts), split for ``n_workers`` workers (:func:`grid_cases_per_task`). A task takes every
    ``n_tasks``-th remaining case (strided: expensive and cheap regions of the grid are shared
    between tasks); the results do not depend on the split (each case is solved on its own, and
    the consolidated table is in grid order). Other kinds: every task, keyed by its cases.
    """
    fn, tasks, keys, sizes = None, [], [], []
    if spec.kind == "grid":
        fn = _evaluate.grid_task
        todo = [p for p in spec.grid_points() if case_id(p) not in done]
        n_tasks = math.ceil(len(todo) / grid_cases_per_task(len(todo), n_workers))
        for a in range(n_tasks):
            chunk = todo[a::n_tasks]
            cases = [(case_id(p), p) for p in chunk]
            tasks.append(([grid_mission(spec, p) for p in chunk], spec.mission_source,
                          spec.waypoints, spec.solver, cases))
            keys.append(case_id({"grid": [c for c, _ in cases]}))
            sizes.append(len(chunk))
    elif spec.kind == "monte_carlo":
        fn = _evaluate.monte_carlo_task
        # (forward statics of every case: refused before the nominal formations are solved)
        check_statically_determinate(system_from_dict(spec.mission_raw, spec.mission_source))
        system, results = _nominal(spec)
        nominal = [(k, r.references_m, system.waypoints[k].position_m, system.waypoints[k].rotation,
                    r.positions_m, r.tensions_n) for k, r in results]
        for a in range(0, spec.n_cases, MC_CASES_PER_TASK):
            cases = np.arange(a, min(a + MC_CASES_PER_TASK, spec.n_cases))
            tasks.append((spec.mission_raw, spec.mission_source, nominal, spec.sigma, spec.seed,
                          cases))
            keys.append(f"mc-{a:07d}")
            sizes.append(len(cases))
    else:
        fn = _evaluate.failure_task
        system, results = _nominal(spec)
        before = [(k, r.references_m, system.waypoints[k].position_m,
                   system.waypoints[k].rotation, r.cost_w) for k, r in results]
        for i in range(system.n):
            m_k, m_L = system.masses_kg[i], system.payload.mass_kg
            shift = (m_k * system.payload.attachments_m[i] / (m_L + m_k)
                     if spec.failed_drone == "hangs" else np.zeros(3))
            tasks.append((failure_mission(spec, i), spec.mission_source, spec.waypoints,
                          spec.solver, i, system.names[i], before, shift, spec.distance_tol_m))
            keys.append(f"fail-{i:04d}")
            sizes.append(1)
    return fn, tasks, keys, sizes


def _grid_cases_done(found: list[Path]) -> frozenset:
    """``case_id``s held by the finished parts of a grid study (only that column is read)."""
    import pyarrow.parquet as pq

    done: set[str] = set()
    for p in found:
        done.update(pq.read_table(p, columns=["case_id"]).column("case_id").to_pylist())
    return frozenset(done)


def _write_part(path: Path, rows: list[dict]) -> None:
    import pandas as pd

    atomic_write(path, lambda tmp: pd.DataFrame(rows).to_parquet(tmp, index=False))


def prepare_folder(spec: StudySpec, outdir: Path, fresh: bool) -> Path:
    """Make ``outdir`` hold this study (refusing another study's parts unless ``fresh``)."""
    parts = outdir / "parts"
    meta = outdir / "study.json"
    fp = fingerprint(spec)
    if meta.exists() and not fresh:
        try:
            old = json.loads(meta.read_text())
        except (OSError, ValueError):
            old = {}
        if old.get("fingerprint") != fp:
            raise InputError("this folder holds another study's results; use a new folder or "
                             "--fresh to discard them", source=str(outdir), key="-o/--outdir")
    if fresh:   # the earlier study's parts and outputs: none of them describes this one
        # (only the part files a study writes: anything else a user put there stays)
        for f in parts.glob("*.parquet") if parts.is_dir() else ():
            f.unlink(missing_ok=True)
        for name in FINAL_FILES:
            (outdir / name).unlink(missing_ok=True)
    parts.mkdir(parents=True, exist_ok=True)
    atomic_write_json(meta, {"fingerprint": fp, "kind": spec.kind, "study": spec.source,
                             "mission": spec.mission_source, "n_cases": spec.n_cases})
    return parts


def run_study(spec: StudySpec, outdir: str | Path, backend, *, fresh: bool = False,
              progress: bool = True, plot: bool = True) -> StudyResult:
    """Run (or resume) a study into ``outdir`` on ``backend`` (see ``_backend``)."""
    from ._report import consolidate

    t0 = time.perf_counter()
    outdir = Path(outdir)
    parts = prepare_folder(spec, outdir, fresh)
    if spec.kind == "grid":                   # resumed by case: any earlier split is fine
        found = sorted(parts.glob("*.parquet"))
        done = _grid_cases_done(found)
        fn, tasks, keys, sizes = build_tasks(spec, backend.n_workers(), done)
        todo, resumed = list(range(len(tasks))), len(found)
        n_done = spec.n_cases - sum(sizes)
        tasks_all = resumed + len(tasks)
    else:
        fn, tasks, keys, sizes = build_tasks(spec)
        todo = [i for i, k in enumerate(keys) if not (parts / f"{k}.parquet").exists()]
        resumed = len(tasks) - len(todo)
        n_done = sum(sizes) - sum(sizes[i] for i in todo)
        tasks_all = len(tasks)
    bar = Progress("study", n_done + sum(sizes[i] for i in todo), enabled=progress,
                   unit="cases", initial=n_done)
    try:
        for j, rows in backend.run(fn, [tasks[i] for i in todo]):
            i = todo[j]
            _write_part(parts / f"{keys[i]}.parquet", rows)
            failed = sum(1 for r in rows if not r.get("success", r.get("holdable", True)))
            bar.update(sizes[i], failed)
    finally:
        bar.close()
    part_files = (sorted(parts.glob("*.parquet")) if spec.kind == "grid"
                  else [parts / f"{k}.parquet" for k in keys])
    blobs, summary, n_rows, n_failed = consolidate(spec, part_files, plot=plot)
    elapsed = time.perf_counter() - t0
    described = backend.describe()
    summary.update(elapsed_s=elapsed, backend=described, n_tasks=tasks_all,
                   n_tasks_resumed=resumed, files=[name for name, _ in blobs] + ["summary.json"])
    # every output is ready: written as one set (all of them or, on a failure, none)
    text = json.dumps(json_clean(summary), indent=2) + "\n"
    files = atomic_write_set([(outdir / name, data, "-o/--outdir") for name, data in blobs]
                             + [(outdir / "summary.json", text, "-o/--outdir")])
    msg = (f"{spec.kind} study: {n_rows} rows from {tasks_all} tasks ({resumed} resumed), "
           f"{n_failed} rows not successful, in {elapsed:.1f} s")
    return StudyResult(success=True, status=Status.OPTIMAL, message=msg, kind=spec.kind,
                       n_tasks=tasks_all, n_tasks_resumed=resumed, n_rows=n_rows,
                       n_failed_cases=n_failed, elapsed_s=elapsed, backend=described,
                       files=files, summary=summary)
