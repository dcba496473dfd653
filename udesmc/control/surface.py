"""Sliding variables (eq. 5 and 21).

All functions act on a leading batch axis: ``x`` has shape (N, n).
"""

from __future__ import annotations

import numpy as np


def sliding_variable(s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Conventional sliding variable sigma = s x (eq. 5), shape (N,)."""
    return x @ s


def initial_term(sigma0: np.ndarray, alpha, t: float) -> np.ndarray:
    """sigma(0) exp(-alpha t): what eq. (21) subtracts from sigma.

    Its time derivative is -alpha times it; eq. (22) and (24) carry
    ``alpha * initial_term`` as the known drift of sigma*.
    """
    return sigma0 * np.exp(-alpha * t)


def modified_sliding_variable(sigma: np.ndarray, sigma0: np.ndarray, alpha, t: float) -> np.ndarray:
    """Modified sliding variable sigma* = sigma - sigma(0) exp(-alpha t) (eq. 21).

    sigma*(0) = 0 for any initial state, and sigma* -> sigma as t -> infinity.
    """
    return sigma - initial_term(sigma0, alpha, t)
