"""formation-opt: formations, calibration and delay certification for cable-suspended payloads.

The toolkit is layered, and imports point one way::

    core  <-  model  <-  formation  <-  trajectory
                 ^
                 +------ simulation (closed loop on MuJoCo; core and model)
                 +------ calibration, lmi  (top-level packages; core and model only)

The public API is re-exported here lazily: ``import formation_opt`` loads nothing heavy, and
``formation_opt.FormationSolver`` imports CasADi only when first used.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "core": ("InputError", "SolverError", "Status"),
    "model": ("Constraints", "Controller", "Drone", "Payload", "System", "Waypoint",
              "load_system", "read_yaml", "system_from_dict",
              "attachment_points", "cable_forces", "forces_from_offsets", "hover_power",
              "reference_offsets", "stiffness_matrix", "thrust_vectors", "vertical_lower_bound",
              "matrix_to_quat", "matrix_to_rpy", "quat_to_matrix", "rpy_to_matrix", "slerp"),
    "formation": ("necessary_conditions", "FormationProblem", "SolverOptions", "FormationResult",
                  "FormationSolver", "solve_formation", "FormationCheck", "verify_formation",
                  "MissionResult", "audit_mission", "solve_mission", "with_formations"),
    "trajectory": ("TrajectoryReport", "TrajectoryOptions", "write_trajectories",
                   "read_crazyswarm"),
    "simulation": ("SimOptions", "SimReport", "simulate", "load_references", "hold_references"),
}
_ALIASES = {"parse_trajectory_options": ("trajectory", "parse_options"),
            "Verification": ("formation", "Verification")}  # deprecated: FormationCheck
_WHERE = {name: (sub, name) for sub, names in _EXPORTS.items() for name in names} | _ALIASES

__all__ = sorted(set(_WHERE) - {"Verification"}) + ["__version__"]


def __getattr__(name: str):
    try:
        sub, attr = _WHERE[name]
    except KeyError:
        raise AttributeError(f"module 'formation_opt' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f".{sub}", __name__), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


def data_path(name: str):
    """Path of a bundled example file (``point_mass_ch8.yaml``, ``calib_example_log.csv``, ...).

    The examples ship inside the package (``formation_opt/data``), so this works from a checkout
    and from an installed wheel alike; the repository's top-level ``data/`` is the same folder.
    """
    from .model import bundled_folder

    path = bundled_folder() / name
    if not path.is_file():
        from .core import InputError

        raise InputError("no bundled example of that name", source=str(path))
    return path
