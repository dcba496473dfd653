"""Model-following form of the laws (Sec. 6): track a reference model with the SMC/UDE.

Plant (phase-variable form, eq. 46): z' = A z + B (u + e); reference model
(eq. 48): z_m' = A_m z_m + B_m r. With the error e_z = z - z_m,

    e_z' = A e_z + w + B u + B e,   w = (A - A_m) z_m - B_m r,

which is eq. (3) with the known drift w. The same
:class:`~udesmc.control.smc.SlidingModeController` acts on e_z with w; there is
no second copy of any law. z is computed from the measured state through the
nominal transformation T (z = T x).

:class:`ModelFollowingController` is the engine (built from matrices);
:class:`ModelFollowingSMC` and its five subclasses ``Sign``, ``Sat``, ``UDE1``,
``UDE2`` and ``Proposed`` are the built-in laws as protocol controllers
(``Cls(context)``, :mod:`udesmc.control.protocol`), with the design of
:func:`design` and the gains of the ``[controller]`` table of each run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from udesmc import errors
from udesmc.control import smc_kernel
from udesmc.control.defaults import EPS_RULE, MODEL_FOLLOWING_DEFAULTS, TAU_LAYER
from udesmc.control.protocol import ControllerContext
from udesmc.control.smc import ControllerConfig, InputMap, SlidingModeController
from udesmc.lti import zoh
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.signals import values_at

__all__ = [
    "MODEL_FOLLOWING_DEFAULTS",
    "TAU_LAYER",
    "UDE1",
    "UDE2",
    "Design",
    "ModelFollowingController",
    "ModelFollowingSMC",
    "Proposed",
    "Sat",
    "Sign",
    "design",
    "resolved_eps",
    "sliding_vector_from_poles",
]


def sliding_vector_from_poles(poles) -> np.ndarray:
    """S = [c_0, ..., c_{n-2}, 1] whose sliding dynamics have the given poles.

    On sigma = s e = 0 in phase-variable coordinates, e_1 obeys
    e_1^(n-1) + c_{n-2} e_1^(n-2) + ... + c_0 e_1 = 0; its characteristic
    polynomial is prod (lambda - p_i).
    """
    poles = np.asarray(poles, dtype=complex)
    if poles.ndim != 1 or poles.size < 1 or np.any(poles.real >= 0):
        raise errors.ConfigError(f"sliding_poles = {poles.tolist()!r} is not allowed; allowed: poles with Re < 0")
    coeffs = np.real_if_close(np.poly(poles))  # [1, c_{n-2}, ..., c_0]
    if np.iscomplexobj(coeffs):
        raise errors.ConfigError(f"sliding_poles = {poles.tolist()!r} is not allowed; allowed: conjugate pairs")
    return np.asarray(coeffs[::-1], dtype=float)


@dataclass(frozen=True)
class Design:
    """The nominal design quantities of the model-following SMC.

    ``A``, ``B`` the phase-variable design model (eq. 46-47), ``T`` the map
    z = T x from [theta, alpha, theta', alpha'], ``s`` the sliding vector and
    ``sb`` = s B, ``A_m``, ``B_m`` the reference model (eq. 48).
    """

    nominal: RigParameters
    A: np.ndarray
    B: np.ndarray
    T: np.ndarray
    s: np.ndarray
    sb: float
    A_m: np.ndarray
    B_m: np.ndarray


def design(nominal: RigParameters, sliding_poles, design_model: str, A_m, B_m) -> Design:
    """Design the model-following laws for the nominal parameters."""
    A, B = analytic.phase_variable_model(nominal, variant=design_model)
    T = analytic.phase_variable_transform(nominal)
    s = sliding_vector_from_poles(sliding_poles)
    return Design(nominal, A, B[:, 0], T, s, float(s @ B[:, 0]), np.asarray(A_m), np.asarray(B_m))


def resolved_eps(eps: float, rho: float, sb: float) -> float:
    """Return the boundary-layer width: ``eps`` if > ``EPS_RULE`` (0), else the rule rho TAU_LAYER (s b)^2.

    With the rule, at the layer edge the UDE's proportional term (1/tau) sigma/(s b)
    alone equals rho at tau = TAU_LAYER, and the sat law's in-layer gain equals the
    UDE's proportional gain at 1 ms.
    """
    return eps if eps > EPS_RULE else rho * TAU_LAYER * sb * sb


class ModelFollowingController:
    """Model-following SMC/UDE on the phase-variable error (Sec. 6).

    Parameters
    ----------
    config : ControllerConfig
        The law (any of ``LAWS``) and its gains.
    A, B : arrays (4, 4), (4,)
        Nominal phase-variable design model (eq. 46-47).
    s : array (4,)
        Sliding vector on the error.
    T : array (4, 4)
        z = T x, x the measured state handed to :meth:`step`.
    A_m, B_m : arrays
        Reference model (eq. 48).
    reference : callable
        r(t) -> a float (the same for every element) or an array (N,).
    batch : int
        N.

    Notes
    -----
    The controller runs its own copy of the reference model (exact ZOH on r at
    the sample time, :func:`udesmc.lti.zoh`). Its input to the sliding-mode
    law is v_in = [x, z_m, r]: the error e = T x - z_m, the known drift
    s w = s (A - A_m) z_m - s B_m r and the next model state
    z_m' = Ad z_m + Bd r are all linear in v_in, so they come out of the law's
    one product per step (:class:`~udesmc.control.smc.InputMap`).
    :attr:`signals` holds the SMC's signals; :attr:`z_m` and :attr:`r` the model
    state and the reference at the current sample.
    """

    def __init__(self, config: ControllerConfig, A, B, s, T, A_m, B_m, reference, batch: int = 1):
        A = errors.shape("A", A, (4, 4))
        self.T = errors.shape("T", T, (4, 4))
        self.A_m = errors.shape("A_m", A_m, (4, 4))
        self.B_m = errors.shape("B_m", B_m, (4,))
        s_vec = errors.shape("s", s, (4,))
        ad, bd = zoh(self.A_m, self.B_m, config.sample_time)
        error = np.vstack([self.T.T, -np.eye(4), np.zeros((1, 4))])  # e = T x - z_m
        drift = np.concatenate([np.zeros(4), (A - self.A_m).T @ s_vec, [-(s_vec @ self.B_m)]])  # s w
        extra = np.vstack([np.zeros((4, 4)), ad.T, bd[None, :]])  # z_m at the next sample
        inputs = InputMap(error, drift, extra, feedback=4, reference=True)  # v_in = [x | z_m | r]
        self.smc = SlidingModeController(config, A, B, s, batch=batch, inputs=inputs)
        self.config, self.batch = config, self.smc.batch
        self.sample_time = self.smc.sample_time
        self.A = self.smc.A
        self.reference = reference
        self.reset()

    @property
    def sb(self) -> float:
        """Return s B, the sliding vector times the design model's input vector."""
        return self.smc.sb

    @property
    def signals(self) -> dict:
        """The SMC's signals of the last step."""
        return self.smc.signals

    @property
    def z_m(self) -> np.ndarray:
        """The reference model's state at the current sample (N, 4)."""
        return self.smc.v[:, 4:8]

    @property
    def r(self) -> np.ndarray:
        """The reference at the current sample (N,)."""
        return self.smc.v[:, 8]

    def reset(self, z_m0=None) -> None:
        """Reset the SMC and the reference model (z_m(0) = 0 by default, as in Sec. 6)."""
        self.smc.reset(None if z_m0 is None else np.broadcast_to(np.asarray(z_m0, dtype=float), (self.batch, 4)))

    def step(self, t: float, x: np.ndarray) -> np.ndarray:
        """Voltage u (N,) at sample time t from the measured state x (N, 4).

        ``z_m`` and ``r`` are the model state and reference at this sample.
        The model is advanced exactly over the sample with this r held (ZOH).
        """
        smc_kernel.load_inputs(self.smc.kernel_state, x, self.reference(t))
        return self.smc.advance(t)

    kernel_signals = SlidingModeController.kernel_signals

    def kernel(self):
        """Return the kernel state for the compiled loop (that of the SMC)."""
        return self.smc.kernel()

    def kernel_inputs(self, times: np.ndarray):
        """(decay (M, N), r (M, N)) at the samples ``times`` (r: :func:`udesmc.signals.values_at`)."""
        return self.smc.decay_at(times), values_at(self.reference, times, self.batch)


