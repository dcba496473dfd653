"""udesmc.gym: a checked, seeded Gymnasium env whose episodes are the testbed's closed loop.

The central claim: driving the env with a controller of the controller protocol gives the
trajectory ``udesmc run`` computes with the same settings, bit for bit, because the env steps the
testbed's own plant, sensors, disturbance and reference model through the loop core's one
per-sample step (udesmc.simulation.core, udesmc.simulation.kernel).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
import warnings
from importlib.metadata import entry_points

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import udesmc.gym as ugym
from udesmc import cli, jit
from udesmc.control import registry
from udesmc.errors import ConfigError
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios

#: check_env's advice that does not apply: the action is a voltage in V, angles and rates are unbounded
SPACE_ADVICE = (
    "symmetric and normalized space",
    "observation space minimum value is",
    "observation space maximum value is",
    "not having a spec",
)
#: the cross-check's settings: 1 kHz control on 0.1 ms physics (10 substeps), one-sample computation
#: delay, encoder quantization and Quanser's high-pass velocity filter, the Sec. 6 disturbance and 40 %
SETTINGS = [
    "controller.sample_time=0.001",
    "run.t_final=0.1",
    "plant.computation_delay_samples=1",
    "sensors.encoder_counts=4096",
    'sensors.velocity="highpass"',
]


def _env(**kwargs):
    kwargs.setdefault("run", {"t_final": 0.2})
    return ugym.RotaryFlexibleJointEnv(**kwargs)


def _episode(env, actions, seed=None, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = {
        "obs": [obs],
        "reward": [],
        "state": [info["state"]],
        "uncertainty": info["uncertainty"],
        "reference": info["reference"],
    }
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out["obs"].append(obs)
        out["reward"].append(reward)
        out["state"].append(info["state"])
        if terminated or truncated:
            break
    return {k: np.array(v) if isinstance(v, list) else v for k, v in out.items()}


def test_gymnasium_make_builds_the_registered_env_and_steps():
    env = gymnasium.make(ugym.ENV_ID)
    assert isinstance(env.unwrapped, ugym.RotaryFlexibleJointEnv)
    obs, _ = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (4,) and np.isfinite(reward) and not terminated and not truncated
    assert info["t"] == pytest.approx(1 / ugym.DEFAULT_CONTROL_RATE_HZ)
    # the "module:id" form needs only `import gymnasium`
    assert isinstance(gymnasium.make(f"udesmc.gym:{ugym.ENV_ID}").unwrapped, ugym.RotaryFlexibleJointEnv)


def test_the_package_declares_the_gymnasium_entry_point():
    (ep,) = [e for e in entry_points(group="gymnasium.envs") if e.name == "udesmc"]
    assert ep.value == "udesmc.gym:register_envs"
    ep.load()()  # registering again is harmless
    assert ugym.ENV_ID in gymnasium.registry


@pytest.mark.parametrize(
    "kwargs",
    [
        {},
        {"uncertainty": True, "observe_reference": True, "sensors": {"noise_std_rad": 1e-3, "encoder_counts": 4096}},
        {"plant": {"engine": "analytic"}},
    ],
    ids=["default", "sampled", "analytic"],
)
def test_check_env_passes_with_only_the_space_advice(kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(_env(**kwargs))
    other = [str(w.message) for w in caught if not any(a in str(w.message) for a in SPACE_ADVICE)]
    assert not other, other


def test_two_envs_with_the_same_seed_give_bit_identical_episodes():
    kwargs = dict(uncertainty=True, sensors={"noise_std_rad": 1e-3, "encoder_counts": 4096})
    actions = np.random.default_rng(1).uniform(-10, 10, size=(100, 1))
    a, b, c = _env(**kwargs), _env(**kwargs), _env(**kwargs)
    first = [_episode(a, actions, seed=7), _episode(a, actions)]  # the second episode continues the seeding
    second = [_episode(b, actions, seed=7), _episode(b, actions)]
    for x, y in zip(first, second, strict=True):
        for key in ("obs", "reward", "state"):
            assert np.array_equal(x[key], y[key]), key
        assert x["uncertainty"] == y["uncertainty"] and x["reference"] == y["reference"]
    other = _episode(c, actions, seed=8)
    assert other["uncertainty"] != first[0]["uncertainty"] and not np.array_equal(other["obs"], first[0]["obs"])
    assert first[1]["uncertainty"] != first[0]["uncertainty"]  # a new draw per episode


def test_the_plant_built_at_construction_serves_every_episode_with_the_numbers_of_a_fresh_env(monkeypatch):
    """One plant build per env (at construction): a new reference or drawn uncertainty per episode reuses it
    (set_parameters), and each episode equals the same episode of a fresh env to the bit."""
    from udesmc import plants

    builds = []
    build_engine = plants.build_engine
    monkeypatch.setattr(plants, "build_engine", lambda *a, **k: builds.append(a[0]) or build_engine(*a, **k))
    actions = np.random.default_rng(2).uniform(-10, 10, size=(60, 1))
    kept = _env(uncertainty=True)
    episodes = [_episode(kept, actions, seed=7 if i == 0 else None) for i in range(3)]
    assert builds == ["mujoco"]
    assert len({tuple(e["uncertainty"].values()) for e in episodes}) == 3
    for e in episodes:
        options = {"uncertainty": e["uncertainty"], "reference": {"amplitude": e["reference"]}}
        fresh = _episode(_env(), actions, options=options)
        for key in ("obs", "reward", "state"):
            assert np.array_equal(fresh[key], e[key]), key


def _udesmc_run(settings, out):
    """`udesmc run --out OUT --set ...` through cli.main; return (summary.json, the configs and the result of the
    command's own run_scenarios call, caught as it runs: the trajectory the command's numbers come from)."""
    from udesmc.testbed import scenario

    ran = []

    def recording_run_scenarios(configs, *args, **kwargs):
        result = run_scenarios(configs, *args, **kwargs)
        ran.append((list(configs), result))
        return result

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(scenario, "run_scenarios", recording_run_scenarios)
        assert cli.main(["run", "--out", str(out), *[a for s in settings for a in ("--set", s)]]) == 0
    ((configs, result),) = ran
    return json.loads((out / "summary.json").read_text()), configs, result


@pytest.mark.parametrize("law", ["sat", "lqr"])
def test_a_protocol_controller_through_the_env_reproduces_udesmc_run_to_the_bit(law, tmp_path):
    assert registry.is_builtin(law)
    settings = [f"controller.law={law}", *SETTINGS]
    config = cfgmod.apply_overrides(cfgmod.TestbedConfig(), settings)
    summary, configs, result = _udesmc_run(settings, tmp_path / "run")  # the command's run is the reference
    assert configs == [config]
    ref = result.trajectory
    env = ugym.RotaryFlexibleJointEnv(config, control_rate_hz=None, random_reference=False)
    obs, info = env.reset(seed=0)
    ctrl = env.controller
    states, commands, z_m = [info["state"]], [], [info["z_m"]]
    truncated = False
    while not truncated:
        u = ctrl.step(info["t"], obs[None, :])
        commands.append(float(u[0]))
        obs, _, terminated, truncated, info = env.step(u)
        assert not terminated
        states.append(info["state"])
        z_m.append(info["z_m"])
    commands.append(float(ctrl.step(info["t"], obs[None, :])[0]))  # the loop computes the last command too
    states, commands, z_m = np.array(states), np.array(commands), np.array(z_m)
    assert states.shape == ref.x[0].shape
    for name, got, want in (("x", states, ref.x[0]), ("u", commands, ref.u[0]), ("z_m", z_m, ref.extra["z_m"][0])):
        assert np.array_equal(got, want), f"{name}: largest difference {np.max(np.abs(got - want))}"
    # and the numbers the command itself writes
    metrics = summary["metrics"]
    err = states @ analytic.phase_variable_transform(RigParameters.paper()).T - z_m
    rms = np.sqrt(np.mean(err**2, axis=0))
    for j in range(4):
        assert rms[j] == pytest.approx(metrics["tracking_rms"][f"x{j + 1}"], rel=1e-9)
    assert np.max(np.abs(commands)) == pytest.approx(metrics["max_abs_control"], rel=1e-9)


def test_the_reward_is_minus_tracking_error_squared_minus_lambda_du_squared():
    env = _env(du_weight=0.05)
    _, info = env.reset(seed=3)
    actions = [np.array([v]) for v in (2.0, -3.0, 12.0, 12.0)]  # 12 V is clipped to 10 V
    previous = 0.0
    for a in actions:
        _, reward, _, _, info = env.step(a)
        u = float(np.clip(a[0], -10, 10))
        y = info["state"][0] + info["state"][1]
        assert reward == pytest.approx(-((y - info["reference"]) ** 2) - 0.05 * (u - previous) ** 2, rel=1e-12)
        previous = u
    assert info["voltage"] == 10.0


def test_timing_one_step_is_one_control_period_of_integer_physics_steps():
    env = _env(control_rate_hz=1000.0, plant={"timestep": 1e-4})
    assert env.sample_time == 1e-3 and env.substeps == 10 and env.metadata["render_fps"] == 1000.0
    env.reset(seed=0)
    for _ in range(5):
        *_, info = env.step(np.zeros(1))
    assert info["t"] == pytest.approx(5e-3, rel=1e-12)
    with pytest.raises(
        ConfigError,
        match=r"control_rate_hz = 3000.0 is not allowed; allowed: a rate whose period "
        r"1/control_rate_hz is a positive integer multiple of plant.timestep",
    ):
        _env(control_rate_hz=3000.0)


def test_episodes_truncate_at_t_final_and_terminate_on_divergence():
    env = _env(run={"t_final": 0.1}, control_rate_hz=500.0)
    ep = _episode(env, [np.zeros(1)] * 1000, seed=0)
    assert len(ep["reward"]) == 50
    env.reset(seed=0, options={"x0": [2e6, 0.0, 0.0, 0.0]})
    *_, terminated, truncated, info = env.step(np.zeros(1))
    assert terminated and not truncated and info["diverged"]


def test_plant_and_sensor_switches_are_the_testbed_configs():
    env = _env(sensors={"encoder_counts": 4096}, plant={"friction": "coulomb"})
    assert env.config.sensors.encoder_counts == 4096 and env.config.plant.friction == "coulomb"
    ep = _episode(env, [np.array([5.0])] * 20, seed=0)
    counts = ep["obs"][:, :2] / (2 * math.pi / 4096)
    assert np.allclose(counts, np.round(counts), atol=1e-9) and np.any(counts != 0)
    with pytest.raises(ConfigError, match=r"unknown config key 'plant.fricton'; did you mean 'plant.friction'\?"):
        _env(plant={"fricton": "coulomb"})


def test_uncertainty_is_drawn_from_the_40_percent_set_per_episode():
    env = _env(uncertainty=True)
    draws = [env.reset(seed=s)[1]["uncertainty"] for s in range(8)]
    values = np.array([[d[k] for k in cfgmod.UNCERTAINTY_FACTORS] for d in draws])
    assert np.all((values >= 0.6) & (values <= 1.4)) and len({tuple(v) for v in values}) == 8
    assert env.episode_config.plant.uncertainty == draws[-1]
    given = {"spring_stiffness": 1.1, "link_inertia": 0.9, "torque_constant": 1.0, "back_emf_constant": 1.0}
    assert env.reset(seed=0, options={"uncertainty": given})[1]["uncertainty"] == given


def test_the_reference_is_random_per_episode_or_given():
    env = _env(observe_reference=True)
    refs = [env.reset(seed=s)[1]["reference"] for s in range(10)]
    assert all(abs(r) <= 0.5 for r in refs) and len(set(refs)) == 10
    obs, info = env.reset(seed=0, options={"reference": {"amplitude": 0.2}})
    assert info["reference"] == 0.2 and obs[4] == 0.2
    fixed = _env(random_reference=False)
    assert fixed.reset(seed=1)[1]["reference"] == cfgmod.ReferenceConfig().amplitude
    with pytest.raises(ConfigError, match=r"reset options \['x1'\] are not allowed"):
        env.reset(options={"x1": 0})


def test_step_before_reset_is_an_error():
    with pytest.raises(gymnasium.error.ResetNeeded):
        _env().step(np.zeros(1))


_RENDER_SCRIPT = textwrap.dedent("""
    import sys
    import numpy as np, udesmc.gym
    from gymnasium.utils.env_checker import check_env
    env = udesmc.gym.RotaryFlexibleJointEnv(render_mode="rgb_array", width=160, height=120, run={"t_final": 0.2})
    try:
        check_env(env)
        env.reset(seed=0, options={"x0": [0.5, 0.2, 0.0, 0.0]})
        image = env.render()
    except udesmc.gym.RenderUnavailable as exc:
        print("RENDER_UNAVAILABLE", exc)
        sys.exit(0)
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8 and image.std() > 0, (image.shape, image.dtype)
    print("RENDERED")
