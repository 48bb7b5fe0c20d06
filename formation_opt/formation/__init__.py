"""Formation: the minimum-power formation for one payload pose, and for every waypoint.

It owns *what* is solved (``FormationProblem``, the corrected eq. 8.3 as a frozen description),
*how* it is discretised into a CasADi NLP (``_nlp``), *which* solver runs it (``FormationSolver``
with IPOPT, warm starts and multistart; ``solve_mission`` over the waypoints), the independent
numpy verifier of every answer (``verify_formation``), the cheap necessary conditions that
diagnose infeasible requests, and the formation outputs (CSV, JSON, figure). It imports ``core``
and ``model``.
"""

from ._clearance import (
    checked_pairs,
    clearances,
    point_segment_distance,
    point_segment_param,
    segment_segment_distance,
    segment_segment_params,
)
from ._dynamic import Motion, inertia_matrix, inertial_moment, payload_inertia
from ._feasibility import necessary_conditions
from ._margins import WARN_FRACTION, margin_line, margin_summary
from ._mission import MissionResult, audit_mission, solve_mission, with_formations
from ._output import stage_formations_figure, terminal_summary, write_outputs
from ._plot import SMALL_TEAM, drone_colorbar, drone_colors, equal_aspect_3d
from ._problem import FormationProblem, SolverOptions
from ._solver import FormationResult, FormationSolver, solve_formation
from ._verify import FormationCheck, verify_formation

__all__ = [
    "Motion", "inertia_matrix", "inertial_moment", "payload_inertia",
    "necessary_conditions", "MissionResult", "audit_mission", "solve_mission", "with_formations",
    "FormationProblem", "SolverOptions", "FormationResult", "FormationSolver", "solve_formation",
    "FormationCheck", "verify_formation", "write_outputs", "stage_formations_figure", "terminal_summary",
    "equal_aspect_3d", "SMALL_TEAM", "drone_colors", "drone_colorbar", "WARN_FRACTION", "margin_line", "margin_summary", "checked_pairs",
    "clearances", "point_segment_distance", "segment_segment_distance", "point_segment_param",
    "segment_segment_params",
]


def __getattr__(name: str):
    if name == "Verification":  # renamed: lmi had a class of the same name
        import warnings

        warnings.warn("formation_opt.Verification is deprecated; use FormationCheck",
                      DeprecationWarning, stacklevel=2)
        return FormationCheck
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
