"""The sweep file of ``udesmc sweep``: its format, and every point expanded and checked before any work.

``udesmc sweep FILE.toml [--executor local|dask] [--scheduler ADDRESS] [--workers N] [--out DIR]``

Sweep file format (TOML)::

    [sweep]
    base = "base.toml"        # optional: a testbed config (path relative to this file); default: the defaults
    set = ["run.t_final=5"]   # optional: overrides of the base, as in `udesmc run --set`
    mode = "grid"             # "grid": the Cartesian product of the values below
                              # "random": `samples` points, each field drawn independently
    samples = 16              # random only: number of points
    seed = 0                  # random only: seed of numpy.random.default_rng
    retries = 2               # optional: re-submissions of a failed task (default RETRIES)

    [fields]                  # config keys as in --set: section.key, plant.uncertainty.NAME or
                              # controller.options.NAME
    "controller.law" = ["proposed", "sat", "controllers/pd.py:PD"]  # grid: these values; random: one of them
    "controller.tau" = [0.01, 0.001]
    "controller.options.kp" = [2.0, 4.0]             # the [controller.options] a user's class reads
    "plant.uncertainty.link_inertia" = { low = 0.6, high = 1.4 }   # random only: uniform

A sweep holds at most :data:`MAX_POINTS` points (10^6): the count (the product of the
grid's list lengths, or ``samples``) is computed from the file before anything is expanded,
and a larger sweep is refused with one line naming it. Every point is checked (it must
build a valid config) before any work starts;
a bad file is a :class:`~udesmc.errors.ConfigError` (one line, exit 2). A
user's controller (``"path/to/file.py:Class"``, the path relative to the working
directory or else to the sweep file, or ``"package.module:Class"``) is loaded
and checked then too, and each point carries the file's absolute path.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path

import numpy as np

from udesmc import errors
from udesmc.control.registry import controller_class, resolve_path
from udesmc.testbed import config as cfgmod

__all__ = ["MODES", "RETRIES", "apply_point", "load_sweep", "point_id"]

MODES = ("grid", "random")


#: most points of one sweep: results.jsonl holds about 1 kB per point, and every point is built
#: and checked before any work (about 50 us each), so 10^6 points take a minute before the first run
MAX_POINTS = 1_000_000


def point_count(mode: str, fields: dict, samples) -> int:
    """Count the points of a sweep from its shape alone (nothing is expanded)."""
    if mode == "random":
        return samples if isinstance(samples, int) and not isinstance(samples, bool) else 0
    return math.prod(len(v) for v in fields.values())


def check_point_count(mode: str, fields: dict, samples) -> int:
    """Return :func:`point_count`, or raise a ConfigError naming it when it exceeds :data:`MAX_POINTS`."""
    n = point_count(mode, fields, samples)
    if n <= MAX_POINTS:
        return n
    if mode == "random":
        raise errors.ConfigError(
            f"sweep.samples = {n} is not allowed; allowed: an integer 1 <= n <= {MAX_POINTS} "
            "(udesmc.scale.sweep_file.MAX_POINTS)"
        )
    shape = " x ".join(str(len(v)) for v in fields.values())
    raise errors.ConfigError(
        f"[fields] = a grid of {shape} = {n} points is not allowed; allowed: at most {MAX_POINTS} points "
        '(udesmc.scale.sweep_file.MAX_POINTS; split the sweep, or use mode = "random")'
    )


#: re-submissions of a failed task (worker crash, lost connection): transient
#: failures are rare and a deterministic one should not cost more than 3 attempts
RETRIES = 2


def _key_path(key: str) -> list[str]:
    parts = key.split(".")
    if len(parts) == 2 or (len(parts) == 3 and tuple(parts[:2]) in cfgmod.TABLES):
        return parts
    tables = " or ".join(f"{a}.{b}.NAME" for a, b in sorted(cfgmod.TABLES))
    raise errors.ConfigError(f"sweep field {key!r} is not allowed; allowed: section.key or {tables}")


def apply_point(base: cfgmod.TestbedConfig, point: dict) -> cfgmod.TestbedConfig:
    """Return ``base`` with the point's values (keys as in ``--set``)."""
    data: dict = {}
    for key, value in point.items():
        parts = _key_path(key)
        if len(parts) == 3:
            sec, tab, name = parts
            table = data.setdefault(sec, {}).setdefault(tab, dict(getattr(getattr(base, sec), tab)))
            table[name] = value
        else:
            data.setdefault(parts[0], {})[parts[1]] = value
    return cfgmod.from_dict(data, base)


