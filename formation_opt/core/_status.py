"""One result vocabulary for the whole toolkit, and explicit maps from each backend's statuses.

Every result object (formation, mission, trajectory report, calibration, certification, LMI
solve, and every check object) carries the same three fixed fields, scipy.optimize style:

``success`` : bool
    The question was answered *yes* and the answer was verified independently.
``status`` : :class:`Status`
    One member of the one enum below (JSON: its string value).
``message`` : str
    One human-readable sentence: what was found, or what failed and why.

``success`` is always ``status.success``. An aggregate result (a mission, a certification)
takes the status of its first failing part. Backend statuses are mapped here, once; an unknown
backend status raises :class:`~formation_opt.core.SolverError` instead of being guessed.
"""

from __future__ import annotations

import warnings
from enum import Enum

from ._errors import SolverError


class Status(str, Enum):
    """Toolkit-wide outcome of a solve, a check or an estimate.

    Successful (``status.success`` is True):

    - ``OPTIMAL``: an optimisation (formation NLP, LMI margin, least-squares calibration)
      converged and its answer was independently verified.
    - ``OPTIMAL_INACCURATE``: converged to reduced accuracy; still verified.
    - ``VERIFIED``: a check passed (formation check, certificate check, condition 7.16, the
      trajectory's dense check) or a composite verdict holds (a certification).

    Unsuccessful, a well-formed "no" (exit status 1 in the commands):

    - ``INFEASIBLE``: the question's answer is no (no formation meets the constraints; the
      Theorem 4 LMI has no certificate: its optimal margin is ``t* <= 0``).
    - ``VERIFICATION_FAILED``: a check failed (a solver claimed success but the numpy check of
      the physics or of the certificate failed; the gains break condition 7.16; the dense
      check of a trajectory found violations).
    - ``UNOBSERVABLE``: the data cannot determine the answer (calibration: the centre of mass
      along gravity, or an undefined attachment frame).
    - ``INSUFFICIENT_DATA``: too little usable data to answer (calibration: no steady state, no
      frames with taut cables, cable forces that do not hold the payload up).
    - ``UPSTREAM_FAILED``: nothing was computed because an input stage failed (the trajectory
      of a mission with a failed waypoint).

    Unsuccessful, the solver did not answer:

    - ``NOT_CONVERGED``: iteration or time limit, restoration failure.
    - ``NUMERICAL_ERROR``: NaN/inf or backend numerical trouble, including a backend that
      declares a problem infeasible although it is feasible by construction (the normalised
      Theorem 4 LMI).
    - ``SOLVER_ERROR``: the backend crashed or was misused.
    """

    OPTIMAL = "optimal"
    OPTIMAL_INACCURATE = "optimal_inaccurate"
    VERIFIED = "verified"
    INFEASIBLE = "infeasible"
    VERIFICATION_FAILED = "verification_failed"
    UNOBSERVABLE = "unobservable"
    INSUFFICIENT_DATA = "insufficient_data"
    UPSTREAM_FAILED = "upstream_failed"
    NOT_CONVERGED = "not_converged"
    NUMERICAL_ERROR = "numerical_error"
    SOLVER_ERROR = "solver_error"

    @property
    def success(self) -> bool:
        """True for ``OPTIMAL``, ``OPTIMAL_INACCURATE`` and ``VERIFIED``."""
        return self in _SUCCESS


_SUCCESS = frozenset({Status.OPTIMAL, Status.OPTIMAL_INACCURATE, Status.VERIFIED})


def check_status(passed: bool) -> Status:
    """The status of a check object: ``VERIFIED`` or ``VERIFICATION_FAILED``."""
    return Status.VERIFIED if passed else Status.VERIFICATION_FAILED


