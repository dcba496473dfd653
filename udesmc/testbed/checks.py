"""Checks of the testbed configuration that span fields, and safe reading of TOML files.

:mod:`udesmc.testbed.config` calls these from its dataclasses' ``__post_init__``: every
limit here is a :class:`~udesmc.errors.ConfigError` naming the key, its value and what is
allowed, raised before any work (a run that would not fit in memory, a physics step far
below the control period, a delay longer than the run, a signal above the Nyquist frequency
of its sampling, UDE gains that overflow, a MuJoCo-only option on the analytic engine).
"""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

from udesmc import errors
from udesmc.rig import effects

__all__ = [
    "BYTES_PER_SAMPLE",
    "MAX_SUBSTEPS",
    "analytic_options",
    "max_samples",
    "memory_bytes",
    "mujoco_only",
    "read_toml",
    "sizes",
    "ude_gains",
]
#: most physics steps per control period (plant.timestep against controller.sample_time)
MAX_SUBSTEPS = 10_000
#: memory one run needs per control sample (trajectory and metric temporaries; the peak measured
#: for Monte Carlo batches is about 300 bytes per plant and sample: udesmc.scale.montecarlo)
BYTES_PER_SAMPLE = 384


def mujoco_only() -> tuple[str, ...]:
    """Return the ``[plant]`` keys only the MuJoCo engine models.

    Its integrator, and the settings of every registered effect declared MuJoCo-only
    (:func:`udesmc.rig.effects.mujoco_only_settings`).
    """
    return ("integrator", *effects.mujoco_only_settings())


def analytic_options(plant) -> None:
    """Reject a MuJoCo-only setting on an engine that does not model it.

    For an engine that does not model every effect (``plant.engine = 'analytic'``: its
    :class:`~udesmc.plants.PlantEntry` says why), every :func:`mujoco_only` key of the PlantConfig
    ``plant`` that differs from its default is a ConfigError (the engine would ignore it).
    """
    from udesmc.plants import PLANTS

    entry = PLANTS.get(plant.engine)
    if entry is None or entry.lacks_effects is None:
        return
    for name in mujoco_only():
        value, default = getattr(plant, name), plant.default(name)
        if value != default:
            raise errors.ConfigError(
                f"plant.{name} = {value!r} is not allowed with plant.engine = {plant.engine!r} "
                f"({entry.lacks_effects}); allowed: plant.engine=mujoco, or plant.{name} = {default!r}"
            )


def rig_parameters(values, names, parameter_set: str = "paper") -> None:
    """Reject a bad ``plant.parameters`` table.

    Its keys must be RigParameters field names (``names``) and its values finite numbers that make a valid
    rig from ``parameter_set`` (the field's own check, e.g. a positive inertia, named as ``plant.parameters.NAME``).
    """
    if not isinstance(values, dict):
        raise errors.ConfigError(
            f"plant.parameters = {values!r} is not allowed; allowed: a table of parameter = value (SI units)"
        )
    for key, val in values.items():
        errors.choice("plant.parameters key", key, names)
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise errors.ConfigError(f"plant.parameters.{key} = {val!r} is not allowed; allowed: a finite number")
    if values:
        import dataclasses

        from udesmc.rig.parameters import RigParameters

        try:
            base = RigParameters.quanser() if parameter_set == "quanser" else RigParameters.paper()
            dataclasses.replace(base, **{k: float(v) for k, v in values.items()})
        except errors.ConfigError as exc:
            text = str(exc)
            raise errors.ConfigError(text if text.startswith("plant.") else f"plant.parameters.{text}") from None


def dcmotor_input_gain(plant) -> None:
    """Reject a true input gain other than 1 when the effects of ``plant`` need MuJoCo's ``dcmotor``.

    The true input gain is ``plant.parameters.input_gain`` (default 1, the value of both parameter sets)
    times ``plant.uncertainty.input_gain``. The dcmotor actuator has one motor constant for the torque
    and the back-EMF (:func:`udesmc.rig.builder.dcmotor_constants`), so it cannot scale the torque per
    volt alone.
    """
    own, factor = plant.parameters.get("input_gain", 1.0), plant.uncertainty.get("input_gain", 1.0)
    if float(own) * float(factor) == 1.0 or not plant.model.uses_dcmotor:
        return
    values = plant.model.effects
    on = [
        f"plant.{s.name} = {values[s.name]!r}"
        for e in effects.effects()
        if e.needs_dcmotor is not None and e.needs_dcmotor(values)
        for s in e.settings
        if values[s.name] != s.default
    ]
    key, value = ("parameters", own) if "input_gain" in plant.parameters else ("uncertainty", factor)
    raise errors.ConfigError(
        f"plant.{key}.input_gain = {value!r} is not allowed with {', '.join(on)} (MuJoCo's dcmotor actuator: "
        "its one motor constant sets torque and back-EMF together); allowed: a true input gain of 1, or those "
        "effects off"
    )


