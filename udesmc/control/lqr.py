"""Quanser's courseware LQR for the rotary flexible joint, as a protocol controller.

State feedback on the measured state x = [theta, alpha, theta', alpha']:

    u = -K (x - x_ref),   x_ref = [r, 0, 0, 0],

with K = R^-1 B^T P and P the stabilising solution of the continuous algebraic
Riccati equation A^T P + P A - P B R^-1 B^T P + Q = 0 on the nominal model
(``scipy.linalg.solve_continuous_are``). The weights default to Quanser's
Rotary Flexible Joint courseware (``setup_flexjoint_exp.m``: Q = diag(170, 50,
0.2, 2), R = 1). With the paper's parameter set K = [13.04, -19.31, 1.22, -0.17].

Quanser's model (``SRV02_ROTFLEX_ABCD_eqns.m``) has the same state, the same
sign of alpha (the link's deflection from the servo, counter-clockwise
positive) and the same matrices as :func:`udesmc.rig.analytic.theta_alpha_model`,
so the gain carries over without a sign change.

Reference: Quanser regulates the servo angle theta to the setpoint with alpha
-> 0. At rest alpha = 0 (no gravity, the spring unloaded), so theta = r means
that the link angle y = theta + alpha is r as well: x_ref = [r, 0, 0, 0] with r
the testbed's reference for y. The law has no integral action: a constant
disturbance voltage leaves a steady offset, and it tracks r directly (not the
reference model of Sec. 6).

Options (``[controller.options]``): ``Q`` (4 numbers: the diagonal, or a 4x4
matrix), ``R`` (a number > 0), or ``K`` (4 numbers, used as given; then Q and R
must not be set).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from udesmc import errors
from udesmc.control.protocol import ControllerContext

__all__ = ["LQR", "QUANSER_Q", "QUANSER_R", "lqr_gain", "riccati_residual"]

#: Quanser's Rotary Flexible Joint courseware weights (setup_flexjoint_exp.m)
QUANSER_Q = (170.0, 50.0, 0.2, 2.0)
QUANSER_R = 1.0


def lqr_gain(A, B, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(K, P) of the continuous-time LQR: K = R^-1 B^T P, P from ``solve_continuous_are``.

    ``B`` may be (n,) or (n, 1); ``R`` a number or (1, 1). K has shape (n,).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    try:
        P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise errors.ConfigError(
            f"LQR: Q, R give no stabilising Riccati solution ({exc}); allowed: Q >= 0 "
            "symmetric, R > 0, (A, B) stabilisable"
        ) from None
    K = np.linalg.solve(R, B.T @ P)
    return K[0], P


def riccati_residual(A, B, Q, R, P) -> float:
    """Max |A^T P + P A - P B R^-1 B^T P + Q| (0 for the exact solution)."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + np.asarray(Q, dtype=float)
    return float(np.abs(res).max())


def _weights(options, n: int) -> tuple[np.ndarray, np.ndarray]:
    Q = np.asarray(options.get("Q", QUANSER_Q if n == 4 else np.ones(n)), dtype=float)
    if Q.shape == (n,):
        Q = np.diag(Q)
    if (
        Q.shape != (n, n)
        or not np.all(np.isfinite(Q))
        or not np.allclose(Q, Q.T)
        or np.linalg.eigvalsh(0.5 * (Q + Q.T)).min() < -1e-12
    ):
        raise errors.ConfigError(
            f"controller.options.Q = {errors.fmt_value(Q)} is not allowed; allowed: {n} numbers "
            f">= 0 (the diagonal) or a symmetric positive semi-definite {n}x{n} matrix"
        )
    R = options.get("R", QUANSER_R)
    errors.positive("controller.options.R", R)
    return Q, np.array([[float(R)]])


class LQR:
    """u = -K (x - [r, 0, 0, 0]) with K from the nominal model (see the module docstring).

    Attributes
    ----------
    K : numpy.ndarray
        The gain (n,), V per state unit.
    P : numpy.ndarray or None
        The Riccati solution (None when K was given).
    signals : dict
        ``theta_ref`` (the setpoint r, rad).
    """

    _K1: float | np.ndarray  # one per run in udesmc.chatter.sweeps.LQRSweep

    def __init__(self, ctx: ControllerContext):
        A = np.asarray(ctx.A, dtype=float)
        n = A.shape[0]
        opts = dict(ctx.options or {})
        unknown = set(opts) - {"Q", "R", "K"}
        if unknown:
            raise errors.ConfigError(
                f"controller.options.{sorted(unknown)[0]} is not allowed for lqr; allowed: Q, R, K"
            )
        if "K" in opts:
            if "Q" in opts or "R" in opts:
                raise errors.ConfigError(
                    "controller.options: K together with Q or R is not allowed; allowed: either K, or Q and/or R"
                )
            self.K = errors.shape("controller.options.K", opts["K"], (n,))
            errors.finite("controller.options.K", self.K)  # returns the same (n,) array
            self.P = None
        else:
            Q, R = _weights(opts, n)
            self.K, self.P = lqr_gain(A, ctx.B, Q, R)
        self.sample_time = float(ctx.sample_time)
        self.batch = int(ctx.batch)
        self.reference = ctx.reference
        self._K1 = float(self.K[0])
        self.signals: dict[str, np.ndarray] = {}

    def reset(self) -> None:
        """Stateless: nothing to forget."""

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Return the voltage u = -K (y - [r(t), 0, 0, 0]) (N,) from the measured state ``y`` (N, 4)."""
        r = self.reference(t)
        u = -(y @ self.K)
        u += self._K1 * r  # -K (x - [r, 0, 0, 0])
        self.signals = {"theta_ref": np.array(r, dtype=float)}
        return u
