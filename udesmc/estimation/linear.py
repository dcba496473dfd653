"""The sampled loop of plant, encoders, a linear estimator and a law's linear part: eigenvalues, noise, response.

Every part is a discrete state-space block at the controller's sample time h:

* plant: x_k+1 = Phi_p x_k + Gam_p (V_k + d_k) (exact ZOH of eq. 41, the matched disturbance d
  held over the sample), positions p_k = [theta, alpha];
* encoders: p_k + n_k, n_k the quantisation error taken as white noise of variance q^2/12 per
  encoder (the linear part of the chain; quantisation itself is not linear);
* estimator (:class:`~udesmc.estimation.observer.ObserverDesign`): xi_k+1 = Phi (I - M C) xi_k +
  Phi M m_k + Gam V_k, [x_hat; e_hat]_k = H (I - M C) xi_k + H M m_k, m_k = S^T (p_k + n_k);
* law (:class:`LawLinearPart`): eta_k+1 = F eta_k + G x_hat_k + G_w w_k, u_k = H eta_k + D x_hat_k +
  D_w w_k - c_e e_hat_k, with w the law's exogenous input (the reference model's z_m and r of the
  model-following form) and c_e = 1 when the estimator's e_hat enters the law, 0 when it only feeds
  x_hat; the sliding variable sigma_k = H_s eta_k + D_s x_hat_k + D_sw w_k;
* the applied voltage V_k = u_k-d (a computation delay of d samples), without the +-10 V limit.

:func:`closed_loop` returns the :class:`Loop` X_k+1 = A X_k + B_n n_k + B_w w_k + B_d d_k with its
outputs u, sigma and y = theta + alpha. The loop is stable when every eigenvalue of A is inside the
unit circle; :func:`noise_rms` is the RMS of u for white n (discrete Lyapunov equation: the sum over the
whole impulse response) and the part above a frequency (the integral of |H(e^{j w h})|^2 over the band);
:func:`response` is the loop's forced response to w and d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from udesmc.lti import zoh

__all__ = [
    "LawLinearPart",
    "Loop",
    "closed_loop",
    "exact_state",
    "largest_eigenvalue",
    "noise_rms",
    "response",
    "static_law",
]


@dataclass(frozen=True)
class LawLinearPart:
    """A law's sampled linear part (module docstring); the exogenous and sigma rows may be empty."""

    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    D: np.ndarray
    c_e: float = 0.0
    G_w: np.ndarray | None = None
    D_w: np.ndarray | None = None
    H_s: np.ndarray | None = None
    D_s: np.ndarray | None = None
    D_sw: np.ndarray | None = None

    @property
    def n_w(self) -> int:
        """The number of exogenous inputs (0 without)."""
        return 0 if self.D_w is None else len(self.D_w)


def static_law(D, c_e: float = 0.0) -> LawLinearPart:
    """Return a law without state: u = D x_hat - c_e e_hat."""
    return LawLinearPart(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), np.asarray(D, dtype=float), c_e)


@dataclass(frozen=True)
class Loop:
    """X_k+1 = A X_k + B_n n_k + B_w w_k + B_d d_k; each output o_k = c[o] X_k + dn[o] n_k + dw[o] w_k."""

    A: np.ndarray
    B_n: np.ndarray
    B_w: np.ndarray
    B_d: np.ndarray
    c: dict = field(default_factory=dict)
    dn: dict = field(default_factory=dict)
    dw: dict = field(default_factory=dict)


