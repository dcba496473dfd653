"""Write a testbed config as a TOML file that :func:`udesmc.testbed.config.load_toml` reads back unchanged."""

from __future__ import annotations

import json
import math

from udesmc.testbed import config as cfgmod

__all__ = ["dumps"]


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"{value!r} has no TOML form")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string: the same escapes as JSON
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_value(v)}" for k, v in value.items()) + "}"
    raise ValueError(f"{value!r} has no TOML form")


def dumps(config: cfgmod.TestbedConfig, header: str = "") -> str:
    """Return the whole config as TOML: one table per section, free tables (``[plant.parameters]``) as sub-tables."""
    data = config.to_dict()
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for section, values in data.items():
        lines += ["", f"[{section}]"]
        tables = []
        for key, value in values.items():
            if (section, key) in cfgmod.TABLES:
                tables.append((key, value))
            else:
                lines.append(f"{key} = {_value(value)}")
        for key, table in tables:
            lines += ["", f"[{section}.{key}]"]
            lines += [f"{json.dumps(str(k))} = {_value(v)}" for k, v in table.items()]
    return "\n".join(lines).lstrip("\n") + "\n"
