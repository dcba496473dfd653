"""Assemble and run a testbed scenario: plant, sensors, controller, signals, metrics.

:func:`build` turns a batch of configs into an :class:`Assembly` (plant,
controller through the controller protocol, sensors, disturbance, reference
model); :func:`run_scenarios` runs it through the one closed-loop core and
computes the metrics. Configs are advanced as one batch when they differ only
in per-run values (the controller's numbers, the plant's uncertainty), so
sweeps and Monte Carlo runs share one loop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from udesmc import errors, metrics, plants
from udesmc.control import model_following
from udesmc.control.guard import build_controller
from udesmc.control.model_following import TAU_LAYER, Design
from udesmc.control.protocol import Controller, ControllerContext
from udesmc.estimation.setup import estimator_settings, wrap
from udesmc.rig import analytic
from udesmc.rig.options import ModelOptions
from udesmc.rig.parameters import RigParameters
from udesmc.sensors import Sensors
from udesmc.signals import Disturbance, DisturbanceBank, Reference, ReferenceModel, reference_model
from udesmc.simulation.rig import simulate_parts
from udesmc.simulation.trajectory import Trajectory
from udesmc.testbed.config import TestbedConfig, section_keys
from udesmc.testbed.results import ChatterMetrics, ResponseMetrics, RunMetrics, ScenarioResult, TrackingRMS

__all__ = [
    "CHATTER_WINDOW_START",
    "ESTIMATOR_SIGNAL_ENTITIES",
    "HF_CUTOFF_HZ",
    "MIN_SAMPLES",
    "PER_RUN",
    "SMC_SIGNAL_ENTITIES",
    "Assembly",
    "ScenarioResult",
    "build",
    "chatter_metrics",
    "controller_context",
    "with_cycle_frequency",
    "design",
    "run_metrics",
    "run_scenarios",
    "resolved_eps",
    "response_metrics",
    "true_parameters",
    "nominal_parameters",
    "model_options",
    "recording_series",
    "TAU_LAYER",
]

#: chatter metrics ignore the first CHATTER_WINDOW_START seconds (initial transient)
CHATTER_WINDOW_START = 2.0
#: E_HF cutoff, Hz: well above the link mode (~4 Hz) and the closed-loop bandwidth (docs/chatter-metrics.md)
HF_CUTOFF_HZ = 20.0

#: per-run fields: may differ between the configs of one batch
PER_RUN = {
    ("controller", "k"),
    ("controller", "tau"),
    ("controller", "eps"),
    ("controller", "rho"),
    ("controller", "alpha"),
    ("plant", "uncertainty"),
    ("plant", "parameters"),
    ("controller", "gate_variable"),
    ("controller", "integrator_policy"),
    ("controller", "ude_order"),
    ("controller", "observer_bandwidth"),
    ("controller", "disturbance_rate_bound"),
}


def nominal_parameters(config: TestbedConfig) -> RigParameters:
    """Return the design model's parameters: the set ``plant.parameter_set`` names."""
    return RigParameters.paper() if config.plant.parameter_set == "paper" else RigParameters.quanser()


def true_parameters(config: TestbedConfig) -> RigParameters:
    """Return the simulated plant's parameters: the nominal set with ``plant.parameters``, times ``uncertainty``."""
    base = nominal_parameters(config)
    if config.plant.parameters:
        base = dataclasses.replace(base, **{k: float(v) for k, v in config.plant.parameters.items()})
    return base.scaled(**config.plant.uncertainty)


def design(config: TestbedConfig) -> Design:
    """Return the model-following SMC design of ``config`` (:func:`udesmc.control.model_following.design`)."""
    c = config.controller
    return model_following.design(
        nominal_parameters(config), c.sliding_poles, c.design_model, *reference_model(config.reference.model)
    )


def resolved_eps(config: TestbedConfig, sb: float) -> float:
    """Eps of ``config``, with 0 meaning the rule rho tau_layer (s b)^2 (see ControllerSettings)."""
    return model_following.resolved_eps(config.controller.eps, config.controller.rho, sb)


#: fewest controller samples a run must have (the chatter window, its second half, needs 16 for Welch)
MIN_SAMPLES = 32


