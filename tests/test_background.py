"""Figures drawn in a forked child (core.BackgroundWriter / OutputSet.stage_later).

The child's files must be exactly what a serial run writes, a failing or killed child must
change nothing for the user (the writer is redone in-process, and its error, if any, is the one
a serial run raises), and an abandoned run must stop its child and leave OUTDIR as it was.
"""

import os
import signal
import time
from pathlib import Path

import pytest

import cli
from formation_opt.core import OutputSet
from formation_opt.core import _background as bg

PARENT = os.getpid()
fork_only = pytest.mark.skipif(not bg.background_enabled(), reason="no fork here")


def write_pid(path):
    Path(path).write_text(str(os.getpid()))


def fails_in_child(path):
    if os.getpid() != PARENT:
        raise RuntimeError("child failure")
    write_pid(path)


def killed_in_child(path):
    if os.getpid() != PARENT:
        os.kill(os.getpid(), signal.SIGKILL)
    write_pid(path)


def child_writes_nothing(path):
    if os.getpid() == PARENT:
        write_pid(path)


def always_fails(path):
    raise ValueError(f"cannot draw {Path(path).name}")


@fork_only
def test_child_writes_the_file_in_another_process(tmp_path):
    f = tmp_path / "a.txt"
    w = bg.BackgroundWriter(write_pid, f, paths=[f])
    assert w.forked
    w.wait()
    assert int(f.read_text()) != PARENT


@fork_only
@pytest.mark.parametrize("writer", [fails_in_child, killed_in_child, child_writes_nothing])
def test_a_failed_child_is_redone_in_this_process(tmp_path, writer):
    f = tmp_path / "a.txt"
    w = bg.BackgroundWriter(writer, f, paths=[f])
    w.wait()
    assert int(f.read_text()) == PARENT


def test_switched_off_runs_at_once_in_this_process(tmp_path, monkeypatch):
    monkeypatch.setenv(bg.ENV_SWITCH, "0")
    f = tmp_path / "a.txt"
    w = bg.BackgroundWriter(write_pid, f, paths=[f])
    assert not w.forked and int(f.read_text()) == PARENT   # before wait(): it already ran
    w.wait()


def test_an_error_reaches_the_caller_and_nothing_is_published(tmp_path):
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    (out_dir / "keep.txt").write_text("user file")
    with pytest.raises(ValueError, match="cannot draw fig.png"):
        with OutputSet(out_dir) as out:
            out.stage("data.csv").write_text("1\n")
            out.stage_later(["fig.png"], always_fails)
            out.publish()
    assert sorted(p.name for p in out_dir.iterdir()) == ["keep.txt"]


@fork_only
def test_an_abandoned_run_stops_its_child(tmp_path):
    pid_file = tmp_path / "pid"

    def slow(path):
        pid_file.write_text(str(os.getpid()))
        time.sleep(60)
        write_pid(path)

    out_dir = tmp_path / "out"
    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(out_dir) as out:
            out.stage_later(["fig.png"], slow)
            for _ in range(500):                 # until the child runs
                if pid_file.exists() and pid_file.read_text():
                    break
                time.sleep(0.01)
            raise KeyboardInterrupt
    assert time.monotonic() - t0 < 30             # (not a timing check: the child sleeps 60 s)
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid_file.read_text()), 0)     # terminated and reaped
    assert not out_dir.exists()                   # created by the run, left as it was


@fork_only
def test_solve_writes_the_same_bytes_with_and_without_the_child(tmp_path, monkeypatch):
    forked = []
    real_wait = bg.BackgroundWriter.wait

    def wait(self):
        forked.append(self.forked)
        real_wait(self)

    monkeypatch.setattr(bg.BackgroundWriter, "wait", wait)
    assert cli.main(["solve", "-o", str(tmp_path / "bg"), "--quiet"]) == 0
    assert forked == [True, True]                 # formations.png, then the trajectory figures
    monkeypatch.setenv(bg.ENV_SWITCH, "0")
    assert cli.main(["solve", "-o", str(tmp_path / "serial"), "--quiet"]) == 0
    assert forked[2:] == [False, False]

    def files(d):
        return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                      if p.is_file() and not p.name.startswith(".") and p.name != "summary.json")

    names = files(tmp_path / "bg")
    assert names == files(tmp_path / "serial")
    assert {"formations.png", "trajectory_3d.png", "trajectory_time.png", "power.png"} <= set(names)
    for rel in names:
        assert (tmp_path / "bg" / rel).read_bytes() == (tmp_path / "serial" / rel).read_bytes(), rel
