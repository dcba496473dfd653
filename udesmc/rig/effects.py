"""The registry of the rig's unmodelled effects: each effect declared once, as one :class:`Effect`.

One declaration gives everything the project needs to know of an effect:

* its settings (:class:`Setting`): each is the configuration key ``plant.NAME``
  (``udesmc run --set plant.NAME=VALUE``, TOML ``[plant]``) and the field ``NAME`` of
  :class:`udesmc.rig.options.ModelOptions`, with its default and its check;
* its builder hooks: what :func:`udesmc.rig.builder.build_spec` does to the MuJoCo model
  (after the joints, on the motor, or as keyword arguments of MuJoCo's ``dcmotor``);
* ``mujoco_only``: the analytic engine (the linear model of eq. 41) refuses a value other
  than the default (:func:`udesmc.testbed.checks.analytic_options`);
* its entries in the chatter study's catalogue (``udesmc chatter``, :func:`udesmc.chatter.plan.catalogue`).

The built-in effects are declared in :mod:`udesmc.rig.builtin_effects`; another is added with
:func:`register_effect` (recipe: ``docs/architecture.md``, "How to add an effect").

**The convention for "off"** (one for the configuration and the builder): a setting is off at
its off value, which is ``"none"`` for a choice of kinds (``friction``), ``0`` for a quantity
(``current_limit``, ``actuator_delay``, ``voltage_limit``), ``[]`` for a list of numbers
(``cogging``) and ``false`` for a switch (``inductance``). The off value is the default except
where the rig has the effect by default (``voltage_limit = 10`` V, Quanser's DAC). In Python,
``None`` is accepted for the off value too (the builder's convention before udesmc 0.2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from udesmc import errors

__all__ = [
    "RESERVED_NAMES",
    "CatalogueEntry",
    "Effect",
    "EffectSettings",
    "ModelParts",
    "Setting",
    "at_least_zero",
    "catalogue",
    "effects",
    "flag",
    "mujoco_only_settings",
    "numbers",
    "one_of",
    "register_effect",
    "setting",
    "settings",
    "unregister_effect",
]

#: names an effect's setting may not take: the fields of ModelOptions and of the testbed's [plant] table
RESERVED_NAMES = frozenset(
    {"timestep", "integrator", "actuator", "effects", "engine", "parameter_set", "uncertainty", "model"}
    | {"computation_delay_samples"}
)


# ------------------------------------------------------------------ checks
def one_of(*allowed: str) -> Callable[[str, Any], str]:
    """Make a check: the value is one of ``allowed`` (the error suggests the closest)."""

    def check(label: str, value) -> str:
        return errors.choice(label, value, allowed)

    return check


def at_least_zero(label: str, value) -> float:
    """Check a finite number >= 0 (0 = off) and return it as a float."""
    return float(errors.positive(label, value, allow_zero=True))


def flag(label: str, value) -> bool:
    """Check true or false."""
    if not isinstance(value, bool):
        raise errors.ConfigError(f"{label} = {value!r} is not allowed; allowed: true or false")
    return value


def numbers(count: int, *, empty: bool, what: str, positive: bool = False) -> Callable[[str, Any], tuple]:
    """Make a check: a list of ``count`` finite numbers (> 0 with ``positive``), or [] (off) with ``empty``.

    ``what`` names the numbers in the message; the value is returned as a tuple of floats.
    """

    def check(label: str, value) -> tuple:
        items = value.tolist() if hasattr(value, "tolist") else value
        ok = isinstance(items, (list, tuple)) and len(items) in ((0, count) if empty else (count,))
        ok = ok and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in items)
        ok = ok and not (positive and any(v <= 0 for v in items))
        if not ok:
            shown = list(items) if isinstance(items, (list, tuple)) else items
            sign = "positive" if positive else "finite"
            allowed = f"[] or {count} {sign} numbers" if empty else f"{count} {sign} numbers"
            raise errors.ConfigError(f"{label} = {shown!r} is not allowed; allowed: {allowed} ({what})")
        return tuple(float(v) for v in items)

    return check


# ------------------------------------------------------------ declarations
@dataclass(frozen=True)
class Setting:
    """One setting of an effect.

    Parameters
    ----------
    name : str
        ``plant.NAME`` in the testbed configuration, ``NAME`` in :class:`~udesmc.rig.options.ModelOptions`.
    default : object
        The default value; its type is the type the configuration accepts (``float``, ``bool``,
        ``str``, ``tuple`` of floats).
    doc : str
        What the setting means, with its unit.
    check : callable
        ``check(label, value) -> value``: the value checked and normalised, or a
        :class:`~udesmc.errors.ConfigError` naming ``label`` (the key as the user wrote it).
    off : object, optional
        The off value when it is not the default (``voltage_limit``: 0).
    exposed : bool
        False for a builder-only setting (a field of ModelOptions, not a configuration key).
    """

    name: str
    default: Any
    doc: str
    check: Callable[[str, Any], Any]
    off: Any = None
    exposed: bool = True

    @property
    def off_value(self):
        """The value that switches the effect off."""
        return self.default if self.off is None else self.off

    def value(self, label: str, value):
        """``value`` checked and normalised (None: the off value)."""
        return self.off_value if value is None else self.check(label, value)


@dataclass(frozen=True)
class CatalogueEntry:
    """One entry of the chatter study's catalogue: the effect switched on at a representative value.

    ``set`` holds testbed overrides over the study's base (``udesmc run --set`` syntax), ``source``
    says where the value comes from, ``predict`` marks a linear lag or delay (harmonic balance and
    the LPRS then apply to the sign and sat laws).
    """

    set: tuple[str, ...]
    source: str
    predict: bool = False

    def as_definition(self) -> dict:
        """Return the entry as a table of ``experiments/chatter.toml``'s ``[effects]``."""
        out: dict = {"set": list(self.set), "source": self.source}
        if self.predict:
            out["predict"] = True
        return out


