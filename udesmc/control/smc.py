"""Sliding mode control laws of the paper, in one batched sampled-data controller.

The design model is x' = A x + b u + b e (eq. 3), e the lumped uncertainty.
A known exogenous drift w (for model following, w = (A - A_m) z_m - B_m r;
zero in Sec. 5) may be added: x' = A x + w + b u + b e.

Laws (``ControllerConfig.law``; the names: :mod:`udesmc.control.laws`):

==========  ================================================================
``sign``    u = u_eq + u_n, u_n = -rho sgn(sigma s b)                 eq. (6)-(8)
``sat``     u_n = -rho sat(sigma s b / eps)   eq. (9), paper-errata item 1
            (``sat_reading``: the two other printed readings)
``ude1``    u_n = -(sb)^-1 (1/tau)(sigma* + k int sigma*)    eq. (18), (24)-(25)
``ude2``    u_n = -(sb)^-1 (2/tau sigma* + (2 tau k + 1)/tau^2 int sigma*
            + k/tau^2 int int sigma*)                              eq. (26)-(30)
``proposed``  -rho sgn(g s b) outside the layer |g s b| > eps, the UDE of
            order ``ude_order`` inside                             eq. (31)-(32)
==========  ================================================================

u_eq = -(sb)^-1 (s A x + s w + sigma(0) alpha e^{-alpha t} + k sigma*) on the
modified surface (eq. 24, 31) and -(sb)^-1 (s A x + s w + k sigma) on the
conventional one (eq. 7); ``sigma*`` is the variable of the chosen surface
(sigma itself on the conventional surface). The two choices eq. (32) leaves open
(``gate_variable``, ``integrator_policy``) and the three readings of eq. (9)'s
inside-layer term (``sat_reading``), with the reasons for each default, are in
``docs/control-laws.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from udesmc import errors, jit
from udesmc.control import smc_kernel, smc_state
from udesmc.control.defaults import SMC_DEFAULTS
from udesmc.control.integrators import RULES as INTEGRATOR_RULES
from udesmc.control.integrators import IntegratorChain
from udesmc.control.laws import (
    BRANCH_INSIDE,
    BRANCH_OUTSIDE,
    GATE_VARIABLES,
    INTEGRATOR_POLICIES,
    LAWS,
    PAPER_SURFACE,
    SAT_READINGS,
    SIGNALS,
    SURFACES,
)
from udesmc.control.smc_state import InputMap

__all__ = [
    "BRANCH_INSIDE",
    "BRANCH_OUTSIDE",
    "GATE_VARIABLES",
    "INTEGRATOR_POLICIES",
    "INTEGRATOR_RULES",
    "LAWS",
    "PAPER_SURFACE",
    "SAT_READINGS",
    "SIGNALS",
    "SMC_DEFAULTS",
    "SURFACES",
    "BoundFunction",
    "ControllerConfig",
    "InputMap",
    "SlidingModeController",
]

BoundFunction = Callable[[np.ndarray, float], np.ndarray]


def _as_tuple(option) -> tuple:
    return (option,) if isinstance(option, str) else tuple(option)


@dataclass(frozen=True)
class ControllerConfig:
    """Configuration of :class:`SlidingModeController`.

    Scalars may also be arrays of shape (N,), one value per batch element. The
    defaults are those of :data:`udesmc.control.defaults.SMC_DEFAULTS`.

    Parameters
    ----------
    law : str
        One of ``LAWS``.
    surface : str or None
        ``"conventional"`` (eq. 5) or ``"modified"`` (eq. 21); None takes the
        paper's choice for the law (``PAPER_SURFACE``).
    k : float
        Reaching gain k > 0 of eq. (7), 1/s.
    eps : float
        Boundary-layer width eps > 0 of eq. (9) and (32), in the unit of sigma s b.
    tau : float
        Time constant tau > 0 of the UDE filter (eq. 17, 26), s.
    ude_order : int
        Order of the UDE filter inside the layer for ``law="proposed"``
        (1: eq. 32 as printed; 2: the filter of eq. 26).
    rho : float or callable
        Switching gain, a constant > 0 or a bound function rho(x, t) -> (N,)
        (Assumption 2, eq. 4), in the unit of u.
    alpha : float
        Decay rate alpha > 0 of the modified surface (eq. 21), 1/s.
    gate_variable : str or sequence of str
        One of ``GATE_VARIABLES`` (eq. 32, open choice); a sequence of N gives
        one per batch element.
    integrator_policy : str or sequence of str
        One of ``INTEGRATOR_POLICIES`` (eq. 32, open choice); a sequence of N
        gives one per batch element.
    integrator_rule : str
        Discretisation of the UDE integrators, one of ``INTEGRATOR_RULES``.
    sample_time : float
        Controller sample time h > 0, s; the output is held (ZOH) between samples.
    sat_reading : str
        One of ``SAT_READINGS``: which reading of eq. (9) ``law="sat"`` uses
        (``docs/control-laws.md``). Other laws allow only ``"standard"``.
    """

    law: str = SMC_DEFAULTS["law"]
    surface: str | tuple[str, ...] | None = SMC_DEFAULTS["surface"]
    k: float | np.ndarray = SMC_DEFAULTS["k"]
    eps: float | np.ndarray = SMC_DEFAULTS["eps"]
    tau: float | np.ndarray = SMC_DEFAULTS["tau"]
    ude_order: int | tuple[int, ...] = SMC_DEFAULTS["ude_order"]
    rho: float | np.ndarray | BoundFunction = SMC_DEFAULTS["rho"]
    alpha: float | np.ndarray = SMC_DEFAULTS["alpha"]
    gate_variable: str | tuple[str, ...] = SMC_DEFAULTS["gate_variable"]
    integrator_policy: str | tuple[str, ...] = SMC_DEFAULTS["integrator_policy"]
    integrator_rule: str = SMC_DEFAULTS["integrator_rule"]
    sample_time: float = SMC_DEFAULTS["sample_time"]
    sat_reading: str = SMC_DEFAULTS["sat_reading"]

    def __post_init__(self):
        """Check every field (ConfigError naming it, its value and what is allowed)."""
        errors.choice("law", self.law, LAWS)
        if self.surface is not None:
            for srf in _as_tuple(self.surface):
                errors.choice("surface", srf, SURFACES)
        errors.positive("k", self.k)
        errors.positive("eps", self.eps)
        errors.positive("tau", self.tau)
        errors.positive("alpha", self.alpha)
        errors.positive("sample_time", self.sample_time)
        for order in (self.ude_order,) if np.ndim(self.ude_order) == 0 else self.ude_order:
            if order not in (1, 2):
                raise errors.ConfigError(f"ude_order = {order!r} is not allowed; allowed: 1, 2")
        if not callable(self.rho):
            errors.positive("rho", self.rho)
        for g in _as_tuple(self.gate_variable):
            errors.choice("gate_variable", g, GATE_VARIABLES)
        for p in _as_tuple(self.integrator_policy):
            errors.choice("integrator_policy", p, INTEGRATOR_POLICIES)
        errors.choice("integrator_rule", self.integrator_rule, INTEGRATOR_RULES)
        errors.choice("sat_reading", self.sat_reading, SAT_READINGS)
        if self.law != "sat" and self.sat_reading != SAT_READINGS[0]:
            raise errors.ConfigError(
                f"sat_reading = {self.sat_reading!r} is not allowed with law = {self.law!r}; "
                f"allowed: {SAT_READINGS[0]!r} (the readings of eq. 9 apply to law 'sat')"
            )

    @property
    def resolved_surface(self) -> str | tuple[str, ...]:
        """The surface actually used (per element if a sequence was given)."""
        return self.surface or PAPER_SURFACE[self.law]

    @property
    def filter_order(self) -> int | tuple[int, ...]:
        """Order of the UDE filter (0 for the laws without one; per element if a sequence)."""
        order = {"ude1": 1, "ude2": 2, "proposed": self.ude_order}.get(self.law, 0)
        return order if np.ndim(order) == 0 else tuple(cast(Sequence[int], order))  # ndim > 0: a sequence

    def replace(self, **changes) -> ControllerConfig:
        """Return a copy with ``changes`` (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


class SlidingModeController:
    """Batched sampled-data SMC / UDE-SMC for x' = A x + w + b u + b e.

    Parameters
    ----------
    config : ControllerConfig
        Law, gains and options.
    A : array (n, n)
        Nominal system matrix of the design model (eq. 1).
    b : array (n,)
        Nominal input vector.
    s : array (n,)
        Sliding vector, sigma = s x (eq. 5); s b must be non-zero.
    batch : int
        N, the number of independent loops advanced together.
    inputs : InputMap, optional
        How the controller's input vector v_in maps to the law's state and
        drift (default: v_in = x, no drift). The model-following form passes
        its measured state, reference-model state and reference this way.

    Notes
    -----
    Everything the laws compute is linear in v = [v_in, d, xi] (d = sigma(0)
    e^{-alpha (t - t0)} on the modified surface, xi the UDE integrator state)
    except the switching terms, so one precomputed matrix product per step
    gives sigma, sigma*, u_eq, the UDE estimate, the next integrator state and
    the input map's extra outputs; the laws then apply sign, sat and the layer
    test of eq. (32) elementwise. That step is one function,
    :func:`udesmc.control.smc_kernel.step`, on the controller's
    :attr:`kernel_state`: :meth:`step` runs it with numpy, the compiled closed
    loop (:mod:`udesmc.simulation.kernel`) the same function compiled. Call
    :meth:`reset` before a run; the first :meth:`step` after it records
    sigma(0) and t0. :meth:`step` must be called once per sample time.
    :attr:`signals` maps the names of ``SIGNALS`` to the (N,) values of the
    last step (fresh arrays after every step).
    """

    def __init__(self, config: ControllerConfig, A, b, s, batch: int = 1, *, inputs: InputMap | None = None):
        self.config = config
        A = np.asarray(A, dtype=float)
        n = A.shape[0] if A.ndim == 2 else -1
        errors.shape("A", A, (n, n))
        self.b = errors.shape("b", b, (n,))
        self.s = errors.shape("s", s, (n,))
        if not isinstance(batch, (int, np.integer)) or batch < 1:
            raise errors.ConfigError(f"batch = {batch!r} is not allowed; allowed: an integer >= 1")
        self.A, self.n, self.batch = A, n, int(batch)
        self.sb = float(self.s @ self.b)
        if abs(self.sb) < 1e-12:
            raise errors.ConfigError(f"s b = {self.sb!r} is not allowed; allowed: s b != 0")
        self.sA = self.s @ A
        c = config

        def per_element(name, value):
            if np.ndim(value) not in (0, 1) or (np.ndim(value) == 1 and len(value) not in (1, self.batch)):
                raise errors.ConfigError(f"{name} has shape {np.shape(value)}; allowed: () or ({self.batch},)")
            return np.array(np.broadcast_to(np.asarray(value, dtype=float), (self.batch,)))

        self.k = per_element("k", c.k)
        self.eps = per_element("eps", c.eps)
        self.tau = per_element("tau", c.tau)
        self.alpha = per_element("alpha", c.alpha)
        self._rho_fn = c.rho if callable(c.rho) else None
        self._rho = None if callable(c.rho) else per_element("rho", c.rho)

        def per_element_option(name, option):
            opts = _as_tuple(option) if not isinstance(option, (int, np.integer)) else (option,)
            if len(opts) not in (1, self.batch):
                raise errors.ConfigError(f"{name} has {len(opts)} entries; allowed: 1 or {self.batch}")
            return np.array(opts * (self.batch if len(opts) == 1 else 1))

        #: 1.0 where the modified surface (eq. 21) is used, 0.0 for the conventional one (eq. 5)
        self.modified = (per_element_option("surface", c.resolved_surface) == "modified").astype(float)
        gates = per_element_option("gate_variable", c.gate_variable)
        policies = per_element_option("integrator_policy", c.integrator_policy)
        self.gate_star = gates == "sigma_star"
        self.policy_integrate = policies == "integrate"
        self.policy_reset = policies == "reset"
        self.policy_bumpless = policies == "bumpless"
        orders = per_element_option("ude_order", c.filter_order).astype(int)
        order = int(orders.max())
        self.chain = IntegratorChain(order, c.sample_time, c.integrator_rule, self.batch) if order else None
        tau, k = self.tau, self.k
        if order:
            # u_n = -(sb)^-1 (c0 sigma* + c1 I1 + c2 I2); order 1 is the order-2 chain with c2 = 0
            first = orders == 1
            self.coef: np.ndarray | None = np.stack(
                [
                    np.where(first, 1.0 / tau, 2.0 / tau),
                    np.where(first, k / tau, (2.0 * tau * k + 1.0) / tau**2),
                    np.where(first, 0.0, k / tau**2),
                ],
                axis=1,
            )[:, : order + 1]
            assert self.chain is not None  # built above for order > 0
            g_sig, g_state = self.chain.output_gains(self.coef[:, 1:])
            #: u_ude = -(ude_gain_sigma sigma* + ude_gain_state . xi), eq. (25)/(30) folded
            self.ude_gain_sigma = (self.coef[:, 0] + g_sig) / self.sb
            self.ude_gain_state = g_state / self.sb
        else:
            self.coef = None
        self.order = order
        self.inputs = inputs if inputs is not None else InputMap.identity(n)
        if self.inputs.error.shape[1] != n:
            raise errors.ConfigError(f"inputs.error has shape {self.inputs.error.shape}; allowed: (n_in, {n})")
        self.sample_time = float(c.sample_time)
        self.kernel_state, self._cols = smc_state.new_state(self)
        self.v, self._M = self.kernel_state.v, self.kernel_state.M
        #: alpha as a float when it is the same for every element (cheaper exp), else None
        self._alpha_uniform = float(self.alpha[0]) if np.all(self.alpha == self.alpha[0]) else None
        self._decay = np.zeros(self.batch)
        self._u, self._sig = self.kernel_state.u, self.kernel_state.sig
        self._signals: dict[str, np.ndarray]
        self._last: np.ndarray | None  # signals (rows, N) of the last step from Python (a compiled run fills _sig)
        self._signals_at, self._signals, self._last, self._last_at = -1, {}, None, -1
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, feedback0=None) -> None:
        """Forget sigma(0), t0 and the integrator states.

        ``feedback0`` (N, nfb) holds the fed-back extra outputs of the first step (the
        model-following form's z_m(0); default 0).
        """
        st = self.kernel_state
        for arr in (
            st.v,
            st.out,
            st.t0,
            st.i,
            self._u,
            self._sig,
            st.f[smc_kernel.SIGMA0],
            st.f[smc_kernel.S0M],
            st.f[smc_kernel.U_N_PREV],
        ):
            arr[...] = 0
        st.b[smc_kernel.INSIDE_PREV] = True
        st.b[smc_kernel.FRESH] = True
        st.b[smc_kernel.TRUE] = True
        st.i[smc_kernel.ALL_INSIDE_PREV] = 1
        st.i[smc_kernel.ANY_FRESH] = 1 if self.order > 0 else 0
        st.fb0[...] = 0.0 if feedback0 is None else feedback0

    @property
    def t0(self) -> float | None:
        """Time of the first step after :meth:`reset` (None before it)."""
        return float(self.kernel_state.t0[0]) if self.kernel_state.i[smc_kernel.STARTED] else None

    @property
    def sigma0(self) -> np.ndarray:
        """Sigma at the first step after :meth:`reset` (N,)."""
        return self.kernel_state.f[smc_kernel.SIGMA0]

    @property
    def out(self) -> np.ndarray | None:
        """The product of the last step [sigma, sigma*, u_eq, e_lin, xi_next, extra] (N, nout)."""
        return self.kernel_state.out if self.kernel_state.i[smc_kernel.STARTED] else None

    @property
    def u(self) -> np.ndarray:
        """The command of the last step (N,)."""
        return self._u

    @property
    def xi(self) -> np.ndarray:
        """The UDE integrator state (N, order) (zero columns without a UDE)."""
        return self.v[:, self._cols["xi"]]

    @property
    def signals(self) -> dict:
        """The signals of the last step by name (``SIGNALS``; fresh arrays after each step)."""
        steps = int(self.kernel_state.i[smc_kernel.STEPS])
        if self._signals_at != steps:
            sig = self._last if self._last is not None and self._last_at == steps else self._sig.copy()
            self._signals = dict(zip(smc_kernel.SIGNAL_ROWS[:-1], sig[:-1], strict=True))
            self._signals["branch"] = sig[-1] != 0.0  # BRANCH_OUTSIDE = 1 where outside
            self._signals_at = steps
        return self._signals

    def rho(self, x: np.ndarray, t: float) -> np.ndarray:
        """Switching gain rho(x, t), shape (N,)."""
        if self._rho_fn is None:
            assert self._rho is not None  # a constant rho: its (N,) values
            return self._rho
        if not np.all(np.isfinite(x)):
            bad = int(np.argmax(~np.isfinite(x).all(axis=1)))
            raise errors.SimulationDiverged(t, x[bad], where=f"x of run {bad} (rho(x, t) not evaluated)")
        r = np.broadcast_to(np.asarray(self._rho_fn(x, t), dtype=float), (self.batch,))
        if not np.all(np.isfinite(r) & (r > 0)):
            raise errors.ConfigError(f"rho(x, t) at t = {t!r} returned {r!r}; allowed: finite and > 0")
        return r

    # ------------------------------------------------------------------- step
    def step(
        self, t: float, x: np.ndarray, w: np.ndarray | None = None, sigma_drift: np.ndarray | None = None
    ) -> np.ndarray:
        """Control at sample time t for the input x (N, n_in) (the state, by default); returns u (N,).

        ``w`` (N, n) is a known exogenous drift (None: zero); a caller that
        has s w already may pass it as ``sigma_drift`` (N,) instead. The
        signals of this step are in :attr:`signals`.
        """
        self.v[:, self._cols["in"]] = x
        if w is None and sigma_drift is None:
            return self.advance(t)
        drift = (w @ self.s if w is not None else 0.0) + (sigma_drift if sigma_drift is not None else 0.0)
        return self.advance(t, drift)

    def advance(self, t: float, sigma_drift=None) -> np.ndarray:
        """Step with the input already written into ``v[:, :n_in]`` (see :meth:`step`); return u (N,)."""
        st = self.kernel_state
        if self._rho_fn is not None and st.law != smc_kernel.UDE1 and st.law != smc_kernel.UDE2:
            st.f[smc_kernel.RHO] = self.rho(self.v[:, self._cols["in"]] @ self.inputs.error, t)
        st.i[smc_kernel.LOAD] = 0
        st.i[smc_kernel.HAS_DRIFT] = sigma_drift is not None
        if sigma_drift is not None:
            st.f[smc_kernel.DRIFT] = sigma_drift
        u, sig = np.empty(self.batch), np.empty((len(smc_kernel.SIGNAL_ROWS), self.batch))  # fresh for `signals`
        smc_kernel.step(st, float(t), None, self.decay_at(float(t)), None, u, sig)
        self._last, self._last_at = sig, int(st.i[smc_kernel.STEPS])
        return u

    def decay_at(self, t):
        """Return e^{-alpha (t - t0)} at time t (N,), or at the times of an array (M, N).

        t0 = t (or the first time) before the first step. Zeros when no element uses the
        modified surface.
        """
        st = self.kernel_state
        scalar = isinstance(t, float) or np.ndim(t) == 0
        if not st.any_modified:
            return self._decay if scalar else np.zeros((len(t), self.batch))
        t0 = float(st.t0[0]) if st.i[smc_kernel.STARTED] else (t if scalar else float(t[0]))
        a = self._alpha_uniform
        if scalar:
            if a is not None and self.batch == 1:
                self._decay[0] = math.exp(-a * (t - t0))
            else:
                self._decay[:] = np.exp(-(a if a is not None else self.alpha) * (t - t0))
            return self._decay
        t = np.asarray(t, dtype=float)
        if a is not None and self.batch == 1:  # math.exp, as the step above (numpy's exp rounds otherwise)
            return smc_kernel.exp_each(-a * (t - t0), jit.compile(smc_kernel._exp_each) if jit.available() else None)[
                :, None
            ]
        if a is not None:
            return np.repeat(np.exp(-a * (t - t0))[:, None], self.batch, axis=1)
        return np.exp(-self.alpha[None, :] * (t[:, None] - t0))

    # --------------------------------------------------------- compiled loop
    #: the rows of the kernel's signals: (name, is a bool signal)
    kernel_signals = tuple((name, name == "branch") for name in smc_kernel.SIGNAL_ROWS)

    def kernel(self):
        """Return the kernel state for the compiled loop, or None when rho is a function.

        The compiled loop loads the input at each step; a rho function is Python code, which it
        cannot call.
        """
        if self._rho_fn is not None:
            return None
        self.kernel_state.i[smc_kernel.LOAD], self.kernel_state.i[smc_kernel.HAS_DRIFT] = 1, 0
        return self.kernel_state

    def kernel_inputs(self, times: np.ndarray):
        """(decay (M, N), r (M, N)) at the samples ``times`` for the compiled loop (r: zeros)."""
        return self.decay_at(times), np.zeros((len(times), self.batch))