def closed_loop(A, B, h: float, design, select, law: LawLinearPart, delay: int = 0) -> Loop:
    """Return the sampled :class:`Loop` (module docstring) for the plant (A, B) of eq. (41).

    ``select`` (2, n_m) forms the estimator's measurement m = select^T ([theta, alpha] + n) (the ESO's
    y = theta + alpha: [[1], [1]]; the Kalman filter's both encoders: the identity); (4, n_m) takes it
    from the whole state (:func:`exact_state`: the law on the true state, n on all four).
    """
    Pp, Gp = zoh(np.asarray(A, float), np.asarray(B, float).reshape(4), h)
    Gp = np.asarray(Gp).reshape(4)
    S = np.asarray(select, dtype=float)
    ns = S.shape[0]
    Cm = S.T @ np.eye(4)[:ns]  # m = Cm x (+ S^T n)
    n_e, n_l, n_d, n_w = design.Phi.shape[0], law.F.shape[0], int(delay), law.n_w
    Hout = np.vstack([design.to_x.T, design.to_e[None, :]])  # [x_hat; e_hat] from the estimator's state
    IMC = np.eye(n_e) - design.M @ design.C
    Ho, Do = Hout @ IMC, Hout @ design.M  # [x_hat; e_hat] = Ho xi + Do m
    N = 4 + n_e + n_l + n_d
    ix, ie, il = slice(0, 4), slice(4, 4 + n_e), slice(4 + n_e, 4 + n_e + n_l)
    # x_hat (and e_hat) as rows on X and n
    xe_X = np.zeros((5, N))
    xe_X[:, ix], xe_X[:, ie] = Do @ Cm, Ho
    xe_n = Do @ S.T  # (5, 2)

    def law_row(D, H, D_w):
        wx = np.concatenate([D, [-law.c_e if D is law.D else 0.0]])
        c = wx @ xe_X
        if n_l:
            c[il] += H
        return c, wx @ xe_n, (np.zeros(n_w) if D_w is None else np.asarray(D_w, dtype=float))

    c_u, d_u, w_u = law_row(law.D, law.H, law.D_w)
    rows_c, rows_n, rows_w = {"u": c_u}, {"u": d_u}, {"u": w_u}
    if law.D_s is not None:
        rows_c["sigma"], rows_n["sigma"], rows_w["sigma"] = law_row(law.D_s, law.H_s, law.D_sw)
    rows_c["y"] = np.zeros(N)
    rows_c["y"][:2] = 1.0
    rows_n["y"], rows_w["y"] = np.zeros(ns), np.zeros(n_w)
    # the applied voltage: u itself (d = 0) or the oldest register (registers hold u_k-1 .. u_k-d)
    if n_d:
        c_v, d_v, w_v = np.zeros(N), np.zeros(ns), np.zeros(n_w)
        c_v[N - 1] = 1.0
    else:
        c_v, d_v, w_v = c_u, d_u, w_u
    Acl, Bn, Bw, Bd = np.zeros((N, N)), np.zeros((N, ns)), np.zeros((N, n_w)), np.zeros(N)
    Acl[ix, ix] = Pp
    Acl[ix] += np.outer(Gp, c_v)
    Bn[ix], Bw[ix], Bd[ix] = np.outer(Gp, d_v), np.outer(Gp, w_v), Gp
    PM = design.Phi @ design.M
    Acl[ie, ix] = PM @ Cm
    Acl[ie, ie] = design.Phi @ IMC
    Acl[ie] += np.outer(design.Gam, c_v)
    Bn[ie] = PM @ S.T + np.outer(design.Gam, d_v)
    Bw[ie] = np.outer(design.Gam, w_v)
    if n_l:
        Acl[il] = law.G @ xe_X[:4]
        Acl[il, il] += law.F
        Bn[il] = law.G @ xe_n[:4]
        if n_w:
            Bw[il] = law.G_w
    if n_d:
        r0 = 4 + n_e + n_l
        Acl[r0], Bn[r0], Bw[r0] = c_u, d_u, w_u
        for j in range(1, n_d):
            Acl[r0 + j, r0 + j - 1] = 1.0
    return Loop(Acl, Bn, Bw, Bd, rows_c, rows_n, rows_w)


def exact_state():
    """Return (design, select) of an "estimator" that hands the law the true state: x_hat = x, e_hat = 0."""
    from udesmc.estimation.observer import ObserverDesign

    eye = np.eye(4)
    design = ObserverDesign(eye, np.zeros(4), eye, eye, eye, eye, np.zeros(4))
    return design, eye