@dataclass
class ModelParts:
    """What a builder hook works on: the MuJoCo spec of the rig being built and its named parts.

    ``mujoco`` is the ``mujoco`` module (a hook needs no import of its own); ``values`` the
    settings of every registered effect by name; ``motor`` is None for the joint hooks.
    """

    mujoco: Any
    spec: Any
    params: Any
    timestep: float
    integrator: str
    values: Mapping[str, Any]
    chassis: Any
    link: Any
    theta: Any
    alpha: Any
    motor: Any = None


@dataclass(frozen=True)
class Effect:
    """One unmodelled effect of the rig (see the module docstring).

    Parameters
    ----------
    name : str
        The effect's name (unique).
    settings : tuple of Setting
        Its configuration keys; their names are unique across effects.
    doc : str
        One line: what the effect is.
    mujoco_only : bool
        Only the MuJoCo engine models it (the analytic engine refuses a value other than the default).
    on_joints : callable, optional
        ``on_joints(parts)``: the builder hook after every body, joint and site of the rig exist,
        before the motor (:class:`ModelParts`).
    on_motor : callable, optional
        ``on_motor(parts)``: the builder hook after the motor actuator exists (``parts.motor``).
    needs_dcmotor : callable, optional
        ``needs_dcmotor(values) -> bool``: the effect needs MuJoCo's ``dcmotor`` actuator.
    dcmotor : callable, optional
        ``dcmotor(values, params, constants) -> dict``: keyword arguments of
        ``MjsActuator.set_to_dcmotor`` (``constants``: :func:`udesmc.rig.builder.dcmotor_constants`).
    check : callable, optional
        ``check(values, timestep, integrator, params)``: limits that span settings (raise ConfigError).
    catalogue : mapping of str to CatalogueEntry
        The effect's entries in the chatter study's catalogue (entry names unique across effects).
    """

    name: str
    settings: tuple[Setting, ...]
    doc: str
    mujoco_only: bool = True
    on_joints: Callable[[ModelParts], None] | None = None
    on_motor: Callable[[ModelParts], None] | None = None
    needs_dcmotor: Callable[[Mapping[str, Any]], bool] | None = None
    dcmotor: Callable[[Mapping[str, Any], Any, dict], dict] | None = None
    check: Callable[[Mapping[str, Any], float, str, Any], None] | None = None
    catalogue: Mapping[str, CatalogueEntry] = field(default_factory=dict)


# ---------------------------------------------------------------- registry
_EFFECTS: dict[str, Effect] = {}


