"""formation-opt: formations, calibration and delay certification for cable-suspended payloads.

The public API is re-exported here; implementation lives in private ``_module.py`` files.
"""

from ._config import (
    Constraints,
    Controller,
    Drone,
    Payload,
    System,
    Waypoint,
    load_system,
    read_yaml,
    system_from_dict,
)
from ._crazyswarm import read_crazyswarm
from ._errors import InputError, SolverError
from ._feasibility import necessary_conditions
from ._mission import MissionResult, audit_mission, solve_mission
from ._model import (
    attachment_points,
    cable_forces,
    forces_from_offsets,
    hover_power,
    reference_offsets,
    stiffness_matrix,
    thrust_vectors,
    vertical_lower_bound,
)
from ._problem import FormationProblem, SolverOptions
from ._rotation import matrix_to_quat, matrix_to_rpy, quat_to_matrix, rpy_to_matrix, slerp
from ._solver import FormationResult, FormationSolver, solve_formation
from ._status import Status
from ._traj_options import TrajectoryOptions
from ._traj_options import parse_options as parse_trajectory_options
from ._traj_output import TrajectoryReport, write_trajectories
from ._verify import Verification, verify_formation

__version__ = "0.1.0"

__all__ = [
    "Constraints", "Controller", "Drone", "Payload", "System", "Waypoint",
    "load_system", "read_yaml", "system_from_dict",
    "InputError", "SolverError", "Status",
    "attachment_points", "cable_forces", "forces_from_offsets", "hover_power",
    "reference_offsets", "stiffness_matrix", "thrust_vectors", "vertical_lower_bound",
    "matrix_to_quat", "matrix_to_rpy", "quat_to_matrix", "rpy_to_matrix", "slerp",
    "necessary_conditions", "FormationProblem", "SolverOptions", "FormationResult",
    "FormationSolver", "solve_formation", "Verification", "verify_formation",
    "MissionResult", "audit_mission", "solve_mission",
    "TrajectoryReport", "TrajectoryOptions", "parse_trajectory_options",
    "write_trajectories", "read_crazyswarm",
    "__version__",
]