def model_options(config: TestbedConfig) -> ModelOptions:
    """Return the rig model's options of ``config``: the :class:`ModelOptions` its ``[plant]`` embeds."""
    return config.plant.model


def _check_batchable(configs: list[TestbedConfig]) -> None:
    ref = configs[0]
    for i, c in enumerate(configs[1:], 1):
        for sec in ("plant", "sensors", "controller", "reference", "disturbance", "run"):
            a, b = getattr(ref, sec), getattr(c, sec)
            for key in section_keys(a):
                if (sec, key) in PER_RUN:
                    continue
                if getattr(a, key) != getattr(b, key):
                    raise errors.ConfigError(
                        f"config {i}: {sec}.{key} = {getattr(b, key)!r} differs from {getattr(a, key)!r}; "
                        "allowed to differ within a batch: " + ", ".join(sorted(".".join(k) for k in PER_RUN))
                    )


@dataclass
class Assembly:
    """The parts of a batch of runs, ready for :func:`udesmc.simulation.rig.simulate_rig`."""

    plant: plants.rig.MujocoRig | plants.rig.AnalyticRig  # a testbed engine (udesmc.plants.ENGINES)
    controller: Controller
    sensors: Sensors
    disturbance: DisturbanceBank
    reference_model: ReferenceModel
    design: Design


def _reference(config: TestbedConfig, batch: int):
    """r(t) as (N,) for the controller context (one shared buffer, refilled per call)."""
    r = Reference(config.reference.kind, config.reference.amplitude, config.reference.frequency_rad_s)
    buf = np.zeros(batch)

    def reference(t):
        buf[:] = r(t)
        return buf

    reference.at = r.at  # type: ignore[attr-defined]  # a function's attribute: the same values at many times (the compiled loop's block inputs)
    return r, reference


def controller_context(configs: list[TestbedConfig], reference) -> ControllerContext:
    """Return the :class:`ControllerContext` of a batch of configs."""
    cfg = configs[0]
    nom = nominal_parameters(cfg)
    A, B = analytic.theta_alpha_model(nom)
    A_m, B_m = reference_model(cfg.reference.model)
    settings = tuple({f.name: getattr(x.controller, f.name) for f in dataclasses.fields(x.controller)} for x in configs)
    return ControllerContext(
        batch=len(configs),
        sample_time=cfg.controller.sample_time,
        nominal=nom,
        A=A,
        B=B[:, 0],
        reference=reference,
        A_m=A_m,
        B_m=B_m,
        options=dict(getattr(cfg.controller, "options", {}) or {}),
        run_settings=settings,
        physics_timestep=cfg.plant.timestep,
    )


def build(
    configs: list[TestbedConfig],
    engine: str | None = None,
    stepping: str = "auto",
    base_dir: str | Path | None = None,
    plant=None,
) -> Assembly:
    """Assemble the :class:`Assembly` of a batch of configs.

    ``stepping`` selects how a MuJoCo batch is advanced (see :class:`udesmc.plants.rig.MujocoRig`);
    ``base_dir`` is where a ``file.py:Class`` controller is looked for after the
    working directory (the folder of the config file). ``plant``: an earlier assembly's plant of as many
    configs with the same engine and ``plant.model``, reused (elements with other true parameters get
    them by ``set_parameters``); reset it before stepping it.
    """
    if not configs:
        raise errors.ConfigError("configs = [] is not allowed; allowed: at least one config")
    _check_batchable(configs)
    cfg = configs[0]
    N = len(configs)
    des = design(cfg)
    c = cfg.controller
    errors.integer_multiple("controller.sample_time", c.sample_time, cfg.plant.timestep, "plant.timestep")
    if round(cfg.run.t_final / c.sample_time) + 1 < MIN_SAMPLES:
        raise errors.ConfigError(
            f"run.t_final = {cfg.run.t_final!r} is too short; allowed: at least "
            f"{MIN_SAMPLES - 1} controller samples ({(MIN_SAMPLES - 1) * c.sample_time:g} s)"
        )
    r, reference = _reference(cfg, N)
    # a user's class is built behind udesmc.control.guard (checked commands, its exceptions exit 4), and the
    # law behind its estimator (controller.estimator; "measured": the law itself)
    controller = wrap(
        estimator_settings(configs),
        controller_context(configs, reference),
        lambda ctx: build_controller(c.law, ctx, base_dir),
    )
    true = [true_parameters(x) for x in configs]
    engine = engine or cfg.plant.engine
    if engine != cfg.plant.engine:  # the plant's checks for this engine (the analytic one rejects MuJoCo-only options)
        dataclasses.replace(cfg.plant, engine=engine)
    if plant is None:
        plant = plants.build_engine(engine, true, cfg.plant, stepping)  # the registered engine (udesmc.plants)
    else:
        for i, p in enumerate(true):
            if p != plant.params[i]:
                plant.set_parameters(i, p)
    sensors = Sensors(cfg.sensors, c.sample_time, N)
    d = cfg.disturbance
    disturbance = DisturbanceBank([Disturbance(d.kind, d.amplitude, d.frequency_rad_s)] * N)
    model = ReferenceModel(des.A_m, des.B_m, r, c.sample_time, N)
    return Assembly(plant, controller, sensors, disturbance, model, des)


