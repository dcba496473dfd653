"""Build a controller behind its estimator from the ``[controller]`` settings of a batch of runs.

:class:`EstimatorSettings` gathers what an estimator needs besides the law: its name and
combination mode, the per-run bandwidths (0: the design rule of :mod:`udesmc.estimation.rule`) and
Kalman rate bounds, the encoder resolution it is designed for, the amplifier limit and the
computation delay that turn the command into the applied voltage. :func:`wrap` builds the law with
a context that carries the estimate and returns the :class:`~udesmc.estimation.estimated.EstimatedController`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from udesmc import errors
from udesmc.control.defaults import ESTIMATOR_DEFAULTS, MODEL_FOLLOWING_DEFAULTS, SMC_DEFAULTS
from udesmc.control.laws import DISTURBANCE_ORDERS
from udesmc.control.protocol import ControllerContext, Estimate
from udesmc.control.smc_kernel import EXT_ADD, EXT_REPLACE
from udesmc.estimation import COMBINES, ESTIMATORS, WITH_E, levant, observer, rule
from udesmc.estimation.estimated import EstimatedController
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters

__all__ = ["DEFAULT_RESOLUTION", "EstimatorSettings", "estimator_settings", "resolved", "wrap"]

#: the disturbance model of each estimator when controller.disturbance_order = 0: the ESO of the issue has z and e
#: as its states; the Kalman filter models d' as well (docs/estimation.md: a constant-e model leaves an error
#: e'/w_e that the law's low stiffness turns into tracking error)
DEFAULT_ORDER = {"eso": 1, "kalman": 2, "levant": 1}
#: the encoder resolution an estimator is designed for when the scenario's sensors are ideal: the rig's
#: 4096-count encoders (the design does not change with the simulated world)
DEFAULT_RESOLUTION = 2 * math.pi / 4096


@dataclass(frozen=True)
class EstimatorSettings:
    """The estimator of a batch (``controller.estimator`` and its knobs; docs/estimation.md).

    name : one of ``ESTIMATORS``.
    combine : one of ``COMBINES`` ("auto": "replace" for an estimator with e_hat in front of a
        law that takes it, else "feed").
    bandwidths : per run, rad/s (0: the rule): the ESO's poles at -w; the differentiator's
        L = q w^4 (0: :func:`udesmc.estimation.rule.levant_bound`).
    rate_bounds : per run, V/s (0: ``rule.DEFAULT_RATE_BOUND``): the Kalman filter's bound on |d'|.
    resolution : rad, the encoder resolution q the estimator is designed for (noise q^2/12).
    order : the disturbance model (1: e constant; 2: e' constant; 3: e'' constant; 0: the estimator's
        default, ``DEFAULT_ORDER``).
    voltage_limit : V (0: none); delay : samples, the computation delay of the loop.
    disturbance : V, the bound on the matched disturbance used by the differentiator's default L.
    """

    name: str = ESTIMATOR_DEFAULTS["estimator"]
    combine: str = ESTIMATOR_DEFAULTS["estimator_combine"]
    bandwidths: tuple = (ESTIMATOR_DEFAULTS["observer_bandwidth"],)
    rate_bounds: tuple = (ESTIMATOR_DEFAULTS["disturbance_rate_bound"],)
    order: int = ESTIMATOR_DEFAULTS["disturbance_order"]
    resolution: float = DEFAULT_RESOLUTION
    voltage_limit: float = 10.0
    delay: int = 0
    disturbance: float = 2.0

    def __post_init__(self):  # noqa: D105
        errors.choice("controller.estimator", self.name, ESTIMATORS)
        errors.choice("controller.estimator_combine", self.combine, COMBINES)
        for w in self.bandwidths:
            errors.positive("controller.observer_bandwidth", w, allow_zero=True)
        for r in self.rate_bounds:
            errors.positive("controller.disturbance_rate_bound", r, allow_zero=True)
        errors.positive("encoder resolution", self.resolution)
        if self.order not in DISTURBANCE_ORDERS:
            raise errors.ConfigError(
                f"controller.disturbance_order = {self.order!r} is not allowed; allowed: "
                + ", ".join(map(str, DISTURBANCE_ORDERS))
            )
        if self.name == "levant" and self.combine in ("replace", "both"):
            raise errors.ConfigError(
                f"controller.estimator_combine = {self.combine!r} is not allowed with controller.estimator = "
                "'levant' (the differentiator has no estimate of e); allowed: 'auto', 'feed'"
            )


def estimator_settings(configs) -> EstimatorSettings:
    """Return the estimator of a batch of testbed configs (``controller.estimator`` and its knobs).

    It is designed for the scenario's encoder resolution and noise (q_eff^2/12 = q^2/12 + noise_std^2; the
    rig's 4096 counts when the encoders are ideal), its amplifier limit and its computation delay.
    """
    cfg = configs[0]
    c, s = cfg.controller, cfg.sensors
    q = 2 * np.pi / s.encoder_counts if s.encoder_counts else DEFAULT_RESOLUTION
    return EstimatorSettings(
        name=c.estimator,
        combine=c.estimator_combine,
        bandwidths=tuple(x.controller.observer_bandwidth for x in configs),
        rate_bounds=tuple(x.controller.disturbance_rate_bound for x in configs),
        order=c.disturbance_order,
        resolution=float(np.sqrt(q * q + 12.0 * s.noise_std_rad**2)),
        voltage_limit=cfg.plant.voltage_limit,
        delay=cfg.plant.computation_delay_samples,
        disturbance=abs(cfg.disturbance.amplitude),
    )


def _per_run(values, batch: int, name: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.size not in (1, batch):
        raise errors.ConfigError(f"{name} has {v.size} values; allowed: 1 or {batch} (the batch)")
    return np.broadcast_to(v, (batch,)).copy()


def _law_settings(ctx: ControllerContext) -> dict:
    """Return the first run's law and gains (a key the run does not set: the built-in laws' default)."""
    run = {
        "law": SMC_DEFAULTS["law"],
        **MODEL_FOLLOWING_DEFAULTS,
        **(dict(ctx.run_settings[0]) if ctx.run_settings else {}),
    }
    return {
        "law": str(run["law"]),
        "k": float(run["k"]),
        "tau": float(run["tau"]),
        "rho": float(run["rho"]),
        "eps": float(run["eps"]),
        "poles": tuple(float(p) for p in run["sliding_poles"]),
        "design_model": str(run["design_model"]),
    }


def _nominal(settings: EstimatorSettings, ctx: ControllerContext) -> RigParameters:
    """Return the rig's model of ``ctx``, which every estimator but "measured" needs."""
    if ctx.nominal is None:
        raise errors.ConfigError(
            f"controller.estimator = {settings.name!r} needs the rig's model; allowed: a rig scenario, "
            "or controller.estimator = 'measured'"
        )
    return ctx.nominal


