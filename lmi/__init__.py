"""Gain certification with communication delay (seed chapter 7).

Condition 7.16 (Theorem 5), the normalised Theorem 4 LMI with a numpy-verified certificate,
the exact answer (rightmost characteristic roots, exact delay margin) beside it, sweeps, and the
``formation-opt certify`` report. Implementation lives in private ``_module.py`` files.
"""

from ._appendix_b import appendix_b_P
from ._bessel_legendre import (
    BesselLegendreProblem,
    best_method,
    make_problem,
    parse_method,
    phi_matrix,
    verify_bessel_legendre,
)
from ._certify import Certification, certify
from ._cli import check_alpha_times_delay, check_delay_alpha_ki, ki_note, run_certify
from ._condition import Condition716, condition_716
from ._exact import DelayMargin, Roots, characteristic_roots, delay_margin, rightmost_root
from ._matrices import (
    DelaySystem,
    Gains,
    delay_matrices,
    delay_system,
    gains_from_system,
    integral_delay_matrices,
    make_gains,
)
from ._multidelay import MultiDelayRoots, multi_delay_margin, multi_delay_roots
from ._simulate import decay_rate, simulate
from ._solve import BlockLmiResult, LmiProblem, lmi_delay_margin, lmi_max_alpha
from ._structure import Block, Decomposition, decompose
from ._theorem4 import (
    NORMALISED_LMI_STATUS,
    CertificateCheck,
    LmiResult,
    s_star,
    solve_theorem4,
    verify_certificate,
)
from ._threads import single_blas_thread
from ._whole_system import (
    DEFAULT_INERTIA_NOTE,
    WholeSystem,
    integral_gains,
    linearise,
    lumped_inertia,
)

__all__ = [
    "Gains", "DelaySystem", "make_gains", "gains_from_system", "delay_matrices", "delay_system",
    "integral_delay_matrices",
    "Condition716", "condition_716",
    "s_star", "solve_theorem4", "verify_certificate", "LmiResult", "CertificateCheck",
    "NORMALISED_LMI_STATUS",
    "Block", "Decomposition", "decompose",
    "LmiProblem", "BlockLmiResult", "lmi_delay_margin", "lmi_max_alpha",
    "Roots", "DelayMargin", "characteristic_roots", "rightmost_root", "delay_margin",
    "simulate", "decay_rate",
    "Certification", "certify", "appendix_b_P",
    "BesselLegendreProblem", "make_problem", "parse_method", "best_method", "phi_matrix",
    "verify_bessel_legendre",
    "MultiDelayRoots", "multi_delay_roots", "multi_delay_margin",
    "WholeSystem", "linearise", "lumped_inertia", "integral_gains", "DEFAULT_INERTIA_NOTE",
    "single_blas_thread", "run_certify", "check_delay_alpha_ki", "check_alpha_times_delay", "ki_note",
]


def __getattr__(name: str):
    if name == "Verification":  # renamed: formation_opt had a class of the same name
        import warnings

        warnings.warn("lmi.Verification is deprecated; use lmi.CertificateCheck",
                      DeprecationWarning, stacklevel=2)
        return CertificateCheck
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
