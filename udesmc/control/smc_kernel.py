"""The per-sample step of :class:`~udesmc.control.smc.SlidingModeController`: one kernel for numpy and numba.

:func:`step` is the law of one sample (the laws are described in
:mod:`udesmc.control.smc`): it writes the input vector v = [v_in | d | xi],
takes the one precomputed product out = v @ M (sigma, sigma*, u_eq, the UDE
estimate, the next integrator state and the input map's extra outputs), then
applies sign, sat and the layer test of eq. (32) elementwise and restarts the
integrators where the policy asks. It works on a :data:`SMCState` (a
namedtuple of arrays owned by the controller, updated in place) and is written
with the part of numpy numba compiles too (:mod:`udesmc.jit`): the
controller's ``step`` runs it as numpy, and the compiled closed loop
(:mod:`udesmc.simulation.kernel`) runs the same function compiled.

Input of the law: v_in = [y | f | r] with y the controller's input (the
state, or the measured state of the model-following form), f the ``extra``
outputs of the previous sample's product fed back (the model-following form's
reference-model state, ``nfb`` columns) and r the reference (``has_r``).

An external estimate of the lumped uncertainty (an estimator of :mod:`udesmc.estimation`) enters
through ``st.ext`` (N,) when ``st.ext_mode[0]`` is not ``EXT_NONE``: ``EXT_REPLACE`` puts -ext in
place of the UDE's term (the law's own estimate; laws without one subtract it), ``EXT_ADD`` subtracts
it as well. ``EXT_NONE`` (the default) never reads ``st.ext``: the law's numbers are unchanged.
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import jit
from udesmc.control.laws import LAWS, SAT_READINGS, SIGNALS
from udesmc.signals import clamp

__all__ = [
    "B_ROWS",
    "F_ROWS",
    "SIGNAL_ROWS",
    "SMCState",
    "SMCViews",
    "count_true",
    "exp_each",
    "load",
    "load_inputs",
    "product",
    "redo",
    "restart",
    "step",
    "ude_term",
]

#: law codes: the positions in ``LAWS`` (udesmc.control.laws)
SIGN, SAT, UDE1, UDE2, PROPOSED = (LAWS.index(name) for name in ("sign", "sat", "ude1", "ude2", "proposed"))
#: sat readings: the positions in ``SAT_READINGS``
SAT_STANDARD, SAT_GAIN, SAT_CONSTANT = (SAT_READINGS.index(name) for name in ("standard", "gain", "constant"))
#: rows of ``st.f`` (float, (rows, N)): per-element gains and state, s b per element, three work rows of
#: :func:`step` (its temporaries, written with ``out=``: no array made per sample; never a ufunc's input and
#: output at once, which costs numpy 3x) and the constants +1 and -1 (a ufunc takes an array at a fraction of
#: what numpy's handling of a Python float costs it)
MODIFIED, SIGMA0, S0M, RHO, EPS, U_N_PREV, DRIFT, COEF0, COEF1, SB, WORK0, WORK1, WORK2, PLUS_ONE, MINUS_ONE = range(15)
#: rows of ``st.b`` (bool, (rows, N)): options, layer state, two constant rows and the work row of the layer test
GATE_STAR, P_INTEGRATE, P_RESET, P_BUMPLESS, INSIDE_PREV, FRESH, FALSE, TRUE, INSIDE = range(9)
#: the numbers of rows of ``st.f`` and ``st.b``
F_ROWS, B_ROWS = MINUS_ONE + 1, INSIDE + 1
#: entries of ``st.i`` (int64): the first step has run; every element was inside the layer at the last
#: step; integrals restart at the next step somewhere; load v_in at the step; subtract a drift; steps taken
STARTED, ALL_INSIDE_PREV, ANY_FRESH, LOAD, HAS_DRIFT, STEPS = range(6)
#: values of ``st.ext_mode[0]`` (a setting that ``reset`` keeps): no external estimate of e; it replaces the
#: UDE's term; it is added to the law's
EXT_NONE, EXT_REPLACE, EXT_ADD = range(3)
#: rows of ``sig``: the controller's signals (udesmc.control.laws.SIGNALS) in this order (branch as 0.0 / 1.0)
SIGNAL_ROWS = SIGNALS


def _product_compiled(v, M, out):
    if M.shape[0] == 1:
        out[:] = v @ M[0]
    else:  # numba has no stacked matmul; a 2-D product per element gives the same numbers
        for i in range(v.shape[0]):
            out[i : i + 1] = v[i : i + 1] @ M[i]


def _exp_each(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])


def exp_each(x, compiled=None):
    """math.exp of every element of x (1-D), by ``compiled`` (the compiled :func:`_exp_each`) when given."""
    out = np.empty_like(x)
    if compiled is None:
        out[:] = [math.exp(v) for v in x.tolist()]
    else:
        compiled(x, out)
    return out


def _surface_compiled(v, n_in, es, out):
    if v.shape[0] == 1:  # numpy's (1, n) @ (n,) is a dot product (BLAS ddot); numba's would be a gemv
        out[0] = np.dot(v[0, :n_in], es)
    else:  # (N, n) @ (n,): a gemv in both
        out[:] = v[:, :n_in] @ es


@jit.kernel(compiled=_surface_compiled)
def surface(v, n_in, es, out):
    """Out = v[:, :n_in] @ es (sigma of the input v_in), by the BLAS call numpy makes for the shape."""
    out[:] = v[:, :n_in] @ es


@jit.kernel(compiled=_product_compiled)
def product(v, M, out):
    """Out = v @ M for M of shape (1, nv, nout) (shared) or (N, nv, nout) (one per element).

    The shared product is numpy's matmul into ``out`` (C-contiguous as the temporary of ``v @ M[0]``
    would be: the same BLAS call).
    """
    if M.shape[0] == 1:
        np.matmul(v, M[0], out=out)
    else:
        out[:] = np.matmul(v[:, None, :], M)[:, 0, :]


@jit.kernel
def count_true(flags):
    """Return how many of the (N,) bools ``flags`` are True (``flags.all()`` costs numpy 5x as much)."""
    if flags.shape[0] == 1:  # read directly: numpy's call costs 10x the read
        return 1 if flags[0] else 0
    return np.count_nonzero(flags)


@jit.kernel
def ude_term(e, ext, ext_mode, work, out):
    """Write the UDE's term of u_n into ``out``: -e (the law's estimate), -ext (EXT_REPLACE), -e - ext (EXT_ADD)."""
    if ext_mode == EXT_REPLACE:
        np.negative(ext, out)
    elif ext_mode == EXT_ADD:
        np.negative(e, work)
        np.subtract(work, ext, out)
    else:
        np.negative(e, out)


@jit.kernel
def load(st, y, r):
    """Write v_in = [y | f | r] into ``st.v`` (f: the previous sample's extra outputs, or ``st.fb0`` at the first)."""
    views = st.views
    views.y[...] = y
    if st.nfb:
        if st.i[STARTED]:
            views.fb[...] = views.out_fb
        else:
            views.fb[...] = st.fb0
    if st.has_r:
        views.r[...] = r


def load_inputs(st, y, r):
    """:func:`load` on the state ``st``."""
    load(st, y, r)


@jit.kernel
def redo(v, M, out, f, flags, sb):
    """Redo the product (after the integrals changed), with the drift subtracted."""
    product(v, M, out)
    if flags[HAS_DRIFT]:
        out[:, 2] -= f[DRIFT] / sb


@jit.kernel
def restart(st, restart_mask, bump, have_bump):
    """Restart the integrals at this sample and redo the product.

    Where ``restart_mask``: to zero; where ``bump`` (bumpless): u_n continuous across the layer
    edge, I2 zeroed.
    """
    v, out, f = st.v, st.out, st.f
    x0 = st.xi0
    sig = out[:, 1].copy()
    target = np.zeros((v.shape[0], st.order))
    mask = restart_mask.copy()
    if have_bump:
        target[:, 0] = np.where(bump, (-st.sb * f[U_N_PREV] - f[COEF0] * sig) / f[COEF1], 0.0)
        mask |= bump
    want = (target - sig.reshape(-1, 1) * st.dd) @ st.cd_inv_t
    for c in range(st.order):
        v[:, x0 + c] = np.where(mask, want[:, c], v[:, x0 + c])
    st.b[FRESH] = False
    st.i[ANY_FRESH] = 0
    redo(v, st.M, out, f, st.i, st.sb)


@jit.kernel
def step(st, t, y, decay, r, u_out, sig_out):
    """Run one sample at time t (the role ``control`` of the compiled loop).

    The command goes into ``st.u`` and ``u_out`` (N,), the signals into ``st.sig`` and
    ``sig_out`` (6, N).

    With ``st.i[LOAD]`` the input v_in = [y | f | r] is written first (:func:`load`), else it is
    already in ``st.v``; ``decay`` is e^{-alpha (t - t0)} per element (the modified surface's d is
    sigma(0) times it); with ``st.i[HAS_DRIFT]`` the known s w in ``st.f[DRIFT]`` is subtracted
    from u_eq as (s w)/(s b).

    The ufuncs write into the state's rows (``out=``): u_n into ``sig[3]``, the temporaries into
    ``f[WORK0]``, ``f[WORK1]`` and ``b[INSIDE]``; each is the operation on the same values as the
    expression in the comment beside it.
    """
    v, out, f, b, flags, sb, views = st.v, st.out, st.f, st.b, st.i, st.sb, st.views
    if flags[LOAD]:
        load(st, y, r)
    if not flags[STARTED]:
        flags[STARTED] = 1
        st.t0[0] = t
        surface(v, st.n_in, st.es, f[SIGMA0])
        f[S0M] = f[MODIFIED] * f[SIGMA0]
    if st.any_modified:
        np.multiply(views.s0m, decay, views.d)  # v[:, n_in] = f[S0M] * decay
    product(v, st.M, out)
    if flags[HAS_DRIFT]:
        out[:, 2] -= f[DRIFT] / sb
    law, rho, eps, ext = st.law, views.rho, views.eps, st.ext
    ext_mode = int(st.ext_mode[0])  # a Python int compares at a fraction of a numpy scalar's cost
    x0, o = st.xi0, st.order
    u, sig = st.u, st.sig
    u_n, w0, w1, w2 = views.u_n, views.work0, views.work1, views.work2
    if law == SIGN:
        np.multiply(views.star, views.sb, w0)  # u_n = -rho * np.sign(out[:, 1] * sb)
        np.sign(w0, w1)
        np.negative(rho, w0)
        np.multiply(w0, w1, u_n)
        inside = b[FALSE]
        count = 0
    elif law == SAT:
        z, inside = w1, views.inside
        np.multiply(views.star, views.sb, w0)  # z = out[:, 1] * sb / eps
        np.divide(w0, eps, z)
        np.abs(z, w0)  # inside = np.abs(z) <= 1.0
        np.less_equal(w0, views.plus_one, inside)
        count = count_true(inside)
        if st.sat_reading == SAT_STANDARD or st.sat_reading == SAT_GAIN:
            clamp(z, views.minus_one, views.plus_one, w0, w2)  # sat(z) = np.minimum(np.maximum(z, -1.0), 1.0)
            if st.sat_reading == SAT_STANDARD:
                np.negative(rho, w0)  # u_n = -rho * sat(z)
            else:
                np.divide(rho, eps, w1)  # u_n = -(rho / eps) * sat(z)
                np.negative(w1, w0)
            np.multiply(w0, w2, u_n)
        else:  # constant: eq. (9) as printed
            u_n[...] = np.where(inside, -rho / eps, -rho * np.sign(z))
    elif law == UDE1 or law == UDE2:
        if flags[ANY_FRESH]:
            restart(st, b[FRESH], b[FALSE], False)
        ude_term(views.e, ext, ext_mode, w0, u_n)
        views.xi[...] = views.out_xi  # v[:, x0 : x0 + o] = out[:, 4 : 4 + o]
        inside = b[TRUE]
        count = inside.shape[0]
    else:  # proposed, eq. (31)-(32)
        g = views.star if st.all_gate_star else np.where(b[GATE_STAR], views.star, out[:, 0])
        gsb, inside = w0, views.inside
        np.multiply(g, views.sb, gsb)  # gsb = g * sb
        np.abs(gsb, w1)  # inside = np.abs(gsb) <= eps
        np.less_equal(w1, eps, inside)
        count = count_true(inside)  # inside.all() is count == N, inside.any() count > 0
        all_inside, none_inside = count == inside.shape[0], count == 0
        fresh = flags[ANY_FRESH] != 0
        if fresh or not (all_inside and flags[ALL_INSIDE_PREV] != 0):
            if fresh or not none_inside:  # else no element is inside: none entered the layer, none restarts
                have_restart = fresh
                entry = inside & ~views.inside_prev
                entered = entry & b[P_RESET]
                rmask = b[FRESH] | entered if have_restart else entered
                have_restart = have_restart or count_true(entered) > 0
                bump = entry & b[P_BUMPLESS]
                have_bump = count_true(bump) > 0
                if have_restart or have_bump:
                    restart(st, rmask if have_restart else b[FALSE], bump, have_bump)
        if none_inside:  # u_n = -rho * np.sign(gsb)
            np.sign(gsb, w1)
            np.negative(rho, w2)
            np.multiply(w2, w1, u_n)
        else:
            ude_term(views.e, ext, ext_mode, w1, u_n)  # u_ude
            if not all_inside:  # u_n = np.where(inside, u_ude, -rho * np.sign(gsb))
                u_n[...] = np.where(inside, u_n, -rho * np.sign(gsb))
        if all_inside or st.all_integrate:
            views.xi[...] = views.out_xi  # v[:, x0 : x0 + o] = out[:, 4 : 4 + o]
        elif not (none_inside and st.none_integrate):  # else every integrator holds
            hold = ~(inside | b[P_INTEGRATE])
            for c in range(o):
                v[:, x0 + c] = np.where(hold, v[:, x0 + c], out[:, 4 + c])
        flags[ALL_INSIDE_PREV] = 1 if all_inside else 0
    if (law == SIGN or law == SAT) and ext_mode != EXT_NONE:
        np.subtract(u_n, ext, w0)  # no estimate of its own to replace: the external one is compensated
        u_n[...] = w0
    np.add(views.ueq, u_n, u)  # u = out[:, 2] + u_n
    views.inside_prev[...] = inside
    views.u_n_prev[...] = u_n
    views.sig3[...] = views.out3  # sig[0], sig[1], sig[2] = sigma, sigma*, u_eq (sig[3] is u_n already)
    if ext_mode == EXT_REPLACE or (ext_mode == EXT_ADD and not o):
        views.e_sig[...] = ext  # the estimate the law applies
    elif ext_mode == EXT_ADD:
        np.add(views.e, ext, views.e_sig)
    elif o:
        views.e_sig[...] = views.e  # sig[4] = out[:, 3]
    if count == inside.shape[0]:  # sig[5] = ~inside (the branch: 1.0 outside)
        views.branch[...] = 0.0
    elif count == 0:
        views.branch[...] = 1.0
    else:
        views.branch[...] = ~inside
    flags[STEPS] += 1
    u_out[...] = u
    sig_out[...] = sig


#: views of an :data:`SMCState`'s arrays that :func:`step` and :func:`load` use, made once (for N = 1 making a
#: view costs numpy as much as the operation on it): v's columns y, f, r, d and xi; out's f, sigma*, u_eq,
#: e_lin and xi_next columns and its first three as rows; sig's first three rows, u_n, e and branch; f's rows
#: rho, eps, s b, S0M, U_N_PREV, the work rows and the constants; b's INSIDE and INSIDE_PREV
SMCViews = jit.state(
    "SMCViews",
    "y fb r d xi out_fb star ueq e out_xi out3 sig3 u_n e_sig branch rho eps sb s0m u_n_prev work0 work1 work2 "
    "plus_one minus_one inside inside_prev",
)


#: the controller's kernel state (arrays packed so that a compiled call passes few of them)
SMCState = jit.state(
    "SMCState",
    "law sat_reading sb n_in ny nfb has_r extra0 xi0 order any_modified all_gate_star all_integrate "
    "none_integrate v M out es f b i t0 dd cd_inv_t fb0 u sig ext ext_mode views",
    control=step,
)


def use_external(st, mode: int) -> np.ndarray:
    """Set how an external estimate of e enters and return ``st.ext``.

    ``mode`` is ``EXT_NONE``, ``EXT_REPLACE`` or ``EXT_ADD`` (the module docstring); ``st.ext`` is the
    (N,) array the estimator writes its estimate into before each step.
    """
    if mode not in (EXT_NONE, EXT_REPLACE, EXT_ADD):
        raise ValueError(f"external estimate mode = {mode!r} is not allowed; allowed: 0, 1, 2")
    st.ext_mode[0] = mode
    return st.ext
