"""Plants the closed loop can step, and the registry of them (in the manner of dm_control's ``suite``).

:class:`Plant` is everything :func:`udesmc.simulation.loop.closed_loop` calls.
A plant advances N copies in lockstep, one control period per call, with its
input held (ZOH) and the matched disturbance given at the instants the plant
asks for (:meth:`Plant.disturbance_offsets`).

The registered plants (:data:`PLANTS`, one :class:`PlantEntry` each; :data:`ALL_PLANTS`
their names, over which the protocol and kernel-equality tests run):

* ``sec5_linear``: :class:`udesmc.plants.linear.SampledLinearPlant`, x' = (A + dA) x + (b + db) u + b v (eq. 1-3).
* ``sec5_lagged``: :class:`udesmc.plants.lagged.LaggedLinearPlant`, the same with an actuator lag and a transport delay.
* ``mujoco``: :class:`udesmc.plants.rig.MujocoRig`, the MJCF model of the rig (``models/rotflex``).
* ``analytic``: :class:`udesmc.plants.rig.AnalyticRig`, the paper's linear rig model (eq. 41), exact ZOH.

The rig plants are the testbed's engines (``plant.engine``, :data:`ENGINES`). This module
imports no plant: each is imported when it is built (the configuration layer reads the
names without loading scipy or MuJoCo). How to add a plant: ``docs/architecture.md``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = [
    "ALL_PLANTS",
    "ENGINES",
    "PLANTS",
    "Plant",
    "PlantEntry",
    "SampledLinearPlant",
    "UncertainLinearPlant",
    "build_engine",
    "load",
]


@runtime_checkable
class Plant(Protocol):
    """N plants advanced in lockstep by the closed loop.

    Attributes
    ----------
    batch : int
        N.
    n : int
        State dimension.
    timestep : float
        Physics (integration) step, s; the control period must be an integer
        multiple of it.
    input_limit : float or None
        The plant clamps its input to +-input_limit (the rig's amplifier, V);
        None: no limit.
    state_names : tuple of str
        The n state components' names (in messages and recordings).
    """

    batch: int
    n: int
    timestep: float
    input_limit: float | None
    state_names: tuple[str, ...]

    def reset(self, x0=None) -> None:
        """Set the state of every plant to ``x0`` ((n,) or (N, n); default rest)."""

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write the true state (N, n) into ``out`` and return it."""

    def disturbance_offsets(self, substeps: int) -> np.ndarray:
        """Return the times (Q,) at which :meth:`advance` needs the disturbance.

        The times are within one control period of ``substeps`` physics steps, s from the
        period's start.
        """

    def advance(self, u: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: input ``u`` (N,) held, ``disturbance`` (N, Q) at the offsets."""

    def warnings(self) -> int:
        """Numerical warnings raised so far (counted as divergence by the loop)."""

    def close(self) -> None:
        """Release resources (thread pools)."""


@dataclass(frozen=True)
class PlantEntry:
    """One registered plant.

    Parameters
    ----------
    name : str
        The registry's name (for a testbed engine: the value of ``plant.engine``).
    cls : str
        ``"module:Class"`` of the plant.
    design_model : {"sec5", "rig"}
        The design model of the controllers that drive it: the Sec. 5 example's
        (:class:`udesmc.control.smc.SlidingModeController` on (A, b, s)) or the rig's
        (the controllers of :data:`udesmc.control.registry.BUILTIN`, built from a
        :class:`~udesmc.control.protocol.ControllerContext`).
    example : callable
        ``example(batch) -> Plant``: a small instance with the paper's numbers (tests, docs).
    engine : callable or None
        ``engine(true_parameters, plant_config, stepping) -> Plant``: the plant of a testbed run
        with ``plant.engine = name`` (None: not a testbed engine).
    compiled : bool
        It has a kernel for the compiled closed loop (``udesmc[fast]``) with the SMC laws.
    doc : str
        One line: what the plant is.
    lacks_effects : str or None
        For a testbed engine that does not model the MuJoCo-only effects (:mod:`udesmc.rig.effects`),
        why (the engine then refuses a MuJoCo-only setting other than its default); None: it models
        every effect.
    """

    name: str
    cls: str
    design_model: str
    example: Callable[[int], Any]
    engine: Callable[..., Any] | None
    compiled: bool
    doc: str
    lacks_effects: str | None = None

    def plant_class(self) -> type:
        """Import and return the plant's class."""
        module, _, name = self.cls.partition(":")
        return getattr(importlib.import_module(module), name)


def _sec5_linear(batch: int):
    from udesmc.plants.linear import SEC5_A, SEC5_B, SEC5_DA, SEC5_DB, SampledLinearPlant, UncertainLinearPlant

    return SampledLinearPlant(UncertainLinearPlant(SEC5_A, SEC5_B, SEC5_DA, SEC5_DB), batch, 1e-3)


def _sec5_lagged(batch: int):
    from udesmc.plants.lagged import LaggedLinearPlant
    from udesmc.plants.linear import SEC5_A, SEC5_B, SEC5_DA, SEC5_DB

    # the first case of the chatter study's Sec. 5 loop: a 5 ms lag and a delay of one control period
    return LaggedLinearPlant(SEC5_A + SEC5_DA, SEC5_B + SEC5_DB, 0.005, 1, 1e-3, batch=batch)


def _rig_parameters(batch: int) -> list:
    from udesmc.rig.parameters import RigParameters

    return [RigParameters.paper()] * batch


def _mujoco_engine(params, plant, stepping: str = "auto"):
    from udesmc.plants.rig import MujocoRig

    return MujocoRig(params, plant.model, stepping=stepping)


def _analytic_engine(params, plant, stepping: str = "auto"):
    from udesmc.plants.rig import AnalyticRig

    return AnalyticRig(params, plant.timestep, plant.voltage_limit or None)


def _mujoco_example(batch: int):
    from udesmc.plants.rig import MujocoRig
    from udesmc.rig.options import ModelOptions

    return MujocoRig(_rig_parameters(batch), ModelOptions(timestep=1e-4))


def _analytic_example(batch: int):
    from udesmc.plants.rig import AnalyticRig

    return AnalyticRig(_rig_parameters(batch), 1e-4, 10.0)


#: the registered plants by name (dm_control's ``suite._DOMAINS``)
PLANTS = {
    entry.name: entry
    for entry in (
        PlantEntry(
            "sec5_linear",
            "udesmc.plants.linear:SampledLinearPlant",
            "sec5",
            _sec5_linear,
            None,
            False,
            "the uncertain LTI plant of the Sec. 5 example, stepped exactly",
        ),
        PlantEntry(
            "sec5_lagged",
            "udesmc.plants.lagged:LaggedLinearPlant",
            "sec5",
            _sec5_lagged,
            None,
            False,
            "the Sec. 5 plant behind a first-order actuator lag and a transport delay (the chatter predictions)",
        ),
        PlantEntry(
            "mujoco",
            "udesmc.plants.rig:MujocoRig",
            "rig",
            _mujoco_example,
            _mujoco_engine,
            True,
            "the rig's MJCF model in MuJoCo, with every registered effect (udesmc.rig.effects)",
        ),
        PlantEntry(
            "analytic",
            "udesmc.plants.rig:AnalyticRig",
            "rig",
            _analytic_example,
            _analytic_engine,
            False,
            "the paper's linear rig model (eq. 41), exact ZOH; no MuJoCo-only effect",
            lacks_effects="the linear model of eq. 41 has no such effect",
        ),
    )
}
#: every registered plant's name (dm_control's ``ALL_TASKS``)
ALL_PLANTS = tuple(PLANTS)
#: the testbed's engines: the values ``plant.engine`` allows
ENGINES = tuple(name for name, entry in PLANTS.items() if entry.engine is not None)


def load(name: str, batch: int = 1):
    """Build a small instance of the registered plant ``name`` (its ``example``), N = ``batch``."""
    from udesmc import errors

    errors.choice("plant", name, ALL_PLANTS)
    return PLANTS[name].example(batch)


def build_engine(name: str, params, plant_config, stepping: str = "auto"):
    """Build the plant of a testbed run on the engine ``name`` (one true RigParameters per element)."""
    from udesmc import errors

    engine = PLANTS[errors.choice("plant.engine", name, ENGINES)].engine
    if engine is None:  # not reached: ENGINES holds the entries with an engine
        raise errors.ConfigError(f"plant.engine = {name!r} is not a testbed engine")
    return engine(params, plant_config, stepping)


def __getattr__(name: str):
    """Import the plant classes of :mod:`udesmc.plants.linear` on first use (it loads scipy)."""
    if name in ("SampledLinearPlant", "UncertainLinearPlant"):
        from udesmc.plants import linear

        return getattr(linear, name)
    raise AttributeError(f"module 'udesmc.plants' has no attribute {name!r}")
