"""The replay of a record's voltage through the MuJoCo rig, window by window, on ``mujoco.sysid``.

Each candidate parameter vector is a config (the base config with the fitted keys set,
:func:`udesmc.identify.keys.with_values`) whose rig is rebuilt by the builder
(:func:`udesmc.rig.builder.build_spec`: every parameter reaches the MJCF as in ``udesmc run``).
The windows of a span are :class:`mujoco.sysid.SystemTrajectory` objects (the measured voltage
held over each sample, as the DAC holds it, at every physics step; the measured positions at
the samples) and :func:`mujoco.sysid.model_residual` rolls all of them out, for every
finite-difference column of the Jacobian, as ONE lockstep batch of ``mujoco.rollout``.

Two things the toolbox's defaults would get wrong for this rig, done through its hooks:

* **the delay** is MuJoCo's own actuator delay (``plant.actuator_delay``), not the
  toolbox's sensor-delay modifier (a shift of the simulated output: it would start each
  window from the measured state and then shift the response, which is not what a delayed
  input does). The actuator reads its command from a history buffer of ``nsample`` steps
  (sized for the delay's upper bound, so every candidate has the same state layout) with
  linear interpolation (``interp="linear"``: a fractional delay is continuous in the fit);
  every window's initial state holds the measured voltage of the steps before it in that
  buffer (``mj_initCtrlHistory``);
* **the record's offsets and drifts** (``record.theta_offset``, ``record.theta_drift``, ...):
  measured = true + offset + drift t, so a window starts from the measured positions minus
  that error (a ``custom_rollout``) and the simulated positions plus it are compared with the
  measured ones (the ``modify_residual`` hook; the toolbox's bias modifier would add it to the
  output only, and the window's start would keep the error).

The residual of a window is (measured - simulated) / std per channel (theta, alpha), the
std of the measured channel over the training span: each channel counts by its normalised
RMS error, the quantity the report shows.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from udesmc.errors import ConfigError
from udesmc.identify import keys as keymod
from udesmc.identify.data import Record
from udesmc.identify.windows import Smoothed, Windows
from udesmc.rig.builder import build_spec
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import model_options

__all__ = ["LINEAR_INTERPOLATION", "MAX_REPLAY_TIMESTEP", "MujocoReplay", "replay_timestep", "sysid"]

#: the largest physics step of the replay, s (the builder's default; RK4 at 0.5 ms equals the exact
#: step map to about 1e-10, docs/rig-parameters.md): a finer plant.timestep is coarsened to it
MAX_REPLAY_TIMESTEP = 5e-4
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: the actuator attribute ``interp`` for linear interpolation of the history (0 zoh, 1 linear, 2 cubic)
LINEAR_INTERPOLATION = 1


def sysid():
    """Return the ``mujoco.sysid`` toolbox, or a ConfigError naming the extra that installs it."""
    import mujoco.sysid as toolbox

    if hasattr(toolbox, "model_residual"):
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.ERROR)  # the toolbox's notes go to the report, not to stderr
    if not hasattr(toolbox, "model_residual"):
        raise ConfigError(
            "udesmc identify needs MuJoCo's system-identification toolbox (mujoco.sysid and its dependencies); "
            "install it with: pip install 'udesmc[identify]'"
        )
    return toolbox


def replay_timestep(config: cfgmod.TestbedConfig, step: float) -> tuple[float, int]:
    """(physics step, steps per sample) of the replay: the largest step <= max(plant.timestep, 0.5 ms) dividing ``step``."""
    limit = max(config.plant.timestep, MAX_REPLAY_TIMESTEP)
    substeps = max(1, int(math.ceil(step / limit - 1e-9)))
    return step / substeps, substeps


class MujocoReplay:
    """The windows of one span replayed through the MuJoCo rig of candidate configs.

    Parameters
    ----------
    config : TestbedConfig
        The base config (``keys.fit_config`` applied).
    fit : list of FitKey
        The fitted keys; the decision vector is each key's value divided by its ``scale``.
    record, smoothed, windows :
        The record, its smoothed positions and velocities, the windows of the span.
    weights : (2,) array
        1 / std of the measured theta and alpha (the residual's scale).
    threads : int
        Rollout threads.
    """

    def __init__(self, config, fit, record: Record, smoothed: Smoothed, windows: Windows, weights, threads: int = 2):
        self.toolbox = sysid()
        self.config, self.fit, self.record, self.windows = config, list(fit), record, windows
        self.weights = np.asarray(weights, dtype=float)
        self.scales = np.array([k.scale for k in self.fit])
        self.timestep, self.substeps = replay_timestep(config, record.step)
        delay_max = max([config.plant.actuator_delay] + [k.high for k in self.fit if k.key == "plant.actuator_delay"])
        self.nsample = int(math.ceil(delay_max / self.timestep)) + 2 if delay_max > 0 else 0
        self.threads = max(1, int(threads))
        x0 = np.array([k.initial for k in self.fit]) / self.scales
        self.params = self.toolbox.ParameterDict()
        for k, x in zip(self.fit, x0, strict=False):
            low = k.low
            if k.key == "plant.actuator_delay":  # MuJoCo reads any delay in (0, dt] as one step: start the fit there
                low = max(low, self.timestep)
            start = min(max(x, low / k.scale), k.high / k.scale)
            self.params.add(self.toolbox.Parameter(k.key, start, low / k.scale, k.high / k.scale))
        model0 = self.model(x0)
        self._qadr = 1 + np.array([model0.joint("theta").qposadr[0], model0.joint("alpha").qposadr[0]])
        self._motor = model0.actuator("motor").id
        self._initial = self._initial_states(model0, smoothed)
        self.trajectories = self._trajectories(model0)
        self._rows = np.arange(1, windows.length + 1) * self.substeps - 1

    # ------------------------------------------------------------------ models
    def candidate(self, x) -> cfgmod.TestbedConfig:
        """Return the config of the decision vector ``x`` (scaled values)."""
        return keymod.with_values(self.config, self.fit, np.asarray(x, dtype=float) * self.scales)

    def model(self, x) -> mujoco.MjModel:
        """Return the rig of the decision vector ``x``, built by the builder, with the replay's step and delay buffer."""
        config = self.candidate(x)
        options = dataclasses.replace(model_options(config), timestep=self.timestep)
        spec = build_spec(keymod.plant_parameters(config), options)
        if self.nsample:
            motor = spec.actuator("motor")
            motor.nsample = self.nsample
            motor.delay = config.plant.actuator_delay
            motor.interp = LINEAR_INTERPOLATION
        model = spec.compile()
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        return model

    def _build(self, params, spec=None) -> mujoco.MjModel:
        """Return the toolbox's BuildModelFn: the rig of the ParameterDict's current values."""
        return self.model(params.as_vector())

    # ---------------------------------------------------------- measured data
    def _initial_states(self, model, smoothed: Smoothed) -> np.ndarray:
        """(n, nstate) full-physics initial states: the measured positions, the smoothed velocities, the voltage
        history before each window in the actuator's buffer (0 V before the record, as when a QUARC model
        starts), the time of the window's first sample.
        """
        data = mujoco.MjData(model)
        nstate = mujoco.mj_stateSize(model, _FULL)
        out = np.empty((self.windows.count, nstate))
        r = self.record
        for i, k0 in enumerate(self.windows.starts):
            mujoco.mj_resetData(model, data)
            data.time = float(r.t[k0])
            data.qpos[self._qadr - 1] = (r.theta[k0], r.alpha[k0])
            data.qvel[[model.joint("theta").dofadr[0], model.joint("alpha").dofadr[0]]] = smoothed.velocities[k0]
            if self.nsample:
                times = data.time - self.timestep * np.arange(self.nsample, 0, -1)
                data_times = r.t[0] + np.arange(r.t.size) * r.step
                index = np.searchsorted(data_times, times + 1e-9 * r.step, side="right") - 1
                held = np.where(index >= 0, r.voltage[np.clip(index, 0, None)], 0.0)  # 0 V before the record
                mujoco.mj_initCtrlHistory(model, data, self._motor, times, held)
            mujoco.mj_forward(model, data)
            mujoco.mj_getState(model, data, out[i], _FULL)
        return out

    def _trajectories(self, model) -> list:
        tb, r, w = self.toolbox, self.record, self.windows
        mapping = self._mapping()
        out = []
        for i, k0 in enumerate(w.starts):
            n = w.length * self.substeps
            held = r.voltage[k0 + np.arange(n + 1) // self.substeps]
            control = tb.TimeSeries(r.t[k0] + self.timestep * np.arange(n + 1), held[:, None])
            rows = k0 + np.arange(1, w.length + 1)
            measured = tb.TimeSeries(r.t[rows], np.column_stack([r.theta[rows], r.alpha[rows]]), mapping)
            out.append(tb.SystemTrajectory(model, control, measured, self._initial[i], None))
        return out

    def _mapping(self):
        tb = self.toolbox
        kind = tb.SignalType.MjStateQPos
        return {"theta_qpos": (kind, np.array([0])), "alpha_qpos": (kind, np.array([1]))}

    # ------------------------------------------------------------ the hooks
    def _error(self, params, times) -> np.ndarray:
        """(len(times), 2) measurement error of the record at ``times``: offset + drift t."""
        values = params.as_vector() * self.scales
        return np.asarray(keymod.offsets(self.fit, values)) + np.outer(times, keymod.drifts(self.fit, values))

    def _rollout(self, models, datas, control_signal, initial_states, param_dicts, **kwargs):
        """Return the toolbox's custom rollout: each window starts from the measured positions minus the record's error."""
        starts = np.array(initial_states, dtype=float)
        n = self.windows.count
        t0 = self.record.t[self.windows.starts]
        for j, params in enumerate(param_dicts):
            starts[j * n : (j + 1) * n, self._qadr] -= self._error(params, t0)
        return self.toolbox.sysid_rollout(models, datas, control_signal, starts, **kwargs)

    def _residual(self, params, predicted, measured, model, return_pred_all, state=None, **kwargs):
        """Return the toolbox's modify_residual: (measured - (simulated + offsets)) * weights at the record's samples."""
        tb = self.toolbox
        simulated = state[self._rows][:, self._qadr] + self._error(params, measured.times)
        if not np.all(np.isfinite(simulated)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(simulated), axis=1))[0])
            raise FloatingPointError(f"the replay became non-finite at t = {measured.times[bad]:.6g} s")
        res = (measured.data - simulated) * self.weights
        return res, tb.TimeSeries(measured.times, simulated, measured.signal_mapping), measured

    # ------------------------------------------------------------- evaluate
    def residuals(self, x) -> np.ndarray:
        """Residuals of the decision vector(s) ``x``: (n,) -> (R,), (n, m) columns -> (R, m); one rollout batch."""
        res, _, _ = self.toolbox.model_residual(
            np.asarray(x, dtype=float),
            self.params,
            self._build,
            self.trajectories,
            modify_residual=self._residual,
            custom_rollout=self._rollout,
            n_threads=self.threads,
            resample_true=False,
        )
        return res

    def residual_fn(self, x, params):
        """Return the residual function :func:`mujoco.sysid.optimize` calls: ([residuals], predictions, measured)."""
        return [self.residuals(x)], None, None

    def predict(self, x) -> np.ndarray:
        """(n, K, 2) simulated measured positions (offsets added) of every window at the decision vector ``x``."""
        _, predicted, _ = self.toolbox.model_residual(
            np.asarray(x, dtype=float),
            self.params,
            self._build,
            self.trajectories,
            modify_residual=self._residual,
            custom_rollout=self._rollout,
            n_threads=self.threads,
            resample_true=False,
        )
        return np.stack([p.data for p in predicted])

    def measured(self) -> np.ndarray:
        """(n, K, 2) measured positions of every window."""
        return np.stack([t.sensordata.data for t in self.trajectories])