def register_effect(effect: Effect) -> Effect:
    """Add ``effect`` to the registry (after the built-in effects) and return it.

    Raises ConfigError when its name, a setting's name or a catalogue entry's name is taken.
    """
    if effect.name in _EFFECTS:
        raise errors.ConfigError(f"effect {effect.name!r} is registered already")
    taken = {s.name for e in _EFFECTS.values() for s in e.settings} | RESERVED_NAMES
    entries = {n for e in _EFFECTS.values() for n in e.catalogue}
    for s in effect.settings:
        if s.name in taken or not s.name.isidentifier():
            raise errors.ConfigError(
                f"effect {effect.name!r}: setting name {s.name!r} is not allowed; allowed: an identifier "
                "not used by another effect or by the [plant] table"
            )
        taken.add(s.name)
    for n in effect.catalogue:
        if n in entries:
            raise errors.ConfigError(f"effect {effect.name!r}: catalogue entry {n!r} is registered already")
    _EFFECTS[effect.name] = effect
    return effect


def unregister_effect(name: str) -> None:
    """Remove the effect ``name`` (for tests that register a toy effect)."""
    del _EFFECTS[name]


def effects() -> tuple[Effect, ...]:
    """Every registered effect, in the order of registration (the built-in ones first)."""
    return tuple(_EFFECTS.values())


def settings(exposed_only: bool = False) -> dict[str, Setting]:
    """Name -> :class:`Setting` of every registered effect (``exposed_only``: the configuration keys)."""
    return {s.name: s for e in _EFFECTS.values() for s in e.settings if s.exposed or not exposed_only}


def setting(name: str) -> Setting | None:
    """Return the setting ``name``, or None."""
    return settings().get(name)


def mujoco_only_settings() -> tuple[str, ...]:
    """Return the configuration keys only the MuJoCo engine models (the analytic engine's refusal)."""
    return tuple(s.name for e in _EFFECTS.values() if e.mujoco_only for s in e.settings if s.exposed)


def catalogue() -> dict[str, CatalogueEntry]:
    """Entry name -> :class:`CatalogueEntry` of every registered effect, in registration order."""
    return {n: entry for e in _EFFECTS.values() for n, entry in e.catalogue.items()}


class EffectSettings(Mapping):
    """The settings of every registered effect by name: an immutable, hashable mapping.

    A setting registered after the mapping was made reads as its default.
    """

    __slots__ = ("_values",)
    _values: dict[str, Any]

    def __init__(self, values: Mapping[str, Any]):
        object.__setattr__(self, "_values", dict(values))

    def __getitem__(self, name: str):
        """Return the setting ``name`` (its default when it was registered after this mapping was made)."""
        try:
            return self._values[name]
        except KeyError:
            s = setting(name)
            if s is None:
                raise
            return s.default

    def __iter__(self) -> Iterator[str]:
        """Iterate over the names: every registered setting, then any other this mapping holds."""
        return iter({**{n: None for n in settings()}, **self._values})

    def __len__(self) -> int:
        """Return the number of names."""
        return len(set(settings()) | set(self._values))

    def __hash__(self) -> int:
        """Hash the settings that differ from their defaults (so registering an effect keeps the hash)."""
        changed = ((k, v) for k, v in self._values.items() if (s := setting(k)) is None or v != s.default)
        return hash(tuple(sorted(changed)))

    def __eq__(self, other) -> bool:
        """Compare the items with another mapping's."""
        return isinstance(other, Mapping) and dict(self.items()) == dict(other.items())

    def __setattr__(self, name, value):
        """Refuse every change."""
        raise AttributeError("EffectSettings is immutable")

    def __repr__(self) -> str:
        """Return the items' representation."""
        return f"EffectSettings({dict(self.items())!r})"

    def __reduce__(self):
        """Pickle the values (for worker processes)."""
        return (EffectSettings, (self._values,))

    @classmethod
    def of(cls, values: Mapping[str, Any], prefix: str = "", exposed_only: bool = False) -> EffectSettings:
        """Make the settings of every registered effect from ``values`` (checked) or their defaults.

        The labels of the messages are ``prefix + name``.

        A name that is not a registered setting raises ConfigError naming the closest one.
        """
        known = settings(exposed_only)
        out = {}
        for name, value in values.items():
            if name not in known:
                errors.choice(f"{prefix}setting" if prefix else "option", name, list(known))
            out[name] = known[name].value(prefix + name, value)
        return cls({n: out.get(n, s.default) for n, s in known.items()} | {n: v for n, v in out.items()})


from udesmc.rig import builtin_effects  # noqa: E402, F401  (registers the built-in effects)
