"""The kernel state of :class:`~udesmc.control.smc.SlidingModeController`, built once per controller.

:func:`product_matrix` is the one product of the law (out = v @ M, :mod:`udesmc.control.smc_kernel`),
:func:`new_state` allocates the :data:`~udesmc.control.smc_kernel.SMCState` whose arrays the per-sample
kernels update in place, with the :data:`~udesmc.control.smc_kernel.SMCViews` of them (:func:`views_of`),
and :class:`InputMap` says how a controller's input vector feeds the law.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from udesmc.control.laws import LAWS, SAT_READINGS
from udesmc.control.smc_kernel import (
    B_ROWS,
    COEF0,
    COEF1,
    EPS,
    F_ROWS,
    GATE_STAR,
    INSIDE,
    INSIDE_PREV,
    MINUS_ONE,
    MODIFIED,
    P_BUMPLESS,
    P_INTEGRATE,
    P_RESET,
    PLUS_ONE,
    RHO,
    S0M,
    SB,
    SIGNAL_ROWS,
    U_N_PREV,
    WORK0,
    WORK1,
    WORK2,
    SMCState,
    SMCViews,
)

__all__ = ["InputMap", "new_state", "product_matrix", "views_of"]


def views_of(st_fields: dict) -> SMCViews:
    """Return the :data:`SMCViews` of the arrays of an :data:`SMCState` (its fields by name)."""
    v, out, f, b, sig = (st_fields[name] for name in ("v", "out", "f", "b", "sig"))
    ny, nfb, n_in, o, e0 = (st_fields[name] for name in ("ny", "nfb", "n_in", "order", "extra0"))
    x0 = n_in + 1
    return SMCViews(
        y=v[:, :ny],
        fb=v[:, ny : ny + nfb],
        r=v[:, ny + nfb],
        d=v[:, n_in],
        xi=v[:, x0 : x0 + o],
        out_fb=out[:, e0 : e0 + nfb],
        star=out[:, 1],
        ueq=out[:, 2],
        e=out[:, 3],
        out_xi=out[:, 4 : 4 + o],
        out3=out[:, :3].T,
        sig3=sig[:3],
        u_n=sig[3],
        e_sig=sig[4],
        branch=sig[5],
        rho=f[RHO],
        eps=f[EPS],
        sb=f[SB],
        s0m=f[S0M],
        u_n_prev=f[U_N_PREV],
        work0=f[WORK0],
        work1=f[WORK1],
        work2=f[WORK2],
        plus_one=f[PLUS_ONE],
        minus_one=f[MINUS_ONE],
        inside=b[INSIDE],
        inside_prev=b[INSIDE_PREV],
    )


def product_matrix(self):
    """Return (M, cols) of the controller ``self``.

    M (1 or N, nv, nout) of out = v @ M, v = [v_in | d | xi], with the columns
    [sigma, sigma*, u_eq, e_lin, xi_next, extra]; cols names the slices of v and out.
    """
    N, o, sb = self.batch, self.order, self.sb
    E, drift, extra = self.inputs.error, self.inputs.drift, self.inputs.extra
    n_in, m = E.shape[0], extra.shape[1]
    Es = E @ self.s  # sigma = v_in . Es
    EsA = E @ self.sA + drift  # s A e + s w = v_in . EsA
    nv, nout = n_in + 1 + o, 4 + o + m
    cols = {
        "in": slice(0, n_in),
        "d": n_in,
        "xi": slice(n_in + 1, n_in + 1 + o),
        "xi_next": slice(4, 4 + o),
        "extra": slice(4 + o, 4 + o + m),
    }
    M = np.zeros((N, nv, nout))
    M[:, :n_in, 0] = Es
    M[:, :n_in, 1] = Es
    M[:, n_in, 1] = -1.0  # sigma* = sigma - d (eq. 21); d = 0 on the conventional surface
    # u_eq = -(sb)^-1 (s A e + s w + alpha d + k sigma*) (eq. 7, 24, 31)
    M[:, :n_in, 2] = -(EsA[None, :] + self.k[:, None] * Es[None, :]) / sb
    M[:, n_in, 2] = -(self.alpha - self.k) / sb
    if o:
        gs, gx = self.ude_gain_sigma, self.ude_gain_state
        ad, bd = self.chain.ad, self.chain.bd
        M[:, :n_in, 3] = gs[:, None] * Es[None, :]  # UDE estimate, eq. (25)/(30)
        M[:, n_in, 3] = -gs
        M[:, n_in + 1 :, 3] = gx
        M[:, :n_in, 4 : 4 + o] = Es[:, None] * bd[None, :]  # xi_next = Ad xi + Bd sigma*
        M[:, n_in, 4 : 4 + o] = -bd
        M[:, n_in + 1 :, 4 : 4 + o] = ad.T
    if m:
        M[:, :n_in, 4 + o :] = extra
    return (np.ascontiguousarray(M[:1]) if np.all(M == M[:1]) else M), cols


def new_state(self):
    """(SMCState, cols) of the controller ``self`` (a SlidingModeController), arrays allocated once."""
    N, o = self.batch, self.order
    M, cols = product_matrix(self)
    im = self.inputs
    n_in, nout = im.error.shape[0], M.shape[2]
    law = LAWS.index(self.config.law)
    chain = self.chain
    f = np.zeros((F_ROWS, N))
    f[MODIFIED], f[RHO], f[EPS] = self.modified, self._rho if self._rho is not None else 1.0, self.eps
    f[SB], f[PLUS_ONE], f[MINUS_ONE] = self.sb, 1.0, -1.0
    if self.coef is not None:
        f[COEF0], f[COEF1] = self.coef[:, 0], self.coef[:, 1]
    b = np.zeros((B_ROWS, N), dtype=bool)
    b[GATE_STAR], b[P_INTEGRATE], b[P_RESET], b[P_BUMPLESS] = (
        self.gate_star,
        self.policy_integrate,
        self.policy_reset,
        self.policy_bumpless,
    )
    fields = dict(
        law=law,
        sat_reading=SAT_READINGS.index(self.config.sat_reading),
        sb=self.sb,
        n_in=n_in,
        ny=n_in - im.feedback - int(im.reference),
        nfb=im.feedback,
        has_r=bool(im.reference),
        extra0=4 + o,
        xi0=n_in + 1,
        order=o,
        any_modified=bool(self.modified.any()),
        all_gate_star=bool(self.gate_star.all()),
        all_integrate=bool(self.policy_integrate.all()),
        none_integrate=not self.policy_integrate.any(),
        v=np.zeros((N, n_in + 1 + o)),
        M=M,
        out=np.zeros((N, nout)),
        es=im.error @ self.s,
        f=f,
        b=b,
        i=np.zeros(6, dtype=np.int64),
        t0=np.zeros(1),
        dd=chain.dd if chain is not None else np.zeros(0),
        cd_inv_t=np.ascontiguousarray(chain._cd_inv.T) if chain is not None else np.zeros((0, 0)),
        fb0=np.zeros((N, im.feedback)),
        u=np.zeros(N),
        sig=np.zeros((len(SIGNAL_ROWS), N)),
        ext=np.zeros(N),
        ext_mode=np.zeros(1, dtype=np.int64),
    )
    return SMCState(**fields, views=views_of(fields)), cols


@dataclass(frozen=True)
class InputMap:
    """How a controller's input vector v_in (N, n_in) feeds the sliding-mode law.

    ``error`` (n_in, n): the law's state e = v_in @ error; ``drift`` (n_in,):
    the known drift of sigma, s w = v_in @ drift; ``extra`` (n_in, m): further
    linear outputs v_in @ extra computed in the same product (the next
    reference-model state of the model-following form). v_in is laid out as
    [y | f | r]: the controller's input y, then ``feedback`` columns f that
    are the first ``feedback`` extra outputs of the previous sample, then the
    reference r when ``reference`` (:func:`udesmc.control.smc_kernel.load_inputs`).
    """

    error: np.ndarray
    drift: np.ndarray
    extra: np.ndarray
    feedback: int = 0
    reference: bool = False

    @classmethod
    def identity(cls, n: int) -> InputMap:
        """Return the map of a controller whose input is the state itself (no drift, no extra outputs)."""
        return cls(np.eye(n), np.zeros(n), np.zeros((n, 0)))
