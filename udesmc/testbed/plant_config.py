"""The testbed's ``[plant]`` table: :class:`PlantConfig`, which embeds the rig's :class:`ModelOptions`.

The keys of ``[plant]`` are the table's own (:data:`PLANT_DEFAULTS`: the engine, the parameter
set, the uncertainty, the computation delay) and those of the model: ``timestep``,
``integrator`` and every exposed setting of every registered effect (:mod:`udesmc.rig.effects`:
spring, voltage_limit, inductance, friction, coulomb_friction, cogging, current_limit,
actuator_delay, and any effect registered later). The model's keys are held by one
:class:`~udesmc.rig.options.ModelOptions` (``PlantConfig.model``), the object the MuJoCo
builder takes, so they are declared once, with one convention for "off" (``"none"``, 0,
``[]``, false: :mod:`udesmc.rig.effects`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from udesmc import errors
from udesmc.control.defaults import SMC_DEFAULTS
from udesmc.plants import ENGINES
from udesmc.rig import effects
from udesmc.rig.options import INTEGRATOR_NAMES, ModelOptions
from udesmc.rig.parameters import RigParameters
from udesmc.testbed import checks

__all__ = [
    "PARAMETER_SETS",
    "PLANT_DEFAULTS",
    "SEC6_UNCERTAINTY",
    "UNCERTAINTY_BOUND",
    "UNCERTAINTY_FACTORS",
    "PlantConfig",
]

#: 40 % uncertainty of Sec. 6, as scale factors on the true plant's parameters (see PlantConfig)
SEC6_UNCERTAINTY = MappingProxyType(
    {"spring_stiffness": 1.4, "link_inertia": 1.4, "torque_constant": 0.6, "back_emf_constant": 0.6}
)
#: the parameters an uncertainty set scales (PlantConfig.uncertainty keys; Sec. 6's four)
UNCERTAINTY_FACTORS = tuple(SEC6_UNCERTAINTY)
#: the uncertainty set: every factor in [1 - UNCERTAINTY_BOUND, 1 + UNCERTAINTY_BOUND] (Sec. 6: 40 %)
UNCERTAINTY_BOUND = 0.4
#: the rig's parameter sets (udesmc.rig.parameters.RigParameters.paper / .quanser)
PARAMETER_SETS = ("paper", "quanser")

#: the ``[plant]`` keys that are not an effect's setting, and their defaults. The physics step is the
#: controller's sample time (one step per control sample, 0.1 ms), not the model file's 0.5 ms
#: (udesmc.rig.options.MODEL_TIMESTEP): the testbed's runs step the rig once per 10 kHz sample.
PLANT_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "engine": "mujoco",
        "parameter_set": "paper",
        "uncertainty": SEC6_UNCERTAINTY,
        "timestep": SMC_DEFAULTS["sample_time"],
        "integrator": "RK4",
        "computation_delay_samples": 0,
    }
)
#: the keys PlantConfig hands to its ModelOptions besides the effects' settings
_MODEL_KEYS = ("timestep", "integrator")


@dataclass(frozen=True, init=False)
class PlantConfig:
    """The simulated rig: ``[plant]``.

    Parameters
    ----------
    engine : str
        A registered testbed engine (:data:`udesmc.plants.ENGINES`): ``"mujoco"`` (the MJCF
        model, default) or ``"analytic"`` (eq. 41, exact ZOH).
    parameter_set : {"paper", "quanser"}
        The nominal parameters: ``"paper"`` (default, Sec. 6) or ``"quanser"``
        (docs/rig-parameters.md).
    uncertainty : dict
        Scale factors of the TRUE plant's parameters against the nominal design model.
        Default: the 40 % of Sec. 6 read as spring stiffness and link inertia +40 % (a
        payload; together they keep K_stiff/J_arm, so T and the matching condition,
        Assumption 1, hold) and motor torque and back-EMF constants -40 % (input gain
        -40 %, like delta_b = -0.4 b in Sec. 5).
    computation_delay_samples : int
        The voltage computed at sample k is applied from sample k + n (a buffer in the
        loop; 0 = none).
    model : ModelOptions, optional
        The model's settings as one object (the keywords below win).
    **settings
        ``timestep`` (physics step, s; default 1e-4, the controller's sample time),
        ``integrator`` (MuJoCo's, default ``"RK4"``) and the setting of every registered
        effect by name (``spring``, ``voltage_limit``, ``inductance``, ``friction``,
        ``coulomb_friction``, ``cogging``, ``current_limit``, ``actuator_delay``: their
        meaning, unit and default in :mod:`udesmc.rig.builtin_effects`). Each reads as an
        attribute (``plant.friction``).

    Notes
    -----
    :meth:`keys` lists every key in the order of :meth:`to_dict`. A key the analytic engine
    does not model (MuJoCo-only) must keep its default there (:func:`udesmc.testbed.checks.analytic_options`).
    """

    engine: str = PLANT_DEFAULTS["engine"]
    parameter_set: str = PLANT_DEFAULTS["parameter_set"]
    uncertainty: dict = field(default_factory=lambda: dict(PLANT_DEFAULTS["uncertainty"]))
    computation_delay_samples: int = PLANT_DEFAULTS["computation_delay_samples"]
    model: ModelOptions = field(default_factory=lambda: ModelOptions(**{k: PLANT_DEFAULTS[k] for k in _MODEL_KEYS}))

    def __init__(self, model: ModelOptions | None = None, **values):
        own = {f.name: f for f in dataclasses.fields(PlantConfig) if f.name != "model"}
        exposed = effects.settings(exposed_only=True)
        changes = {}
        for name, value in values.items():
            if name in own:
                continue
            if name not in _MODEL_KEYS and name not in exposed:
                errors.choice("plant key", name, self.keys())
            changes[name] = value
        for name, f in own.items():
            if name in values:
                object.__setattr__(self, name, values[name])
            elif f.default_factory is not dataclasses.MISSING:
                object.__setattr__(self, name, f.default_factory())
            else:
                object.__setattr__(self, name, f.default)
        if "timestep" in changes:
            errors.positive("plant.timestep", changes["timestep"])
        if "integrator" in changes:
            errors.choice("plant.integrator", changes["integrator"], INTEGRATOR_NAMES)
        checked = {k: exposed[k].value(f"plant.{k}", v) if k in exposed else v for k, v in changes.items()}
        base = model if model is not None else ModelOptions(**{k: PLANT_DEFAULTS[k] for k in _MODEL_KEYS})
        object.__setattr__(self, "model", base.replace(**checked) if checked else base)
        self._check()

    def _check(self) -> None:
        errors.choice("plant.engine", self.engine, ENGINES)
        errors.choice("plant.parameter_set", self.parameter_set, PARAMETER_SETS)
        if not isinstance(self.computation_delay_samples, int) or self.computation_delay_samples < 0:
            raise errors.ConfigError(
                f"plant.computation_delay_samples = {self.computation_delay_samples!r} is not "
                "allowed; allowed: an integer >= 0"
            )
        if not isinstance(self.uncertainty, dict):
            raise errors.ConfigError(
                f"plant.uncertainty = {self.uncertainty!r} is not allowed; allowed: a table of parameter = scale factor"
            )
        names = [f.name for f in dataclasses.fields(RigParameters)]
        for key, val in self.uncertainty.items():
            errors.choice("plant.uncertainty key", key, names)
            if isinstance(val, bool) or not isinstance(val, (int, float)):
                raise errors.ConfigError(
                    f"plant.uncertainty.{key} = {val!r} is not allowed; allowed: a number (a scale factor > 0)"
                )
            errors.positive(f"plant.uncertainty.{key}", val)
        checks.analytic_options(self)

    def __getattr__(self, name: str):
        """Return the model's key ``name`` (``plant.timestep``, ``plant.friction``)."""
        if name.startswith("_") or name == "model":
            raise AttributeError(name)
        if name in _MODEL_KEYS or name in effects.settings(exposed_only=True):
            return getattr(object.__getattribute__(self, "model"), name)
        raise AttributeError(f"'PlantConfig' object has no attribute {name!r}")

    @classmethod
    def keys(cls) -> list[str]:
        """Return every ``[plant]`` key, in the order of :meth:`to_dict`."""
        own = [f.name for f in dataclasses.fields(cls) if f.name != "model"]
        last = own.index("computation_delay_samples")
        return [*own[:last], *_MODEL_KEYS, *effects.settings(exposed_only=True), *own[last:]]

    @classmethod
    def default(cls, key: str):
        """Return the default value of the ``[plant]`` key ``key``."""
        return PLANT_DEFAULTS[key] if key in PLANT_DEFAULTS else effects.settings()[key].default

    def to_dict(self) -> dict:
        """Return every key's value as plain data (the dump in ``udesmc run``'s summary.json)."""
        return {k: dict(v) if isinstance(v, dict) else v for k in self.keys() for v in (getattr(self, k),)}

    def __repr__(self) -> str:
        """Return the keys and values, as a call."""
        return "PlantConfig(" + ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items()) + ")"
