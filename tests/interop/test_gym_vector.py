"""udesmc.gym's native vector env: SyncVectorEnv's numbers per index, in one lockstep batch.

The claim: ``gymnasium.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")``
steps N rigs as one testbed batch (mujoco.batch from N = 8) through the loop core's per-sample
step, and env i gives what env i of ``SyncVectorEnv`` of the single env gives with the same seeds:
the same observations, rewards, terminations, truncations and info, also across Gymnasium's
next-step autoresets at different times. A failure means the batch mixes up envs (seeds, draws,
models, episode times) or steps them differently from the single env.
"""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import udesmc.gym as ugym
from udesmc.errors import ConfigError

#: every realism switch the single env's tests use, short episodes (32 steps at 500 Hz)
REALISM = dict(
    uncertainty=True,
    observe_reference=True,
    run={"t_final": 0.064},
    plant={"computation_delay_samples": 1, "friction": "coulomb", "inductance": True},
    sensors={"noise_std_rad": 1e-3, "encoder_counts": 4096, "velocity": "highpass"},
)
#: the reference model's state z_m (info only) comes from a (N, 4) @ (4, 4) product in the batch and a
#: (1, 4) @ (4, 4) one in the single env: OpenBLAS rounds those differently in the last bit
Z_M_TOL = 1e-12