def run_scenarios(
    configs: list[TestbedConfig],
    engine: str | None = None,
    progress=None,
    stepping: str = "auto",
    base_dir: str | Path | None = None,
    on_block=None,
    rule: metrics.StatusRule | None = None,
) -> ScenarioResult:
    """Run the configs as one batch and compute their metrics.

    Parameters
    ----------
    configs : list of TestbedConfig
        The batch; they may differ only in per-run values (``PER_RUN``).
    engine : str, optional
        Run on this registered engine instead of each config's ``plant.engine``.
    progress, on_block : callable, optional
        Handed to :func:`udesmc.simulation.rig.simulate_rig`.
    stepping : str
        How a MuJoCo batch is advanced (:class:`udesmc.plants.rig.MujocoRig`).
    base_dir : path, optional
        Where a ``file.py:Class`` controller is looked for after the working directory.
    rule : StatusRule, optional
        The status rule whose thresholds decide where ``f_ch_hz`` is defined (default thresholds).

    Returns
    -------
    ScenarioResult
        With one :class:`~udesmc.testbed.results.RunMetrics` per run.
    """
    parts = build(configs, engine, stepping, base_dir)
    try:
        cfg = configs[0]
        delay = cfg.plant.computation_delay_samples
        traj = simulate_parts(parts, cfg.run.t_final, progress=progress, delay_samples=delay, on_block=on_block)
    finally:
        parts.plant.close()
    limit = configs[0].plant.voltage_limit or None
    return ScenarioResult(list(configs), parts.design, traj, run_metrics(traj, limit, rule))


def chatter_metrics(volts, sigma, dt: float, rule: metrics.StatusRule | None = None) -> list[ChatterMetrics]:
    """Compute the chatter metrics of each run from its applied voltage and sigma over the window (N, K).

    The one definition every command uses: :func:`udesmc.metrics.chatter_metrics` (cutoff
    ``HF_CUTOFF_HZ``), with ``f_ch_hz`` the Welch peak of the voltage where the status rule
    ``rule`` sees a cycle (:func:`udesmc.metrics.cycle_frequency`), else None, and ``f_dominant_hz``
    the Welch peak in every case.
    """
    rule, spectrum = rule or metrics.StatusRule(), metrics.welch_psd(volts, dt)  # the spectrum once, for all three
    chat = metrics.chatter_metrics(volts, sigma, dt, HF_CUTOFF_HZ, spectrum=spectrum)
    hf_rms = metrics.high_frequency_rms(volts, dt, HF_CUTOFF_HZ, spectrum=spectrum)
    cycle = metrics.cycle_frequency(rule, chat["f_dominant_hz"], chat["hf_ratio"], hf_rms)
    return [
        ChatterMetrics(
            rms_sigma=float(chat["rms_sigma"][i]),
            amplitude=float(chat["amplitude"][i]),
            f_ch_hz=cycle[i],
            tv_rate=float(chat["tv_rate"][i]),
            hf_ratio=float(chat["hf_ratio"][i]),
            zero_crossing_rate=float(chat["zero_crossing_rate"][i]),
            f_dominant_hz=float(chat["f_dominant_hz"][i]),
        )
        for i in range(len(cycle))
    ]