""")


def test_rgb_array_rendering_through_mujoco_renderer_with_egl():
    """MuJoCo picks its GL backend when it is imported, hence a fresh interpreter with MUJOCO_GL=egl. The
    interpreter's episodes take the numpy path (UDESMC_JIT=0: the same numbers, without loading numba and the
    compiled loop, about 1.3 CPU-s; rendering never runs compiled code)."""
    env = {**os.environ, "MUJOCO_GL": "egl", "OPENBLAS_NUM_THREADS": "1", jit.ENV_SWITCH: "0"}
    proc = subprocess.run([sys.executable, "-c", _RENDER_SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    if "RENDER_UNAVAILABLE" in proc.stdout:
        pytest.skip(proc.stdout.strip())
    assert "RENDERED" in proc.stdout


def test_without_a_gl_context_rendering_is_a_clear_error(monkeypatch):
    """What MuJoCo raises with no display and its default backend becomes RenderUnavailable naming MUJOCO_GL."""

    def no_context(*args, **kwargs):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded into this process")

    monkeypatch.setattr(mujoco, "Renderer", no_context)
    env = _env(render_mode="rgb_array")
    env.reset(seed=0)
    with pytest.raises(
        ugym.RenderUnavailable, match=r"needs an OpenGL context .* set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
    ):
        env.render()


def test_the_env_and_closed_loop_with_the_same_controller_give_the_same_trajectory_to_the_bit():
    """A user's controller class (no kernel: the loop calls its step) driving the env, and closed_loop
    running the same class on the same parts: the same states, commands and reference model."""
    from udesmc.simulation.loop import closed_loop
    from udesmc.testbed.scenario import build

    class Damped:
        """u = -2 (theta - 0.3) - 0.1 theta' (a protocol controller of a user)."""

        sample_time = 2e-3
        batch = 1
        signals: dict = {}

        def reset(self):
            pass

        def step(self, t, y):
            return -2.0 * (y[:, 0] - 0.3) - 0.1 * y[:, 2]

    env = _env(control_rate_hz=500.0, run={"t_final": 0.2}, random_reference=False, uncertainty=True)
    obs, info = env.reset(seed=4)
    ctrl, states, commands = Damped(), [info["state"]], []
    truncated = False
    while not truncated:
        u = ctrl.step(info["t"], obs[None, :])
        commands.append(u[0])
        obs, _, terminated, truncated, info = env.step(u)
        assert not terminated
        states.append(info["state"])
    commands.append(ctrl.step(info["t"], obs[None, :])[0])
    parts = build([env.episode_config])
    parts.sensors.rng = np.random.default_rng(0)  # the env's noise stream is irrelevant here: ideal sensors
    traj = closed_loop(
        parts.plant,
        ctrl,
        env.episode_config.run.t_final,
        sensors=parts.sensors,
        disturbance=parts.disturbance,
        reference_model=parts.reference_model,
    )
    assert np.array_equal(np.array(states), traj.x[0]) and np.array_equal(np.array(commands), traj.u[0])


