"""Simulation: the closed loop of drones, cables and payload on MuJoCo.

``formation-opt simulate`` flies the references of a ``solve`` output folder: MuJoCo
integrates the drones (point masses driven by external forces), the payload (a rigid body
with its mass and inertia) and the cables (spatial tendons with a length limit, so they go
slack), while this package runs the chapter-7 outer loop of every drone at the control rate
with the mission's gains, coupling graph and per-drone delays. It imports ``core`` and
``model``; ``mujoco``, scipy, pandas and matplotlib are imported where they are used. See
``docs/simulation.md``.
"""

from ._cli import DEFAULT_DISTANCE_TOL_M, distance_tol, simulate_outdir
from ._engine import SimOptions, SimRun, simulate
from ._mjcf import build_mjcf
from ._output import write_sim_outputs
from ._references import References, hold_references, load_references, static_hold
from ._report import SimReport, evaluate

__all__ = ["SimOptions", "SimRun", "simulate", "References", "hold_references", "static_hold",
           "load_references", "SimReport", "evaluate", "write_sim_outputs", "simulate_outdir",
           "build_mjcf", "distance_tol", "DEFAULT_DISTANCE_TOL_M"]