def resolved(settings: EstimatorSettings, ctx: ControllerContext, combine: str) -> dict:
    """Return the numbers the estimator runs with.

    Per run: ``bandwidths`` (the rule applied), ``lipschitz`` (levant), ``rate_bounds`` (kalman); and the
    disturbance model ``order`` and the ``resolution``.
    """
    N = ctx.batch
    law = _law_settings(ctx)
    w = _per_run(settings.bandwidths, N, "controller.observer_bandwidth")
    order = settings.order or DEFAULT_ORDER.get(settings.name, 1)
    out = {"name": settings.name, "combine": combine, "resolution": settings.resolution, "order": order}
    if settings.name == "eso":
        if np.any(w == 0):  # the rule on the law's equivalent control and e_hat (its k and sliding poles), the
            # same observer whatever the combination (the ablation compares combinations at one w_o)
            w0 = rule.eso_bandwidth(
                _nominal(settings, ctx),
                ctx.sample_time,
                settings.resolution,
                "proposed",
                "replace",
                law["k"],
                law["tau"],
                law["rho"],
                law["eps"],
                law["poles"],
                law["design_model"],
                settings.delay,
                order=order,
            )
            w = np.where(w == 0, w0, w)
        out["bandwidths"] = w.tolist()
    elif settings.name == "levant":
        bound = rule.levant_bound(_nominal(settings, ctx), settings.voltage_limit, settings.disturbance)
        L = np.where(w == 0, bound, levant.lipschitz_from_bandwidth(w, settings.resolution))
        out["lipschitz"] = L.tolist()
        out["bandwidths"] = ((L / settings.resolution) ** 0.25).tolist()
    else:
        r = _per_run(settings.rate_bounds, N, "controller.disturbance_rate_bound")
        out["rate_bounds"] = np.where(r == 0, rule.DEFAULT_RATE_BOUND, r).tolist()
    return out