def largest_eigenvalue(M: np.ndarray, h: float) -> dict:
    """Return the eigenvalue of largest magnitude: ``abs``, ``hz`` and ``rate``.

    ``hz`` = |angle|/(2 pi h) is its frequency, ``rate`` = ln|lambda|/h its growth (1/s; < 0 decays).
    """
    ev = np.linalg.eigvals(M)
    lam = ev[int(np.argmax(np.abs(ev)))]
    return {"abs": float(abs(lam)), "hz": float(abs(np.angle(lam)) / (2 * math.pi * h)), "rate": math.log(abs(lam)) / h}


def noise_rms(
    loop: Loop, h: float, variance: float, above_hz: float, points: int = 2000, output: str = "u", total: bool = True
) -> dict:
    """Return the RMS of u (V; or another ``output``) for white noise of ``variance`` on each encoder.

    ``total`` and the part ``above`` ``above_hz`` (``total=False``: the part above alone, without the
    Lyapunov equation that only the total needs).

    Total: sqrt(variance (c_u P c_u^T + |d_u|^2)) with P the solution of P = A P A^T + B_n B_n^T (the
    sum of the squared impulse response). Above: the band integral (1/pi) int |H|^2 dtheta over
    theta = 2 pi f h in [2 pi above_hz h, pi] (trapezoid rule on ``points`` frequencies). Infinite when
    the loop is unstable.
    """
    import scipy.linalg

    A, Bn, c_u, d_u = loop.A, loop.B_n, loop.c[output], loop.dn[output]
    if np.abs(np.linalg.eigvals(A)).max() >= 1.0:
        return {"total": math.inf, "above": math.inf} if total else {"above": math.inf}
    # a diagonal similarity that balances the rows and columns (the states span rad to V and rad/s^3):
    # the output u does not change, the Lyapunov equation becomes well conditioned
    A, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    Bn, c_u = Bn / scale[:, None], c_u * scale
    out = {}
    if total:
        P = scipy.linalg.solve_discrete_lyapunov(A, Bn @ Bn.T, method="bilinear")
        out["total"] = math.sqrt(max(float(c_u @ P @ c_u + d_u @ d_u), 0.0) * variance)
    theta = np.linspace(2 * math.pi * above_hz * h, math.pi, points)
    zI = np.exp(1j * theta)[:, None, None] * np.eye(A.shape[0])[None] - A[None]
    resp = np.linalg.solve(zI, np.broadcast_to(Bn, (points, *Bn.shape)))  # (points, N, 2)
    H = np.einsum("n,pnm->pm", c_u, resp) + d_u[None, :]
    band = float(np.trapezoid((np.abs(H) ** 2).sum(axis=1), theta) / math.pi)
    out["above"] = math.sqrt(max(band, 0.0) * variance)
    return out


def response(loop: Loop, w: np.ndarray, d: np.ndarray) -> dict:
    """Return the forced response from rest to the exogenous input ``w`` (K, n_w) and disturbance ``d`` (K,).

    Every output of the loop as a (K,) array.
    """
    K = len(d)
    X = np.zeros(loop.A.shape[0])
    out = {name: np.zeros(K) for name in loop.c}
    At, Bw = loop.A, loop.B_w
    kicks = np.multiply.outer(d, loop.B_d)  # Bd d_k of every sample (each element one product, as in the loop)
    rows = [(out[name], c, loop.dw[name]) for name, c in loop.c.items()]
    if w.shape[1]:
        for k in range(K):
            wk = w[k]
            for o, c, dw in rows:
                o[k] = c @ X + dw @ wk
            X = At @ X + Bw @ wk + kicks[k]
    else:
        for k in range(K):
            for o, c, _ in rows:
                o[k] = c @ X + 0.0
            X = At @ X + 0.0 + kicks[k]
    return out
