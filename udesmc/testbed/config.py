"""Scenario configuration of the testbed: frozen dataclasses, TOML and ``--set``.

Every field has a default (the Sec. 6 scenario with the proposed law) and a
docstring with its unit and reason; ``docs/assumptions.md`` collects the
reasons. Sections and keys:

``[plant]``, ``[sensors]``, ``[controller]``, ``[reference]``,
``[disturbance]``, ``[run]`` (see the dataclasses below). An unknown key is an
error that names the closest valid key; a value of the wrong type is an error
naming the key, the value and the expected type.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

from udesmc import errors
from udesmc.control.defaults import MODEL_FOLLOWING_DEFAULTS, SMC_DEFAULTS
from udesmc.control.laws import DISTURBANCE_ORDERS, ESTIMATOR_COMBINES, ESTIMATORS, GATE_VARIABLES, INTEGRATOR_POLICIES
from udesmc.sensors import SensorConfig
from udesmc.testbed import checks
from udesmc.testbed.checks import read_toml
from udesmc.testbed.plant_config import (
    PLANT_DEFAULTS,
    SEC6_UNCERTAINTY,
    UNCERTAINTY_BOUND,
    UNCERTAINTY_FACTORS,
    PlantConfig,
)

__all__ = [
    "CONTROLLER_DEFAULTS",
    "PLANT_DEFAULTS",
    "RENAMED",
    "SEC6_UNCERTAINTY",
    "SECTIONS",
    "TABLES",
    "UNCERTAINTY_BOUND",
    "UNCERTAINTY_FACTORS",
    "ControllerSettings",
    "DisturbanceConfig",
    "PlantConfig",
    "ReferenceConfig",
    "RunConfig",
    "SensorConfig",
    "TestbedConfig",
    "apply_overrides",
    "from_dict",
    "load_toml",
    "section_keys",
]

#: the testbed's ``[controller]`` defaults: the engine's law and sample time, the built-in laws' keys
#: (udesmc.control.defaults, where the reasons are) and the free options; ControllerSettings takes its
#: defaults from here (tests/test_defaults.py fails when they drift apart)
CONTROLLER_DEFAULTS: typing.Mapping[str, typing.Any] = MappingProxyType(
    {
        "law": SMC_DEFAULTS["law"],
        **MODEL_FOLLOWING_DEFAULTS,
        "sample_time": SMC_DEFAULTS["sample_time"],
        "options": MappingProxyType({}),
    }
)


@dataclass(frozen=True)
class ControllerSettings:
    """The controller: a built-in law or a user's class (:mod:`udesmc.control.registry`).

    The defaults are :data:`CONTROLLER_DEFAULTS`.

    law : a built-in name: "proposed" (eq. 31-32, default), "sat", "sign",
        "ude1", "ude2" (the paper's laws in model-following form), or a
        baseline: "lqr" (Quanser's courseware LQR), "super_twisting",
        "implicit_smc" (Acary-Brogliato); or a user class
        "package.module:Class" or "path/to/file.py:Class" (the path
        relative to the working directory or to the config file).
    options : the ``[controller.options]`` table, handed to the controller as
        ``context.options`` (empty by default; the built-in SMC laws read the
        keys below instead).
    k : reaching gain, 1/s (paper: 5).
    tau : UDE filter time constant, s (paper: 10 ms and 1 ms; default 1 ms).
    eps : boundary-layer width in units of sigma s b; 0 (default) means
        rho tau_layer (s b)^2 with tau_layer = 1 ms: at the layer edge the
        UDE's proportional term (1/tau) sigma/(s b) alone equals rho, and the
        sat law's in-layer gain equals the UDE's proportional gain at 1 ms.
    rho : switching gain, V (default 5 = 1.5 x 2 V/(1 - 0.4), the rule of Sec. 5).
    alpha : modified-surface decay rate, 1/s (default 5, equal to the default k: see
        docs/assumptions.md; it does not follow a changed k).
    ude_order : 1 (eq. 32) or 2 (eq. 26 filter inside the layer).
    gate_variable, integrator_policy : the open choices of eq. (32).
    sliding_poles : poles of the sliding dynamics (default triple -10 rad/s:
        faster than the reference model's dominant poles, |-1.76 +- 1.60j| =
        2.4 rad/s, and below the link mode, 25 rad/s).
    sample_time : controller sample time, s (default 1e-4: tau/10 at 1 ms).
    design_model : "physical" (input gain 17622) or "printed" (eq. 47 as printed).
    estimator : what the law receives (docs/estimation.md): "measured" (default: the
        sensors' output), "eso" (extended state observer on y), "kalman" (steady-state
        Kalman filter on both encoders) or "levant" (Levant's differentiator of y).
    estimator_combine : how a built-in law uses the estimator's e_hat: "auto" (default:
        "replace" where the estimator has one and the law takes it, else "feed"),
        "replace" (in place of the UDE's term), "feed" (x_hat only), "both".
    observer_bandwidth : rad/s; 0 (default) means the design rule of
        udesmc.estimation.rule (the ESO's poles at -w; the differentiator's L = q w^4).
    disturbance_rate_bound : the Kalman filter's bound on the rate of its last disturbance
        state (|d''| in V/s^2 for disturbance_order 2, |d'| in V/s for 1, |d'''| in V/s^3 for 3); 0
        (default) means 20.
    disturbance_order : the estimator's model of the lumped uncertainty: 1 (constant, e' = 0),
        2 (ramp, e'' = 0), 3 (parabola, e''' = 0); 0 (default) means the estimator's own: 1 for
        "eso" (its states are z and e), 2 for "kalman" (docs/estimation.md: why).
    """

    law: str = CONTROLLER_DEFAULTS["law"]
    k: float = CONTROLLER_DEFAULTS["k"]
    tau: float = CONTROLLER_DEFAULTS["tau"]
    eps: float = CONTROLLER_DEFAULTS["eps"]
    rho: float = CONTROLLER_DEFAULTS["rho"]
    alpha: float = CONTROLLER_DEFAULTS["alpha"]
    ude_order: int = CONTROLLER_DEFAULTS["ude_order"]
    gate_variable: str = CONTROLLER_DEFAULTS["gate_variable"]
    integrator_policy: str = CONTROLLER_DEFAULTS["integrator_policy"]
    sliding_poles: tuple = CONTROLLER_DEFAULTS["sliding_poles"]
    sample_time: float = CONTROLLER_DEFAULTS["sample_time"]
    design_model: str = CONTROLLER_DEFAULTS["design_model"]
    estimator: str = CONTROLLER_DEFAULTS["estimator"]
    estimator_combine: str = CONTROLLER_DEFAULTS["estimator_combine"]
    observer_bandwidth: float = CONTROLLER_DEFAULTS["observer_bandwidth"]
    disturbance_rate_bound: float = CONTROLLER_DEFAULTS["disturbance_rate_bound"]
    disturbance_order: int = CONTROLLER_DEFAULTS["disturbance_order"]
    options: dict = field(default_factory=lambda: dict(CONTROLLER_DEFAULTS["options"]))

    def __post_init__(self):
        """Check every field (ConfigError naming the key, its value and what is allowed)."""
        from udesmc.control.registry import BUILTIN

        if not (isinstance(self.law, str) and ":" in self.law):
            errors.choice("controller.law", self.law, BUILTIN)
        for name in ("k", "tau", "rho", "alpha", "sample_time"):
            errors.positive(f"controller.{name}", getattr(self, name))
        checks.ude_gains(self.tau, self.k)
        if self.ude_order not in (1, 2):
            raise errors.ConfigError(f"controller.ude_order = {self.ude_order!r} is not allowed; allowed: 1, 2")
        errors.choice("controller.gate_variable", self.gate_variable, GATE_VARIABLES)
        errors.choice("controller.integrator_policy", self.integrator_policy, INTEGRATOR_POLICIES)
        errors.choice("controller.design_model", self.design_model, ("physical", "printed"))
        errors.choice("controller.estimator", self.estimator, ESTIMATORS)
        errors.choice("controller.estimator_combine", self.estimator_combine, ESTIMATOR_COMBINES)
        errors.positive("controller.observer_bandwidth", self.observer_bandwidth, allow_zero=True)
        errors.positive("controller.disturbance_rate_bound", self.disturbance_rate_bound, allow_zero=True)
        if self.disturbance_order not in DISTURBANCE_ORDERS:
            raise errors.ConfigError(
                f"controller.disturbance_order = {self.disturbance_order!r} is not allowed; allowed: "
                + ", ".join(map(str, DISTURBANCE_ORDERS))
            )
        errors.positive("controller.eps", self.eps, allow_zero=True)
        if len(self.sliding_poles) != 3:
            raise errors.ConfigError(
                f"controller.sliding_poles = {list(self.sliding_poles)!r} is not allowed; allowed: 3 poles"
            )


@dataclass(frozen=True)
class ReferenceConfig:
    """Reference model (48) and its input r(t) (paper-errata item 5).

    model : "unity_dc" (default: -160 in place of the printed zero, so the
        link angle follows r) or "printed" (an integrator: r commands velocity).
    kind : "step" (default), "square", "sinusoidal" or "zero".
    amplitude : rad (default 0.5 rad = 29 deg: inside Quanser's +-90 deg watchdog).
    frequency_rad_s : for "square" and "sinusoidal".
    """

    model: str = "unity_dc"
    kind: str = "step"
    amplitude: float = 0.5
    frequency_rad_s: float = 0.5

    def __post_init__(self):
        """Check every field (ConfigError naming the key, its value and what is allowed)."""
        errors.choice("reference.model", self.model, ("unity_dc", "printed"))
        errors.choice("reference.kind", self.kind, ("step", "square", "sinusoidal", "zero"))
        errors.finite("reference.amplitude", self.amplitude)
        errors.positive("reference.frequency_rad_s", self.frequency_rad_s)


@dataclass(frozen=True)
class DisturbanceConfig:
    """Matched disturbance voltage d(t) at the motor (Sec. 6: d = 2 sin t)."""

    kind: str = "sinusoidal"
    amplitude: float = 2.0
    frequency_rad_s: float = 1.0

    def __post_init__(self):
        """Check every field (ConfigError naming the key, its value and what is allowed)."""
        from udesmc.signals import KINDS

        errors.choice("disturbance.kind", self.kind, KINDS)
        errors.finite("disturbance.amplitude", self.amplitude)
        errors.positive("disturbance.frequency_rad_s", self.frequency_rad_s)


@dataclass(frozen=True)
class RunConfig:
    """Run length and recording (``docs/recording.md``).

    t_final : s (default 10: several disturbance periods and the reference settling).
    record_rate_hz : rate of the recorded time series, Hz (default 1000: a tenth of the
        10 kHz loop keeps a 10 s run.rrd near 3.4 MB and quick to load; 0 records every
        sample). Samples are taken, not filtered: chatter above half this rate aliases
        (``udesmc run`` prints a hint).
    scene_rate_hz : rate of the recorded 3D scene, Hz (default 60, a screen's frame rate).
    deflection_gain : the 3D scene draws the link at theta + gain * alpha (default 100: the
        default run's peak deflection, 5e-4 rad = 0.03 deg, is drawn as 3 deg, its tip moving
        more than the link's width; 1 draws the true deflection).
    """

    t_final: float = 10.0
    record_rate_hz: float = 1000.0
    scene_rate_hz: float = 60.0
    deflection_gain: float = 100.0

    def __post_init__(self):
        """Check every field (ConfigError naming the key, its value and what is allowed)."""
        errors.positive("run.t_final", self.t_final)
        errors.positive("run.record_rate_hz", self.record_rate_hz, allow_zero=True)
        errors.positive("run.scene_rate_hz", self.scene_rate_hz)
        errors.positive("run.deflection_gain", self.deflection_gain)


#: keys that were renamed: old dotted key -> the new key and what it means
RENAMED = {
    "run.scene_stride": "run.scene_rate_hz (the 3D scene's rate in Hz, default 60; "
    "run.record_rate_hz sets the time series' rate)"
}


@dataclass(frozen=True)
class TestbedConfig:
    """The whole scenario; ``TestbedConfig()`` is the Sec. 6 default."""

    __test__ = False  # not a pytest test class despite the name

    plant: PlantConfig = field(default_factory=PlantConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    run: RunConfig = field(default_factory=RunConfig)

    def __post_init__(self):
        """Check every field (ConfigError naming the key, its value and what is allowed)."""
        checks.sizes(self)

    def to_dict(self) -> dict:
        """Return the whole scenario as plain data (nested dicts by section, every key's value)."""
        return {
            f.name: section.to_dict() if isinstance(section, PlantConfig) else dataclasses.asdict(section)
            for f in dataclasses.fields(self)
            for section in (getattr(self, f.name),)
        }


SECTIONS = {f.name: f.type for f in dataclasses.fields(TestbedConfig)}
#: fields that are tables of free keys, settable as section.table.KEY
TABLES = {("plant", "parameters"), ("plant", "uncertainty"), ("controller", "options")}


def _section_class(name: str):
    return {
        "plant": PlantConfig,
        "sensors": SensorConfig,
        "controller": ControllerSettings,
        "reference": ReferenceConfig,
        "disturbance": DisturbanceConfig,
        "run": RunConfig,
    }[name]


def section_keys(section) -> list[str]:
    """Return the keys of a section (its class or an instance).

    The dataclass fields, or for ``[plant]`` :meth:`PlantConfig.keys` (its own keys, the model's
    and every registered effect's).
    """
    cls = section if isinstance(section, type) else type(section)
    return cls.keys() if cls is PlantConfig else [f.name for f in dataclasses.fields(cls)]


def _all_keys() -> list[str]:
    return [f"{sec}.{key}" for sec in SECTIONS for key in section_keys(_section_class(sec))]


def _unknown(key: str) -> errors.ConfigError:
    if key in RENAMED:
        return errors.ConfigError(f"config key {key!r} was replaced; use {RENAMED[key]}")
    hint = difflib.get_close_matches(key, _all_keys(), n=1, cutoff=0.5)
    extra = f"; did you mean {hint[0]!r}?" if hint else ""
    return errors.ConfigError(f"unknown config key {key!r}{extra}")


def _coerce(key: str, value, default):
    """Check/convert a TOML value to the field's type."""
    target = type(default)
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
    elif isinstance(default, int):
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif isinstance(default, float):
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if not math.isfinite(float(value)):
                raise errors.ConfigError(f"{key} = {value!r} is not allowed; allowed: a finite number")
            return float(value)
    elif isinstance(default, str):
        if isinstance(value, str):
            return value
    elif isinstance(default, tuple):
        if isinstance(value, (list, tuple)) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
        ):
            return tuple(float(v) for v in value)
    elif isinstance(default, dict):
        if isinstance(value, dict):
            return dict(value)
    raise errors.ConfigError(f"{key} = {value!r} has the wrong type; allowed: {target.__name__}")


def from_dict(data: dict, base: TestbedConfig | None = None) -> TestbedConfig:
    """Make a config from nested dicts (TOML tables) over ``base`` (default: the defaults)."""
    base = base or TestbedConfig()
    sections = {}
    for sec, values in data.items():
        if sec not in SECTIONS:
            raise _unknown(sec if not isinstance(values, dict) or not values else f"{sec}.{next(iter(values))}")
        if not isinstance(values, dict):
            raise errors.ConfigError(f"[{sec}] must be a table of keys, got {values!r}")
        current = getattr(base, sec)
        fields = set(section_keys(current))
        changes = {}
        for key, value in values.items():
            if key not in fields:
                raise _unknown(f"{sec}.{key}")
            if (sec, key) in TABLES:
                if not isinstance(value, dict):
                    raise errors.ConfigError(f"{sec}.{key} = {value!r} has the wrong type; allowed: a table")
                changes[key] = dict(value)
                continue
            changes[key] = _coerce(f"{sec}.{key}", value, getattr(current, key))
        sections[sec] = dataclasses.replace(current, **changes)
    return dataclasses.replace(base, **sections)


def load_toml(path) -> TestbedConfig:
    """Read a TOML config file."""
    p = Path(path)
    data = read_toml(path, "--config")
    config = from_dict(data)
    law = config.controller.law
    if ":" in law:  # a file.py:Class spec is relative to the working directory, else to this file
        from udesmc.control.registry import resolve_path

        config = dataclasses.replace(
            config,
            controller=dataclasses.replace(config.controller, law=resolve_path(law, base_dir=p.resolve().parent)),
        )
    return config


def apply_overrides(config: TestbedConfig, assignments: typing.Sequence[str]) -> TestbedConfig:
    """Apply ``section.key=value`` strings to ``config``.

    Values are parsed as TOML values (``controller.tau=0.01``, ``controller.law="sat"`` or
    ``controller.law=sat``).
    """
    data: dict = {}
    for item in assignments:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or "." not in key:
            raise errors.ConfigError(f"--set {item!r} is not allowed; allowed: section.key=value")
        parts = key.split(".")
        if len(parts) == 3 and tuple(parts[:2]) in TABLES:
            value = _parse_value(key, raw)
            sec, tab = parts[:2]
            data.setdefault(sec, {}).setdefault(tab, dict(getattr(getattr(config, sec), tab)))[parts[2]] = value
            continue
        if len(parts) != 2:
            raise _unknown(key)
        data.setdefault(parts[0], {})[parts[1]] = _parse_value(key, raw)
    return from_dict(data, config)


def _parse_value(key: str, raw: str):
    raw = raw.strip()
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw  # a bare word: a string
    except RecursionError:
        raise errors.ConfigError(f"--set {key}: the value is nested too deeply") from None
    except ValueError:  # an integer beyond Python's digit limit (sys.get_int_max_str_digits)
        shown = raw if len(raw) <= 40 else f"{raw[:30]}... ({len(raw)} characters)"
        raise errors.ConfigError(
            f"--set {key} = {shown} is not allowed; allowed: a number of at most 4300 digits"
        ) from None
