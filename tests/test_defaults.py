"""Each concept is declared once: the default tables and the classes that take their defaults agree, and
the repeated tables (law names, sat readings, signal names) are one object everywhere.

A failure means a default or a name was changed in one place and not in the table it comes from (or
the other way round): change the table (udesmc/control/defaults.py, udesmc/testbed/config.py,
udesmc/testbed/plant_config.py, udesmc/rig/builtin_effects.py), not the class.
"""

from __future__ import annotations

import dataclasses

import pytest

import udesmc.config
from udesmc import estimation
from udesmc.control import defaults, laws, model_following, registry, smc, smc_kernel
from udesmc.estimation import estimated
from udesmc.rig import effects
from udesmc.rig.options import MODEL_TIMESTEP, ModelOptions
from udesmc.testbed import config as cfgmod
from udesmc.testbed import scenario
from udesmc.testbed.plant_config import PLANT_DEFAULTS, PlantConfig


def _field_defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        out[f.name] = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    return out


def test_the_engine_takes_every_default_from_its_table():
    assert _field_defaults(smc.ControllerConfig) == dict(defaults.SMC_DEFAULTS)
    assert smc.ControllerConfig() == smc.ControllerConfig(**defaults.SMC_DEFAULTS)


def test_the_testbed_controller_takes_every_default_from_its_table():
    table = dict(cfgmod.CONTROLLER_DEFAULTS)
    table["options"] = dict(table["options"])
    assert _field_defaults(cfgmod.ControllerSettings) == table


def test_the_testbed_table_derives_from_the_engine_and_the_built_in_laws():
    """Law and sample time from the engine; every key the built-in laws read from their table; nothing else
    (the free options) besides."""
    table = cfgmod.CONTROLLER_DEFAULTS
    assert table["law"] == defaults.SMC_DEFAULTS["law"]
    assert table["sample_time"] == defaults.SMC_DEFAULTS["sample_time"]
    for key, value in defaults.MODEL_FOLLOWING_DEFAULTS.items():
        assert table[key] == value, key
    assert set(table) - set(defaults.MODEL_FOLLOWING_DEFAULTS) == {"law", "sample_time", "options"}


def test_the_built_in_laws_share_the_engine_gains_and_differ_in_eps_by_the_one_declared_rule():
    """eps = 0.02 (a width) for the engine, EPS_RULE = 0 (the rule rho tau_layer (s b)^2) for the built-in
    laws: the one difference, declared once; every other shared key has the engine's value."""
    mf, engine = defaults.MODEL_FOLLOWING_DEFAULTS, defaults.SMC_DEFAULTS
    shared = set(mf) & set(engine)
    assert {k for k in shared if mf[k] != engine[k]} == {"eps"}
    assert mf["eps"] == defaults.EPS_RULE == 0.0 and engine["eps"] == 0.02
    assert model_following.resolved_eps(defaults.EPS_RULE, 5.0, 100.0) == 5.0 * defaults.TAU_LAYER * 100.0**2
    assert model_following.resolved_eps(0.02, 5.0, 100.0) == 0.02


def test_a_run_without_controller_settings_takes_the_built_in_laws_defaults():
    """ModelFollowingSMC fills a key the run does not set from MODEL_FOLLOWING_DEFAULTS."""
    cfg = cfgmod.TestbedConfig()
    ctx = scenario.controller_context([cfg], lambda t: 0.0)
    full = model_following.Proposed(ctx).engine.config
    bare = model_following.Proposed(dataclasses.replace(ctx, run_settings=({},))).engine.config
    for name in ("k", "tau", "eps", "rho", "alpha"):
        assert list(getattr(full, name)) == list(getattr(bare, name)), name


def test_the_plant_takes_its_defaults_from_its_table_and_the_effect_registry():
    plant = PlantConfig()
    for key in PlantConfig.keys():
        want = PLANT_DEFAULTS[key] if key in PLANT_DEFAULTS else effects.settings()[key].default
        assert getattr(plant, key) == want, key
        assert PlantConfig.default(key) == want, key
    assert set(PlantConfig.keys()) == set(PLANT_DEFAULTS) | set(effects.settings(exposed_only=True))