def test_the_envs_hold_no_per_sample_logic_of_their_own():
    """udesmc.gym never advances, reads or measures a part, evaluates the disturbance or indexes a delay
    ring itself: every sample goes through the loop core (LoopCore.run, prepare, restart, bad_state, ...)."""
    import ast
    from pathlib import Path

    forbidden = {"advance", "measure", "state", "model_step", "disturbance_offsets", "kernel_inputs", "warnings"}
    forbidden |= {"disturbance", "each"}  # d(t) of a DisturbanceBank
    found = []
    for path in sorted(Path(ugym.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in forbidden:
                found.append(f"{path.name}:{node.lineno} .{node.func.attr}()")
            if isinstance(node, ast.Attribute) and node.attr == "pending":
                found.append(f"{path.name}:{node.lineno} .pending")
    assert not found, found


def _readme_block(heading: str) -> str:
    """The first python code block of README.md after ``heading``."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = text[text.index(heading) :]
    start = section.index("```python\n") + len("```python\n")
    return section[start : section.index("```", start)]


@pytest.mark.claims
def test_the_readme_gym_example_reproduces_udesmc_run_bit_for_bit(tmp_path, capsys):
    """README: "Driving it with the config's controller reproduces `udesmc run` bit for bit", with its own
    example (proposed, uncertainty=True, 4096 counts, 1 kHz). The example runs verbatim; a wrapper records
    its actions and infos. The equivalent `udesmc run --set ...` (the episode's drawn factors and reference)
    gives the same states, commands and z_m to the bit (the trajectory of the command's own run_scenarios
    call, caught as it runs, with the episode's config), the command's summary.json the metrics of that
    trajectory, and the printed RMS(y - y_m) is the README's."""
    from udesmc.testbed.scenario import run_metrics

    recorded = {"u": [], "info": []}

    class Recorder(gymnasium.Wrapper):
        def reset(self, **kwargs):
            obs, info = self.env.reset(**kwargs)
            recorded["info"].append(info)
            return obs, info

        def step(self, action):
            recorded["u"].append(float(np.asarray(action)[0]))
            out = self.env.step(action)
            recorded["info"].append(out[4])
            return out

    make = gymnasium.make
    namespace = {}
    gymnasium.make = lambda *a, **k: Recorder(make(*a, **k))
    try:
        exec(compile(_readme_block("## Use it from Gymnasium"), "README.md", "exec"), namespace)
    finally:
        gymnasium.make = make
    printed = capsys.readouterr().out
    env = namespace["env"].unwrapped
    episode = env.episode_config
    assert episode.controller.law == "proposed" and env.uncertainty and episode.sensors.encoder_counts == 4096
    sets = [
        'controller.law="proposed"',
        f"controller.sample_time={episode.controller.sample_time!r}",
        "sensors.encoder_counts=4096",
        f"reference.amplitude={episode.reference.amplitude!r}",
        *[f"plant.uncertainty.{k}={v!r}" for k, v in episode.plant.uncertainty.items()],
    ]
    assert cfgmod.apply_overrides(cfgmod.TestbedConfig(), sets) == episode  # the equivalent `udesmc run` config
    document, configs, ref = _udesmc_run(sets, tmp_path / "run")  # the command's own run is the reference
    assert configs == [episode]
    states = np.array([i["state"] for i in recorded["info"]])
    z_m = np.array([i["z_m"] for i in recorded["info"]])
    assert np.array_equal(states, ref.trajectory.x[0])
    assert np.array_equal(np.array(recorded["u"]), ref.trajectory.u[0, :-1])  # the last command is not applied
    assert np.array_equal(z_m, ref.trajectory.extra["z_m"][0])
    summary = document["metrics"]
    want = run_metrics(ref.trajectory, episode.plant.voltage_limit or None)[0]
    assert summary["tracking_rms"] == dict(want["tracking_rms"])
    assert summary["max_abs_control"] == want["max_abs_control"]
    y_m = ref.trajectory.extra["z_m"][0, 1:, 0]
    rms = np.sqrt(np.mean(np.square(states[1:, 0] + states[1:, 1] - y_m)))
    assert f"{rms:.2g} rad" in printed and "0.0049 rad" in _readme_block("## Use it from Gymnasium")
    assert f"{rms:.2g}" == "0.0049", printed