def run_metrics(
    traj: Trajectory, voltage_limit: float | None, rule: metrics.StatusRule | None = None
) -> list[RunMetrics]:
    """Compute the metrics of every run of ``traj``.

    Per run: tracking RMS per phase variable (whole run), max |u|, fraction of samples in voltage
    saturation, and the chatter metrics (after 2 s; :func:`chatter_metrics` with the status rule
    ``rule``).
    """
    err = traj.extra["z"] - traj.extra["z_m"]
    dt = float(traj.t[1] - traj.t[0])
    w = traj.window(min(CHATTER_WINDOW_START, traj.t[-1] / 2))
    volts = traj.extra["voltage"]
    sigma = traj.signals.get("sigma")
    chat = chatter_metrics(volts[:, w], sigma[:, w] if sigma is not None else np.zeros_like(volts[:, w]), dt, rule)
    branch, e_hat = traj.signals.get("branch"), traj.signals.get("e_hat")
    out = []
    for i in range(traj.batch):
        rms = np.sqrt(np.mean(err[i] ** 2, axis=0))
        out.append(
            RunMetrics(
                tracking_rms=TrackingRMS(*(float(rms[j]) for j in range(4))),
                max_abs_control=float(np.max(np.abs(traj.u[i]))),
                max_abs_voltage=float(np.max(np.abs(volts[i]))),
                saturation_fraction=float(np.mean(traj.extra["saturated"][i])),
                fraction_outside_layer=float(np.mean(branch[i])) if branch is not None else 0.0,
                estimation_error_max=float(np.max(np.abs(traj.extra["e_true"][i, w] - e_hat[i, w])))
                if e_hat is not None
                else None,
                chatter=chat[i],
            )
        )
    return out


def with_cycle_frequency(chatter, hf_rms_volts: float, rule: metrics.StatusRule | None = None):
    """Return one run's chatter metrics with ``f_ch_hz`` decided by the status rule ``rule``.

    ``chatter`` is a :class:`ChatterMetrics` or a mapping; :func:`udesmc.metrics.cycle_frequency`
    decides on its ``f_dominant_hz``, ``hf_ratio`` and ``hf_rms_volts``. A record gives a record, a
    mapping a dict.
    """
    rule = rule or metrics.StatusRule()
    cycle = metrics.cycle_frequency(rule, chatter["f_dominant_hz"], chatter["hf_ratio"], hf_rms_volts)[0]
    if isinstance(chatter, ChatterMetrics):
        return dataclasses.replace(chatter, f_ch_hz=cycle)
    return {**chatter, "f_ch_hz": cycle}


def response_metrics(
    traj: Trajectory, config: TestbedConfig, rule: metrics.StatusRule | None = None
) -> list[ResponseMetrics]:
    """Per run: the step response of y = theta + alpha and the figures a side-by-side comparison needs.

    ``step``: :func:`udesmc.metrics.step_metrics` of the true y towards the reference
    amplitude (rise time, 2 % settling time, overshoot, peak |alpha|) for a ``step``
    reference, else None; ``rms_y_minus_r``: RMS of y - r after the chatter window
    start (2 s); ``hf_rms_volts``: RMS of the applied voltage above 20 Hz in that
    window (the dither amplitude when the run does not chatter); ``status``: the
    :func:`udesmc.metrics.status` rule (``rule``, default :class:`~udesmc.metrics.StatusRule`).
    """
    rule = rule or metrics.StatusRule()
    dt = float(traj.t[1] - traj.t[0])
    w = traj.window(min(CHATTER_WINDOW_START, traj.t[-1] / 2))
    y = traj.x[:, :, 0] + traj.x[:, :, 1]
    r, volts = traj.extra["reference"], traj.extra["voltage"][:, w]
    spectrum = metrics.welch_psd(volts, dt)  # once, for both
    hf_rms = metrics.high_frequency_rms(volts, dt, HF_CUTOFF_HZ, spectrum=spectrum)
    hf_ratio = metrics.high_frequency_ratio(volts, dt, HF_CUTOFF_HZ, spectrum=spectrum)
    out = []
    for i in range(traj.batch):
        step = (
            metrics.step_metrics(traj.t, y[i], config.reference.amplitude, alpha=traj.x[i, :, 1])
            if config.reference.kind == "step"
            else None
        )
        out.append(
            ResponseMetrics(
                step=step,
                rms_y_minus_r=float(np.sqrt(np.mean((y[i, w] - r[i, w]) ** 2))),
                hf_rms_volts=float(hf_rms[i]),
                status=metrics.status(
                    rule,
                    diverged=False,
                    hf_ratio=float(hf_ratio[i]),
                    hf_rms=float(hf_rms[i]),
                    max_abs_theta=float(np.max(np.abs(traj.x[i, :, 0]))),
                    max_abs_control=float(np.max(np.abs(traj.u[i]))),
                ),
            )
        )
    return out


