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
  cubic interpolation (``interp="cubic"``: a fractional delay is smooth in the fit, without the kink
  linear interpolation has at every physics step; docs/identification.md);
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

__all__ = [
    "CUBIC_INTERPOLATION",
    "MAX_REPLAY_TIMESTEP",
    "MODEL_CACHE",
    "RESIDUAL_MEMO",
    "STARTS",
    "START_BOUNDS",
    "START_SCALES",
    "MujocoReplay",
    "replay_timestep",
    "sysid",
]

#: the largest physics step of the replay, s (the builder's default; RK4 at 0.5 ms equals the exact
#: step map to about 1e-10, docs/rig-parameters.md): a finer plant.timestep is coarsened to it
MAX_REPLAY_TIMESTEP = 5e-4
_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
#: the actuator attribute ``interp`` for cubic interpolation of the history (0 zoh, 1 linear, 2 cubic)
CUBIC_INTERPOLATION = 2
#: the fitted correction of each window's initial state (theta, alpha in rad, theta', alpha' in rad/s):
#: its scale in the decision vector (about the error of a measured start) and its bound
START_SCALES = (1e-3, 1e-3, 0.03, 0.03)
START_BOUNDS = (0.05, 0.05, 3.0, 3.0)
#: the name of the window starts' parameter in the toolbox's ParameterDict
STARTS = "window_starts"
#: models kept by the replay's cache (one per distinct value of the fitted plant keys)
MODEL_CACHE = 64
#: single evaluations of the residuals the replay keeps (decision vector -> residuals)
RESIDUAL_MEMO = 64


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
    """Return (physics step, steps per sample) of the replay.

    The step is the largest one <= max(plant.timestep, 0.5 ms) that divides the sampling period ``step``.
    """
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
    free_starts : bool
        Multiple shooting proper: each window's initial state (theta, alpha, theta', alpha') is
        the measured one plus a correction that the fit estimates with the keys (one
        parameter :data:`STARTS` of 4 values per window, after the keys in the decision
        vector). Without (the default) every window starts from the measured state: the
        prediction the report's NRMSE scores.
    """

    def __init__(
        self,
        config,
        fit,
        record: Record,
        smoothed: Smoothed,
        windows: Windows,
        weights,
        threads: int = 2,
        free_starts: bool = False,
    ):
        self.toolbox = sysid()
        self.config, self.fit, self.record, self.windows = config, list(fit), record, windows
        self.weights = np.asarray(weights, dtype=float)
        self.scales = np.array([k.scale for k in self.fit])
        self.free_starts = bool(free_starts)
        self.start_scales = np.tile(START_SCALES, windows.count) if self.free_starts else np.zeros(0)
        self._models: dict[bytes, mujoco.MjModel] = {}
        self._plant_keys = np.array([k.key not in keymod.RECORD_KEYS for k in self.fit], dtype=bool)
        self._memo_single: dict[tuple, np.ndarray] = {}  # decision vector -> residuals (the last RESIDUAL_MEMO)
        self._memo_jacobian: dict[tuple, np.ndarray] = {}  # the last multi-column evaluation
        self._rollouts: dict = {}  # (window, keys, correction) -> rollout of the last single evaluation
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
        if self.free_starts:
            bound = np.tile(np.asarray(START_BOUNDS) / np.asarray(START_SCALES), windows.count)
            self.params.add(self.toolbox.Parameter(STARTS, np.zeros(bound.size), -bound, bound))
        model0 = self.model(x0)
        self._qadr = 1 + np.array([model0.joint("theta").qposadr[0], model0.joint("alpha").qposadr[0]])
        self._vadr = 1 + model0.nq + np.array([model0.joint("theta").dofadr[0], model0.joint("alpha").dofadr[0]])
        self._motor = model0.actuator("motor").id
        self._initial = self._initial_states(model0, smoothed)
        self.trajectories = self._trajectories(model0)
        self._rows = np.arange(1, windows.length + 1) * self.substeps - 1

    # ------------------------------------------------------------------ models
    def candidate(self, x) -> cfgmod.TestbedConfig:
        """Return the config of the decision vector ``x`` (scaled values)."""
        keys = np.asarray(x, dtype=float)[: len(self.fit)]
        return keymod.with_values(self.config, self.fit, keys * self.scales)

    @property
    def size(self) -> int:
        """Length of the decision vector: the keys, then the window starts' corrections (``free_starts``)."""
        return len(self.fit) + self.start_scales.size

    def full(self, x) -> np.ndarray:
        """Return the decision vector(s) ``x`` of the keys alone completed with zero start corrections."""
        x = np.asarray(x, dtype=float)
        missing = self.size - x.shape[0]
        if missing <= 0:
            return x
        return np.concatenate([x, np.zeros((missing, *x.shape[1:]))], axis=0)

    def starts(self, x) -> np.ndarray:
        """(n, 4) corrections of the windows' initial states of the decision vector ``x`` (zeros without them)."""
        x = np.asarray(x, dtype=float)
        if not self.free_starts:
            return np.zeros((self.windows.count, 4))
        return (x[len(self.fit) : self.size] * self.start_scales).reshape(-1, 4)

    def model(self, x) -> mujoco.MjModel:
        """Return the rig of the decision vector ``x``, built by the builder, with the replay's step and delay buffer.

        Models are cached by the values of the plant's keys (a record offset or drift and a start
        correction do not change the rig: :func:`udesmc.identify.keys.with_values` leaves them out).
        """
        keys = np.asarray(x, dtype=float)[: len(self.fit)]
        tag = keys[self._plant_keys].tobytes()
        if tag not in self._models:
            if len(self._models) >= MODEL_CACHE:
                self._models.pop(next(iter(self._models)))
            self._models[tag] = self._compile(keys)
        return self._models[tag]

    def _compile(self, x) -> mujoco.MjModel:
        config = self.candidate(x)
        options = dataclasses.replace(model_options(config), timestep=self.timestep)
        spec = build_spec(keymod.plant_parameters(config), options)
        if self.nsample:
            motor = spec.actuator("motor")
            motor.nsample = self.nsample
            motor.delay = config.plant.actuator_delay
            motor.interp = CUBIC_INTERPOLATION
        model = spec.compile()
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        # what the replay never reads, skipped (the states are the same, bit for bit): the sensors (the
        # residual reads the state; unless an engine plugin could read them), and the collision detection
        # of a rig none of whose geoms can collide
        if model.nplugin == 0:
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_SENSOR
        if model.npair == 0 and not (np.any(model.geom_contype) or np.any(model.geom_conaffinity)):
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
        return model

    def _build(self, params, spec=None) -> mujoco.MjModel:
        """Return the toolbox's BuildModelFn: the rig of the ParameterDict's current values."""
        return self.model(params.as_vector())

    # ---------------------------------------------------------- measured data
    def _initial_states(self, model, smoothed: Smoothed) -> np.ndarray:
        """Return the (n, nstate) full-physics initial states of the windows.

        The measured positions, the smoothed velocities, the voltage history before each window in the
        actuator's buffer (0 V before the record, as when a QUARC model starts), the time of the window's
        first sample.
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
        values = params.as_vector()[: len(self.fit)] * self.scales
        return np.asarray(keymod.offsets(self.fit, values)) + np.outer(times, keymod.drifts(self.fit, values))

    def _rollout(self, models, datas, control_signal, initial_states, param_dicts, **kwargs):
        """Return the toolbox's custom rollout: each window's start is the measured state less the record's error.

        Positions less offset + drift t, velocities less the drift rate; plus the fitted corrections of the
        window starts (``free_starts``).
        """
        starts = np.array(initial_states, dtype=float)
        n = self.windows.count
        t0 = self.record.t[self.windows.starts]
        tags = []
        for j, params in enumerate(param_dicts):
            rows = slice(j * n, (j + 1) * n)
            x = params.as_vector()
            starts[rows, self._qadr] -= self._error(params, t0)
            starts[rows, self._vadr] -= np.asarray(keymod.drifts(self.fit, x[: len(self.fit)] * self.scales))
            correction = self.starts(x)
            starts[rows, self._qadr] += correction[:, :2]
            starts[rows, self._vadr] += correction[:, 2:]
            keys = x[: len(self.fit)].tobytes()
            tags += [(w, keys, correction[w].tobytes()) for w in range(n)]
        if not self.free_starts:
            return self.toolbox.sysid_rollout(models, datas, control_signal, starts, **kwargs)
        # A finite-difference column of one window's start correction changes that window only: the
        # others are the rollouts of the point the Jacobian is taken at (the last single evaluation).
        todo = [i for i, tag in enumerate(tags) if tag not in self._rollouts]
        done = {}
        if todo:
            fresh = self.toolbox.sysid_rollout(
                [models[i] for i in todo], datas, [control_signal[i] for i in todo], starts[todo], **kwargs
            )
            done = dict(zip(todo, fresh, strict=True))
        out = [done[i] if i in done else self._rollouts[tag] for i, tag in enumerate(tags)]
        if len(param_dicts) == 1:
            self._rollouts = dict(zip(tags, out, strict=True))
        return out

    def _residual(self, params, predicted, measured, model, return_pred_all, state=None, **kwargs):
        """Return the toolbox's modify_residual: (measured - (simulated + offsets)) * weights at the samples."""
        tb = self.toolbox
        simulated = state[self._rows[:, None], self._qadr] + self._error(params, measured.times)
        if not np.all(np.isfinite(simulated)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(simulated), axis=1))[0])
            raise FloatingPointError(f"the replay became non-finite at t = {measured.times[bad]:.6g} s")
        res = (measured.data - simulated) * self.weights
        return res, tb.TimeSeries(measured.times, simulated, measured.signal_mapping), measured

    # ------------------------------------------------------------- evaluate
    def _model_residual(self, x):
        """Run every window at the decision vector(s) ``x`` in one rollout batch (``mujoco.sysid.model_residual``)."""
        return self.toolbox.model_residual(
            self.full(x),
            self.params,
            self._build,
            self.trajectories,
            modify_residual=self._residual,
            custom_rollout=self._rollout,
            n_threads=self.threads,
            resample_true=False,
        )

    def residuals(self, x) -> np.ndarray:
        """Residuals of the decision vector(s) ``x``: (n,) -> (R,), (n, m) columns -> (R, m); one rollout batch.

        A call made before is not rolled out again (the solver makes some twice: a trial step clamped to
        the same point by the bounds, the Jacobian and the residual at the optimum); the replay keeps the
        last :data:`RESIDUAL_MEMO` single evaluations and the last Jacobian. Only the same call is reused
        (the same decision vectors in the same order), so its numbers are those of a new rollout.
        """
        x = self.full(x)
        cols = x[:, None] if x.ndim == 1 else x
        tag = (cols.shape, cols.tobytes())
        single = cols.shape[1] == 1
        found = self._memo_single.get(tag) if single else self._memo_jacobian.get(tag)
        if found is not None and single and self.free_starts and not self._rolled_last(cols[:, 0]):
            found = None  # evaluated again, so that the next Jacobian's start columns find its rollouts
        if found is None:
            found, _, _ = self._model_residual(cols)
        if single:
            self._memo_single.pop(tag, None)
            self._memo_single[tag] = found
            while len(self._memo_single) > RESIDUAL_MEMO:
                self._memo_single.pop(next(iter(self._memo_single)))
        else:
            self._memo_jacobian = {tag: found}
        return found[:, 0].copy() if x.ndim == 1 else found.copy(order="K")

    def _rolled_last(self, x) -> bool:
        """Tell whether ``x`` is the point of the last single rollout (whose windows the start columns reuse)."""
        keys = x[: len(self.fit)].tobytes()
        correction = self.starts(x)
        return all((w, keys, correction[w].tobytes()) in self._rollouts for w in range(self.windows.count))

    def residual_fn(self, x, params):
        """Return the residual function :func:`mujoco.sysid.optimize` calls: ([residuals], predictions, measured)."""
        return [self.residuals(x)], None, None

    def predict(self, x) -> np.ndarray:
        """(n, K, 2) simulated measured positions (offsets added) of every window at the decision vector ``x``.

        ``x`` of the keys alone: every window from its measured start.
        """
        _, predicted, _ = self._model_residual(x)
        return np.stack([p.data for p in predicted])

    def measured(self) -> np.ndarray:
        """(n, K, 2) measured positions of every window."""
        return np.stack([t.sensordata.data for t in self.trajectories])
