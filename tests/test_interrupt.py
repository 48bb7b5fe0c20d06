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
    assert len(runs) < 10                       # before: all 64 starts (and no exception)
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