def wrap(settings: EstimatorSettings, ctx: ControllerContext, build_inner: Callable[[ControllerContext], object]):
    """Return the controller ``build_inner(context)`` behind the estimator of ``settings``.

    For "measured" it is the bare controller.
    """
    if settings.name == "measured":
        return build_inner(ctx)
    nominal = _nominal(settings, ctx)
    N, h = ctx.batch, ctx.sample_time
    law = _law_settings(ctx)
    T = analytic.phase_variable_transform(nominal)
    info = resolved(settings, ctx, settings.combine)
    if settings.name == "levant":
        designs = None
        st = levant.new_levant_state(info["lipschitz"], T, h, N)
        kernels = (levant.differentiate, levant._no_prediction, levant.reset_levant)  # noqa: SLF001
    else:
        if settings.name == "eso":
            Az, Bz = analytic.phase_variable_model(nominal, variant=law["design_model"])
            order = info["order"]
            designs = [observer.eso_design(Az, Bz[:, 0], T, h, w, order) for w in dict.fromkeys(info["bandwidths"])]
            by_w = dict(zip(dict.fromkeys(info["bandwidths"]), designs, strict=True))
            designs = [by_w[w] for w in info["bandwidths"]]
        else:
            by_r = {
                r: rule.kalman_for(nominal, h, settings.resolution, r, info["order"])
                for r in dict.fromkeys(info["rate_bounds"])
            }
            designs = [by_r[r] for r in info["rate_bounds"]]
        sel = np.zeros((4, 1 if settings.name == "eso" else 2))
        sel[:2] = rule.select_matrix(settings.name)
        st = observer.new_observer_state(designs, sel, N, settings.voltage_limit, settings.delay)
        kernels = (observer.observe, observer.predict, observer.reset_observer)
    has_e = settings.name in WITH_E
    estimate = Estimate(settings.name, "feed", st.xhat, st.zhat, st.ehat if has_e else None)
    inner = build_inner(dataclasses.replace(ctx, estimate=estimate))
    combine = settings.combine
    method = getattr(inner, "external_estimate", None)  # optional in the controller protocol
    external_estimate = method if callable(method) else None
    if combine == "auto":
        takes_e = has_e and external_estimate is not None and external_estimate(0) is not None
        combine = "replace" if takes_e else "feed"
    if combine in ("replace", "both"):
        mode = EXT_REPLACE if combine == "replace" else EXT_ADD
        ext = external_estimate(mode) if external_estimate is not None else None
        if ext is None:
            raise errors.ConfigError(
                f"controller.estimator_combine = {combine!r} is not allowed with controller.law = "
                f"{law['law']!r} (it has no estimate of e to replace); allowed: 'auto', 'feed'"
            )
        st = st._replace(ehat=ext)
    info["combine"] = combine
    wrapped = EstimatedController(inner, st, kernels, has_e, info)
    wrapped.designs = designs
    return wrapped
