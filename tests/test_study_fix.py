"""``formation-opt sweep`` on a Dask cluster named by address or scheduler file (the path a
user takes), refusals before anything is created, and the final outputs written as one set.

The cluster is a ``LocalCluster`` on loopback started by the test (bounded: it stops when the
``with`` block ends); the sweep runs as a separate ``python cli.py`` process that connects to it
the way a user's command connects to ``dask scheduler``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest
import yaml

import formation_opt as fo
from conftest import ROOT
from formation_opt.study import LocalBackend, load_study, run_study

G = 9.81
GRID = {"kind": "grid", "mission": "point_mass_ch8.yaml", "waypoints": [0],
        "solver": {"starts": 2, "seed": 0}, "grid": {"payload_mass": [0.3, 0.5]}}


def _cli(*args, timeout=240):
    return subprocess.run([sys.executable, str(ROOT / "cli.py"), *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def _study(tmp_path, doc=GRID):
    f = tmp_path / "grid study.yaml"
    f.write_text(yaml.safe_dump(doc))
    return f


def _check_grid_rows(folder):
    """The two cases of GRID, against the all-vertical bound derived by hand: 3 drones of
    0.67 kg (point_mass_ch8.yaml), xi = 1, each lifting a third of the total weight."""
    df = pd.read_parquet(folder / "results.parquet")
    assert list(df["payload_mass"]) == [0.3, 0.5] and df["success"].all()
    for r in df.itertuples():
        u = (3 * 0.67 + r.payload_mass) * G / 3
        assert r.lower_bound_w == pytest.approx(3 * u ** 1.5, rel=1e-12)
        assert r.cost_w >= r.lower_bound_w * (1 - 1e-9)


def test_sweep_through_scheduler_address_and_scheduler_file(tmp_path):
    distributed = pytest.importorskip("distributed")
    f = _study(tmp_path)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        sched = tmp_path / "sched.json"          # what `dask scheduler --scheduler-file` writes
        sched.write_text(json.dumps({"type": "Scheduler", "address": address}))
        runs = {"addr": ("--scheduler", address), "file": ("--scheduler-file", sched)}
        results = {k: _cli("sweep", f, "-o", tmp_path / f"study {k}", *opt, "--no-plot")
                   for k, opt in runs.items()}
    for k, r in results.items():
        out = tmp_path / f"study {k}"
        assert r.returncode == 0, r.stderr[-2000:]
        assert "Traceback" not in r.stderr and "IOLoop" not in r.stderr
        summary = json.loads((out / "summary.json").read_text())
        assert summary["backend"] == {"backend": "dask", "scheduler": address, "workers": 2}
        assert summary["n_rows"] == 2 and summary["files"] == ["results.parquet", "summary.json"]
        _check_grid_rows(out)


@pytest.mark.parametrize("content, what", [
    (None, "no such scheduler file"),
    ("{not json", "not valid JSON"),
    ('{"type": "Scheduler"}', "'address'"),
    (b"\xff\xfe\x00garbage", "not valid JSON"),
])
def test_unusable_scheduler_file_is_refused_at_once(tmp_path, content, what):
    sched = tmp_path / "sched.json"
    if isinstance(content, bytes):
        sched.write_bytes(content)
    elif content is not None:
        sched.write_text(content)
    out = tmp_path / "out"
    # (Dask itself waits for a missing file for ever: the timeout turns that into a failure)
    r = _cli("sweep", ROOT / "data" / "study_monte_carlo.yaml", "-o", out,
             "--scheduler-file", sched, timeout=60)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    assert "--scheduler-file" in r.stderr and what in r.stderr and str(sched) in r.stderr
    assert not out.exists()


@pytest.mark.parametrize("extra", [["--workers", "0"], ["--workers", "-3"],
                                   ["--scheduler", "tcp://a:1", "--scheduler-file", "x.json"],
                                   ["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"]])
def test_bad_arguments_create_no_outdir(tmp_path, extra):
    out = tmp_path / "never"
    r = _cli("sweep", _study(tmp_path), "-o", out, *extra, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert extra[0] in r.stderr
    assert not out.exists()


class _FailsAtTheEnd(LocalBackend):
    """Runs every task, then cannot describe itself (as a closed Dask client could not)."""

    ran = False

    def __init__(self):
        super().__init__(1)

    def describe(self) -> dict:
        if self.ran:
            raise RuntimeError("IOLoop is closed")
        return super().describe()

    def run(self, fn, tasks):
        yield from super().run(fn, tasks)
        self.ran = True


def test_a_failure_at_the_end_leaves_no_half_written_set(tmp_path):
    spec = load_study(_study(tmp_path))
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="IOLoop"):
        run_study(spec, out, _FailsAtTheEnd(), progress=False, plot=True)
    for name in ("results.parquet", "study.png", "summary.json"):
        assert not (out / name).exists(), name
    # one case per task (2 cases, 1 worker): both parts are kept for a resume
    assert len(list((out / "parts").glob("*.parquet"))) == 2
    # ... and the rerun resumes it and writes the whole set
    res = run_study(spec, out, LocalBackend(1), progress=False, plot=True)
    assert res.success and res.n_tasks_resumed == 2
    assert sorted(p.name for p in res.files) == ["results.parquet", "study.png", "summary.json"]
    _check_grid_rows(out)


def test_fresh_discards_the_earlier_outputs_too(tmp_path):
    spec = load_study(_study(tmp_path))
    out = tmp_path / "out"
    run_study(spec, out, LocalBackend(1), progress=False, plot=True)
    assert (out / "study.png").is_file()
    run_study(spec, out, LocalBackend(1), fresh=True, progress=False, plot=False)
    assert not (out / "study.png").exists()      # not the figure of the discarded results
    assert json.loads((out / "summary.json").read_text())["n_tasks_resumed"] == 0


def test_dask_backend_describes_itself_after_closing_its_client(tmp_path):
    distributed = pytest.importorskip("distributed")
    from formation_opt.study import DaskBackend

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with DaskBackend(scheduler=cluster.scheduler_address) as backend:
            assert list(backend.run(pow, [(2, 3), (3, 2)])) in ([(0, 8), (1, 9)], [(1, 9), (0, 8)])
            assert backend.client.status == "running"    # run() leaves the client open
        assert backend.client.status == "closed"
        assert backend.describe() == {"backend": "dask", "scheduler": cluster.scheduler_address,
                                      "workers": 1}
    with pytest.raises(fo.InputError, match="--scheduler-file"):
        DaskBackend(scheduler_file=str(tmp_path / "missing.json"))


def test_losing_the_scheduler_is_an_input_error_not_a_traceback():
    distributed = pytest.importorskip("distributed")
    import time

    from formation_opt.study import DaskBackend

    cluster = distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                       protocol="tcp", host="127.0.0.1", dashboard_address=None)
    try:
        backend = DaskBackend(scheduler=cluster.scheduler_address)
        gen = backend.run(time.sleep, [(0,), (3,)])     # (the second task: at most 3 s)
        assert next(gen) == (0, None)
        cluster.close()                                 # the scheduler goes away mid-run
        with pytest.raises(fo.InputError, match="--scheduler: lost the Dask scheduler"):
            next(gen)
        backend.close()
        assert backend.client.status == "closed"
    finally:
        cluster.close()


def _no_permission(path):
    raise PermissionError(f"[Errno 13] Permission denied: {path!r}")


def test_a_tasks_own_os_error_is_not_reported_as_a_lost_scheduler():
    """A task that fails with an OSError of its own (a worker cannot write a file) must surface
    as that error, not as "lost the Dask scheduler ... run the same command again"."""
    distributed = pytest.importorskip("distributed")
    from formation_opt.study import DaskBackend

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        with DaskBackend(scheduler=cluster.scheduler_address) as backend:
            with pytest.raises(PermissionError, match="Permission denied"):
                list(backend.run(_no_permission, [("/x",)]))


def test_fresh_keeps_files_a_study_did_not_write(tmp_path):
    """--fresh discarded the whole parts/ folder, a user's files in it too."""
    from formation_opt.study._run import prepare_folder
    from formation_opt.study._spec import load_study

    study = tmp_path / "s.yaml"
    study.write_text("kind: monte_carlo\nmission: data/rigid_plate_4.yaml\n"
                     "monte_carlo: {cases: 4, seed: 0, sigma: {cable_length_m: 0.01}}\n")
    spec = load_study(study)                   # (data/NAME resolves to the bundled example)
    out = tmp_path / "o"
    (out / "parts").mkdir(parents=True)
    (out / "parts" / "mine.txt").write_text("keep")
    (out / "parts" / "x.parquet").write_text("old part")
    prepare_folder(spec, out, fresh=True)
    assert (out / "parts" / "mine.txt").read_text() == "keep"
    assert not (out / "parts" / "x.parquet").exists()
