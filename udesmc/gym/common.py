"""What the single and the vector env share: the options, an episode's draws, the reward and the scene.

The envs differ only in how many plants step in lockstep; an env of the
vector env and a single env seeded alike draw the same episodes (the same
calls on their own ``np_random`` in the same order: :func:`episode_config`,
then :func:`noise_seed`) and compute the same observations and rewards.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from typing import NamedTuple

import mujoco
import numpy as np

from udesmc import errors
from udesmc.rig.builder import build_scene_spec
from udesmc.testbed import config as cfgmod
from udesmc.testbed import scenario

__all__ = [
    "DEFAULT_CONTROL_RATE_HZ",
    "DU_WEIGHT",
    "NEVER_LAST",
    "RESET_OPTIONS",
    "SECTIONS",
    "VOLTAGE_BOUND",
    "WARNING_STRIDE",
    "EnvSettings",
    "RenderUnavailable",
    "check_reset_options",
    "control_period",
    "env_config",
    "env_settings",
    "episode_config",
    "initial_state",
    "noise_seed",
    "reward",
    "scene_renderer",
]

#: the action box, V (Quanser's DAC range, as plant.voltage_limit's default)
VOLTAGE_BOUND = 10.0
#: default control rate, Hz (Quanser's own controllers run at 500 Hz)
DEFAULT_CONTROL_RATE_HZ = 500.0
#: default weight lambda of (du)^2 in the reward, rad^2/V^2
DU_WEIGHT = 1e-3
#: the config sections the env takes as keyword tables (TestbedConfig's own keys and checks)
SECTIONS = ("plant", "sensors", "controller", "reference", "disturbance", "run")
#: MuJoCo's warnings are counted every WARNING_STRIDE steps (reading them costs as much as the
#: physics); a bad acceleration also makes the state non-finite, which every step checks
WARNING_STRIDE = 32
#: the keys reset(options=...) accepts
RESET_OPTIONS = ("reference", "uncertainty", "x0")
#: the env's samples never include the loop's last one (whose command is not applied)
NEVER_LAST = 2**62


class RenderUnavailable(RuntimeError):
    """No OpenGL context for MuJoCo's renderer on this machine."""


def env_config(config, control_rate_hz, tables: Mapping, flags: Mapping) -> cfgmod.TestbedConfig:
    """Return the env's :class:`TestbedConfig`.

    ``config`` (a config, a TOML path or None), the keyword tables over it, the sample time
    1/``control_rate_hz``; ``flags`` (name -> value) must be booleans.
    """
    if config is None:
        config = cfgmod.TestbedConfig()
    elif not isinstance(config, cfgmod.TestbedConfig):
        config = cfgmod.load_toml(config)
    config = cfgmod.from_dict({k: dict(v) for k, v in tables.items() if v is not None}, config)
    if control_rate_hz is not None:
        config = dataclasses.replace(
            config,
            controller=dataclasses.replace(
                config.controller, sample_time=control_period(control_rate_hz, config.plant.timestep)
            ),
        )
    for name, flag in flags.items():
        if not isinstance(flag, bool):
            raise errors.ConfigError(f"{name} = {flag!r} is not allowed; allowed: True, False")
    return config


class EnvSettings(NamedTuple):
    """What an env derives from its arguments (:func:`env_settings`)."""

    config: cfgmod.TestbedConfig
    sample_time: float  # s, one env step
    substeps: int  # physics steps per env step
    steps: int  # env steps of an episode (run.t_final)
    du_weight: float  # rad^2/V^2, the weight of (du)^2 in the reward


def env_settings(config, control_rate_hz, tables: Mapping, flags: Mapping, du_weight) -> EnvSettings:
    """Return the config (:func:`env_config`), the step, its physics steps, the episode's steps and du_weight."""
    config = env_config(config, control_rate_hz, tables, flags)
    sample_time = config.controller.sample_time
    substeps = errors.integer_multiple("controller.sample_time", sample_time, config.plant.timestep, "plant.timestep")
    steps = int(round(config.run.t_final / sample_time))
    return EnvSettings(
        config, sample_time, substeps, steps, float(errors.positive("du_weight", du_weight, allow_zero=True))
    )


