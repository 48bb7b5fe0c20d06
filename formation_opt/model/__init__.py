"""Model: the system file and the physics shared by every command.

It owns the validated, frozen description of a team (``System``: drones, cables, payload,
constraints, controller gains and graph, waypoints), read from YAML with errors that name the file
and key; the static physics of the corrected equations (attachment points, cable forces, thrust
vectors, hover power, the eq. 8.2 stiffness relation between offsets and cable forces, the
all-vertical lower bound); and the rotation conventions. It imports only ``core``. See
``docs/model.md`` for the equations and conventions.
"""

from ._equilibrium import Equilibria, StaticsParams, check_statically_determinate, forward_statics
from ._examples import EXAMPLES_FOLDER, bundled_examples, bundled_file, bundled_folder, example_path
from ._inertia import check_payload_inertia, orientation_moves, requires_inertia
from ._physics import (
    E_Z,
    attachment_points,
    cable_forces,
    forces_from_offsets,
    hover_power,
    reference_offsets,
    stiffness_matrix,
    thrust_vectors,
    vertical_lower_bound,
)
from ._rotation import matrix_to_quat, matrix_to_rpy, quat_to_matrix, rpy_to_matrix, skew, slerp
from ._system import (
    CALIBRATE_DRONE_KEYS,
    CERTIFY_DRONE_KEYS,
    DEFAULT_GAIN,
    FEEDFORWARD,
    MAX_DRONES,
    MAX_NAME_LENGTH,
    MAX_WAYPOINTS,
    NAME_PATTERN,
    RANGES,
    SOLVE_DRONE_KEYS,
    Constraints,
    Controller,
    Drone,
    KeyContext,
    Payload,
    System,
    Waypoint,
    check_drone_names,
    load_system,
    number_text,
    read_yaml,
    short_repr,
    system_from_dict,
)

__all__ = [
    "Constraints", "Controller", "Drone", "Payload", "System", "Waypoint",
    "load_system", "number_text", "read_yaml", "system_from_dict", "KeyContext", "short_repr",
    "check_drone_names", "NAME_PATTERN", "MAX_NAME_LENGTH", "MAX_DRONES", "MAX_WAYPOINTS",
    "RANGES",
    "FEEDFORWARD", "DEFAULT_GAIN", "check_payload_inertia", "orientation_moves", "requires_inertia",
    "SOLVE_DRONE_KEYS", "CALIBRATE_DRONE_KEYS", "CERTIFY_DRONE_KEYS",
    "E_Z", "attachment_points", "cable_forces", "forces_from_offsets", "hover_power",
    "reference_offsets", "stiffness_matrix", "thrust_vectors", "vertical_lower_bound",
    "Equilibria", "StaticsParams", "forward_statics", "check_statically_determinate",
    "matrix_to_quat", "matrix_to_rpy", "quat_to_matrix", "rpy_to_matrix", "skew", "slerp",
    "example_path", "bundled_examples", "bundled_file", "bundled_folder", "EXAMPLES_FOLDER",
]
