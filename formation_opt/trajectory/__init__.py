"""Trajectory: flyable references between the waypoints' formations.

It owns the timing law and payload pose path, the continuation through verified intermediate
formations, the polynomial fit of each drone's reference, time stretching against speed,
acceleration and thrust limits, the dense check of the result, and its export (sampled CSV,
Crazyswarm piecewise polynomials, figures). It imports ``core``, ``model`` and ``formation``.
"""

from ._crazyswarm import read_crazyswarm, safe_name, write_crazyswarm
from ._dynamic import DynamicSettings, check_dynamic_inputs, dynamic_settings
from ._options import TrajectoryOptions, parse_options
from ._output import (
    TrajectoryReport,
    planned_files,
    planned_solves,
    sample,
    stale_trajectory_outputs,
    write_trajectories,
)
from ._references import controller_matrices, largest_step_s, reference_errors

__all__ = [
    "TrajectoryOptions", "parse_options", "TrajectoryReport", "write_trajectories",
    "stale_trajectory_outputs", "planned_files", "planned_solves", "sample", "read_crazyswarm", "write_crazyswarm",
    "DynamicSettings", "dynamic_settings", "check_dynamic_inputs", "reference_errors",
    "controller_matrices", "largest_step_s",
    "safe_name",
]
