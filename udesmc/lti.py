"""Linear time-invariant helpers shared by the plants, the controllers and the predictions."""

from __future__ import annotations

import numpy as np

__all__ = ["zoh"]

#: zoh()'s results by their exact inputs (A's and B's shapes and bytes, h and its type): the same inputs give the
#: same floats, and a study discretises the same models again and again (every run of a scenario its reference
#: model and its plant); the oldest entry goes first when it is full
_CACHE: dict = {}
CACHE_SIZE = 256


def zoh(A, B, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation of x' = A x + B u over a period h.

    Parameters
    ----------
    A : array (n, n)
    B : array (n,) or (n, m)
    h : float
        Hold period, s.

    Returns
    -------
    (Phi, Gamma) : arrays (n, n) and the shape of B
        x[k+1] = Phi x[k] + Gamma u[k] with u held over [k h, (k+1) h):
        Phi = e^{A h}, Gamma = int_0^h e^{A s} ds B, both from one matrix
        exponential of the augmented matrix ``[[A, B], [0, 0]] h``
        (``scipy.signal.cont2discrete``, method ``"zoh"``).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    key = (A.shape, A.tobytes(), B.shape, B.tobytes(), type(h), float(h))
    done = _CACHE.get(key)
    if done is None:
        done = _zoh(A, B, h)
        if len(_CACHE) >= CACHE_SIZE:
            del _CACHE[next(iter(_CACHE))]
        _CACHE[key] = done
    return done[0].copy(), done[1].copy()  # copies: a caller may change its arrays


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Return :func:`zoh` of float arrays A and B, computed."""
    from scipy import signal  # here: modules that the configuration layer imports use this one, and a
    # command that stops at a bad setting should not pay scipy.signal's 0.5 s import

    B2 = B[:, None] if B.ndim == 1 else B
    n, m = A.shape[0], B2.shape[1]
    phi, gam, *_ = signal.cont2discrete((A, B2, np.eye(n), np.zeros((n, m))), h, method="zoh")
    gam = np.asarray(gam)
    return np.asarray(phi), gam[:, 0] if B.ndim == 1 else gam
