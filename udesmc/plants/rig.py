"""The flexible-joint rig as a steppable plant: MuJoCo, or the paper's linear model.

Both satisfy :class:`udesmc.plants.Plant` (state [theta, alpha, theta', alpha'],
n = 4); ``advance(voltage, disturbance)`` is one control period with the
commanded voltage (N,) held and ``disturbance`` (N, substeps) giving the matched
disturbance voltage at each physics step of the period. ``step(voltage, d)``
is one physics step (d of shape (N,)). ``voltage_limit`` (V or None) is the
plant's ``input_limit``.

The input is the motor voltage in volts, clamped to +-voltage_limit (the
amplifier) where a limit is set; the disturbance is not clamped (it is not a
voltage the amplifier produces: it models load torques in volt units, eq. 2).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import mujoco
import numpy as np

from udesmc import errors, jit
from udesmc.lti import zoh
from udesmc.plants import mujoco_address, mujoco_stepping
from udesmc.rig import analytic
from udesmc.rig.builder import ModelOptions, build_model
from udesmc.rig.parameters import RigParameters, disturbance_torque_per_volt
from udesmc.signals import clamp

__all__ = ["ROLLOUT_MIN_BATCH", "STATE_NAMES", "STEPPING", "AnalyticRig", "MujocoRig"]

#: the state of both rig plants
STATE_NAMES = ("theta", "alpha", "theta_dot", "alpha_dot")
#: how a MujocoRig advances its N plants (see MujocoRig)
STEPPING = ("auto", "loop", "batch", "rollout")
#: "auto" uses mujoco.batch from this batch size up (below it the compiled loop is faster)
BATCH_MIN = 8
#: the former name of BATCH_MIN (rollout was the batched engine before mujoco.batch)
ROLLOUT_MIN_BATCH = BATCH_MIN


def loop_compiles() -> bool:
    """Tell whether a MujocoRig stepped by ``"loop"`` runs in the compiled loop.

    That takes numba and ``mj_step`` by address on a verified MuJoCo release
    (:mod:`udesmc.plants.mujoco_address`).
    """
    return jit.available() and mujoco_address.supported()


class _Rig:
    """What both rig plants share: the state, volts in, the amplifier limit, the disturbance's times.

    The state is (theta, alpha, theta_dot, alpha_dot); the disturbance is sampled at the start of every
    physics step (MuJoCo applies it there; the analytic rig holds it over the step).
    """

    n = 4
    state_names = STATE_NAMES
    input_unit = "V"
    voltage_limit: float | None
    timestep: float

    @property
    def input_limit(self) -> float | None:
        return self.voltage_limit

    def disturbance_offsets(self, substeps: int) -> np.ndarray:
        """Return the times within a control period (s) at which d is sampled: the start of each physics step."""
        return self.timestep * np.arange(substeps)


class MujocoRig(_Rig):
    """N MuJoCo rigs (models may differ per plant), advanced in lockstep.

    Parameters
    ----------
    params : sequence of RigParameters
        The true parameters of each plant (N entries).
    options : ModelOptions
        Model switches (spring, inductance, friction, delay, voltage limit,
        timestep, integrator), shared by the batch.
    stepping : {"auto", "loop", "batch", "rollout"}
        The engine (:mod:`udesmc.plants.mujoco_stepping`): ``"loop"``, one MjData
        per plant and ``mj_step`` one after the other (from the compiled loop by
        C address); ``"batch"``, :class:`mujoco.batch.Batch` on ``threads``
        threads including the caller's; ``"rollout"``, ``mujoco.rollout`` on a
        persistent pool (equal to the loop only without constraints: the
        solver's warm start is not carried). Loop and batch give the same
        numbers with every model. ``"auto"`` (default): batch for N >=
        ``BATCH_MIN``, else the loop.
    threads : int or None
        Threads of the batch or rollout engine (None: the CPU count, capped at 8 and at N).
    """

    def __init__(
        self, params: Sequence[RigParameters], options: ModelOptions, stepping: str = "auto", threads: int | None = None
    ):
        if len(params) == 0:
            raise errors.ConfigError("params = [] is not allowed; allowed: at least one RigParameters")
        self.params, self.options = list(params), options
        self.batch = len(self.params)
        self._cache: dict[RigParameters, mujoco.MjModel] = {}
        self.models = [self._model(p) for p in self.params]
        self.timestep = float(self.models[0].opt.timestep)
        self.voltage_limit = options.voltage_limit or None  # 0 = no limit (the convention of udesmc.rig.effects)
        self._torque_per_volt = np.array([disturbance_torque_per_volt(p) for p in self.params])
        try:
            layout = mujoco_stepping.Layout(self.models[0], self._torque_per_volt)
        except ValueError as exc:
            raise errors.ConfigError(str(exc)) from None
        errors.choice("stepping", stepping, STEPPING)
        if stepping == "auto":
            stepping = "batch" if self.batch >= BATCH_MIN else "loop"
        self.stepping = stepping
        self.engine: mujoco_stepping.LoopEngine | mujoco_stepping.BatchEngine | mujoco_stepping.RolloutEngine
        if stepping == "loop":
            self.engine = mujoco_stepping.LoopEngine(self.models, layout)
        else:
            if threads is None:
                threads = min(os.cpu_count() or 1, 8, self.batch)
            if not isinstance(threads, (int, np.integer)) or isinstance(threads, bool) or threads < 0:
                raise errors.ConfigError(f"threads = {threads!r} is not allowed; allowed: an integer >= 0")
            engine = mujoco_stepping.BatchEngine if stepping == "batch" else mujoco_stepping.RolloutEngine
            self.engine = engine(self.models, layout, int(threads))
        self.threads = getattr(self.engine, "threads", 0)
        self._x0 = np.zeros((self.batch, 4))

    def _model(self, p: RigParameters, cache: bool = True) -> mujoco.MjModel:
        if p in self._cache:
            return self._cache[p]
        model = build_model(p, self.options)
        # a diverging run must show as a non-finite state at its first bad step, not as
        # MuJoCo's silent reset to the initial state (the loop reports the first bad sample)
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        if cache:
            self._cache[p] = model
        return model

    def reset(self, x0=None, ids=None) -> None:
        """Set plants ``ids`` (default all) to ``x0`` ((4,) or (N, 4); default rest)."""
        x = self._x0
        x[:] = 0.0 if x0 is None else np.broadcast_to(np.asarray(x0, float), (self.batch, 4))
        self.engine.reset(x, range(self.batch) if ids is None else ids)

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write the true state (N, 4) of every plant into ``out`` and return it."""
        return self.engine.state(out)

    def kernel(self):
        """Return the kernel state of the compiled loop, or None.

        Only the loop stepping on a verified MuJoCo release has one (:mod:`udesmc.plants.mujoco_address`).
        """
        return self.engine.kernel()

    def python_kernel(self):
        """Return the role state of the Python loop, or None (the loop calls :meth:`state` and :meth:`advance`).

        The loop stepping's :data:`~udesmc.plants.mujoco_stepping.DataState`: its ``read`` and ``advance``
        are what :meth:`state` and :meth:`advance` run, without the calls in between.
        """
        kernel = getattr(self.engine, "python_kernel", None)
        return kernel() if kernel is not None else None

    def step(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """Advance one physics step with ``voltage`` (N,) and the disturbance ``disturbance`` (N,)."""
        self.advance(voltage, np.asarray(disturbance)[:, None])

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: ``disturbance.shape[1]`` physics steps with ``voltage`` held."""
        self.engine.advance(voltage, disturbance)

    def set_parameters(self, i: int, params: RigParameters) -> None:
        """Give plant i the true parameters ``params`` (a new model; reset it before stepping it)."""
        self.params[i] = params
        self.models[i] = self._model(params, cache=False)  # a new model per episode must not accumulate
        self._torque_per_volt[i] = disturbance_torque_per_volt(params)
        self.engine.set_model(i, self.models[i])

    def warnings(self) -> int:
        """Return the total of MuJoCo warnings raised so far (all plants).

        With rollout stepping, those raised in the rollout threads' data.
        """
        return (
            int(self.engine.warnings_each().sum())
            if self.stepping != "rollout"
            else int(sum(int(d.warning.number.sum()) for d in self.engine.warning_sources()))
        )

    def warnings_each(self) -> np.ndarray:
        """MuJoCo warnings raised so far per plant (N,) (with rollout, each plant counts the pool's)."""
        return self.engine.warnings_each()

    def warning_text(self) -> str:
        """MuJoCo's own text of each kind of warning raised so far, with its count ("" if none)."""
        kinds: dict[int, list[int]] = {}
        if isinstance(self.engine, mujoco_stepping.BatchEngine):  # the engine of stepping == "batch"
            for i, n, info in self.engine.warning_kinds():
                kinds[i] = [n, info]
        for d in self.engine.warning_sources():
            for i, w in enumerate(d.warning):
                if w.number:
                    entry = kinds.setdefault(i, [0, int(w.lastinfo)])
                    entry[0] += int(w.number)
        texts = (
            mujoco.mju_warningText(i, info).replace(" The simulation is unstable.", "").rstrip(".")
            for i, (_, info) in sorted(kinds.items())
        )
        return "; ".join(
            f"MuJoCo: {t} ({n} warnings)" for t, (n, _) in zip(texts, (kinds[i] for i in sorted(kinds)), strict=True)
        )

    def close(self) -> None:
        """Stop the engine's threads (if any)."""
        self.engine.close()


class AnalyticRig(_Rig):
    """N copies of the paper's linear model (eq. 41), stepped exactly (ZOH).

    ``x' = A_p x + B_p (sat(V) + d)`` with (A_p, B_p) from
    :func:`udesmc.rig.analytic.theta_alpha_model` of each plant's true
    parameters; V and d are held over each step of ``timestep`` seconds.
    ``voltage_limit`` None (the paper's idealisation) means no clamp.
    """

    def __init__(self, params: Sequence[RigParameters], timestep: float, voltage_limit: float | None = None):
        if len(params) == 0:
            raise errors.ConfigError("params = [] is not allowed; allowed: at least one RigParameters")
        self.params = list(params)
        self.batch = len(self.params)
        self.timestep = float(errors.positive("timestep", timestep))
        self.voltage_limit = None if voltage_limit is None else float(errors.positive("voltage_limit", voltage_limit))
        limit = self.voltage_limit or 0.0
        self._limits = np.array([-limit]), np.array([limit])  # the clamp's bounds, as arrays (see step)
        self._phi = np.zeros((self.batch, 4, 4))
        # the transposed view of the stack, as the products x @ phi^T have always been computed (a
        # C-contiguous copy would take another BLAS path and move the last bits)
        self._phiT = self._phi.transpose(0, 2, 1)
        self._gam = np.zeros((self.batch, 4))
        for i, p in enumerate(self.params):
            self._set(i, p)
        self.x = np.zeros((self.batch, 4))
        self._x_phi, self._v_gam = np.zeros((self.batch, 4)), np.zeros((self.batch, 4))  # the terms of step
        # step's other buffers and views, made once: the clamped voltage, the applied one (and as a column),
        # the shared map (views of element 0's, which _set writes in place)
        self._above, self._clamped, self._v = np.zeros(self.batch), np.zeros(self.batch), np.zeros(self.batch)
        self._v_col = self._v[:, None]
        self._phiT0, self._gam0 = self._phiT[0], self._gam[0]

    def _set(self, i: int, p: RigParameters) -> None:
        A, B = analytic.theta_alpha_model(p)
        p_h, g_h = zoh(A, B[:, 0], self.timestep)
        self._phi[i], self._gam[i] = p_h, g_h
        self._shared = len(set(self.params)) == 1

    def set_parameters(self, i: int, params: RigParameters) -> None:
        """Give plant i the true parameters ``params`` (reset it before stepping it)."""
        self.params[i] = params
        self._set(i, params)

    def reset(self, x0=None, ids=None) -> None:
        """Set plants ``ids`` (default all) to ``x0`` ((4,) or (N, 4); default rest)."""
        x = np.zeros((self.batch, 4)) if x0 is None else np.broadcast_to(np.asarray(x0, float), (self.batch, 4))
        if ids is None:
            self.x = np.array(x)
        else:
            self.x[ids] = x[ids]

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write the state (N, 4) of every plant into ``out`` and return it."""
        out[:] = self.x
        return out

    def step(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """Advance one exact step of ``timestep``: ``voltage`` (N,), clamped to the limit, plus ``disturbance`` (N,)."""
        v = self._v  # v = voltage + disturbance, into its buffer
        if self.voltage_limit is None:
            np.add(voltage, disturbance, out=v)
        else:  # np.clip(voltage, -limit, limit): its wrapper, and numpy's handling of a float, cost 3x the ufuncs
            low, high = self._limits  # clamped = np.minimum(np.maximum(voltage, low), high)
            clamp(voltage, low, high, self._above, self._clamped)
            np.add(self._clamped, disturbance, out=v)
        if self._shared:  # x = x @ phi^T + v[:, None] * gam, the products into buffers and the sum into x
            np.matmul(self.x, self._phiT0, out=self._x_phi)
            np.multiply(self._v_col, self._gam0, out=self._v_gam)
            np.add(self._x_phi, self._v_gam, out=self.x)
        else:
            self.x = np.einsum("nj,nji->ni", self.x, self._phiT) + self._v_col * self._gam

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: ``disturbance.shape[1]`` exact steps with ``voltage`` held."""
        for dj in disturbance.T:
            self.step(voltage, dj)

    def warnings(self) -> int:
        """Return 0: the exact discretisation raises no warnings."""
        return 0

    def warnings_each(self) -> np.ndarray:
        """Return zeros (N,): no warnings per plant."""
        return np.zeros(self.batch, dtype=np.int64)

    def close(self) -> None:
        """Do nothing: the analytic rig holds no resources."""
