"""The verdict of a certification (:func:`lmi.certify`): condition 7.16 and the verified
certificate (:func:`_verdict`), and for ``controller.model: integral`` the drone subsystem
with its integrators judged by its exact rightmost root (:func:`_set_integral`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formation_opt.core import Status

if TYPE_CHECKING:
    from ._certify import Certification
    from ._condition import Condition716
    from ._matrices import Gains
    from ._solve import BlockLmiResult
    from ._theorem4 import CertificateCheck



def _set_integral(cert: Certification, gains: Gains, unit_mass: bool, ki: float) -> None:
    """The drone subsystem with the integrators: exact rightmost root and the verdict."""
    from ._matrices import integral_delay_matrices
    from ._multidelay import multi_delay_roots

    B1, B2 = integral_delay_matrices(gains, ki * np.asarray(gains.kp, float), unit_mass)
    r = multi_delay_roots(B1, [B2], [cert.delay_s], count=1, N0=6)
    cert.ki_per_s, cert.rightmost_integral = ki, complex(r.rightmost)
    cert.integral_converged = bool(r.converged)
    cert.message = (cert.message + f"; controller.model integral (ki = {ki:g}/s): condition "
                    "7.16 and the LMI are derived for the PD law 7.8 and certify its PD part only")
    if cert.success and not cert.rightmost_integral.real < -cert.alpha:
        cert.success, cert.status = False, Status.VERIFICATION_FAILED
        cert.message = (f"not certified: the PD part is certified, but the integral loop's "
                        f"exact decay rate (drones with integrators, ki = {ki:g}/s) "
                        f"{-cert.rightmost_integral.real:.4g} is below alpha = {cert.alpha:g}")


def _verdict(cond: Condition716, lmi: BlockLmiResult, user: CertificateCheck | None,
             h: float, alpha: float) -> tuple[bool, Status, str]:
    """``success, status, message`` of a certification (see :class:`Certification`)."""
    at = f"at delay {h:g} s and decay rate {alpha:g}"
    if not cond.success:
        return False, cond.status, f"not certified: {cond.message}"
    if lmi.success:
        return True, Status.VERIFIED, (f"certified {at}: condition 7.16 holds and the Theorem 4 "
                                       "certificate (Q free) was verified in numpy")
    if user is not None and user.success:
        return True, Status.VERIFIED, (f"certified {at}: condition 7.16 holds and the given "
                                       "certificate was verified in numpy")
    extra = "" if user is None else f"; the given certificate: {user.message}"
    return False, lmi.status, f"not certified {at}: Theorem 4 (Q free): {lmi.message}{extra}"
