"""The single env ``udesmc/RotaryFlexibleJoint-v0``: one rig stepped by the loop core, one control period a step."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
from gymnasium import spaces

from udesmc import errors
from udesmc.gym import common
from udesmc.gym.common import DEFAULT_CONTROL_RATE_HZ, DU_WEIGHT, NEVER_LAST, VOLTAGE_BOUND, WARNING_STRIDE
from udesmc.plants.rig import AnalyticRig, MujocoRig
from udesmc.simulation.core import BLOCK, LoopCore
from udesmc.simulation.kernel import Held
from udesmc.testbed import config as cfgmod
from udesmc.testbed import scenario

__all__ = ["RotaryFlexibleJointEnv"]


class RotaryFlexibleJointEnv(gymnasium.Env):
    """The Quanser rotary flexible joint (MuJoCo or the analytic model) as a Gymnasium env.

    ## Description

    An SRV02 servo turns a link through two springs (Quanser's rotary flexible joint, the
    plant of Sec. 6 of Suryawanshi, Shendge and Phadke, 2016). One :meth:`step` is one
    control period of the testbed's closed loop (:mod:`udesmc.simulation.core`) with the
    agent in the controller's place: the action (motor voltage) is held over the period
    (after ``plant.computation_delay_samples`` periods, if set), the plant advances
    ``period / plant.timestep`` physics steps with the matched disturbance d(t), then the
    new state is measured and the reference model advanced. The plant, sensors, disturbance
    and reference model are the testbed's own (:func:`udesmc.testbed.scenario.build` of the
    episode's :class:`~udesmc.testbed.config.TestbedConfig`), so a controller of the
    controller protocol driving the env (:attr:`controller`) reproduces ``udesmc run`` with
    the same settings, to the bit.

    ## Action Space

    ``Box(-10, 10, (1,), float64)``; an action outside the box is clipped to it, and the
    plant's own ``plant.voltage_limit`` clamps it again as in the testbed.

    | Num | Action        | Min | Max | Unit |
    |-----|---------------|-----|-----|------|
    | 0   | motor voltage | -10 | 10  | V    |

    ## Observation Space

    ``Box(-inf, inf, (4,), float64)`` (``(5,)`` with ``observe_reference``): the sensor
    model's output (encoder quantization, noise, velocity filter as configured).

    | Num | Observation                          | Min  | Max | Unit  |
    |-----|--------------------------------------|------|-----|-------|
    | 0   | theta, the servo angle (measured)    | -inf | inf | rad   |
    | 1   | alpha, the link deflection           | -inf | inf | rad   |
    | 2   | theta', the servo rate               | -inf | inf | rad/s |
    | 3   | alpha', the deflection rate          | -inf | inf | rad/s |
    | 4   | r, the reference (observe_reference) | -inf | inf | rad   |

    ## Rewards

    -(y - r)^2 - du_weight (u_k - u_{k-1})^2 with the true link angle y = theta + alpha and
    r at the end of the step, u the clipped action (u_{-1} = 0).

    ## Starting State

    At rest (or ``reset(options={"x0": [theta, alpha, theta', alpha']})``); the sensor
    filters start at rest there and the reference model at z_m = 0. With ``uncertainty`` the
    four factors of the 40 % set are drawn per episode, with ``random_reference`` the
    reference amplitude, both from the env's ``np_random``.

    ## Episode End

    Terminated when the loop's divergence policy flags the sample (a non-finite state or
    |x| >= 1e6, checked every step; a MuJoCo warning, counted every ``WARNING_STRIDE``
    steps): ``info["diverged"]``. Truncated at ``run.t_final`` (round(t_final / period) steps).

    ## Info

    ``t``, the true ``state``, ``y``, ``reference``, the reference model's ``z_m``, the applied
    ``voltage``, the ``disturbance`` at the step's start, the episode's ``uncertainty``
    factors, ``diverged``.

    ## Arguments

    | Parameter           | Type                  | Default  | Description                                          |
    |---------------------|-----------------------|----------|------------------------------------------------------|
    | `config`            | TestbedConfig or path | `None`   | the scenario (a TOML file like `udesmc run --config`) |
    | `control_rate_hz`   | float or None         | `500.0`  | steps per second (1/rate a multiple of the timestep)  |
    | `uncertainty`       | bool                  | `False`  | draw the 40 % set (4 factors in [0.6, 1.4]) per episode |
    | `random_reference`  | bool                  | `True`   | draw the amplitude in [-a, a], a = reference.amplitude |
    | `observe_reference` | bool                  | `False`  | append r to the observation                          |
    | `du_weight`         | float                 | `1e-3`   | lambda of the reward, rad^2/V^2                      |
    | `plant` ... `run`   | mapping               | `None`   | keys of that config section (every realism switch)   |
    | `render_mode`       | "rgb_array" or None   | `None`   | MuJoCo's renderer (an OpenGL context)                |
    | `width`, `height`   | int                   | 480, 360 | rendered image size, pixels                          |

    ``config`` defaults to ``TestbedConfig()``; ``control_rate_hz`` None keeps
    ``controller.sample_time``; the tables ``plant``, ``sensors``, ``controller``, ``reference``,
    ``disturbance`` and ``run`` take the keys of ``udesmc run --set``, checked as in a TOML file;
    rendering without a display needs ``MUJOCO_GL=egl`` (or ``osmesa``).

    ``reset(options=...)`` takes ``reference`` (a table of reference keys for this episode),
    ``uncertainty`` (a table of factors for this episode) and ``x0``.
    ``gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")`` gives
    :class:`udesmc.gym.vector.RotaryFlexibleJointVectorEnv`, the same env N times in one
    lockstep batch.

    ## Version History

    * v0: initial version (udesmc 0.x); the native vector env (``vector_entry_point``) added
      with the loop core, with the same observations as ``SyncVectorEnv`` of this env.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": DEFAULT_CONTROL_RATE_HZ}

    def __init__(
        self,
        config: cfgmod.TestbedConfig | str | Path | None = None,
        *,
        control_rate_hz: float | None = DEFAULT_CONTROL_RATE_HZ,
        uncertainty: bool = False,
        random_reference: bool = True,
        observe_reference: bool = False,
        du_weight: float = DU_WEIGHT,
        plant: Mapping | None = None,
        sensors: Mapping | None = None,
        controller: Mapping | None = None,
        reference: Mapping | None = None,
        disturbance: Mapping | None = None,
        run: Mapping | None = None,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
    ):
        tables = dict(
            plant=plant, sensors=sensors, controller=controller, reference=reference, disturbance=disturbance, run=run
        )
        flags = dict(uncertainty=uncertainty, random_reference=random_reference, observe_reference=observe_reference)
        if render_mode is not None:
            errors.choice("render_mode", render_mode, self.metadata["render_modes"])
        for name, size in (("width", width), ("height", height)):
            if not isinstance(size, int) or isinstance(size, bool) or size < 1:
                raise errors.ConfigError(f"{name} = {size!r} is not allowed; allowed: an integer >= 1")
        config, self.sample_time, self.substeps, self.steps, self.du_weight = common.env_settings(
            config, control_rate_hz, tables, flags, du_weight
        )
        self.config = config
        self.uncertainty, self.random_reference, self.observe_reference = (
            uncertainty,
            random_reference,
            observe_reference,
        )
        self.render_mode, self.width, self.height = render_mode, width, height
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.sample_time}
        self.action_space = spaces.Box(-VOLTAGE_BOUND, VOLTAGE_BOUND, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(5 if observe_reference else 4,), dtype=np.float64)
        self._held = Held(np.zeros(1))
        self._parts: scenario.Assembly | None = None
        self._core: LoopCore | None = None
        self._episode: cfgmod.TestbedConfig | None = None
        self._render = None
        # every setting checked now, not at the first reset; the plant is kept for the episodes (a reset
        # builds a new one only for another engine or model: a drawn uncertainty replaces its model)
        self._plant: MujocoRig | AnalyticRig | None = scenario.build([config]).plant
        self._rig: tuple | None = self._rig_of(config)

    # ------------------------------------------------------------------ episodes
    @property
    def episode_config(self) -> cfgmod.TestbedConfig | None:
        """Return the :class:`TestbedConfig` of the current episode (sampled factors and reference included)."""
        return self._episode

    @property
    def controller(self):
        """Return the controller ``controller.law`` names, built by the registry for the current episode.

        Its context holds the episode's reference, nominal model and sample time, and :meth:`reset`
        resets it: call ``controller.step(info["t"], obs[None, :4])`` for each action.
        """
        if self._parts is None:
            raise gymnasium.error.ResetNeeded("call reset() before using the controller")
        return self._parts.controller

    def reset(self, *, seed: int | None = None, options: Mapping | None = None):
        """Start an episode (its draws from ``np_random``, then the loop core's start and first observe)."""
        super().reset(seed=seed)
        options = dict(options or {})
        common.check_reset_options(options)
        episode = common.episode_config(self.config, options, self.np_random, self.uncertainty, self.random_reference)
        if self._parts is None or episode != self._episode:
            if self._rig != self._rig_of(episode):
                self._close_plant()
            try:
                self._parts = scenario.build([episode], plant=self._plant)
            except BaseException:  # the kept plant may hold part of the episode's models: build anew next time
                self._close_plant()
                raise
            self._plant, self._rig = self._parts.plant, self._rig_of(episode)
            self._episode = episode
            parts = self._parts
            self._core = LoopCore(
                parts.plant,
                self._held,
                sensors=parts.sensors,
                disturbance=parts.disturbance,
                reference_model=parts.reference_model,
                delay_samples=episode.plant.computation_delay_samples,
                block=BLOCK,
                sample_time=self.sample_time,
            )
        parts, core = self._parts, self._core
        assert parts is not None and core is not None  # built above for this episode
        # the sensor noise of each episode comes from the env's seeded generator
        parts.sensors.rng = np.random.default_rng(common.noise_seed(self.np_random))
        x0 = common.initial_state(options)
        parts.controller.reset()  # the user's controller, reset with the episode
        core.start(x0)
        self._warnings = core.warnings_each()
        self._k, self._kb, self._u_prev = 0, 0, 0.0
        self._voltage = self._d = 0.0
        core.prepare(0, core.block)
        core.run(0, 1, 0, NEVER_LAST)  # observe sample 0
        return self._observe(0), self._info(0, False)

    def step(self, action):
        """Hold ``action`` over one control period: the loop core's act of sample k, then observe of k + 1."""
        if self._core is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        core, k = self._core, self._k
        u = np.clip(np.asarray(action, dtype=np.float64).reshape(1), -VOLTAGE_BOUND, VOLTAGE_BOUND)
        self._held.u[:] = u
        j = k - self._kb
        with np.errstate(over="ignore", invalid="ignore"):
            if j + 1 < core.block:  # act of k and observe of k + 1: one call of the per-sample step
                core.run(2 * k + 1, 2 * k + 3, self._kb, NEVER_LAST)
            else:  # the block ends with sample k: the next block's inputs come between the two
                core.run(2 * k + 1, 2 * k + 2, self._kb, NEVER_LAST)
            lim = core.plant.input_limit
            applied = float(core.applied(k)[0])
            self._voltage = applied if lim is None else float(np.clip(applied, -lim, lim))
            self._d = float(core.dq[j, 0, 0])
            bad_command = bool(core.bad_command(j)[0])
            if j + 1 == core.block:
                self._kb = k + 1
                core.prepare(self._kb, self._kb + core.block)
                core.run(2 * k + 2, 2 * k + 3, self._kb, NEVER_LAST)
            self._k = k + 1
            j1 = self._k - self._kb
            count = self._k % WARNING_STRIDE == 0 or self._k >= self.steps
            diverged = bool(
                core.bad_state(j1)[0] or bad_command or (count and (core.warnings_each() > self._warnings)[0])
            )
            x = core.xb[j1, 0]
            y, r = float(x[0] + x[1]), float(core.rb[j1, 0])
            reward = float(common.reward(y, r, float(u[0]), self._u_prev, self.du_weight))
        self._u_prev = float(u[0])
        return self._observe(j1), reward, diverged, self._k >= self.steps and not diverged, self._info(j1, diverged)

    def _observe(self, j: int) -> np.ndarray:
        """Return the observation of row j: the measurement (and r)."""
        core = self._core
        assert core is not None  # observed only after reset()
        y = core.yb[j, 0]
        return np.append(y, core.rb[j, 0]) if self.observe_reference else y.copy()

    def _info(self, j: int, diverged: bool) -> dict:
        core, episode = self._core, self._episode
        assert core is not None and episode is not None  # only after reset()
        x = core.xb[j, 0]
        return {
            "t": self._k * self.sample_time,
            "state": x.copy(),
            "y": float(x[0] + x[1]),
            "reference": float(core.rb[j, 0]),
            "z_m": core.zb[j, 0].copy(),
            "voltage": self._voltage,
            "disturbance": self._d,
            "uncertainty": dict(episode.plant.uncertainty),
            "diverged": diverged,
        }

    # ------------------------------------------------------------------ rendering
    def render(self):
        """Return the rig at the current state as an (height, width, 3) uint8 image (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._core is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        if self._render is None:
            self._render = common.scene_renderer(self._episode, self.width, self.height)
        renderer, model, data = self._render
        x = self._core.xb[self._k - self._kb, 0]
        data.joint("theta").qpos[0], data.joint("alpha").qpos[0] = x[0], x[1]
        data.joint("theta").qvel[0], data.joint("alpha").qvel[0] = x[2], x[3]
        mujoco.mj_forward(model, data)
        renderer.update_scene(data, camera="overview")
        return renderer.render()

    @staticmethod
    def _rig_of(config: cfgmod.TestbedConfig):
        """Return what a built plant is made for besides its true parameters: the engine and the model options."""
        return config.plant.engine, config.plant.model

    def _close_plant(self) -> None:
        if self._plant is not None:
            self._plant.close()
        self._plant = self._rig = self._parts = self._core = None

    def close(self):
        """Release the plant and the renderer."""
        self._close_plant()
        if self._render is not None:
            self._render[0].close()
            self._render = None
