"""The sampled loop of plant, encoders, a linear estimator and a law's linear part: eigenvalues and noise.

Every part is a discrete state-space block at the controller's sample time h:

* plant: x_k+1 = Phi_p x_k + Gam_p V_k (exact ZOH of eq. 41), positions p_k = [theta, alpha];
* encoders: p_k + n_k, n_k the quantisation error taken as white noise of variance q^2/12 per
  encoder (the linear part of the chain; quantisation itself is not linear);
* estimator (:class:`~udesmc.estimation.observer.ObserverDesign`): xi_k+1 = Phi (I - M C) xi_k +
  Phi M m_k + Gam V_k, [x_hat; e_hat]_k = H (I - M C) xi_k + H M m_k, m_k = S^T (p_k + n_k);
* law (:class:`LawLinearPart`): eta_k+1 = F eta_k + G x_hat_k, u_k = H_l eta_k + D_l x_hat_k -
  c_e e_hat_k (c_e = 1 when the estimator's e_hat enters the law, 0 when it only feeds x_hat);
* the applied voltage V_k = u_k-d (a computation delay of d samples), without the +-10 V limit.

:func:`closed_loop` returns the loop matrix X_k+1 = A_cl X_k + B_n n_k and the command u_k =
c_u X_k + d_u n_k. The loop is stable when every eigenvalue of A_cl is inside the unit circle;
:func:`noise_rms` is the RMS of u for white n (discrete Lyapunov equation, the sum over the whole
impulse response) and the part above a frequency (the integral of |H(e^{j w h})|^2 over the band).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from udesmc.lti import zoh

__all__ = ["LawLinearPart", "closed_loop", "noise_rms", "largest_eigenvalue", "static_law"]


@dataclass(frozen=True)
class LawLinearPart:
    """A law's sampled linear part: eta_k+1 = F eta_k + G x_hat_k, u_k = H eta_k + D x_hat_k - c_e e_hat_k."""

    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    D: np.ndarray
    c_e: float = 0.0


def static_law(D, c_e: float = 0.0) -> LawLinearPart:
    """Return a law without state: u = D x_hat - c_e e_hat."""
    return LawLinearPart(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), np.asarray(D, dtype=float), c_e)


def closed_loop(A, B, h: float, design, select, law: LawLinearPart, delay: int = 0):
    """(A_cl, B_n, c_u, d_u) of the sampled loop (module docstring) for the plant (A, B) of eq. (41).

    ``select`` (2, n_m) forms the estimator's measurement m = select^T [theta, alpha] (the ESO's
    y = theta + alpha: [[1], [1]]; the Kalman filter's both encoders: the identity).
    """
    Pp, Gp = zoh(np.asarray(A, float), np.asarray(B, float).reshape(4), h)
    Gp = np.asarray(Gp).reshape(4)
    S = np.asarray(select, dtype=float)
    pos = np.eye(4)[:2]
    Cm = S.T @ pos  # m = Cm x (+ S^T n)
    n_e, n_l, n_d = design.Phi.shape[0], law.F.shape[0], int(delay)
    Hout = np.vstack([design.to_x.T, design.to_e[None, :]])  # [x_hat; e_hat] from the estimator's state
    IMC = np.eye(n_e) - design.M @ design.C
    Ho, Do = Hout @ IMC, Hout @ design.M  # output = Ho xi + Do m
    wx = np.concatenate([law.D, [-law.c_e]])  # u = wx . [x_hat; e_hat] + H eta
    N = 4 + n_e + n_l + n_d
    ix, ie, il = slice(0, 4), slice(4, 4 + n_e), slice(4 + n_e, 4 + n_e + n_l)
    # u_k = c_u X_k + d_u n_k
    c_u = np.zeros(N)
    c_u[ix] = (wx @ Do) @ Cm
    c_u[ie] = wx @ Ho
    c_u[il] = law.H
    d_u = (wx @ Do) @ S.T  # (2,)
    # the applied voltage: u itself (d = 0) or the oldest register (registers hold u_k-1 .. u_k-d)
    if n_d:
        c_v, d_v = np.zeros(N), np.zeros(2)
        c_v[4 + n_e + n_l + n_d - 1] = 1.0
    else:
        c_v, d_v = c_u, d_u
    Acl = np.zeros((N, N))
    Bn = np.zeros((N, 2))
    Acl[ix, ix] = Pp
    Acl[ix] += np.outer(Gp, c_v)
    Bn[ix] = np.outer(Gp, d_v)
    PM = design.Phi @ design.M
    Acl[ie, ix] = PM @ Cm
    Acl[ie, ie] = design.Phi @ IMC
    Acl[ie] += np.outer(design.Gam, c_v)
    Bn[ie] = PM @ S.T + np.outer(design.Gam, d_v)
    if n_l:
        x_of_X = np.zeros((4, N))  # x_hat = x_of_X X + x_of_n n
        x_of_X[:, ix] = Do[:4] @ Cm
        x_of_X[:, ie] = Ho[:4]
        Acl[il] = law.G @ x_of_X
        Acl[il, il] += law.F
        Bn[il] = law.G @ Do[:4] @ S.T
    if n_d:
        Acl[4 + n_e + n_l] = c_u
        Bn[4 + n_e + n_l] = d_u
        for j in range(1, n_d):
            Acl[4 + n_e + n_l + j, 4 + n_e + n_l + j - 1] = 1.0
    return Acl, Bn, c_u, d_u


