"""Load experiment definitions (TOML) from the installed ``udesmc.experiments``."""

from __future__ import annotations

import tomllib
from importlib import resources

from udesmc import errors


def available() -> list[str]:
    """Names of the definitions shipped with the package."""
    root = resources.files("udesmc.experiments")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load(name: str) -> dict:
    """The definition ``experiments/<name>.toml`` as a dict."""
    errors.choice("experiment", name, available())
    with resources.files("udesmc.experiments").joinpath(f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)