class ModelFollowingSMC:
    """A built-in sliding-mode law of the paper as a protocol controller (Sec. 6 form).

    Built as ``Cls(context)``: the design (:func:`design`) comes from the
    context's nominal parameters, reference model and the ``sliding_poles`` and
    ``design_model`` keys of the ``[controller]`` table; the gains k, tau, eps
    (0: the rule of :func:`resolved_eps`), rho, alpha and the options
    ``ude_order``, ``gate_variable``, ``integrator_policy`` are read per run,
    so a batch may sweep them; a key the run does not set takes its value from
    :data:`~udesmc.control.defaults.MODEL_FOLLOWING_DEFAULTS`. ``signals`` holds
    :data:`udesmc.control.laws.SIGNALS`.
    """

    #: one of udesmc.control.smc.LAWS, set by each subclass
    law = "proposed"
    #: the law makes y follow the reference model y_m (reports give RMS(y - y_m) for it)
    follows_reference_model = True

    def __init__(self, ctx: ControllerContext):
        if ctx.nominal is None or ctx.A_m is None:
            raise errors.ConfigError(
                f"controller.law = {self.law!r} needs the rig and a reference model; "
                "allowed: a rig scenario (plant.engine mujoco or analytic)"
            )
        runs = [{**MODEL_FOLLOWING_DEFAULTS, **dict(r)} for r in (ctx.run_settings or ({},) * ctx.batch)]
        if len(runs) != ctx.batch:
            raise errors.ConfigError(f"run_settings has {len(runs)} entries; allowed: {ctx.batch} (the batch)")
        first = runs[0]
        for key in ("sliding_poles", "design_model"):
            if any(tuple(np.atleast_1d(r[key])) != tuple(np.atleast_1d(first[key])) for r in runs):
                raise errors.ConfigError(f"controller.{key} differs within a batch; allowed: one value per batch")
        self.design = design(ctx.nominal, first["sliding_poles"], first["design_model"], ctx.A_m, ctx.B_m)
        sb = self.design.sb
        config = ControllerConfig(
            law=self.law,
            k=np.array([r["k"] for r in runs], dtype=float),
            tau=np.array([r["tau"] for r in runs], dtype=float),
            eps=np.array([resolved_eps(r["eps"], r["rho"], sb) for r in runs]),
            rho=np.array([r["rho"] for r in runs], dtype=float),
            alpha=np.array([r["alpha"] for r in runs], dtype=float),
            ude_order=tuple(r["ude_order"] for r in runs),
            gate_variable=tuple(r["gate_variable"] for r in runs),
            integrator_policy=tuple(r["integrator_policy"] for r in runs),
            sample_time=ctx.sample_time,
        )
        d = self.design
        self.engine = ModelFollowingController(config, d.A, d.B, d.s, d.T, d.A_m, d.B_m, ctx.reference, batch=ctx.batch)
        self.sample_time = self.engine.sample_time
        self.batch = ctx.batch
        if type(self).step is ModelFollowingSMC.step:  # a subclass with its own step keeps it
            # the hot path, without an extra call layer: the instance's step is the engine's (called as step(t, y))
            self.step = self.engine.step  # type: ignore[method-assign, assignment]
            self.kernel, self.kernel_inputs = self.engine.kernel, self.engine.kernel_inputs
            self.kernel_signals = self.engine.kernel_signals

    @property
    def signals(self) -> dict:
        """Return the signals of the last step (:data:`udesmc.control.laws.SIGNALS`)."""
        return self.engine.signals

    def reset(self) -> None:
        """Forget every state of the law and of its reference model."""
        self.engine.reset()

    def external_estimate(self, mode: int) -> np.ndarray | None:
        """Return the (N,) array through which an estimator's e_hat enters the law.

        See :func:`udesmc.control.smc_kernel.use_external`; None for a subclass with its own step
        (super-twisting, the implicit sign law), whose switching term is not the paper's.
        """
        if type(self).step is not ModelFollowingSMC.step:
            return None
        return smc_kernel.use_external(self.engine.smc.kernel_state, mode)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:  # replaced per instance by the engine's step
        """Return the voltage (N,) at sample time ``t`` from the measured state ``y`` (N, 4)."""
        return self.engine.step(t, y)


class Sign(ModelFollowingSMC):
    """u_n = -rho sgn(sigma s b), eq. (6)-(8), conventional surface."""

    law = "sign"


class Sat(ModelFollowingSMC):
    """u_n = -rho sat(sigma s b / eps), eq. (9) in its standard reading, conventional surface."""

    law = "sat"


class UDE1(ModelFollowingSMC):
    """First-order UDE-SMC, eq. (24)-(25), modified surface, no switching."""

    law = "ude1"


class UDE2(ModelFollowingSMC):
    """Second-order UDE-SMC, eq. (26)-(30), modified surface, no switching."""

    law = "ude2"


class Proposed(ModelFollowingSMC):
    """The proposed law, eq. (31)-(32): -rho sgn outside the layer, the UDE inside."""

    law = "proposed"
