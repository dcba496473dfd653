"""Batched MuJoCo stepping: lockstep batches equal single runs.

A failure means the batch axis mixes plants (wrong per-element parameters or
state bookkeeping), or that ``mujoco.batch.Batch`` or ``mujoco.rollout`` does not
reproduce ``mj_step`` from the carried state.
"""

import numpy as np
import pytest

from udesmc import errors, jit
from udesmc.plants.rig import BATCH_MIN, MujocoRig
from udesmc.testbed.config import TestbedConfig as Config  # not "Test*": pytest would try to collect it
from udesmc.testbed.config import apply_overrides
from udesmc.testbed.scenario import model_options, run_scenarios, true_parameters

FACTORS = ("spring_stiffness", "link_inertia", "torque_constant", "back_emf_constant")
#: round-off: the same mj_step sequence in the same order gives bit-equal results
TOL = 1e-12


def _configs(n, extra=(), seed=3):
    """n plants of the 40 % set, 0.1 s each (1000 samples): a mix-up of two plants' parameters already moves
    x, u, sigma and e_hat by 4e-4 to 6e-3 relative (10^8 TOL), and the rollout's missing warm start with Coulomb
    friction by 1.6e-6 (measured on these configs)."""
    rng = np.random.default_rng(seed)
    out = []
    for f in rng.uniform(0.6, 1.4, (n, len(FACTORS))):
        sets = [f"plant.uncertainty.{k}={float(v)!r}" for k, v in zip(FACTORS, f, strict=True)]
        out.append(apply_overrides(Config(), ["run.t_final=0.1", *extra, *sets]))
    return out


def _close(a, b):
    for name in ("x", "u", "sigma", "e_hat"):
        x, y = (getattr(t, name) if name in ("x", "u") else t.signals[name] for t in (a, b))
        assert np.max(np.abs(x - y)) <= TOL * max(1.0, np.max(np.abs(x))), name


@pytest.mark.parametrize(
    "extra", [(), ("plant.timestep=5e-5",), ("plant.inductance=true",)], ids=["substeps1", "substeps2", "inductance"]
)
def test_rollout_equals_loop(extra):
    cfgs = _configs(BATCH_MIN, extra)
    loop = run_scenarios(cfgs, stepping="loop").trajectory
    roll = run_scenarios(cfgs, stepping="rollout").trajectory
    _close(loop, roll)


@pytest.mark.parametrize(
    "extra",
    [(), ("plant.timestep=5e-5",), ("plant.inductance=true",), ('plant.friction="coulomb"',)],
    ids=["substeps1", "substeps2", "inductance", "coulomb"],
)
def test_mujoco_batch_equals_the_loop_to_the_bit(extra):
    """mujoco.batch.Batch carries the whole integration state (the solver's warm start included),
    so it gives the loop's numbers with constraints too (Coulomb friction), where the rollout does not."""
    cfgs = _configs(BATCH_MIN, extra)
    with jit.disabled():  # mj_step from Python on one MjData per plant
        loop = run_scenarios(cfgs, stepping="loop").trajectory
    batch = run_scenarios(cfgs, stepping="batch").trajectory
    for name in ("x", "u"):
        assert np.array_equal(getattr(loop, name), getattr(batch, name)), name
    assert np.array_equal(loop.signals["sigma"], batch.signals["sigma"])


def test_batch_equals_single_runs():
    cfgs = _configs(BATCH_MIN)
    batch = run_scenarios(cfgs).trajectory  # "auto": mujoco.batch at this size
    for i in (0, 3, BATCH_MIN - 1):
        single = run_scenarios([cfgs[i]]).trajectory
        _close(batch.select(i), single)


def test_auto_selection():
    cfg = Config()
    params = [true_parameters(cfg)] * BATCH_MIN
    assert MujocoRig(params[:1], model_options(cfg)).stepping == "loop"
    big = MujocoRig(params, model_options(cfg))
    assert big.stepping == "batch" and big.threads >= 1
    big.close()
    # Coulomb friction is a constraint: the batch carries the solver's warm start, so it is taken too
    fric = apply_overrides(cfg, ['plant.friction="coulomb"'])
    assert MujocoRig(params, model_options(fric)).stepping == "batch"
    with pytest.raises(
        errors.ConfigError, match=r"^stepping = 'threads' is not allowed; allowed: 'auto', 'loop', 'batch', 'rollout'$"
    ):
        MujocoRig(params, model_options(cfg), stepping="threads")