def deprecated_alias(new: str, old: str) -> property:
    """A read-only property ``old`` that warns and returns attribute ``new``.

    For result fields renamed to the common vocabulary (``certified``, ``passed``, ``ok``,
    ``complete`` -> ``success``); kept for one version.
    """
    def get(self):
        warnings.warn(f"{type(self).__name__}.{old} is deprecated; use .{new}",
                      DeprecationWarning, stacklevel=2)
        return getattr(self, new)

    return property(get, doc=f"Deprecated alias of ``{new}`` (kept for one version).")


# IPOPT return_status strings as reported by CasADi's nlpsol stats()["return_status"].
IPOPT_STATUS: dict[str, Status] = {
    "Solve_Succeeded": Status.OPTIMAL,
    "Solved_To_Acceptable_Level": Status.OPTIMAL_INACCURATE,
    "Feasible_Point_Found": Status.OPTIMAL_INACCURATE,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
    "Search_Direction_Becomes_Too_Small": Status.NOT_CONVERGED,
    "Diverging_Iterates": Status.NOT_CONVERGED,
    "User_Requested_Stop": Status.NOT_CONVERGED,
    "Maximum_Iterations_Exceeded": Status.NOT_CONVERGED,
    "Maximum_CpuTime_Exceeded": Status.NOT_CONVERGED,
    "Maximum_WallTime_Exceeded": Status.NOT_CONVERGED,
    "Restoration_Failed": Status.NOT_CONVERGED,
    "Error_In_Step_Computation": Status.NUMERICAL_ERROR,
    "Not_Enough_Degrees_Of_Freedom": Status.SOLVER_ERROR,
    "Invalid_Problem_Definition": Status.SOLVER_ERROR,
    "Invalid_Option": Status.SOLVER_ERROR,
    "Invalid_Number_Detected": Status.NUMERICAL_ERROR,
    "Unrecoverable_Exception": Status.SOLVER_ERROR,
    "NonIpopt_Exception_Thrown": Status.SOLVER_ERROR,
    "Insufficient_Memory": Status.SOLVER_ERROR,
    "Internal_Error": Status.SOLVER_ERROR,
}

# CasADi's sqpmethod (the SQP pass of small teams, formation.SolverOptions.nlp_solver). Only a
# success that also passes the independent verification is kept; every other status sends the
# start to IPOPT, whose status then stands, so none of these is ever a result of its own. A
# status not listed here is not an error: that start also goes to IPOPT.
SQP_STATUS: dict[str, Status] = {
    "Solve_Succeeded": Status.OPTIMAL,
    "Maximum_Iterations_Exceeded": Status.NOT_CONVERGED,
    "Search_Direction_Becomes_Too_Small": Status.NOT_CONVERGED,
    "Maximum_WallTime_Exceeded": Status.NOT_CONVERGED,
    "User_Requested_Stop": Status.NOT_CONVERGED,
    "Infeasible_Problem_Detected": Status.INFEASIBLE,
}

# cvxpy problem.status strings (Clarabel, SCS and the rest go through cvxpy's own map), for a
# problem that may really be infeasible. A problem that is feasible and bounded by
# construction maps "infeasible"/"unbounded" to NUMERICAL_ERROR instead (see
# lmi._theorem4.NORMALISED_LMI_STATUS).
CVXPY_STATUS: dict[str, Status] = {
    "optimal": Status.OPTIMAL,
    "optimal_inaccurate": Status.OPTIMAL_INACCURATE,
    "infeasible": Status.INFEASIBLE,
    "infeasible_inaccurate": Status.INFEASIBLE,
    "unbounded": Status.SOLVER_ERROR,
    "unbounded_inaccurate": Status.SOLVER_ERROR,
    "infeasible_or_unbounded": Status.INFEASIBLE,
    "user_limit": Status.NOT_CONVERGED,
    "solver_error": Status.NUMERICAL_ERROR,
}


def map_status(table: dict, backend_status: object, backend: str) -> Status:
    """Map a backend status through ``table``; unknown statuses raise SolverError."""
    try:
        return table[backend_status]
    except KeyError:
        raise SolverError(f"{backend} returned an unknown status {backend_status!r}") from None
