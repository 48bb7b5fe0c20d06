"""The P matrix published in seed appendix B (eqs. B.1-B.4), transcribed digit for digit.

The seed prints ``P = [[P11, P12], [P12, P22]]``, which is not symmetric; it is read here as
``P = [[P11, P12], [P12^T, P22]]`` (its eigenvalues then match the printed list). The seed says
it satisfies Theorem 4 with ``alpha = 1``, ``Q = I_18`` and ``T = 0.04`` for the chapter 7 gains.
"""

from __future__ import annotations

import numpy as np

_P11 = """
0.644 0 0 0.061 0 0 0.001 0 0
0 0.6948 0 0 0.0833 0 0 0.0225 0
0 0 0.713 0 0 0.0672 0 0 0.018
0.061 0 0 0.035 0 0 0.0125 0 0
0 0.0833 0 0 0.0518 0 0 0.0229 0
0 0 0.0672 0 0 0.0425 0 0 0.0149
0.001 0 0 0.0125 0 0 0.6446 0 0
0 0.0225 0 0 0.0229 0 0 0.6948 0
0 0 0.0180 0 0 0.0149 0 0 0.7137
"""
_P12 = """
0.0125 0 0 0.001 0 0 0.0125 0 0
0 0.0229 0 0 0.0225 0 0 0.0229 0
0 0 0.0149 0 0 0.018 0 0 0.0149
0.0061 0 0 0.0125 0 0 0.0061 0 0
0 0.0144 0 0 0.0229 0 0 0.0144 0
0 0 0.0096 0 0 0.0149 0 0 0.0096
0.0610 0 0 0.001 0 0 0.0125 0 0
0 0.0833 0 0 0.0225 0 0 0.0229 0
0 0 0.0672 0 0 0.018 0 0 0.0149
"""
_P22 = """
0.0350 0 0 0.0125 0 0 0.0061 0 0
0 0.0518 0 0 0.0229 0 0 0.0144 0
0 0 0.0425 0 0 0.0149 0 0 0.0096
0.0125 0 0 0.6446 0 0 0.0610 0 0
0 0.0229 0 0 0.6948 0 0 0.0833 0
0 0 0.0149 0 0 0.7137 0 0 0.0672
0.0061 0 0 0.0610 0 0 0.0350 0 0
0 0.0144 0 0 0.0833 0 0 0.0518 0
0 0 0.0096 0 0 0.0672 0 0 0.0425
"""

#: The eigenvalues the seed prints for its P (appendix B).
PRINTED_EIGENVALUES = np.array([0.0251, 0.0251, 0.0288, 0.0288, 0.0317, 0.0317, 0.0351, 0.0484,
                                0.0563, 0.6473, 0.6473, 0.6587, 0.6779, 0.6779, 0.6998, 0.6998,
                                0.7631, 0.7642])


def _parse(text: str) -> np.ndarray:
    return np.array([[float(v) for v in row.split()] for row in text.strip().splitlines()])


def appendix_b_P() -> np.ndarray:
    """Appendix B's P as ``[[P11, P12], [P12^T, P22]]``, shape (18, 18), state order of eq. 7.22."""
    P11, P12, P22 = _parse(_P11), _parse(_P12), _parse(_P22)
    return np.block([[P11, P12], [P12.T, P22]])
