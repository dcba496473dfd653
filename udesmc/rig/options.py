"""The switches of the rig model (:class:`ModelOptions`), with the settings of every registered effect.

This module imports no MuJoCo, so the testbed's configuration embeds :class:`ModelOptions`
(``plant.*``) without loading the physics; :mod:`udesmc.rig.builder` builds the model from it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from udesmc import errors
from udesmc.rig import effects

__all__ = ["ACTUATORS", "INTEGRATOR_NAMES", "MODEL_TIMESTEP", "ModelOptions"]

#: MuJoCo's integrators by name (udesmc.rig.builder maps them to mujoco.mjtIntegrator)
INTEGRATOR_NAMES = ("RK4", "Euler", "implicit", "implicitfast")
ACTUATORS = ("auto", "general", "dcmotor")
#: s, the model's own physics step: 0.5 ms = 2 kHz, a divisor of the usual control periods 1 ms and
#: 2 ms, and the timestep of models/rotflex/rotflex.xml. The testbed runs at its controller's sample
#: time instead (udesmc.testbed.config.PLANT_DEFAULTS, 0.1 ms): the model as a file, and a model
#: stepped once per control sample of 10 kHz, are two uses with two defaults.
MODEL_TIMESTEP = 5e-4


@dataclass(frozen=True, init=False)
class ModelOptions:
    """Switches of the rig model. The defaults are exactly the paper's linear model.

    Parameters
    ----------
    timestep : float
        s, physics timestep (default :data:`MODEL_TIMESTEP`, 0.5 ms).
    integrator : {"RK4", "Euler", "implicit", "implicitfast"}
        Default RK4: 4th order, so the discrete model matches the continuous one to ~1e-9 at
        0.5 ms and mjd_transitionFD converts back exactly via logm.
    actuator : {"auto", "general", "dcmotor"}
        ``"auto"`` uses a ``general`` actuator (the paper's torque, exactly) unless an effect
        needs MuJoCo's ``dcmotor`` (inductance, LuGre, cogging).
    effects : mapping, optional
        The effects' settings as a mapping (what :attr:`effects` holds); the keywords below win.
    **settings
        The setting of any registered effect by name (:mod:`udesmc.rig.effects`; the built-in
        ones: ``spring``, ``springs_match_stiffness``, ``voltage_limit``, ``inductance``,
        ``friction``, ``coulomb_friction``, ``lugre``, ``cogging``, ``current_limit``,
        ``actuator_delay``), each off at its off value (the convention:
        :mod:`udesmc.rig.effects`; None is accepted for it). A setting reads as an attribute
        (``options.friction``).

    Attributes
    ----------
    effects : EffectSettings
        Every registered effect's setting by name.
    """

    timestep: float = MODEL_TIMESTEP
    integrator: str = "RK4"
    actuator: str = "auto"
    effects: effects.EffectSettings = field(default_factory=lambda: effects.EffectSettings({}))

    def __init__(
        self,
        timestep: float = MODEL_TIMESTEP,
        integrator: str = "RK4",
        actuator: str = "auto",
        effects: Mapping[str, Any] | None = None,
        **settings,
    ):
        from udesmc.rig import effects as registry

        errors.positive("timestep", timestep)
        errors.choice("integrator", integrator, INTEGRATOR_NAMES)
        errors.choice("actuator", actuator, ACTUATORS)
        values = registry.EffectSettings.of({**dict(effects or {}), **settings})
        object.__setattr__(self, "timestep", float(timestep))
        object.__setattr__(self, "integrator", integrator)
        object.__setattr__(self, "actuator", actuator)
        object.__setattr__(self, "effects", values)
        if actuator == "general" and self.needs_dcmotor:
            raise errors.ConfigError(
                "actuator = 'general' is not allowed with inductance/LuGre/cogging; allowed: 'dcmotor' or 'auto'"
            )

    def __getattr__(self, name: str):
        """Return the effect setting ``name`` (``options.friction``)."""
        if name.startswith("__") or name == "effects":
            raise AttributeError(name)
        values = object.__getattribute__(self, "effects")
        try:
            return values[name]
        except KeyError:
            raise AttributeError(f"'ModelOptions' object has no attribute {name!r}") from None

    @classmethod
    def names(cls) -> list[str]:
        """Return every name :class:`ModelOptions` takes: its own fields and every registered setting."""
        return ["timestep", "integrator", "actuator", *effects.settings()]

    def replace(self, **changes) -> ModelOptions:
        """Return a copy with ``changes`` (fields or settings by name; an unknown name is a ConfigError)."""
        for name in changes:
            errors.choice("option", name, self.names())
        return dataclasses.replace(self, **changes)

    @property
    def needs_dcmotor(self) -> bool:
        """True if a switched-on effect exists only in MuJoCo's ``dcmotor``."""
        return any(e.needs_dcmotor is not None and e.needs_dcmotor(self.effects) for e in effects.effects())

    @property
    def uses_dcmotor(self) -> bool:
        """True if the actuator is a ``dcmotor`` (see :func:`udesmc.rig.builder.dcmotor_constants`)."""
        return self.actuator == "dcmotor" or (self.actuator == "auto" and self.needs_dcmotor)
