"""The modified sliding surface's initial term (eq. 21).

The controller computes sigma = s x (eq. 5) together with s A x in one
product, and sigma* = sigma - :func:`initial_term` (eq. 21) in line: the
decay term is needed twice (in sigma* and, times alpha, in the equivalent
control of eq. 24), so it is evaluated once per step.
"""

from __future__ import annotations

import numpy as np

__all__ = ["initial_term"]


def initial_term(sigma0: np.ndarray, alpha, t: float) -> np.ndarray:
    """sigma(0) exp(-alpha t): what eq. (21) subtracts from sigma.

    ``sigma0`` has shape (N,); ``alpha`` is a scalar or of shape (N,).
    Its time derivative is -alpha times it; eq. (22) and (24) carry
    ``alpha * initial_term`` as the known drift of sigma*.
    """
    return sigma0 * np.exp(-alpha * t)
