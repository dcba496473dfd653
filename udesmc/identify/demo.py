"""A synthetic lab session: the record ``udesmc identify --demo`` identifies.

The "true" rig is the paper set with :data:`TRUTH` (stiffness +20 %, viscous damping x3,
Coulomb friction 0.03 N m, input gain -10 %, a 2 ms actuator delay), driven closed loop by
Quanser's LQR (``controller.law = "lqr"``) at 500 Hz on a +-0.5 rad square wave of period
2 s, through the rig's sensor chain: 4096-count encoders, position noise of 0.2 mrad, the
high-pass velocity estimate (``sensors.velocity = "highpass"``). The record keeps what a
QUARC session records: the time, the commanded voltage (after the +-10 V limit) and the two
encoder readings (the sensor model applied to the true state with the loop's seed, sample by
sample). The physics step is 0.5 ms with ``implicitfast`` (MuJoCo's actuator delay is then an
exact shift, docs/rig-parameters.md), in the rig and in the base config alike.

The base config of the identification is the same session with the nominal rig (the paper
set, no uncertainty factors, no friction, no delay).
"""

from __future__ import annotations

import functools

import numpy as np

from udesmc.identify.data import Record, check_record
from udesmc.identify.keys import DEFAULT_FIT
from udesmc.sensors import Sensors
from udesmc.testbed import config as cfgmod

__all__ = ["FIT", "SECONDS", "SESSION", "TRUTH", "base_config", "record", "true_config"]

#: the demo's "true" values of the fitted keys
TRUTH = {
    "plant.parameters.spring_stiffness": 1.2 * 1.248,
    "plant.parameters.viscous_damping": 3 * 0.004,
    "plant.coulomb_friction": 0.03,
    "plant.parameters.input_gain": 0.9,
    "plant.actuator_delay": 0.002,
}
#: the keys the demo fits: the default set (udesmc.identify.keys.DEFAULT_FIT; the link inertia held at
#: its catalogue value, which the truth keeps)
FIT = DEFAULT_FIT
#: the lab session (controller, reference, sensors, physics) shared by the truth and the base config
SESSION = [
    "plant.uncertainty={}",
    "plant.integrator=implicitfast",
    "plant.timestep=0.0005",
    "controller.law=lqr",
    "controller.sample_time=0.002",
    "reference.kind=square",
    "reference.amplitude=0.5",
    "reference.frequency_rad_s=3.141592653589793",
    "disturbance.kind=zero",
    "sensors.encoder_counts=4096",
    "sensors.noise_std_rad=0.0002",
    "sensors.velocity=highpass",
    "sensors.seed=7",
]
#: length of the demo record, s (train on the first half, validate on the second)
SECONDS = 10.0


def base_config(seconds: float = SECONDS) -> cfgmod.TestbedConfig:
    """Return the nominal config of the demo session (what the identification starts from)."""
    return cfgmod.apply_overrides(cfgmod.TestbedConfig(), [*SESSION, f"run.t_final={seconds!r}"])


def true_config(seconds: float = SECONDS) -> cfgmod.TestbedConfig:
    """Return the demo's "true" rig: the session with :data:`TRUTH`."""
    sets = [f"{key}={value!r}" for key, value in TRUTH.items()] + ["plant.friction=coulomb"]
    return cfgmod.apply_overrides(base_config(seconds), sets)


def record(seconds: float = SECONDS) -> Record:
    """Simulate the session on the true rig and return the record its encoders and DAC give.

    The session is deterministic (the sensors' seed is the config's): it is simulated once per length in a
    process (:func:`_session`) and each call returns a record of its own arrays.
    """
    t, voltage, angles = (a.copy() for a in _session(float(seconds)))
    return check_record(t, voltage, angles[:, 0], angles[:, 1], where="demo")


@functools.lru_cache(maxsize=4)
def _session(seconds: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, voltage, [theta, alpha] (T, 2)) of the session of ``seconds`` on the true rig, read-only."""
    from udesmc.testbed.scenario import run_scenarios

    config = true_config(seconds)
    traj = run_scenarios([config], progress=None).trajectory
    sensors = Sensors(config.sensors, config.controller.sample_time, 1)
    angles = np.empty((traj.t.size, 2))
    for k in range(traj.t.size):
        angles[k] = sensors.measure(traj.x[:, k])[0, :2]
    out = (np.array(traj.t, dtype=float), np.array(traj.extra["voltage"][0], dtype=float), angles)
    for a in out:
        a.setflags(write=False)
    return out