def control_period(rate_hz, timestep: float) -> float:
    """Return 1/rate_hz, checked to be an integer multiple of the physics step."""
    if isinstance(rate_hz, bool) or not isinstance(rate_hz, (int, float, np.integer, np.floating)):
        raise errors.ConfigError(f"control_rate_hz = {rate_hz!r} is not allowed; allowed: a number > 0 (Hz)")
    errors.positive("control_rate_hz", rate_hz)
    period = 1.0 / float(rate_hz)
    try:
        errors.integer_multiple("control period", period, timestep, "plant.timestep")
    except errors.ConfigError:
        raise errors.ConfigError(
            f"control_rate_hz = {rate_hz!r} is not allowed; allowed: a rate whose period 1/control_rate_hz is a "
            f"positive integer multiple of plant.timestep = {timestep!r} s (e.g. {1.0 / (10 * timestep):g} Hz)"
        ) from None
    return period


def check_reset_options(options: Mapping) -> None:
    """Refuse keys of reset(options=...) outside RESET_OPTIONS."""
    unknown = set(options) - set(RESET_OPTIONS)
    if unknown:
        raise errors.ConfigError(
            f"reset options {sorted(unknown)!r} are not allowed; allowed: {', '.join(RESET_OPTIONS)}"
        )


def episode_config(
    config: cfgmod.TestbedConfig, options: Mapping, np_random, uncertainty: bool, random_reference: bool
) -> cfgmod.TestbedConfig:
    """Return one episode's config.

    The uncertainty factors are given, or drawn from ``np_random`` when ``uncertainty``; then the
    reference is given, or its amplitude drawn when ``random_reference``.
    """
    cfg = config
    if options.get("uncertainty") is not None:
        cfg = cfgmod.from_dict({"plant": {"uncertainty": dict(options["uncertainty"])}}, cfg)
    elif uncertainty:
        factors = np_random.uniform(
            1 - cfgmod.UNCERTAINTY_BOUND, 1 + cfgmod.UNCERTAINTY_BOUND, size=len(cfgmod.UNCERTAINTY_FACTORS)
        )
        drawn = dict(zip(cfgmod.UNCERTAINTY_FACTORS, map(float, factors), strict=True))
        cfg = dataclasses.replace(
            cfg, plant=dataclasses.replace(cfg.plant, uncertainty={**cfg.plant.uncertainty, **drawn})
        )
    if options.get("reference") is not None:
        cfg = cfgmod.from_dict({"reference": dict(options["reference"])}, cfg)
    elif random_reference:
        a = abs(cfg.reference.amplitude)
        cfg = dataclasses.replace(
            cfg, reference=dataclasses.replace(cfg.reference, amplitude=float(np_random.uniform(-a, a)))
        )
    return cfg


def noise_seed(np_random) -> int:
    """Draw the seed of an episode's sensor noise generator (after :func:`episode_config`)."""
    return int(np_random.integers(0, 2**63 - 1))


def initial_state(options: Mapping) -> np.ndarray | None:
    """Return the reset option ``x0`` checked ((4,), finite), or None."""
    x0 = options.get("x0")
    if x0 is None:
        return None
    x0_arr = errors.shape("x0", x0, (4,))
    errors.finite("x0", x0_arr)  # returns the same (4,) array
    return x0_arr


def reward(y, r, u, u_prev, du_weight: float):
    """Return -(y - r)^2 - du_weight (u - u_prev)^2 (scalars or arrays: products, the same numbers for both)."""
    e, du = y - r, u - u_prev
    return -(e * e) - du_weight * du * du


def scene_renderer(config: cfgmod.TestbedConfig, width: int, height: int):
    """Return (mujoco.Renderer, model, data) of the rig's scene (floor, light, camera "overview")."""
    model = build_scene_spec(scenario.true_parameters(config), scenario.model_options(config)).compile()
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no display / no EGL / no OSMesa: MuJoCo and PyOpenGL raise different types
        raise RenderUnavailable(
            f"render_mode='rgb_array' needs an OpenGL context and MuJoCo could not create one "
            f"(MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}): {type(exc).__name__}: {exc}; without a display "
            "set MUJOCO_GL=egl or MUJOCO_GL=osmesa before mujoco is imported"
        ) from exc
    return renderer, model, mujoco.MjData(model)
