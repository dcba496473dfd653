"""Levant's arbitrary-order robust exact differentiator of the link angle y, up to y''' (n = 3).

Continuous form (Levant, "Higher-order sliding modes, differentiation and output-feedback control",
Int. J. Control 76(9/10), 2003, the paper's ref. [22]; recursive form), for a signal f = y whose
fourth derivative is bounded by L (rad/s^4):

    z0' = v0,  v0 = -l3 L^(1/4) |z0 - f|^(3/4) sgn(z0 - f) + z1
    z1' = v1,  v1 = -l2 L^(1/3) |z1 - v0|^(2/3) sgn(z1 - v0) + z2
    z2' = v2,  v2 = -l1 L^(1/2) |z2 - v1|^(1/2) sgn(z2 - v1) + z3
    z3' = -l0 L sgn(z3 - v2)

with Levant's parameters (l0, l1, l2, l3) = (1.1, 1.5, 2, 3). Without noise z_i = y^(i) after a
finite time; with samples every tau the accuracy is |z_i - y^(i)| <= mu_i L tau^(4 - i), and with
a bounded noise of size eps it is mu_i L^(i/4) eps^((4 - i)/4) (same paper, Theorem 6).

Discretisation: Livne and Levant, "Proper discretization of homogeneous differentiators",
Automatica 50(8), 2014: the Euler step of each equation plus the Taylor terms of the chain of
integrators it contains,

    z_i(k+1) = z_i(k) + tau v_i(k) + sum_{j=2}^{3-i} tau^j / j! z_{i+j}(k),

which keeps the accuracy orders above and removes the Euler step's error on signals with large
lower derivatives. The estimate of sample k is z(k), computed from the samples before it.

The differentiator knows no model and takes no input: it has no estimate of the lumped
uncertainty (a law that uses it keeps its own UDE). Its one knob is L; ``controller.observer_bandwidth``
w sets it as L = q w^4 with q the encoder resolution: the time scale (q/L)^(1/4) of the
differentiator's homogeneous dynamics at the noise level q is then 1/w (:mod:`udesmc.estimation.rule`).
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import errors, jit

__all__ = ["LAMBDAS", "LevantState", "differentiate", "new_levant_state", "lipschitz_from_bandwidth"]

#: Levant's parameters (l0, l1, l2, l3) of the recursive form for n = 3 (Levant 2003)
LAMBDAS = (1.1, 1.5, 2.0, 3.0)


def lipschitz_from_bandwidth(bandwidth, resolution: float):
    """L = q w^4 (rad/s^4): the bound whose homogeneous time scale at the noise level q is 1/w."""
    return resolution * np.asarray(bandwidth, dtype=float) ** 4


def _pow_sign_compiled(x, p, out):
    for i in range(x.shape[0]):
        v = x[i]
        out[i] = math.pow(abs(v), p) * (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0))
    return out


@jit.kernel(compiled=_pow_sign_compiled)
def _pow_sign(x, p, out):
    """Write |x|^p sgn(x) elementwise into ``out`` and return it.

    C's pow in both paths: numpy's array power rounds differently from it in about 5 % of the values, so
    the compiled loop would not give the same numbers.
    """
    for i, v in enumerate(x.tolist()):
        out[i] = math.pow(abs(v), p) * (1.0 if v > 0.0 else (-1.0 if v < 0.0 else 0.0))
    return out


@jit.kernel
def differentiate(st, y):
    """Run one sample of the differentiator (the role ``estimate``).

    Writes z_hat = z(k) into ``zhat`` and x_hat = T^-1 z_hat into ``xhat``, then z(k+1) from the
    measurement y(k) = theta + alpha of the sensors' output ``y`` (N, 4).
    """
    z, g, tau = st.z, st.gains, st.tau
    f = y @ st.select
    if st.count[0] == 0:  # start at the first sample: z0 = y, derivatives 0
        z[:, 0] = f[:, 0]
        z[:, 1:] = 0.0
    st.count[0] += 1
    st.zhat[:] = z
    st.xhat[:] = z @ st.to_x
    z0, z1, z2, z3 = z[:, 0].copy(), z[:, 1].copy(), z[:, 2].copy(), z[:, 3].copy()
    p, buf = st.powers, st.buf
    v0 = -g[3] * _pow_sign(z0 - f[:, 0], p[0], buf) + z1
    v1 = -g[2] * _pow_sign(z1 - v0, p[1], buf) + z2
    v2 = -g[1] * _pow_sign(z2 - v1, p[2], buf) + z3
    w3 = -g[0] * np.sign(z3 - v2)
    z[:, 0] = z0 + tau * v0 + (tau * tau / 2.0) * z2 + (tau * tau * tau / 6.0) * z3
    z[:, 1] = z1 + tau * v1 + (tau * tau / 2.0) * z3
    z[:, 2] = z2 + tau * v2
    z[:, 3] = z3 + tau * w3


@jit.kernel
def _no_prediction(st, u):
    pass


#: the differentiator's kernel state: ``gains`` (4, N) = [l0 L, l1 L^(1/2), l2 L^(1/3), l3 L^(1/4)] per element
LevantState = jit.state(
    "LevantState",
    "select to_x tau gains powers z zhat xhat ehat buf count",
    estimate=differentiate,
    predict=_no_prediction,
)


def new_levant_state(lipschitz, T, h: float, batch: int):
    """Return the :data:`LevantState` of N = ``batch`` runs with bound(s) ``lipschitz`` (rad/s^4) at sample time h.

    (No return annotation: ``LevantState`` is a namedtuple class made at import time by
    :func:`udesmc.jit.state`, which a type checker cannot use as a type.)
    """
    L = np.broadcast_to(np.asarray(lipschitz, dtype=float), (batch,))
    if not np.all(np.isfinite(L) & (L > 0)):
        raise errors.ConfigError(f"Levant's bound L = {L.tolist()!r} is not allowed; allowed: finite numbers > 0")
    l0, l1, l2, l3 = LAMBDAS
    # the factor of each correction: l3 L^(1/4), l2 L^(1/3), l1 L^(1/2), l0 L (in the order of ``LAMBDAS``)
    gains = np.stack([l0 * L, l1 * L ** (1.0 / 2.0), l2 * L ** (1.0 / 3.0), l3 * L ** (1.0 / 4.0)])
    select = np.zeros((4, 1))
    select[:2, 0] = 1.0  # y = theta + alpha
    return LevantState(
        select=select,
        to_x=np.ascontiguousarray(np.linalg.inv(np.asarray(T, dtype=float)).T),
        tau=float(h),
        gains=np.ascontiguousarray(gains),
        powers=np.array([3.0 / 4.0, 2.0 / 3.0, 1.0 / 2.0]),
        z=np.zeros((batch, 4)),
        zhat=np.zeros((batch, 4)),
        xhat=np.zeros((batch, 4)),
        ehat=np.zeros(batch),
        buf=np.zeros(batch),
        count=np.zeros(1, dtype=np.int64),
    )


def reset_levant(st) -> None:
    """Start again at the next sample."""
    for arr in (st.z, st.zhat, st.xhat, st.count):
        arr[...] = 0
