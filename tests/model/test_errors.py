"""Bad parameters and overrides raise ConfigError naming the parameter, its value and the allowed range."""

import pytest

from udesmc.errors import ConfigError
from udesmc.rig.builder import ModelOptions, build_model
from udesmc.rig.parameters import RigParameters


def test_unknown_parameter_suggests_closest():
    with pytest.raises(ConfigError, match="spring_stiffness"):
        RigParameters.paper().scaled(spring_stifness=1.1)


@pytest.mark.parametrize("field", ["servo_inertia", "link_inertia", "spring_stiffness", "armature_resistance"])
def test_negative_or_zero_value_rejected(field):
    with pytest.raises(ConfigError, match=field):
        RigParameters(**{field: -1.0})
    with pytest.raises(ConfigError, match=field):
        RigParameters.paper().scaled(**{field: 0.0})


def test_efficiency_above_one_rejected():
    with pytest.raises(ConfigError, match="motor_efficiency"):
        RigParameters(motor_efficiency=1.2)


@pytest.mark.parametrize("limit", [0.0, -10.0])
def test_voltage_limit_must_be_positive(limit):
    with pytest.raises(ConfigError, match="voltage_limit"):
        build_model(voltage_limit=limit)


def test_unknown_option_suggests_closest():
    with pytest.raises(ConfigError, match="voltage_limit"):
        build_model(voltage_limt=5.0)


@pytest.mark.parametrize("kwargs, name", [
    ({"spring": "spring"}, "spring"),
    ({"friction": "viscous"}, "friction"),
    ({"integrator": "rk4"}, "integrator"),
    ({"timestep": 0.0}, "timestep"),
    ({"actuator_delay": -0.001}, "actuator_delay"),
    ({"current_limit": 0.0}, "current_limit"),
    ({"inductance": True}, "timestep"),  # RK4 at 0.5 ms cannot integrate a 69 us current
    ({"friction": "lugre"}, "timestep"),
    ({"actuator": "general", "inductance": True, "integrator": "Euler"}, "actuator"),
])
def test_bad_options(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        build_model(**kwargs)


def test_options_are_frozen():
    with pytest.raises(AttributeError):
        ModelOptions().timestep = 1.0