def ude_gains(tau: float, k: float) -> None:
    """Reject a ``controller.tau``, ``controller.k`` pair whose UDE filter gains are not finite.

    The gains (:mod:`udesmc.control.smc`): 1/tau, k/tau, (2 tau k + 1)/tau^2, k/tau^2.
    """
    tau, k = float(tau), float(k)
    try:
        gains: tuple[float, ...] = (1.0 / tau, k / tau, (2.0 * tau * k + 1.0) / tau**2, k / tau**2)
    except (ZeroDivisionError, OverflowError):
        gains = (math.inf,)
    if not all(math.isfinite(g) for g in gains):
        raise errors.ConfigError(
            f"controller.tau = {tau!r} is not allowed with controller.k = {k!r}: the UDE filter's gains "
            "(up to (2 tau k + 1)/tau^2) are not finite numbers; allowed: a larger tau (tau >= 1e-150 s) or a "
            "smaller k"
        )


def memory_bytes() -> int:
    """Return the machine's physical memory, bytes (``os.sysconf``; 8 GiB where it cannot be read)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def max_samples() -> int:
    """Most control samples one run may have: half this machine's memory at ``BYTES_PER_SAMPLE`` each."""
    return max(1, memory_bytes() // 2 // BYTES_PER_SAMPLE)


def sizes(c) -> None:
    """Check the cross-field limits of the TestbedConfig ``c``.

    A run that fits in memory, a bounded number of physics steps per sample, delays within the
    run, and signal frequencies below the Nyquist frequency of the steps they are evaluated at.
    """
    T, h, dt = c.run.t_final, c.controller.sample_time, c.plant.timestep
    if h > T:
        raise errors.ConfigError(
            f"controller.sample_time = {h!r} is not allowed; allowed: at most run.t_final = {T!r} s"
        )
    samples = T / h
    limit = max_samples()
    if not samples <= limit:
        need = (
            f": {samples:.3g} samples need about {samples * BYTES_PER_SAMPLE / 2**30:.3g} GiB"
            if math.isfinite(samples)
            else ""
        )
        raise errors.ConfigError(
            f"run.t_final = {T!r} is not allowed with controller.sample_time = {h!r}{need}; allowed: at most {limit} "
            f"samples (run.t_final <= {limit * h:.6g} s) on this machine ({memory_bytes() / 2**30:.0f} GiB)"
        )
    if not h / dt <= MAX_SUBSTEPS:
        raise errors.ConfigError(
            f"plant.timestep = {dt!r} is not allowed with controller.sample_time = {h!r}; allowed: at most "
            f"{MAX_SUBSTEPS} physics steps per control sample (plant.timestep >= {h / MAX_SUBSTEPS:.3g} s)"
        )
    if c.plant.actuator_delay > T:
        raise errors.ConfigError(
            f"plant.actuator_delay = {c.plant.actuator_delay!r} is not allowed; allowed: at most "
            f"run.t_final = {T!r} s (a longer delay applies no command within the run)"
        )
    if c.plant.computation_delay_samples > samples:
        raise errors.ConfigError(
            f"plant.computation_delay_samples = {c.plant.computation_delay_samples!r} is not allowed; allowed: at most "
            f"the run's {int(samples)} samples (a longer delay applies no command within the run)"
        )
    for key, w, step, what in (
        ("reference.frequency_rad_s", c.reference.frequency_rad_s, h, "controller.sample_time"),
        ("disturbance.frequency_rad_s", c.disturbance.frequency_rad_s, dt, "plant.timestep"),
    ):
        if w > math.pi / step:
            raise errors.ConfigError(
                f"{key} = {w!r} is not allowed; allowed: below the Nyquist frequency pi / {what} = "
                f"{math.pi / step:.6g} rad/s (it is sampled every {step:g} s)"
            )


def read_toml(path, name: str = "--config") -> dict:
    """Read the tables of the TOML file ``path``.

    Every way it can fail is one :class:`~udesmc.errors.ConfigError` naming ``name`` and the path
    (missing, not a file, unreadable, not UTF-8, not TOML, nested too deeply).
    """
    text = str(path) if path is not None else ""
    if not text.strip():
        raise errors.ConfigError(f"{name} = {text!r} is not allowed; allowed: the path of a TOML file")
    p = Path(path)
    if not p.is_file():
        raise errors.ConfigError(f"{name} = {text!r} is not allowed; allowed: an existing TOML file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise errors.ConfigError(f"{name} = {text!r} cannot be read: {exc.strerror or exc}") from None
    try:
        source = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise errors.ConfigError(
            f"{name} = {text!r} is not UTF-8 text (byte {raw[exc.start]:#04x} at offset "
            f"{exc.start}); allowed: a UTF-8 TOML file"
        ) from None
    try:
        return tomllib.loads(source)
    except tomllib.TOMLDecodeError as exc:
        raise errors.ConfigError(f"{name} = {text!r} is not valid TOML: {exc}") from None
    except RecursionError:
        raise errors.ConfigError(f"{name} = {text!r} is not allowed: its values are nested too deeply") from None
    except ValueError as exc:  # e.g. an integer beyond Python's digit limit
        raise errors.ConfigError(f"{name} = {text!r} is not allowed: {exc}") from None
