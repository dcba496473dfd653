"""An unmodelled effect is one declaration (udesmc.rig.effects): registering a toy effect makes its key a
``udesmc run --set`` key with its default, its builder hook part of the MuJoCo model, its key part of the
analytic engine's refusal, and its entry part of the chatter catalogue; and the built-in effects keep one
convention for "off" in the configuration and the builder.
"""

from __future__ import annotations

import json

import pytest

from udesmc import cli
from udesmc.chatter import plan
from udesmc.errors import ConfigError
from udesmc.rig import effects
from udesmc.rig.builder import build_model
from udesmc.rig.options import ModelOptions
from udesmc.testbed import checks
from udesmc.testbed.config import TestbedConfig, apply_overrides, load_toml
from udesmc.testbed.plant_config import PlantConfig

#: what the toy effect's hook saw, per build
SEEN: list[float] = []


def _toy_on_joints(parts: effects.ModelParts) -> None:
    """A viscous damping added to the link's joint (the toy effect's model)."""
    SEEN.append(parts.values["toy_damping"])
    if parts.values["toy_damping"] > 0:
        parts.alpha.damping = [parts.params.link_damping + parts.values["toy_damping"], 0.0, 0.0]


TOY = effects.Effect(
    name="toy_damping",
    settings=(effects.Setting("toy_damping", 0.0, "N m s/rad, extra link damping (0 = none)", effects.at_least_zero),),
    doc="a toy effect: extra viscous damping of the link",
    on_joints=_toy_on_joints,
    catalogue={"toy_damping": effects.CatalogueEntry(("plant.toy_damping=0.001",), "a toy value")},
)


@pytest.fixture
def toy():
    """The toy effect registered for one test."""
    effects.register_effect(TOY)
    SEEN.clear()
    try:
        yield TOY
    finally:
        effects.unregister_effect(TOY.name)


def test_a_registered_effect_is_a_run_key_with_its_default(toy, tmp_path, capsys):
    """`udesmc run --set plant.toy_damping=...` is accepted, the run's summary.json holds the value (and the
    default when not set), and the builder hook built the model with it."""
    assert TestbedConfig().plant.toy_damping == 0.0
    assert TestbedConfig().to_dict()["plant"]["toy_damping"] == 0.0
    assert apply_overrides(TestbedConfig(), ["plant.toy_damping=0.002"]).plant.toy_damping == 0.002
    rc = cli.main(
        ["run", "--set", "plant.toy_damping=0.002", "--set", "run.t_final=0.01", "--out", str(tmp_path / "a")]
    )
    assert rc == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "a" / "summary.json").read_text())["config"]["plant"]["toy_damping"] == 0.002
    assert SEEN == [0.002]
    toml = tmp_path / "toy.toml"
    toml.write_text("[plant]\ntoy_damping = 0.003\n")
    assert load_toml(toml).plant.toy_damping == 0.003


def test_a_registered_effect_changes_the_model_only_when_on(toy):
    plain, damped = build_model(), build_model(toy_damping=0.5)
    assert damped.dof_damping[1] == pytest.approx(plain.dof_damping[1] + 0.5)
    assert build_model(toy_damping=0.0).dof_damping[1] == plain.dof_damping[1]


def test_a_registered_effect_value_is_checked_by_its_declaration(toy, capsys):
    with pytest.raises(ConfigError, match=r"^plant.toy_damping = -1.0 is not allowed; allowed: finite and >= 0$"):
        apply_overrides(TestbedConfig(), ["plant.toy_damping=-1"])
    with pytest.raises(ConfigError, match=r"did you mean 'plant.toy_damping'"):
        apply_overrides(TestbedConfig(), ["plant.toy_dampin=1"])


