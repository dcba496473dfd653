"""Every registered plant and controller satisfies its protocol, and every pair runs the same numbers on the
compiled loop as on the numpy path (dm_control's suite_test runs over ALL_TASKS the same way).

The registries: :data:`udesmc.plants.PLANTS` (the Sec. 5 plant, the lagged one, the MuJoCo rig, the
analytic rig) and :data:`udesmc.control.registry.BUILTIN` (the paper's five laws and the baselines).
A rig plant runs every built-in controller (through a ControllerContext, as ``udesmc run`` builds them);
a Sec. 5 plant runs the five laws of the sliding-mode engine on the Sec. 5 design. A new registered plant
or controller is covered here without a new test. The equality tolerance is test_kernels.py's 1e-12.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pytest

from udesmc import jit, plants
from udesmc.control import laws, registry
from udesmc.control.protocol import Controller
from udesmc.control.smc import ControllerConfig, SlidingModeController
from udesmc.plants import PLANTS, Plant
from udesmc.plants.linear import SEC5_A, SEC5_B, SEC5_S
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import kernel
from udesmc.simulation.loop import closed_loop
from udesmc.testbed import scenario
from udesmc.testbed.config import TestbedConfig, apply_overrides

RIG_PLANTS = [name for name, entry in PLANTS.items() if entry.design_model == "rig"]
SEC5_PLANTS = [name for name, entry in PLANTS.items() if entry.design_model == "sec5"]
CONTROLLERS = tuple(registry.BUILTIN)
PAIRS = [(p, c) for p in RIG_PLANTS for c in CONTROLLERS] + [(p, law) for p in SEC5_PLANTS for law in laws.LAWS]


def test_the_registry_holds_the_four_plants_and_the_engines_are_the_rig_plants():
    assert set(plants.ALL_PLANTS) == {"sec5_linear", "sec5_lagged", "mujoco", "analytic"}
    assert plants.ENGINES == ("mujoco", "analytic") == tuple(RIG_PLANTS)
    with pytest.raises(Exception, match=r"plant.engine = 'gazebo' is not allowed; allowed: 'mujoco', 'analytic'"):
        apply_overrides(TestbedConfig(), ["plant.engine=gazebo"])


@pytest.mark.parametrize("name", plants.ALL_PLANTS)
def test_every_registered_plant_satisfies_the_plant_protocol(name):
    plant = plants.load(name, batch=2)
    try:
        assert isinstance(plant, Plant) and isinstance(plant, PLANTS[name].plant_class())
        assert plant.batch == 2 and len(plant.state_names) == plant.n
        plant.reset()
        x0 = plant.state(np.empty((2, plant.n)))
        np.testing.assert_array_equal(x0, 0.0)
        offsets = np.asarray(plant.disturbance_offsets(2))
        assert offsets.ndim == 1 and offsets.size >= 1 and np.all(np.diff(offsets) >= 0)
        for _ in range(3):  # a transport delay holds the first input back
            plant.advance(np.array([1.0, -1.0]), np.zeros((2, offsets.size)))
        x1 = plant.state(np.empty((2, plant.n)))
        assert np.all(np.isfinite(x1)) and np.any(x1 != 0.0), "a held input moves the plant"
        assert plant.warnings() == 0
    finally:
        plant.close()


def _rig_config(plant: str, law: str) -> TestbedConfig:
    cfg = apply_overrides(TestbedConfig(), ["run.t_final=0.05", f"plant.engine={plant}"])
    return apply_overrides(cfg, [f'controller.law="{law}"'])


@pytest.mark.parametrize("law", CONTROLLERS)
def test_every_registered_controller_satisfies_the_controller_protocol(law):
    cfg = _rig_config("analytic", law)
    ctx = scenario.controller_context([cfg, cfg], lambda t: np.full(2, 0.5))
    ctl = registry.controller_class(law)(ctx)
    assert isinstance(ctl, Controller) and ctl.sample_time == cfg.controller.sample_time
    ctl.reset()
    u = np.asarray(ctl.step(0.0, np.zeros((2, 4))))
    assert u.shape == (2,) and np.all(np.isfinite(u))
    assert isinstance(ctl.signals, Mapping)
    if law in laws.LAWS:
        assert tuple(ctl.signals) == laws.SIGNALS


def _compiled_body(plant, sensors, model, controller):
    return kernel.compiled_body(plant, sensors, model, controller)


def _sec5_run(plant_name: str, law: str):
    def run():
        plant = plants.load(plant_name, batch=2)
        # tau = 20 ms: slow enough for the lagged plant's 5 ms lag and one-period delay (1 ms diverges there)
        config = ControllerConfig(law=law, sample_time=1e-3, tau=0.02)
        ctl = SlidingModeController(config, SEC5_A, SEC5_B, SEC5_S, batch=2)
        bank = DisturbanceBank([Disturbance("sinusoidal", 0.5, 2.0)] * 2)
        return plant, ctl, closed_loop(plant, ctl, 0.2, disturbance=bank, x0=[[1.0, 0.0], [0.5, -0.2]])

    return run


@pytest.mark.compiled
@pytest.mark.parametrize("plant, law", PAIRS, ids=[f"{p}-{c}" for p, c in PAIRS])
def test_every_registered_plant_and_controller_run_the_same_on_the_compiled_loop_and_numpy(
    plant, law, assert_same_trajectory
):
    """The pair runs; where the registry says the compiled loop has the pair (a plant with ``compiled`` and
    a law of the sliding-mode family) it takes that path, and it equals the numpy path."""
    if PLANTS[plant].design_model == "rig":
        cfgs = [_rig_config(plant, law)] * 2
        parts = scenario.build(cfgs)
        try:
            body = _compiled_body(parts.plant, parts.sensors, parts.reference_model, parts.controller)
        finally:
            parts.plant.close()
        with jit.disabled():
            numpy_path = scenario.run_scenarios(cfgs).trajectory
        before = kernel.runs()[0]
        other = scenario.run_scenarios(cfgs).trajectory
    else:
        run = _sec5_run(plant, law)
        p, ctl, _ = run()
        body = _compiled_body(p, None, None, ctl)
        with jit.disabled():
            numpy_path = run()[2]
        before = kernel.runs()[0]
        other = run()[2]
    expected = PLANTS[plant].compiled and law in laws.LAWS
    assert (body is not None) == expected, f"registry: compiled={PLANTS[plant].compiled} for {plant!r}"
    ran = kernel.runs()[0] - before
    assert (ran > 0) == expected, f"the compiled body ran {ran} half-samples; the registry expects {expected}"
    assert np.all(np.isfinite(numpy_path.x))
    assert_same_trajectory(numpy_path, other)
