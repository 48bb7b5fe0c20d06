"""What one waypoint's solve returns (:class:`FormationResult`) and the solver's own records."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core import Status, deprecated_alias
from ._dynamic import Motion
from ._verify import FormationCheck


@dataclass(frozen=True, eq=False)
class FormationResult:
    """One waypoint's formation (scipy.optimize style: fixed fields).

    Attributes
    ----------
    success : bool
        Converged *and* independently verified (``status.success``).
    status : Status
        IPOPT's status mapped (``OPTIMAL``, ``OPTIMAL_INACCURATE``, ``INFEASIBLE``,
        ``NOT_CONVERGED``, ...); ``VERIFICATION_FAILED`` when IPOPT claimed success but
        :func:`verify_formation` did not confirm the formation.
    message : str
    position_m : ndarray, shape (3,)
        Payload position asked for.
    rotation : ndarray, shape (3, 3)
        Payload orientation asked for.
    positions_m : ndarray, shape (n, 3)
        Predicted steady-state drone positions ``q_i``.
    references_m : ndarray, shape (n, 3)
        References to command (eq. 8.2 offsets for ``pd``; ``q_i`` for ``integral``).
    tensions_n : ndarray, shape (n,)
    thrusts_n : ndarray, shape (n, 3)
        Thrust vectors ``mu_i``.
    power_w : ndarray, shape (n,)
    cost_w : float
        Total hover power ``sum xi ||mu_i||^1.5``.
    lower_bound_w : float
        All-vertical lower bound (docs/model.md).
    verification : FormationCheck or None
        The independent numpy check (None when no candidate converged).
    solve_time_s : float
        Wall time of this waypoint, all starts included.
    n_starts : int
        Starts tried (warm, fresh and multistart).
    n_iterations : int
        NLP solver iterations of the kept start.
    backend_status : str
        The NLP solver's return status of the kept start.
    nlp_solver : str
        Which solver produced the kept start: "sqpmethod" (CasADi's SQP method, verified) or
        "ipopt" (``SolverOptions.nlp_solver``).
    origin : str
        "warm", "fresh" (the one fresh start a warm start is compared with), "multistart"
        or "precheck".
    violated : list of (violation, constraint, drones)
        For failures: the constraints violated at IPOPT's least-infeasible point.
    """

    success: bool
    status: Status
    message: str
    position_m: np.ndarray
    rotation: np.ndarray
    positions_m: np.ndarray
    references_m: np.ndarray
    tensions_n: np.ndarray
    thrusts_n: np.ndarray
    power_w: np.ndarray
    cost_w: float
    lower_bound_w: float
    verification: FormationCheck | None
    solve_time_s: float
    n_starts: int
    n_iterations: int = 0
    backend_status: str = ""
    origin: str = ""
    violated: list = field(default_factory=list)
    nlp_solver: str = "ipopt"
    x: np.ndarray | None = None
    lam_g: np.ndarray | None = None
    lam_x: np.ndarray | None = None
    motion: Motion | None = None  # what a moving formation carries (None: at rest)

    starts_tried = deprecated_alias("n_starts", "starts_tried")
    iterations = deprecated_alias("n_iterations", "iterations")

    @property
    def gap(self) -> float:
        """Relative gap to the all-vertical lower bound, ``cost / bound - 1``."""
        return self.cost_w / self.lower_bound_w - 1.0 if self.lower_bound_w > 0 else float("nan")


@dataclass(frozen=True)
class _Physics:
    """Everything derived from one solution vector, computed (and verified) once."""

    positions_m: np.ndarray
    tensions_n: np.ndarray
    thrusts_n: np.ndarray
    references_m: np.ndarray
    verification: FormationCheck


@dataclass
class _Attempt:
    x: np.ndarray
    lam_g: np.ndarray
    lam_x: np.ndarray
    cost: float
    status: Status
    backend_status: str
    iterations: int
    verification: FormationCheck | None
    origin: str
    physics: _Physics | None = None
    x0: np.ndarray | None = None   # the initial point of the IPOPT run (growth re-solves)
    solver: str = "ipopt"          # "sqpmethod" when the SQP pass produced it
    nlp: object = None             # the CompiledNLP whose rows lam_g belongs to

    @property
    def good(self) -> bool:
        return self.status.success and self.verification is not None and self.verification.success
