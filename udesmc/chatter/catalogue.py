"""The chatter study's catalogue of effects: the definition's entries and those of the registered effects.

``experiments/chatter.toml``'s ``[effects]`` lists the catalogue; an unmodelled effect of the rig
declares its own entries (:class:`udesmc.rig.effects.Effect`, ``catalogue``), so a new effect
appears in the study without a line in the definition. :func:`catalogue` merges the two.
"""

from __future__ import annotations

from udesmc import errors
from udesmc.reports import load_definition
from udesmc.rig import effects as effect_registry

__all__ = ["REGISTERED", "catalogue", "load_chatter_definition", "with_catalogue"]

#: the value of an ``[effects]`` entry that places a registered effect's catalogue entry there
REGISTERED = "registered"


def catalogue(d: dict) -> dict:
    """Return the chatter study's catalogue: entry name -> ``{set, source[, predict]}``, in order.

    The definition's ``[effects]`` entries in their order, where ``NAME = "registered"`` stands for
    the catalogue entry ``NAME`` of a registered effect (:func:`udesmc.rig.effects.catalogue`);
    then the registered entries the definition does not name, in registration order. A table of
    the definition under a registered entry's name replaces that entry.
    """
    registered = {name: entry.as_definition() for name, entry in effect_registry.catalogue().items()}
    out = {}
    for name, entry in d["effects"].items():
        if entry == REGISTERED:
            if name not in registered:
                raise errors.ConfigError(
                    f"chatter.toml [effects] {name} = {REGISTERED!r} is not allowed: no registered effect has the "
                    f"catalogue entry {name!r}; allowed: {', '.join(map(repr, registered))}"
                )
            out[name] = registered[name]
        else:
            out[name] = entry
    for name, entry in registered.items():
        out.setdefault(name, entry)
    return out


def with_catalogue(d: dict) -> dict:
    """Return the definition ``d`` with its ``[effects]`` replaced by the full :func:`catalogue` (idempotent)."""
    return {**d, "effects": catalogue(d)}


def load_chatter_definition() -> dict:
    """Load ``experiments/chatter.toml`` with the full catalogue (:func:`with_catalogue`)."""
    return with_catalogue(load_definition("chatter"))
