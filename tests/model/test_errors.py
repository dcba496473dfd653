"""Bad parameters and overrides raise ConfigError naming the parameter, its value and the allowed range."""

import dataclasses

import pytest

from udesmc.errors import ConfigError
from udesmc.rig.builder import ModelOptions, build_model
from udesmc.rig.parameters import RigParameters


def test_unknown_parameter_suggests_closest():
    with pytest.raises(
        ConfigError,
        match=r"^parameter = 'spring_stifness' is not allowed; .*"
        r"\(did you mean 'spring_stiffness'\?\)$",
    ):
        RigParameters.paper().scaled(spring_stifness=1.1)


@pytest.mark.parametrize("field", ["servo_inertia", "link_inertia", "spring_stiffness", "armature_resistance"])
def test_negative_or_zero_value_rejected(field):
    with pytest.raises(ConfigError, match=rf"^{field} = -1.0 is not allowed; allowed: finite and > 0$"):
        RigParameters(**{field: -1.0})
    with pytest.raises(ConfigError, match=rf"^{field} = 0.0 is not allowed; allowed: finite and > 0$"):
        RigParameters.paper().scaled(**{field: 0.0})


def test_efficiency_above_one_rejected():
    with pytest.raises(
        ConfigError, match=r"^motor_efficiency = 1.2 is not allowed; allowed: 0 < motor_efficiency <= 1$"
    ):
        RigParameters(motor_efficiency=1.2)


@pytest.mark.parametrize("limit", [-10.0, float("inf")])
def test_voltage_limit_must_be_finite_and_not_negative(limit):
    with pytest.raises(ConfigError, match=rf"^voltage_limit = {limit!r} is not allowed; allowed: finite and >= 0$"):
        build_model(voltage_limit=limit)


@pytest.mark.parametrize("off", [0.0, None])
def test_voltage_limit_zero_or_none_removes_the_limit(off):
    """The one convention for "off" (udesmc.rig.effects): 0, and None in Python, remove the ctrlrange."""
    assert not build_model(voltage_limit=off).actuator_ctrllimited[0]


def test_unknown_option_suggests_closest():
    with pytest.raises(
        ConfigError,
        match=r"^option = 'voltage_limt' is not allowed; .*"
        r"\(did you mean 'voltage_limit'\?\)$",
    ):
        build_model(voltage_limt=5.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"spring": "spring"}, "spring"),
        ({"friction": "viscous"}, "friction"),
        ({"integrator": "rk4"}, "integrator"),
        ({"timestep": 0.0}, "timestep"),
        ({"actuator_delay": -0.001}, "actuator_delay"),
        ({"current_limit": -1.0}, "current_limit"),
        ({"inductance": True}, "timestep"),  # RK4 at 0.5 ms cannot integrate a 69 us current
        ({"friction": "lugre"}, "timestep"),
        ({"actuator": "general", "inductance": True, "integrator": "Euler"}, "actuator"),
    ],
)
def test_bad_options_name_the_option_that_is_not_allowed(kwargs, name):
    with pytest.raises(ConfigError, match=rf"^{name} = \S+ is not allowed"):
        build_model(**kwargs)


def test_options_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        ModelOptions().timestep = 1.0