def _pair(n, **kwargs):
    native = gymnasium.make_vec(ugym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    sync = gymnasium.make_vec(ugym.ENV_ID, num_envs=n, vectorization_mode="sync", **kwargs)
    return native, sync


def _equal(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    return x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


def _same_info(a: dict, b: dict, path=""):
    assert a.keys() == b.keys(), (path, sorted(a), sorted(b))
    for key in a:
        if isinstance(a[key], dict):
            _same_info(a[key], b[key], f"{path}{key}.")
        elif key == "z_m":
            np.testing.assert_allclose(a[key], b[key], rtol=Z_M_TOL, atol=Z_M_TOL, err_msg=path + key)
        else:
            assert a[key].dtype == b[key].dtype, (path + key, a[key].dtype, b[key].dtype)
            assert _equal(a[key], b[key]), (path + key, a[key], b[key])


def _run_both(native, sync, steps, seed=3, actions=None, options=None):
    """Step both with the same actions; assert every index equal at every step; return the steps' flags."""
    rng = np.random.default_rng(seed)
    ov, iv = native.reset(seed=seed, options=options)
    os_, is_ = sync.reset(seed=seed, options=options)
    assert np.array_equal(ov, os_)
    _same_info(iv, is_)
    ends = []
    for t in range(steps):
        a = rng.uniform(-10, 10, native.action_space.shape) if actions is None else actions(t)
        out_v, out_s = native.step(a), sync.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated"), out_v[:4], out_s[:4], strict=True):
            assert _equal(x, y), (t, name, x, y)
        _same_info(out_v[4], out_s[4])
        ends.append(out_v[2] | out_v[3])
    return np.array(ends)


def test_make_vec_builds_the_native_vector_env_with_next_step_autoreset():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns about a missing or mistyped autoreset_mode
        env = gymnasium.make_vec(ugym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(env, VectorEnv) and isinstance(env, ugym.RotaryFlexibleJointVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert env.num_envs == 3 and env.unwrapped.spec.id == ugym.ENV_ID
    assert env.action_space == batch_space(env.single_action_space, 3)
    assert env.observation_space == batch_space(env.single_observation_space, 3)
    assert env.unwrapped._parts.plant.stepping == "loop"  # below mujoco.batch's size
    env.close()


@pytest.mark.claims
def test_64_envs_give_sync_vector_envs_numbers_per_index_across_autoresets():
    """At 64 envs (mujoco.batch on every core) with every realism switch, uncertainty drawn per env and
    episode, observations bit for bit across two next-step autoresets of every env, at 8 different steps of
    the batch: env i's first episode ends at step 1 + i % 8 (a non-finite action terminates it; not at step 0,
    whose NaN reward Gymnasium's passive checker of the sync env would warn about), its second one (32 steps)
    by truncation 33 steps later, so 43 steps cover both autoresets of every env (the steps after its two
    ends). Random actions otherwise, as in the other tests."""
    n = 64
    first_end = 1 + np.arange(n) % 8
    rng = np.random.default_rng(3)

    def actions(t):
        a = rng.uniform(-10, 10, (n, 1))
        a[first_end == t, 0] = np.nan
        return a

    native, sync = _pair(n, **REALISM)
    assert native.unwrapped._parts.plant.stepping == "batch" and native.unwrapped.steps == 32
    ends = _run_both(native, sync, 43, actions=actions)
    assert ends.sum(axis=0).min() >= 2  # every env ended (and was reset) at least twice
    envs = np.arange(n)
    assert ends[first_end, envs].all() and ends[first_end + 33, envs].all() and ends.sum() == 2 * n
    draws = np.array(native.unwrapped._factors["link_inertia"])
    assert len(set(draws.tolist())) == 64  # each env its own draw
    native.close()
    sync.close()


def test_an_env_ending_early_resets_alone_and_keeps_its_own_episode_time():
    """A non-finite action terminates env 2 at step 3 (the loop's divergence policy: a bad command); it
    resets at step 4 while the others go on, so from then on the envs' episode times differ (the
    disturbance and reference at each env's own time), as in SyncVectorEnv."""
    n = 10

    def actions(t):
        a = np.full((n, 1), 1.5)
        if t == 3:
            a[2, 0] = np.nan
        return a

    kwargs = dict(REALISM, reference={"kind": "sinusoidal", "frequency_rad_s": 40.0})
    native, sync = _pair(n, **kwargs)
    ends = _run_both(native, sync, 40, actions=actions)
    assert ends[3, 2] and not ends[3, [0, 1, 3]].any()
    t = native.unwrapped._k * native.unwrapped.sample_time
    assert len(set(np.round(t, 9).tolist())) == 2  # env 2 lives in another episode time than the rest
    native.close()
    sync.close()


@pytest.mark.compiled
@pytest.mark.parametrize("n", [1, 5])
def test_small_batches_on_the_compiled_loop_give_the_same_numbers(n):
    native, sync = _pair(n, **REALISM)
    assert native.unwrapped._parts.plant.stepping == "loop"
    _run_both(native, sync, 30)


def test_the_analytic_engine_agrees_with_sync_within_1e_9():
    """The analytic rig's batch product (einsum over per-plant matrices) rounds differently from a single
    plant's matrix product, so here the agreement is 1e-9, not the bit."""
    kwargs = dict(uncertainty=True, run={"t_final": 0.064}, plant={"engine": "analytic", "voltage_limit": 10.0})
    native, sync = _pair(8, **kwargs)
    rng = np.random.default_rng(0)
    ov, _ = native.reset(seed=1)
    os_, _ = sync.reset(seed=1)
    for _ in range(40):
        a = rng.uniform(-10, 10, (8, 1))
        (ov, rv, *_), (os_, rs, *_) = native.step(a), sync.step(a)
        np.testing.assert_allclose(ov, os_, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(rv, rs, rtol=1e-9, atol=1e-12)


def test_gymnasium_checks_for_vector_envs():
    """What Gymnasium checks of a vector env: spaces batched from the single env's, observations in the
    observation space, seeding determinism (data_equivalence of two seeded resets and rollouts), fresh
    arrays each step, the info masks, and its wrappers that require next-step autoreset."""
    env = gymnasium.make_vec(ugym.ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", **REALISM)
    obs, info = env.reset(seed=11)
    assert env.observation_space.contains(obs)
    assert all(np.all(info[f"_{k}"]) for k in info if not k.startswith("_"))
    actions = env.action_space.sample()
    first = [env.reset(seed=11), env.step(actions), env.step(actions)]
    second = [env.reset(seed=11), env.step(actions), env.step(actions)]
    assert data_equivalence(first, second, exact=True)
    obs1 = env.step(actions)[0]
    obs2 = env.step(actions)[0]
    assert obs1 is not obs2 and not np.shares_memory(obs1, obs2)
    assert env.observation_space.contains(obs2)
    wrapped = gymnasium.wrappers.vector.NormalizeObservation(gymnasium.wrappers.vector.RecordEpisodeStatistics(env))
    wrapped.reset(seed=0)
    for _ in range(40):  # past the episode end (32 steps): the statistics wrapper sees the autoreset
        *_, info = wrapped.step(actions)
    env.close()


def test_seeds_none_int_or_one_per_env():
    env = gymnasium.make_vec(ugym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", uncertainty=True)
    a = env.reset(seed=[7, 8, 9])[1]["uncertainty"]["spring_stiffness"]
    b = env.reset(seed=7)[1]["uncertainty"]["spring_stiffness"]
    assert np.array_equal(a, b)
    single = ugym.RotaryFlexibleJointEnv(uncertainty=True)
    assert single.reset(seed=8)[1]["uncertainty"]["spring_stiffness"] == a[1]
    c = env.reset()[1]["uncertainty"]["spring_stiffness"]  # each env's generator goes on
    assert not np.array_equal(a, c)
    with pytest.raises(ConfigError, match=r"seed = \[1, 2\] is not allowed; allowed: None, an int or 3 seeds"):
        env.reset(seed=[1, 2])
    with pytest.raises(ConfigError, match=r"reset options \['reset_mask'\] are not allowed"):
        env.reset(options={"reset_mask": np.ones(3, dtype=bool)})
    with pytest.raises(gymnasium.error.ResetNeeded):
        gymnasium.make_vec(ugym.ENV_ID, num_envs=2, vectorization_mode="vector_entry_point").step(np.zeros((2, 1)))


def test_the_readme_vector_example_runs():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = text[text.index("**Many envs at once.**") :]
    start = section.index("```python\n") + len("```python\n")
    namespace = {}
    exec(compile(section[start : section.index("```", start)], "README.md", "exec"), namespace)
    envs = namespace["envs"]
    assert isinstance(envs, ugym.RotaryFlexibleJointVectorEnv) and namespace["obs"].shape == (64, 4)
    assert len(set(namespace["info"]["uncertainty"]["link_inertia"].tolist())) == 64
    envs.close()
