"""The native vector env: N rigs of :class:`~udesmc.gym.env.RotaryFlexibleJointEnv` in one lockstep batch.

``gymnasium.make_vec("udesmc/RotaryFlexibleJoint-v0", num_envs=N,
vectorization_mode="vector_entry_point")`` builds
:class:`RotaryFlexibleJointVectorEnv`. Its N plants are one testbed batch
(:func:`udesmc.testbed.scenario.build`: MuJoCo's :class:`mujoco.batch.Batch` on
every core from N = 8, the compiled loop below), stepped by the loop core
(:mod:`udesmc.simulation.core`) one control period per :meth:`step`, through the
same per-sample step as the single env and ``udesmc run``. Each env keeps its own
episode: its own ``np_random`` (seeded ``seed + i`` by ``reset(seed=seed)``, as
``SyncVectorEnv`` seeds its envs), its own draws of the uncertainty factors, the
reference amplitude and the sensor noise generator, its own episode time (the
disturbance and the reference at that time), its own plant model. Per index it
gives what ``SyncVectorEnv`` of the single env gives with the same seeds.

Autoreset: Gymnasium's next-step mode (``metadata["autoreset_mode"]`` is
:attr:`gymnasium.vector.AutoresetMode.NEXT_STEP`): the step after an env's
episode ends resets that env (its action is ignored, its reward is 0, it is
neither terminated nor truncated, its ``info`` is the reset's). ``info`` is a
dict of arrays (N, ...) with a ``_key`` mask beside each key, as Gymnasium's
vector envs give it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from udesmc import errors
from udesmc.gym import common
from udesmc.gym.common import DEFAULT_CONTROL_RATE_HZ, DU_WEIGHT, NEVER_LAST, VOLTAGE_BOUND, WARNING_STRIDE
from udesmc.signals import Reference, ReferenceBank
from udesmc.simulation.core import LoopCore
from udesmc.simulation.kernel import Held
from udesmc.testbed import config as cfgmod
from udesmc.testbed import scenario

__all__ = ["AUTORESET_MODE", "RotaryFlexibleJointVectorEnv"]

#: the autoreset mode of the vector env (the only one it implements)
AUTORESET_MODE = AutoresetMode.NEXT_STEP


class RotaryFlexibleJointVectorEnv(gymnasium.vector.VectorEnv):
    """``num_envs`` rigs of :class:`~udesmc.gym.env.RotaryFlexibleJointEnv` stepped in one lockstep batch.

    Action ``Box(-10, 10, (N, 1), float64)``, observation ``Box(-inf, inf, (N, 4), float64)``
    (``(N, 5)`` with ``observe_reference``), rewards, terminations and truncations (N,), ``info``
    a dict of (N, ...) arrays with ``_key`` masks: each row as the single env defines it (its
    docstring has the tables). Next-step autoreset (the module docstring).

    Parameters
    ----------
    num_envs : int
        N >= 1.
    config, control_rate_hz, uncertainty, random_reference, observe_reference, du_weight
        As :class:`~udesmc.gym.env.RotaryFlexibleJointEnv`, shared by every env.
    plant, sensors, controller, reference, disturbance, run : mapping, optional
        Keys of that config section (every realism switch), shared by every env.
    render_mode : None
        The vector env does not render (render a single env).

    ``reset(seed=..., options=...)``: ``seed`` None, an int (env i gets ``seed + i``) or one per
    env; ``options`` (``reference``, ``uncertainty``, ``x0``) apply to every env, as
    ``SyncVectorEnv`` passes them on. ``reset_mask`` is refused: with next-step autoreset an env
    resets itself in the step after its episode ends.
    """

    metadata = {"render_modes": [], "autoreset_mode": AUTORESET_MODE}

    def __init__(
        self,
        num_envs: int = 1,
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
    ):
        errors.integer("num_envs", num_envs, 1)
        if render_mode is not None:
            raise errors.ConfigError(f"render_mode = {render_mode!r} is not allowed; allowed: None (render one env)")
        tables = dict(
            plant=plant, sensors=sensors, controller=controller, reference=reference, disturbance=disturbance, run=run
        )
        flags = dict(uncertainty=uncertainty, random_reference=random_reference, observe_reference=observe_reference)
        config, self.sample_time, self.substeps, self.steps, self.du_weight = common.env_settings(
            config, control_rate_hz, tables, flags, du_weight
        )
        self.config = config
        self.num_envs = N = int(num_envs)
        self.uncertainty, self.random_reference, self.observe_reference = (
            uncertainty,
            random_reference,
            observe_reference,
        )
        self.render_mode = None
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.sample_time}
        self.single_action_space = spaces.Box(-VOLTAGE_BOUND, VOLTAGE_BOUND, shape=(1,), dtype=np.float64)
        self.single_observation_space = spaces.Box(
            -np.inf, np.inf, shape=(5 if observe_reference else 4,), dtype=np.float64
        )
        self.action_space = batch_space(self.single_action_space, N)
        self.observation_space = batch_space(self.single_observation_space, N)
        # one testbed batch of N plants; each env's episode then sets its own plant and reference
        self._parts = parts = scenario.build([config] * N)
        ref = config.reference
        self._references = ReferenceBank([Reference(ref.kind, ref.amplitude, ref.frequency_rad_s)] * N)
        parts.reference_model.reference = self._references
        parts.sensors.rngs = [np.random.default_rng(0) for _ in range(N)]
        self._held = Held(np.zeros(N))
        self._core = LoopCore(
            parts.plant,
            self._held,
            sensors=parts.sensors,
            disturbance=parts.disturbance,
            reference_model=parts.reference_model,
            delay_samples=config.plant.computation_delay_samples,
            block=1,  # each env's episode time is its own: the inputs are made step by step
            sample_time=self.sample_time,
        )
        self._generators: list[np.random.Generator | None] = [None] * N
        self._episodes: list[cfgmod.TestbedConfig] = [config] * N
        self._factors: dict[str, np.ndarray] = {}  # each env's uncertainty factors, by name
        self._k = np.zeros(N, dtype=np.int64)  # each env's sample in its episode
        self._g = 0  # the batch's step (the delay ring's position)
        self._u_prev = np.zeros(N)
        self._warnings = np.zeros(N, dtype=np.int64)
        self._autoreset = np.zeros(N, dtype=bool)
        self._voltage, self._d = np.zeros(N), np.zeros(N)
        self._started = False

    # ------------------------------------------------------------------ episodes
    @property
    def episode_configs(self) -> list[cfgmod.TestbedConfig]:
        """Return each env's :class:`TestbedConfig` of its current episode."""
        return list(self._episodes)

    # one generator per env, as gymnasium's own SyncVectorEnv.np_random (VectorEnv's is one, settable)
    @property  # type: ignore[misc]
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]
        """Return each env's generator (as ``SyncVectorEnv.np_random``)."""
        return tuple(self._generator(i) for i in range(self.num_envs))

    def _generator(self, i: int) -> np.random.Generator:
        generator = self._generators[i]
        if generator is None:
            generator = self._generators[i] = seeding.np_random()[0]
        return generator

    def _new_episode(self, i: int, options: Mapping) -> None:
        """Draw env i's episode (the single env's draws, in its order) and give it to the batch's parts."""
        rng = self._generator(i)
        episode = common.episode_config(self.config, options, rng, self.uncertainty, self.random_reference)
        params = scenario.true_parameters(episode)
        if params != self._parts.plant.params[i]:
            self._parts.plant.set_parameters(i, params)
        ref = episode.reference
        self._references.references[i] = Reference(ref.kind, ref.amplitude, ref.frequency_rad_s)
        rngs = self._parts.sensors.rngs
        assert rngs is not None  # one generator per env, given in __init__
        rngs[i] = np.random.default_rng(common.noise_seed(rng))
        self._episodes[i] = episode
        for name, value in episode.plant.uncertainty.items():
            self._factors.setdefault(name, np.ones(self.num_envs))[i] = float(value)

    def reset(self, *, seed: int | Sequence[int | None] | None = None, options: Mapping | None = None):
        """Start every env's episode (seeded ``seed + i``, or one seed each) and observe sample 0."""
        N = self.num_envs
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * N
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(N)]
        else:
            if isinstance(seed, bool):  # not an int here, nor a sequence (list(True) raised a TypeError)
                raise errors.ConfigError(f"seed = {seed!r} is not allowed; allowed: None, an int or {N} seeds")
            seeds = list(seed)
            if len(seeds) != N:
                raise errors.ConfigError(f"seed = {seed!r} is not allowed; allowed: None, an int or {N} seeds")
        options = dict(options or {})
        if "reset_mask" in options:
            raise errors.ConfigError(
                "reset options ['reset_mask'] are not allowed; allowed: "
                f"{', '.join(common.RESET_OPTIONS)} (next-step autoreset resets an env after its episode ends)"
            )
        common.check_reset_options(options)
        for i, s in enumerate(seeds):
            if s is not None:
                self._generators[i] = seeding.np_random(s)[0]
        for i in range(N):
            self._new_episode(i, options)
        self._started = True
        core = self._core
        core.start(common.initial_state(options))
        self._warnings = core.warnings_each()
        self._k[:] = 0
        self._g = 0
        self._u_prev[:] = 0.0
        self._voltage[:] = 0.0
        self._d[:] = 0.0
        self._autoreset[:] = False
        core.prepare(0, 1, times=self._times())
        core.run(0, 1, 0, NEVER_LAST)  # observe sample 0 of every env
        return self._observe(), self._info(np.zeros(N, dtype=bool))

    def _times(self) -> np.ndarray:
        """Return (1, N): each env's time in its episode."""
        return (self._k * self.sample_time)[None, :]

    def step(self, actions):
        """Step every env one control period (next-step autoreset of the envs whose episode ended)."""
        if not self._started:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        N, core, g = self.num_envs, self._core, self._g
        u = np.clip(np.asarray(actions, dtype=np.float64).reshape(N), -VOLTAGE_BOUND, VOLTAGE_BOUND)
        self._held.u[:] = u
        resetting = self._autoreset.copy()
        with np.errstate(over="ignore", invalid="ignore"):
            core.run(2 * g + 1, 2 * g + 2, g, NEVER_LAST)  # act of every env
            lim = core.plant.input_limit
            applied = core.applied(g)
            self._voltage[:] = applied if lim is None else np.clip(applied, -lim, lim)
            self._d[:] = core.dq[0, :, 0]
            bad_command = core.bad_command(0)
            ids = np.flatnonzero(resetting)
            if ids.size:
                self._autoreset_envs(ids)
            self._g = g = g + 1
            self._k[~resetting] += 1
            core.prepare(g, g + 1, times=self._times())
            core.run(2 * g, 2 * g + 1, g, NEVER_LAST)  # observe of every env
            count = (self._k % WARNING_STRIDE == 0) | (self._k >= self.steps)
            bad = core.bad_state(0) | bad_command
            if count.any():
                bad |= count & (core.warnings_each() > self._warnings)
            x = core.xb[0]
            y, r = x[:, 0] + x[:, 1], core.rb[0]
            rewards = common.reward(y, r, u, self._u_prev, self.du_weight)
        terminated = bad & ~resetting
        truncated = (self._k >= self.steps) & ~terminated & ~resetting
        rewards = np.where(resetting, 0.0, rewards)
        self._u_prev[:] = np.where(resetting, 0.0, u)
        self._voltage[resetting] = 0.0
        self._d[resetting] = 0.0
        self._autoreset = terminated | truncated
        return self._observe(), rewards, terminated, truncated, self._info(terminated)

    def _autoreset_envs(self, ids: np.ndarray) -> None:
        """Start a new episode of the envs ``ids`` (after the batch's act, before its observe)."""
        core = self._core
        for i in ids:
            self._new_episode(int(i), {})
        core.restart(ids)
        self._warnings[ids] = core.warnings_each()[ids]
        self._k[ids] = 0

    def _observe(self) -> np.ndarray:
        core = self._core
        y = core.yb[0]
        return np.concatenate([y, core.rb[0][:, None]], axis=1) if self.observe_reference else y.copy()

    def _info(self, diverged: np.ndarray) -> dict:
        core, N = self._core, self.num_envs
        x = core.xb[0]
        every = np.ones(N, dtype=bool)
        factors = {}
        for name, values in self._factors.items():
            factors[name] = values.copy()
            factors[f"_{name}"] = every.copy()
        info = {
            "t": self._k * self.sample_time,
            "state": x.copy(),
            "y": x[:, 0] + x[:, 1],
            "reference": core.rb[0].copy(),
            "z_m": core.zb[0].copy(),
            "voltage": self._voltage.copy(),
            "disturbance": self._d.copy(),
            "uncertainty": factors,
            "diverged": np.asarray(diverged, dtype=bool).copy(),
        }
        for key in list(info):
            info[f"_{key}"] = every.copy()
        return info

    def close_extras(self, **kwargs) -> None:
        """Stop the batch's threads."""
        self._parts.plant.close()