def _resolve_laws(base: cfgmod.TestbedConfig, fields: dict, folder: Path) -> tuple[cfgmod.TestbedConfig, dict]:
    """Return the base and the fields with every ``file.py:Class`` law made absolute.

    A path is made absolute against the working directory, else the sweep file's folder; every law's
    class is loaded and checked.
    """
    law = base.controller.law
    if ":" in law:
        base = dataclasses.replace(
            base, controller=dataclasses.replace(base.controller, law=resolve_path(law, base_dir=folder))
        )
    controller_class(base.controller.law)
    values = fields.get("controller.law")
    if isinstance(values, list):
        laws = [resolve_path(v, base_dir=folder) if isinstance(v, str) and ":" in v else v for v in values]
        for v in laws:
            if isinstance(v, str) and ":" in v:
                controller_class(v)  # built-in names are checked with the point's config
        fields = {**fields, "controller.law": laws}
    return base, fields


def point_id(point: dict, base: cfgmod.TestbedConfig | None = None) -> str:
    """Return a stable id of a point (its sorted JSON, and the base config when given), 16 hex digits.

    With ``base``, changing the sweep's base configuration changes every id, so a
    resumed sweep never takes results computed on another base for finished work.
    """
    key = point if base is None else {"point": point, "base": base.to_dict()}
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:16]


def load_sweep(path) -> tuple[cfgmod.TestbedConfig, list[dict], int]:
    """Load a sweep file: return (base config, points, retries), every point checked."""
    p = Path(path)
    data = cfgmod.read_toml(path, "FILE.toml")
    unknown = set(data) - {"sweep", "fields"}
    if unknown:
        raise errors.ConfigError(f"sweep table {sorted(unknown)[0]!r} is not allowed; allowed: [sweep], [fields]")
    sw, fields = data.get("sweep", {}), data.get("fields", {})
    for name, table in (("sweep", sw), ("fields", fields)):
        if not isinstance(table, dict):
            raise errors.ConfigError(f"{name} = {errors.fmt_value(table)} is not allowed; allowed: a table [{name}]")
    bad = set(sw) - {"base", "set", "mode", "samples", "seed", "retries"}
    if bad:
        raise errors.ConfigError(
            f"sweep.{sorted(bad)[0]} is not allowed; allowed: base, set, mode, samples, seed, retries"
        )
    if "base" in sw and not (isinstance(sw["base"], str) and sw["base"].strip()):
        raise errors.ConfigError(
            f"sweep.base = {sw['base']!r} is not allowed; allowed: the path of a TOML config "
            "(a string, relative to the sweep file)"
        )
    sets = sw.get("set", [])
    if not (isinstance(sets, list) and all(isinstance(x, str) for x in sets)):
        raise errors.ConfigError(
            f'sweep.set = {sets!r} is not allowed; allowed: a list of strings "section.key=value" (as udesmc run --set)'
        )
    base = cfgmod.load_toml(p.parent / sw["base"]) if "base" in sw else cfgmod.TestbedConfig()
    base = cfgmod.apply_overrides(base, sets)
    mode = errors.choice("sweep.mode", sw.get("mode", "grid"), MODES)
    retries = sw.get("retries", RETRIES)
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise errors.ConfigError(f"sweep.retries = {retries!r} is not allowed; allowed: an integer >= 0")
    if not fields:
        raise errors.ConfigError("[fields] is empty; allowed: at least one config key with its values")
    for key, spec in fields.items():
        _key_path(key)
        ok_list = isinstance(spec, list) and len(spec) > 0
        ok_range = (
            isinstance(spec, dict)
            and set(spec) == {"low", "high"}
            and mode == "random"
            and all(isinstance(spec[k], (int, float)) for k in spec)
            and spec["low"] < spec["high"]
        )
        if not (ok_list or ok_range):
            allowed = "a non-empty list" + (" or {low, high} with low < high" if mode == "random" else "")
            raise errors.ConfigError(f"fields.{key} = {spec!r} is not allowed; allowed: {allowed}")
    check_point_count(mode, fields, sw.get("samples"))  # from the shape alone, before anything is expanded
    base, fields = _resolve_laws(base, fields, p.resolve().parent)
    keys = list(fields)
    if mode == "grid":
        points = [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(fields[k] for k in keys))]
    else:
        samples = sw.get("samples")
        if not isinstance(samples, int) or isinstance(samples, bool) or samples < 1:
            raise errors.ConfigError(f"sweep.samples = {samples!r} is not allowed; allowed: an integer >= 1")
        seed = sw.get("seed", 0)
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise errors.ConfigError(f"sweep.seed = {seed!r} is not allowed; allowed: an integer >= 0")
        rng = np.random.default_rng(seed)
        points = []
        for _ in range(samples):
            pt = {}
            for k in keys:
                spec = fields[k]
                if isinstance(spec, dict):
                    pt[k] = float(rng.uniform(spec["low"], spec["high"]))
                else:
                    pt[k] = spec[int(rng.integers(len(spec)))]
            points.append(pt)
    for pt in points:
        apply_point(base, pt)  # raises ConfigError on a bad value, before any work
    return base, points, retries