def largest_eigenvalue(M: np.ndarray, h: float) -> dict:
    """Return the eigenvalue of largest magnitude: ``abs``, ``hz`` and ``rate``.

    ``hz`` = |angle|/(2 pi h) is its frequency, ``rate`` = ln|lambda|/h its growth (1/s; < 0 decays).
    """
    ev = np.linalg.eigvals(M)
    lam = ev[int(np.argmax(np.abs(ev)))]
    return {"abs": float(abs(lam)), "hz": float(abs(np.angle(lam)) / (2 * math.pi * h)), "rate": math.log(abs(lam)) / h}


def noise_rms(Acl, Bn, c_u, d_u, h: float, variance: float, above_hz: float, points: int = 4000) -> dict:
    """RMS of u (V) for white noise of ``variance`` on each encoder: ``total`` and ``above`` ``above_hz``.

    Total: sqrt(variance (c_u P c_u^T + |d_u|^2)) with P the solution of P = A_cl P A_cl^T + B_n B_n^T
    (the sum of the squared impulse response). Above: the band integral (1/pi) int |H|^2 dtheta
    over theta = 2 pi f h in [2 pi above_hz h, pi] (trapezoid rule on ``points`` frequencies).
    Infinite when the loop is unstable.
    """
    import scipy.linalg

    if np.abs(np.linalg.eigvals(Acl)).max() >= 1.0:
        return {"total": math.inf, "above": math.inf}
    # a diagonal similarity that balances the rows and columns (the states span rad to V and rad/s^3):
    # the output u does not change, the Lyapunov equation becomes well conditioned
    Acl, (scale, _) = scipy.linalg.matrix_balance(Acl, permute=False, separate=True)
    Bn, c_u = Bn / scale[:, None], c_u * scale
    P = scipy.linalg.solve_discrete_lyapunov(Acl, Bn @ Bn.T, method="bilinear")
    total = float(c_u @ P @ c_u + d_u @ d_u)
    theta = np.linspace(2 * math.pi * above_hz * h, math.pi, points)
    zI = np.exp(1j * theta)[:, None, None] * np.eye(Acl.shape[0])[None] - Acl[None]
    resp = np.linalg.solve(zI, np.broadcast_to(Bn, (points, *Bn.shape)))  # (points, N, 2)
    H = np.einsum("n,pnm->pm", c_u, resp) + d_u[None, :]
    band = float(np.trapezoid((np.abs(H) ** 2).sum(axis=1), theta) / math.pi)
    return {"total": math.sqrt(max(total, 0.0) * variance), "above": math.sqrt(max(band, 0.0) * variance)}