def test_a_registered_mujoco_only_effect_is_refused_by_the_analytic_engine(toy, tmp_path, capsys):
    assert "toy_damping" in checks.mujoco_only()
    rc = cli.main(
        ["run", "--set", "plant.engine=analytic", "--set", "plant.toy_damping=0.1", "--out", str(tmp_path / "b")]
    )
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0] == (
        "udesmc: error: plant.toy_damping = 0.1 is not allowed with plant.engine = 'analytic' (the linear model of "
        "eq. 41 has no such effect); allowed: plant.engine=mujoco, or plant.toy_damping = 0.0"
    )
    assert not (tmp_path / "b").exists()


def test_a_registered_effect_enters_the_chatter_catalogue(toy):
    d = plan.load_chatter_definition()
    assert d["effects"]["toy_damping"] == {"set": ["plant.toy_damping=0.001"], "source": "a toy value"}
    assert list(d["effects"])[-1] == "toy_damping", "an entry the definition does not place comes last"
    defn = plan.Definition.parse(d, quick=True)
    assert defn.effects["toy_damping"].plant.toy_damping == 0.001
    laws = {t.key.law for t in plan.catalogue_tasks(defn) if t.key.effect == "toy_damping"}
    assert laws == set(d["controllers"]["laws"])


def test_unregistering_removes_the_key(toy):
    effects.unregister_effect(TOY.name)
    try:
        with pytest.raises(ConfigError, match=r"unknown config key 'plant.toy_damping'"):
            apply_overrides(TestbedConfig(), ["plant.toy_damping=1"])
        assert "toy_damping" not in plan.load_chatter_definition()["effects"]
    finally:
        effects.register_effect(TOY)


def test_an_effect_cannot_take_a_name_in_use():
    for name in ("friction", "timestep", "engine"):
        clash = effects.Effect(name="x", settings=(effects.Setting(name, 0.0, "", effects.at_least_zero),), doc="")
        with pytest.raises(ConfigError, match=rf"setting name '{name}' is not allowed"):
            effects.register_effect(clash)
    with pytest.raises(ConfigError, match=r"effect 'friction' is registered already"):
        effects.register_effect(effects.Effect(name="friction", settings=(), doc=""))


def test_the_chatter_definition_can_only_place_registered_entries():
    d = plan.load_chatter_definition()
    d["effects"] = {**d["effects"], "nothing": plan.REGISTERED}
    with pytest.raises(ConfigError, match=r"no registered effect has the catalogue entry 'nothing'"):
        plan.catalogue(d)


# ------------------------------------------------------------ one convention for "off"
@pytest.mark.parametrize(
    "key, off", [("friction", "none"), ("cogging", ()), ("current_limit", 0.0), ("inductance", False)]
)
def test_the_configuration_and_the_builder_write_off_the_same_way(key, off):
    """PlantConfig's value is the ModelOptions value the builder gets, with no translation; None is the
    off value too in Python."""
    plant = PlantConfig()
    assert getattr(plant, key) == getattr(plant.model, key) == off
    assert getattr(ModelOptions(**{key: None}), key) == off


def test_the_old_toml_and_set_spellings_of_off_are_accepted():
    cfg = apply_overrides(
        TestbedConfig(), ['plant.friction="none"', "plant.current_limit=0", "plant.cogging=[]", "plant.voltage_limit=0"]
    )
    p = cfg.plant
    assert (p.friction, p.current_limit, p.cogging, p.voltage_limit) == ("none", 0.0, (), 0.0)
    assert p.model == ModelOptions(timestep=1e-4, voltage_limit=0.0)
    assert not build_model(options=p.model).actuator_ctrllimited[0], "voltage_limit = 0 removes the ctrlrange"


def test_the_registered_mujoco_only_keys_are_the_refused_ones():
    assert checks.mujoco_only() == (
        "integrator",
        "spring",
        "inductance",
        "friction",
        "coulomb_friction",
        "cogging",
        "current_limit",
        "actuator_delay",
    )
    assert "voltage_limit" not in checks.mujoco_only(), "the analytic rig clamps the voltage too"