def test_the_testbed_steps_the_rig_once_per_control_sample_and_the_model_file_at_its_own_step():
    """The two physics steps are two declared facts: the testbed's is derived from the controller's sample
    time, the model's (models/rotflex/rotflex.xml) is MODEL_TIMESTEP."""
    assert PlantConfig().timestep == defaults.SMC_DEFAULTS["sample_time"] == cfgmod.ControllerSettings().sample_time
    assert ModelOptions().timestep == MODEL_TIMESTEP == 5e-4
    from udesmc.rig.builder import scene_path

    assert 'timestep="0.0005"' in scene_path().with_name("rotflex.xml").read_text()


def test_the_model_options_and_the_plant_share_the_effects_defaults():
    options, plant = ModelOptions(), PlantConfig()
    for name, setting in effects.settings().items():
        assert getattr(options, name) == setting.default, name
        if setting.exposed:
            assert getattr(plant, name) == getattr(plant.model, name) == setting.default, name


def test_the_gathered_defaults_hold_every_table():
    every = udesmc.config.defaults()
    for key, value in cfgmod.CONTROLLER_DEFAULTS.items():
        assert every[f"controller.{key}"] == value, key
    for key in PlantConfig.keys():
        assert every[f"plant.{key}"] == PlantConfig.default(key), key
    for key, value in defaults.SMC_DEFAULTS.items():
        assert every[f"smc.{key}"] == value, key
    assert every["model.timestep"] == MODEL_TIMESTEP and every["sensors.encoder_counts"] == 0
    every["controller.k"] = -1.0
    assert udesmc.config.defaults()["controller.k"] == 5.0, "defaults() returns a copy"


def test_the_tables_are_read_only():
    with pytest.raises(TypeError):
        defaults.SMC_DEFAULTS["eps"] = 1.0  # type: ignore[index]
    with pytest.raises(TypeError):
        cfgmod.CONTROLLER_DEFAULTS["k"] = 1.0  # type: ignore[index]


@pytest.mark.parametrize(
    "name, owners",
    [
        ("LAWS", (smc.LAWS, smc_kernel.LAWS, registry.SMC_LAWS)),
        ("SAT_READINGS", (smc.SAT_READINGS, smc_kernel.SAT_READINGS)),
        ("SIGNALS", (smc.SIGNALS, smc_kernel.SIGNAL_ROWS)),
        ("ESTIMATOR_SIGNALS", (estimated.ESTIMATE_SIGNALS,)),
        ("ESTIMATORS", (estimation.ESTIMATORS,)),
        ("ESTIMATOR_COMBINES", (estimation.COMBINES,)),
        ("ESTIMATORS_WITH_E", (estimation.WITH_E,)),
        ("GATE_VARIABLES", (smc.GATE_VARIABLES,)),
        ("INTEGRATOR_POLICIES", (smc.INTEGRATOR_POLICIES,)),
    ],
)
def test_each_table_of_names_is_one_object(name, owners):
    for table in owners:
        assert table is getattr(laws, name)


def test_the_kernel_codes_are_the_positions_in_the_tables():
    assert [smc_kernel.SIGN, smc_kernel.SAT, smc_kernel.UDE1, smc_kernel.UDE2, smc_kernel.PROPOSED] == [
        laws.LAWS.index(n) for n in ("sign", "sat", "ude1", "ude2", "proposed")
    ]
    assert [smc_kernel.SAT_STANDARD, smc_kernel.SAT_GAIN, smc_kernel.SAT_CONSTANT] == [0, 1, 2]
    assert laws.SAT_READINGS[0] == defaults.SMC_DEFAULTS["sat_reading"]


def test_every_built_in_law_has_its_class_and_its_recording_entity():
    for law in laws.LAWS:
        cls = registry.controller_class(law)
        assert cls.law == law and cls.__name__ == laws.LAW_CLASSES[law]
    assert set(scenario.SMC_SIGNAL_ENTITIES) == set(laws.SIGNALS)
    assert set(scenario.ESTIMATOR_SIGNAL_ENTITIES) == set(laws.ESTIMATOR_SIGNALS)


def test_the_reference_at_many_times_is_one_function():
    """ReferenceModel.kernel_inputs and the model-following law's kernel inputs give the same r."""
    import numpy as np

    from udesmc.signals import Reference, ReferenceModel, reference_model, values_at

    r = Reference("square", 0.5, 2.0)
    times = np.arange(50) * 0.01
    model = ReferenceModel(*reference_model("unity_dc"), r, 0.01, 3)
    np.testing.assert_array_equal(model.kernel_inputs(times), values_at(r, times, 3))
    plain = values_at(lambda t: float(r(t)), times, 3)  # without .at: one call per time
    np.testing.assert_array_equal(plain, values_at(r, times, 3))
