"""udesmc: sliding mode control with an uncertainty and disturbance estimator.

A MuJoCo testbed for the boundary-layer SMC + UDE of Suryawanshi, Shendge and
Phadke (Int. J. Dynam. Control, 2016) on the Quanser rotary flexible joint.
The package's layers and where each concept lives: ``docs/architecture.md``.

The public API (``__all__``) is imported on first use, so ``import udesmc`` loads
neither numpy, MuJoCo nor numba, and changes nothing in the process (no
environment variable: the commands set theirs, :mod:`udesmc.runtime`). Use as a
library: README, "Use it as a library".
"""

#: ``udesmc.__version__``: the installed package's version (``importlib.metadata``; written only in
#: pyproject.toml), read on first use like the names below
_VERSION = "__version__"

#: public name -> the module that defines it (imported when the name is first used)
_EXPORTS = {
    # configuration
    "TestbedConfig": "udesmc.testbed.config",
    "PlantConfig": "udesmc.testbed.config",
    "ControllerSettings": "udesmc.testbed.config",
    "load_toml": "udesmc.testbed.config",
    "from_dict": "udesmc.testbed.config",
    "apply_overrides": "udesmc.testbed.config",
    "defaults": "udesmc.config",
    # running and results
    "run_scenarios": "udesmc.testbed.scenario",
    "response_metrics": "udesmc.testbed.scenario",
    "ScenarioResult": "udesmc.testbed.results",
    "RunMetrics": "udesmc.testbed.results",
    "ChatterMetrics": "udesmc.testbed.results",
    "TrackingRMS": "udesmc.testbed.results",
    "ResponseMetrics": "udesmc.testbed.results",
    "Trajectory": "udesmc.simulation.trajectory",
    "closed_loop": "udesmc.simulation.loop",
    # controllers, plants, effects
    "Controller": "udesmc.control.protocol",
    "ControllerContext": "udesmc.control.protocol",
    "Plant": "udesmc.plants",
    "RigParameters": "udesmc.rig.parameters",
    "ModelOptions": "udesmc.rig.options",
    "Effect": "udesmc.rig.effects",
    "register_effect": "udesmc.rig.effects",
    "StatusRule": "udesmc.metrics",
    # errors
    "ConfigError": "udesmc.errors",
    "SimulationDiverged": "udesmc.errors",
}

#: submodules reachable as attributes before they are imported (``udesmc.runtime``, ``udesmc.config``)
_SUBMODULES = ("config", "runtime")

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str):
    """Import the public name ``name`` from its module on first use (PEP 562)."""
    import importlib

    if name == _VERSION:
        from importlib import metadata

        value = metadata.version("udesmc")
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f"udesmc.{name}")
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'udesmc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """Return the module's names, the lazily imported public ones included."""
    return sorted(set(globals()) | set(__all__) | set(_SUBMODULES))
