"""Figures drawn in a forked child (core.BackgroundWriter / OutputSet.stage_later).

The child's files must be exactly what a serial run writes, a failing or killed child must
change nothing for the user (the writer is redone in-process, and its error, if any, is the one
a serial run raises), and an abandoned run must stop its child and leave OUTDIR as it was.
"""

import functools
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


def slow_writer(pid_file, path):
    """Says its pid, then takes a minute (the tests stop it long before); a child that is not
    stopped leaves ``<pid_file>.finished`` behind."""
    pid_file.write_text(str(os.getpid()))
    time.sleep(60)
    pid_file.with_suffix(".finished").write_text("not stopped")
    write_pid(path)


def slow_child(tmp_path):
    """``(pid file, a slow_writer that says its pid there, an output folder not yet made)``."""
    pid_file = tmp_path / "pid"
    return pid_file, functools.partial(slow_writer, pid_file), tmp_path / "out"


def wait_for_child(pid_file):
    for _ in range(500):
        if pid_file.exists() and pid_file.read_text():
            return
        time.sleep(0.01)


def assert_child_gone(pid_file, out_dir):
    """The child that said its pid in ``pid_file`` is gone and reaped, and the output folder
    the run would have made does not exist."""
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid_file.read_text()), 0)
    assert not out_dir.exists()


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
    pid_file, slow, out_dir = slow_child(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(out_dir) as out:
            out.stage_later(["fig.png"], slow)
            wait_for_child(pid_file)             # until the child runs
            raise KeyboardInterrupt
    assert_child_gone(pid_file, out_dir)          # created by the run, left as it was
    assert not pid_file.with_suffix(".finished").exists()   # stopped, not waited for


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


@fork_only
def test_an_interrupt_while_waiting_stops_the_child(tmp_path):
    pid_file, slow, out_dir = slow_child(tmp_path)
    with pytest.raises(KeyboardInterrupt):
        with OutputSet(out_dir) as out:
            out.stage_later(["fig.png"], slow)
            proc = out._pending[0]._proc
            real_join = proc.join
            calls = []

            def join(timeout=None):               # Ctrl-C arrives while publish() waits
                calls.append(timeout)
                if len(calls) == 1:
                    raise KeyboardInterrupt
                return real_join(timeout)

            proc.join = join
            wait_for_child(pid_file)             # until the child runs
            out.publish()
    assert_child_gone(pid_file, out_dir)


@fork_only
def test_the_child_does_not_hold_the_folder_lock(tmp_path):
    seen = tmp_path / "lock_fd_in_child"
    with OutputSet(tmp_path / "out") as out:
        fd = out._lock.fd

        def probe(path):
            try:
                os.fstat(fd)
                seen.write_text("open")
            except OSError:
                seen.write_text("closed")
            write_pid(path)

        out.stage_later(["fig.png"], probe)
        out.publish()
    assert seen.read_text() == "closed"


def _writer_in_a_pool_worker(path):
    w = bg.BackgroundWriter(write_pid, path, paths=[path])
    w.wait()
    return w.forked, os.getpid()


@fork_only
def test_a_daemonic_process_draws_in_process(tmp_path):
    import multiprocessing

    f = tmp_path / "a.txt"
    with multiprocessing.get_context("fork").Pool(1) as pool:   # pool workers are daemonic
        forked, pid = pool.apply(_writer_in_a_pool_worker, (f,))
    assert not forked and int(f.read_text()) == pid


@fork_only
def test_a_killed_run_leaves_no_child_behind(tmp_path):
    import subprocess
    import sys
    import textwrap

    pid_file = tmp_path / "child_pid"
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(f"""
        import os, time
        from formation_opt.core import _background as bg
        def slow(path):
            open({str(pid_file)!r}, "w").write(str(os.getpid()))
            time.sleep(60)
        w = bg.BackgroundWriter(slow, {str(tmp_path / "x")!r})
        time.sleep(60)
    """))
    run = subprocess.Popen([sys.executable, str(script)], cwd=str(Path(bg.__file__).parents[2]))
    try:
        for _ in range(1000):
            if pid_file.exists() and pid_file.read_text():
                break
            time.sleep(0.02)
        child = int(pid_file.read_text())
        run.kill()                                   # SIGKILL: no cleanup code runs
        run.wait()
        for _ in range(500):                         # the kernel sends the child SIGTERM
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.02)
        with pytest.raises(ProcessLookupError):
            os.kill(child, 0)
    finally:
        run.kill()


def hangs_in_child(path):
    if os.getpid() != PARENT:
        time.sleep(60)
    write_pid(path)


@fork_only
def test_a_hung_child_is_stopped_and_the_file_drawn_here(tmp_path):
    f = tmp_path / "a.txt"
    w = bg.BackgroundWriter(hangs_in_child, f, paths=[f], timeout_s=0.5)
    child = w._proc.pid
    w.wait()
    assert int(f.read_text()) == PARENT
    with pytest.raises(ProcessLookupError):
        os.kill(child, 0)
