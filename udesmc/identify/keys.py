"""The quantities ``udesmc identify`` fits, spelled as ``--set`` keys, and their bounds.

* ``plant.parameters.NAME``: any :class:`~udesmc.rig.parameters.RigParameters` field of the
  true plant (absolute value, SI units), e.g. ``plant.parameters.spring_stiffness``;
  ``plant.parameters.input_gain`` is the input gain (amplifier and torque constant together);
* ``plant.coulomb_friction`` (N m at the load shaft; the base plant's ``friction`` becomes
  ``"coulomb"`` when it is ``"none"``) and ``plant.actuator_delay`` (s);
* ``record.theta_offset`` and ``record.alpha_offset`` (rad), ``record.theta_drift`` and
  ``record.alpha_drift`` (rad/s): the zero of each angle in the record and its slow drift
  (measured = true + offset + drift t). They belong to the record, not to the rig, so they do
  not go into ``calibrated.toml``.

A key is given as ``KEY`` (default bounds, :func:`default_bounds`) or ``KEY=LOW:HIGH``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from udesmc.errors import ConfigError
from udesmc.rig.parameters import RigParameters
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import true_parameters

__all__ = [
    "BOUND_FACTOR",
    "DEFAULT_FIT",
    "HELD",
    "FIXED_BOUNDS",
    "PLANT_KEYS",
    "RECORD_KEYS",
    "FitKey",
    "allowed_keys",
    "default_bounds",
    "drifts",
    "fit_config",
    "initial_value",
    "offsets",
    "parse_fit",
    "plant_parameters",
    "with_values",
]

#: the default fit set: what a position record of the rig determines. The issue's set less the link
#: inertia, which stays at its catalogue value (the link's mass and length give it): with it, the
#: inertias, the stiffness, the input gain, the friction and the total damping scale together without
#: changing the motion (docs/identification.md, "Identifiability"); ``--fit plant.parameters.link_inertia``
#: adds it back, and the report then flags the direction as not determined
DEFAULT_FIT = (
    "plant.parameters.spring_stiffness",
    "plant.parameters.viscous_damping",
    "plant.parameters.servo_inertia",
    "plant.coulomb_friction",
    "plant.parameters.input_gain",
    "plant.actuator_delay",
)
#: the parameter held at its catalogue value so that the default set is identifiable
HELD = "plant.parameters.link_inertia"
RECORD_KEYS = ("record.theta_offset", "record.alpha_offset", "record.theta_drift", "record.alpha_drift")
PLANT_KEYS = ("plant.coulomb_friction", "plant.actuator_delay")
#: default bounds of the keys that are not scaled from their initial value
FIXED_BOUNDS = {
    "plant.coulomb_friction": (0.0, 0.2),
    "plant.actuator_delay": (0.0, 0.02),
    "plant.parameters.input_gain": (0.5, 1.5),
    "record.theta_offset": (-0.2, 0.2),
    "record.alpha_offset": (-0.2, 0.2),
    "record.theta_drift": (-0.05, 0.05),
    "record.alpha_drift": (-0.05, 0.05),
}
#: other RigParameters fields: [initial / BOUND_FACTOR, initial * BOUND_FACTOR]
BOUND_FACTOR = 10.0
#: the efficiencies stay in (0, 1]
_EFFICIENCIES = ("plant.parameters.motor_efficiency", "plant.parameters.gearbox_efficiency")


@dataclass(frozen=True)
class FitKey:
    """One fitted quantity: its key, initial value (from the base config) and bounds."""

    key: str
    initial: float
    low: float
    high: float

    @property
    def name(self) -> str:
        """The last part of the key (``spring_stiffness``, ``coulomb_friction``, ``alpha_offset``)."""
        return self.key.rsplit(".", 1)[1]

    @property
    def scale(self) -> float:
        """A typical size of the quantity: |initial|, or the half-range of the bounds where initial is 0."""
        return abs(self.initial) if self.initial != 0 else 0.5 * (self.high - self.low)


def allowed_keys() -> list[str]:
    """Every key ``--fit`` accepts."""
    names = [f"plant.parameters.{f.name}" for f in dataclasses.fields(RigParameters)]
    return names + list(PLANT_KEYS) + list(RECORD_KEYS)


def initial_value(config: cfgmod.TestbedConfig, key: str) -> float:
    """Return the value of ``key`` in the base config (a record offset: 0)."""
    if key in RECORD_KEYS:
        return 0.0
    if key == "plant.coulomb_friction" and config.plant.friction == "none":
        return 0.0  # no friction in the base rig: the fit starts (and the baseline stays) there
    if key.startswith("plant.parameters."):
        name = key.split(".", 2)[2]
        if name in config.plant.parameters:
            return float(config.plant.parameters[name])
        nominal = RigParameters.quanser() if config.plant.parameter_set == "quanser" else RigParameters.paper()
        return float(getattr(nominal, name))
    return float(getattr(config.plant, key.split(".", 1)[1]))


def default_bounds(key: str, initial: float) -> tuple[float, float]:
    """Default bounds of ``key`` around its initial value (module docstring)."""
    if key in FIXED_BOUNDS:
        low, high = FIXED_BOUNDS[key]
        return min(low, initial), max(high, initial)
    high = initial * BOUND_FACTOR
    if key in _EFFICIENCIES:
        high = 1.0
    return initial / BOUND_FACTOR, high


def parse_fit(specs, config: cfgmod.TestbedConfig) -> list[FitKey]:
    """Return the fit keys of ``--fit`` specs (default :data:`DEFAULT_FIT`).

    Each is checked: known, given once, its bounds around the base config's value.
    """
    specs = list(specs) if specs else list(DEFAULT_FIT)
    keys = allowed_keys()
    out: list[FitKey] = []
    for spec in specs:
        key, sep, bounds = str(spec).partition("=")
        key = key.strip()
        if key not in keys:
            from difflib import get_close_matches

            hint = get_close_matches(key, keys, n=1, cutoff=0.5)
            more = f"; did you mean {hint[0]!r}?" if hint else ""
            raise ConfigError(
                f"--fit {key!r} is not allowed; allowed: plant.parameters.NAME (a RigParameters field), "
                f"{', '.join(PLANT_KEYS + RECORD_KEYS)}{more}"
            )
        if any(k.key == key for k in out):
            raise ConfigError(f"--fit {key!r} is given twice; allowed: each key once")
        initial = initial_value(config, key)
        if sep:
            lo_text, colon, hi_text = bounds.partition(":")
            try:
                low, high = float(lo_text), float(hi_text)
            except ValueError:
                low = high = math.nan
            if not colon or not (math.isfinite(low) and math.isfinite(high)) or not low < high:
                raise ConfigError(f"--fit {spec!r} is not allowed; allowed: KEY or KEY=LOW:HIGH with LOW < HIGH")
        else:
            low, high = default_bounds(key, initial)
        if not low <= initial <= high:
            raise ConfigError(
                f"--fit {spec!r} is not allowed: the base config's value {initial!r} is outside [{low!r}, {high!r}]; "
                "allowed: bounds around the starting value"
            )
        if key.startswith("plant.parameters.") and key != "plant.parameters.input_gain" and low <= 0:
            if key != "plant.parameters.link_damping" or low < 0:
                raise ConfigError(f"--fit {spec!r} is not allowed; allowed: LOW > 0 (a physical parameter)")
        if key == "plant.actuator_delay" and low < 0:
            raise ConfigError(f"--fit {spec!r} is not allowed; allowed: LOW >= 0 (a delay)")
        if key == "plant.coulomb_friction" and low < 0:
            raise ConfigError(f"--fit {spec!r} is not allowed; allowed: LOW >= 0 (a friction torque)")
        out.append(FitKey(key, initial, float(low), float(high)))
    return out


def fit_config(config: cfgmod.TestbedConfig, keys: list[FitKey]) -> cfgmod.TestbedConfig:
    """Return the base config ready for a fit of ``keys``: Coulomb friction switched on where it is fitted."""
    if any(k.key == "plant.coulomb_friction" for k in keys):
        if config.plant.friction == "lugre":
            raise ConfigError(
                "--fit plant.coulomb_friction is not allowed with plant.friction = 'lugre' (the LuGre model has its "
                "own Coulomb level in plant.lugre); allowed: plant.friction = 'none' or 'coulomb'"
            )
        if config.plant.friction == "none":
            coulomb: dict[str, Any] = {"friction": "coulomb"}  # a model key: PlantConfig hands it to its ModelOptions
            config = dataclasses.replace(config, plant=dataclasses.replace(config.plant, **coulomb))
    return config


def with_values(config: cfgmod.TestbedConfig, keys: list[FitKey], values) -> cfgmod.TestbedConfig:
    """``config`` with the plant keys set to ``values`` (the record offsets are not part of a config)."""
    params = dict(config.plant.parameters)
    plant: dict[str, Any] = {}
    for k, v in zip(keys, values, strict=False):
        if k.key.startswith("plant.parameters."):
            params[k.key.split(".", 2)[2]] = float(v)
        elif k.key in PLANT_KEYS:
            plant[k.key.split(".", 1)[1]] = float(v)
    return dataclasses.replace(config, plant=dataclasses.replace(config.plant, parameters=params, **plant))


def offsets(keys: list[FitKey], values) -> tuple[float, float]:
    """(theta offset, alpha offset) in rad from the fitted values (0 where not fitted)."""
    found = {k.key: float(v) for k, v in zip(keys, values, strict=False)}
    return found.get("record.theta_offset", 0.0), found.get("record.alpha_offset", 0.0)


def drifts(keys: list[FitKey], values) -> tuple[float, float]:
    """(theta drift, alpha drift) in rad/s from the fitted values (0 where not fitted)."""
    found = {k.key: float(v) for k, v in zip(keys, values, strict=False)}
    return found.get("record.theta_drift", 0.0), found.get("record.alpha_drift", 0.0)


def plant_parameters(config: cfgmod.TestbedConfig) -> RigParameters:
    """Return the true plant of ``config`` (:func:`udesmc.testbed.scenario.true_parameters`)."""
    return true_parameters(config)
