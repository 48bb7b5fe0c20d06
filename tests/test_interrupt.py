"""Ctrl-C stops a long solve. CasADi catches the ``KeyboardInterrupt`` of a Ctrl-C inside IPOPT
and only ends that one solve (status ``NonIpopt_Exception_Thrown``), so a large team's
multistart used to go on with its next start: a 100-drone ``formation-opt solve`` ran on for
minutes after three Ctrl-C."""

import os
import signal
import threading

import numpy as np
import pytest

import formation_opt as fo
from conftest import ring_team_data


@pytest.fixture(autouse=True)
def python_sigint_handler():
    """Python's own Ctrl-C handler for each test, whatever the suite was started under (a
    command started in the background by a non-interactive shell inherits SIGINT ignored, and
    Python then keeps it ignored: no Ctrl-C reaches it, and none is expected to)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_ctrl_c_inside_ipopt_stops_the_multistart():
    system = fo.system_from_dict(ring_team_data(16), source="ring16.yaml")
    sol = fo.FormationSolver(system, fo.SolverOptions(seed=0))
    runs = []

    def on_solve():
        runs.append(1)
        if len(runs) == 1:     # a few ms into the next IPOPT run (each takes tens of ms here)
            threading.Timer(0.005, os.kill, (os.getpid(), signal.SIGINT)).start()

    sol.on_solve = on_solve
    with pytest.raises(KeyboardInterrupt):
        sol.solve(np.array([0.0, 0.0, 1.5]), starts=64)
    assert len(runs) < 32                       # before: all 64 starts (and no exception)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler   # handler restored


def test_ctrl_c_with_a_process_pool_stops_it_without_worker_tracebacks(capfd):
    """Ctrl-C reaches the workers of ``workers=2`` too (a terminal signals the whole process
    group): they ignore it, and the parent stops them. Before, an idle worker (the pool stays
    up while ``solve`` computes the trajectory) died printing a KeyboardInterrupt traceback."""
    import time

    system = fo.system_from_dict(ring_team_data(20), source="ring20.yaml")
    sol = fo.FormationSolver(system, fo.SolverOptions(seed=0, workers=2, progress=False))

    def ctrl_c(parent: bool = True):      # what a terminal does: every process of the group
        procs = list((sol._pool._ex._processes or {}).values())
        for p in procs:
            os.kill(p.pid, signal.SIGINT)
        if parent:
            os.kill(os.getpid(), signal.SIGINT)
        return procs

    try:
        assert sol.solve(np.array([0.0, 0.0, 1.5]), starts=4).success
        procs = ctrl_c(parent=False)              # the pool is idle now
        time.sleep(0.5)
        assert procs and all(p.is_alive() for p in procs)
        timer = threading.Timer(0.3, ctrl_c)     # and now during a multistart
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            sol.solve(np.array([0.5, 0.0, 1.5]), starts=64)
        timer.cancel()
    finally:
        sol.close()
    assert "Traceback" not in capfd.readouterr().err


def test_sigterm_stops_solve_and_leaves_the_folder_as_it_was(tmp_path):
    """SIGTERM (``timeout``, SLURM's time limit) used to end the process at once: the output
    folder kept a staging folder and the lock file. Now the run stops like Ctrl-C: exit 143,
    "terminated", the folder exactly as before."""
    import subprocess
    import sys
    import time

    import yaml

    from conftest import ROOT

    d = ring_team_data(30)
    d["mission"] = {"waypoints": [{"t": 0.0, "position": [0.0, 0.0, 1.5]}]}
    mission = tmp_path / "ring30.yaml"
    mission.write_text(yaml.safe_dump(d))
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, str(ROOT / "cli.py"), "solve", str(mission), "-o",
                             str(out), "--no-plot", "--quiet"], stderr=subprocess.PIPE, text=True,
                            env=env)
    time.sleep(3.0)                      # (a 30-drone multistart takes tens of seconds)
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143, err[-500:]
    assert "terminated" in err and "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]     # no staging, no lock