#: where the signals of the built-in SMC laws go in a recording (other names: controller/<name>)
SMC_SIGNAL_ENTITIES = {
    "sigma": "sliding/sigma",
    "sigma_star": "sliding/sigma_star",
    "u_eq": "control/u_eq",
    "u_n": "control/u_n",
    "branch": "control/branch",
    "e_hat": "estimator/e_hat",
}
#: where the signals of an estimator in front of a law go (udesmc.control.laws.ESTIMATOR_SIGNALS)
ESTIMATOR_SIGNAL_ENTITIES = {
    "est_y": "estimation/y_hat",
    "est_y_dot": "estimation/y_dot_hat",
    "est_y_ddot": "estimation/y_ddot_hat",
    "est_y_dddot": "estimation/y_dddot_hat",
    "est_e": "estimation/e_hat",
}
#: the true phase variables beside an estimator's estimates (entity stem, column of z)
ESTIMATED_TRUE = (("y", 0), ("y_dot", 1), ("y_ddot", 2), ("y_dddot", 3))


def recording_series(traj: Trajectory, i: int) -> dict[str, np.ndarray]:
    """Return the Rerun time series of run i: entity path -> (K,) array (``docs/recording.md``).

    ``tracking/y`` is the link angle y = theta + alpha (the first phase variable),
    ``tracking/y_m`` the reference model's output and ``tracking/r`` its input,
    ``tracking/error`` y - y_m; ``angles/theta`` and ``angles/alpha`` the true state;
    ``control/voltage`` the applied voltage; the controller's signals under the names of
    ``SMC_SIGNAL_ENTITIES`` (an estimator's: ``ESTIMATOR_SIGNAL_ENTITIES``) or ``controller/<name>``;
    ``estimator/e_true`` the true lumped uncertainty and, with a UDE estimate, ``estimator/error`` =
    e_hat - e_true;
    ``disturbance/d``; behind an estimator its z_hat and e_hat under ``estimation/*_hat`` beside the true
    ``estimation/y`` .. ``estimation/y_dddot`` (z = T x) and ``estimation/e``. Works on a whole trajectory
    and on a block of one.
    """
    y = traj.extra["z"][i, :, 0]
    series = {"tracking/y": y}
    if traj.extra.get("z_m") is not None and traj.extra["z_m"].shape[1]:
        y_m = traj.extra["z_m"][i, :, 0]
        series.update({"tracking/y_m": y_m, "tracking/r": traj.extra["reference"][i], "tracking/error": y - y_m})
    series.update(
        {"angles/theta": traj.x[i, :, 0], "angles/alpha": traj.x[i, :, 1], "control/voltage": traj.extra["voltage"][i]}
    )
    for name, values in traj.signals.items():
        entity = SMC_SIGNAL_ENTITIES.get(name) or ESTIMATOR_SIGNAL_ENTITIES.get(name, f"controller/{name}")
        series[entity] = values[i].astype(float)
    e_true = traj.extra["e_true"][i]
    series["estimator/e_true"] = e_true
    if "e_hat" in traj.signals:
        series["estimator/error"] = series["estimator/e_hat"] - e_true
    if "est_y" in traj.signals:  # an estimator: its estimates beside the true values (docs/estimation.md)
        for stem, j in ESTIMATED_TRUE:
            series[f"estimation/{stem}"] = traj.extra["z"][i, :, j]
        if "est_e" in traj.signals:
            series["estimation/e"] = e_true
    series["disturbance/d"] = traj.disturbance[i]
    return series
