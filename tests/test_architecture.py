"""The package's import graph flows one way (docs/architecture.md), and heavy imports stay in their layer.

Every ``import udesmc...`` in every module under ``udesmc/`` is read with ``ast`` (including
imports inside functions). A module may import a module of a strictly lower layer, or one of its
own package. A failure names the importing module, the imported one and both layers: it means a
layer reaches up (a cycle in the making) and the change belongs one layer lower or behind an
argument.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

import udesmc

ROOT = Path(udesmc.__file__).parent

#: module prefix -> layer (the longest matching prefix wins); docs/architecture.md draws the same table
LAYERS = {
    "udesmc": 0,
    "udesmc.errors": 0,
    "udesmc.lti": 0.5,
    "udesmc.parallel": 0.5,
    "udesmc.metrics": 0.5,
    "udesmc.files": 0.5,
    "udesmc.rig": 1,
    "udesmc.signals": 2,
    "udesmc.sensors": 2,
    "udesmc.control": 3,
    "udesmc.plants": 3,
    "udesmc.estimation": 3.5,
    "udesmc.simulation": 4,
    "udesmc.testbed.config": 5,
    "udesmc.testbed.scenario": 5,
    "udesmc.testbed": 5,
    "udesmc.config": 5.5,
    "udesmc.reports": 6,
    "udesmc.recording": 6,
    "udesmc.chatter.prediction": 7,
    "udesmc.chatter.lagged_loop": 7,
    "udesmc.testbed.run": 8,
    "udesmc.reproduce": 8,
    "udesmc.chatter": 8,
    "udesmc.scale": 8,
    "udesmc.compare": 8,
    "udesmc.gym": 8,
    "udesmc.identify": 8,
    "udesmc.cli": 9,
}
#: output modules: they turn plain arrays into files and depend on nothing but the errors
#: (and udesmc.files, the writes that a full disk or a stalled file system cannot hang)
OUTPUT_ONLY_IMPORTS = {
    "udesmc.reports": {"udesmc.errors", "udesmc.files"},
    "udesmc.recording": {"udesmc.errors", "udesmc.files"},
}
#: third-party packages confined to a few modules
CONFINED = {
    "mujoco": (
        "udesmc.rig.builder",
        "udesmc.rig.validate",
        "udesmc.plants.rig",
        "udesmc.plants.mujoco_stepping",
        "udesmc.plants.mujoco_address",
        "udesmc.gym.env",
        "udesmc.gym.common",
        "udesmc.identify.replay",
    ),
    "rerun": ("udesmc.recording",)
    + tuple(f"udesmc.recording.{m}" for m in ("runs", "scene", "blueprint", "stream", "rrd", "reading")),
}
#: pyarrow (a dependency of rerun-sdk) builds Rerun's record batches, so it stays with rerun
CONFINED["pyarrow"] = ("udesmc.recording.columns", "udesmc.recording.stream")
#: numba (the optional extra udesmc[fast]) and its llvmlite: only the compilation module knows them
CONFINED["numba"] = ("udesmc.jit",)
CONFINED["llvmlite"] = ("udesmc.jit",)


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(name: str) -> int:
    best = max((p for p in LAYERS if name == p or name.startswith(p + ".")), key=len)
    return LAYERS[best]


def _package(name: str) -> str:
    parts = name.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else name


@functools.cache
def _imports(path: Path) -> tuple[tuple[int, str], ...]:
    """Return (line, module) of every import in ``path``, parsed once for all the tests (the files do not change)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append((node.lineno, alias.name))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            for alias in node.names:  # "from udesmc.control import smc" imports udesmc.control.smc
                found.append((node.lineno, f"{node.module}.{alias.name}"))
    return tuple(found)


@functools.cache
def _modules() -> tuple[Path, ...]:
    return tuple(sorted(ROOT.rglob("*.py")))


@functools.cache
def _known(name: str) -> bool:
    return (ROOT.parent / Path(*name.split("."))).with_suffix(".py").is_file() or (
        ROOT.parent / Path(*name.split(".")) / "__init__.py"
    ).is_file()


@pytest.mark.parametrize("path", _modules(), ids=lambda p: _module_name(p))
def test_imports_point_only_to_lower_layers_or_the_same_package(path):
    me = _module_name(path)
    bad = []
    for line, target in _imports(path):
        if not target.startswith("udesmc.") or not _known(target) or target == me:
            continue
        same_package = _package(target) == _package(me) and _package(me) != "udesmc"
        if same_package or me == "udesmc":
            continue
        if _layer(target) >= _layer(me):
            bad.append(f"line {line}: {me} (layer {_layer(me)}) imports {target} (layer {_layer(target)})")
        allowed = OUTPUT_ONLY_IMPORTS.get(me, OUTPUT_ONLY_IMPORTS.get(_package(me)))
        if allowed is not None and target not in allowed and target != "udesmc":
            bad.append(f"line {line}: output module {me} imports {target}; allowed: {sorted(allowed)}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("package,owners", CONFINED.items())
def test_heavy_third_party_packages_are_imported_only_where_the_architecture_says(package, owners):
    users = sorted(
        {
            _module_name(p)
            for p in _modules()
            for _, target in _imports(p)
            if target == package or target.startswith(package + ".")
        }
    )
    strays = [u for u in users if u not in owners]
    assert not strays, f"{package} imported by {strays}; allowed only in {owners}"


def test_no_module_outside_reproduce_imports_reproduce_except_the_command_line():
    users = sorted({_module_name(p) for p in _modules() for _, t in _imports(p) if t.startswith("udesmc.reproduce")})
    strays = [u for u in users if not (u.startswith("udesmc.reproduce") or u == "udesmc.cli")]
    assert not strays, strays


def test_every_module_has_a_layer_and_stays_under_450_lines():
    too_long = {}
    for path in _modules():
        name = _module_name(path)
        assert _layer(name) is not None
        lines = len(path.read_text().splitlines())
        if lines > 450:
            too_long[name] = lines
    assert not too_long, f"modules over 450 lines (split along their jobs): {too_long}"
