"""The loop core: the parts, buffers, delay ring, disturbance and divergence policy of N closed loops.

:class:`LoopCore` is what :func:`udesmc.simulation.loop.closed_loop` runs a
whole run through, block by block, and what the Gymnasium envs
(:mod:`udesmc.gym`) step one control period at a time: both call the one
per-sample step (:func:`udesmc.simulation.kernel.run_block`) on the same
buffers, so an env driven by a controller computes what the loop computes.

Per block of samples k0 .. k1 - 1 (:meth:`LoopCore.prepare`): the disturbance
at the instants the plant asks for, and what the parts' kernels need from
Python (:mod:`udesmc.simulation.kernel`). :meth:`LoopCore.run` then runs
half-samples of the block (observe of k is 2k, act of k is 2k + 1), compiled
when every part has a kernel and numba is there, else as Python.

Divergence policy (the same for every plant and every caller): a sample is bad
when its state has a non-finite component or one with |x| >= ``state_limit``
(default 1e6), when its command is non-finite or |u| >= ``command_limit``
(default 1e6; None: only non-finite), or when the plant raised a numerical
warning (MuJoCo's). :meth:`LoopCore.check` raises
:class:`~udesmc.errors.SimulationDiverged` at the first bad sample of a stretch
(the loop's whole-run policy); :meth:`LoopCore.bad_state`, :meth:`LoopCore.bad_command` and
:meth:`LoopCore.warnings_each` flag each plant at a sample (the envs' per-episode policy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from udesmc import errors
from udesmc.sensors import NoSensors
from udesmc.simulation import kernel
from udesmc.simulation.trajectory import first_bad_sample

__all__ = ["BLOCK", "COMMAND_LIMIT", "STATE_LIMIT", "LoopCore"]

#: |state| (in the plant's units) at or above this is divergence
STATE_LIMIT = 1e6
#: |command| (in the plant's input unit; V for the rig) at or above this is divergence
COMMAND_LIMIT = 1e6
#: control samples per block (disturbance precomputed, divergence checked, progress reported)
BLOCK = 1024


class LoopCore:
    """N closed loops of ``plant`` and ``controller`` (see the module docstring).

    Parameters
    ----------
    plant, controller, sensors, disturbance, reference_model, delay_samples, state_limit, command_limit
        As :func:`udesmc.simulation.loop.closed_loop` takes them; ``controller`` may be a
        :data:`~udesmc.simulation.kernel.Held` state (a command set from outside, with
        ``sample_time`` given).
    block : int
        Rows of the block buffers (samples per :meth:`prepare`).
    sample_time : float, optional
        The control period when ``controller`` has no ``sample_time`` (a Held state).
    """

    def __init__(
        self,
        plant,
        controller,
        *,
        sensors=None,
        disturbance=None,
        reference_model=None,
        delay_samples: int = 0,
        block: int = BLOCK,
        state_limit: float = STATE_LIMIT,
        command_limit: float | None = COMMAND_LIMIT,
        sample_time: float | None = None,
    ):
        h = controller.sample_time if sample_time is None else sample_time
        self.h = h = float(errors.positive("sample_time", h))
        self.substeps = errors.integer_multiple("sample_time", h, plant.timestep, "the plant's physics timestep")
        N, n = plant.batch, plant.n
        if getattr(controller, "batch", N) != N or (sensors is not None and sensors.batch != N):
            raise errors.ConfigError(
                f"batch sizes differ: plant {N}, controller {getattr(controller, 'batch', N)}, "
                f"sensors {getattr(sensors, 'batch', N)}"
            )
        if not isinstance(delay_samples, (int, np.integer)) or delay_samples < 0:
            raise errors.ConfigError(f"delay_samples = {delay_samples!r} is not allowed; allowed: an integer >= 0")
        self.plant, self.controller, self.sensors = plant, controller, sensors
        self.disturbance, self.reference_model = disturbance, reference_model
        self.state_limit, self.command_limit = state_limit, command_limit
        self.N, self.n, self.block = N, n, int(block)
        self.offsets = np.asarray(plant.disturbance_offsets(self.substeps), dtype=float)
        nm = reference_model.n if reference_model is not None else 0
        B, Q = self.block, self.offsets.size
        self.xb = np.zeros((B, N, n))  # the state is always buffered: the divergence check needs it
        self.yb = np.zeros((B, N, n))
        self.ub = np.zeros((B, N))
        self.rb, self.zb = np.zeros((B, N)), np.zeros((B, N, nm))
        self.pending = np.zeros((delay_samples + 1, N))  # ring buffer of the last d + 1 commands
        self._no_disturbance = np.zeros((B, N, Q))
        self.dk: np.ndarray | None = None
        self.dq = self._no_disturbance
        # the role states for Python (plant, sensors, reference model, controller), taken by start()
        self.python: tuple[Any, Any, Any, Any] | None = None
        self.compiled: kernel.CompiledBody | None = None
        self.signal_names: list[tuple[str, bool]] | None = None
        self.sb = np.zeros((B, 0, N))
        # the buffers' rows for the Python run_block (_buffer_rows), and the sb they were made with (the
        # other buffers are made here once; sb again when the signals change)
        self._rows: tuple[list, list, list, list, list, list] = ([], [], [], [], [], [])
        self._rows_of: np.ndarray | None = None
        # the rows of the block inputs dq, noise, mref, decay and cref as lists (_input_rows), made once per block
        self._inputs: tuple[list, list, list, list, list] | None = None

    # ------------------------------------------------------------------ runs
    def start(self, x0=None, compile: bool = True) -> None:
        """Reset every part in the loop's order and take the parts' role states.

        The order: plant, controller, true state, sensors, reference model, delay ring. ``compile``
        False keeps the run on the Python path.
        """
        self.plant.reset(x0)
        if not isinstance(self.controller, kernel.Held):
            self.controller.reset()
        x = np.zeros((self.N, self.n))
        self.plant.state(x)
        if self.sensors is not None:
            self.sensors.reset(x)
        if self.reference_model is not None:
            self.reference_model.reset()
        self.pending[:] = 0.0
        self.refresh(compile)

    def restart(self, ids, x0=None) -> None:
        """Reset the elements ``ids`` alone in the loop's order, the others untouched.

        Plant, true state, sensors, reference model, their delay ring; then the role states are taken
        again (a plant may have new models).
        """
        self.plant.reset(x0, ids=ids)
        x = np.zeros((self.N, self.n))
        self.plant.state(x)
        if self.sensors is not None:
            self.sensors.reset(x, ids=ids)
        if self.reference_model is not None:
            self.reference_model.reset(ids=ids)
        self.pending[:, ids] = 0.0
        self.refresh()

    def refresh(self, compile: bool = True) -> None:
        """Take the parts' role states again (after a plant changed its models)."""
        ctrl = _HeldController(self.controller) if isinstance(self.controller, kernel.Held) else self.controller
        python, compiled = kernel.role_states(self.plant, self.sensors, self.reference_model, ctrl)
        self.python = python
        body = kernel.CompiledBody(compiled) if compiled is not None and compile else None
        self.compiled = body.claim() if body is not None else None
        names = getattr(ctrl, "kernel_signals", None) if not isinstance(python[3], kernel.ControllerMethods) else None
        if names is not None:
            self._set_signals(list(names))

    def _set_signals(self, names) -> None:
        self.signal_names = names
        if self.sb.shape[1] != len(names):
            self.sb = np.zeros((self.block, len(names), self.N))

    def times(self, k0: int, k1: int) -> np.ndarray:
        """Return the sample times of samples k0 .. k1 - 1, s (as ``np.arange(samples) * h`` gives them)."""
        return np.arange(k0, k1) * self.h

    def prepare(self, k0: int, k1: int, times=None) -> None:
        """Make the block inputs of samples k0 .. k1 - 1 (rows 0 .. k1 - k0 - 1).

        The disturbance and what the parts' kernels need. ``times`` (B, N): each element's own sample
        times (default the shared ``times(k0, k1)``).
        """
        B, N, Q, offsets = k1 - k0, self.N, self.offsets.size, self.offsets
        shared = times is None
        tk = self.times(k0, k1) if shared else np.asarray(times, dtype=float)
        dist = self.disturbance
        if dist is None:
            self.dk, self.dq = None, self._no_disturbance
        elif shared:
            self.dk = dist(tk)  # (N, B) at the samples
            if Q == 1 and offsets[0] == 0.0:
                self.dq = np.ascontiguousarray(self.dk.T)[:, :, None]  # (B, N, 1)
            else:
                dq = dist((tk[:, None] + offsets[None, :]).ravel()).reshape(N, B, Q)
                self.dq = np.ascontiguousarray(dq.transpose(1, 0, 2))  # (B, N, Q)
        else:
            per = tk.T  # (N, B)
            self.dk = dist.each(per)
            if Q == 1 and offsets[0] == 0.0:
                self.dq = np.ascontiguousarray(self.dk.T)[:, :, None]
            else:
                dq = dist.each((per[:, :, None] + offsets[None, None, :]).reshape(N, B * Q)).reshape(N, B, Q)
                self.dq = np.ascontiguousarray(dq.transpose(1, 0, 2))
        assert self.python is not None, "start() takes the role states before the first block"
        sens, model, ctrl = self.python[1:]
        if isinstance(sens, (kernel.SensorMethods, NoSensors)):
            self.noise = np.zeros((B, 0, N, 2))
        else:
            self.noise = np.ascontiguousarray(self.sensors.kernel_inputs(tk))
        if isinstance(model, kernel.ModelMethods):
            self.mref = np.array(np.broadcast_to(tk.reshape(B, -1), (B, N)))
        elif self.reference_model is None:
            self.mref = np.zeros((B, N))
        else:
            self.mref = self.reference_model.kernel_inputs(tk)
        if isinstance(ctrl, (kernel.ControllerMethods, kernel.Held)):
            self.decay = self.cref = np.zeros((B, N))
        else:
            decay, self.cref = self.controller.kernel_inputs(tk)
            self.decay = np.ascontiguousarray(decay)
        self._inputs = None

    def run(self, s0: int, s1: int, kb: int, samples: int) -> None:
        """Run half-samples s0 .. s1 - 1 of the block prepared for its first sample ``kb`` (:func:`run_block`)."""
        assert self.python is not None, "start() takes the role states before the first block"
        ctrl = self.python[3]
        if isinstance(ctrl, kernel.ControllerMethods) and ctrl.names[0] is None and s0 < s1:
            # a controller through its methods: its signals are known after its first step
            first = min(s1, s0 + 2 - s0 % 2)
            self._run(s0, first, kb, samples)
            if ctrl.names[0] is not None:
                self._set_signals(ctrl.names[0])
                for i, (name, _) in enumerate(ctrl.names[0]):
                    self.sb[(first - 1) // 2 - kb, i] = ctrl.names[1][name]
            s0 = first
        self._run(s0, s1, kb, samples)

    def _run(self, s0, s1, kb, samples) -> None:
        body = self.compiled
        states: tuple[Any, Any, Any, Any] | None = body.states if body is not None else self.python
        assert states is not None, "start() takes the role states before the first block"
        if body is not None:
            buffers = (self.xb, self.yb, self.ub, self.zb, self.rb, self.sb)
            inputs = (self.dq, self.noise, self.mref, self.decay, self.cref)
            body.run(s0, s1, kb, samples, self.h, *states, *buffers, self.pending, *inputs, kernel.COMPILED_RUNS)
        else:
            rows = self._input_rows()
            kernel.run_block(
                s0, s1, kb, samples, self.h, *states, *self._buffer_rows(), self.pending, *rows, kernel.PYTHON_RUNS
            )

    def _buffer_rows(self) -> tuple[list, list, list, list, list, list]:
        """Return the rows of the buffers xb, yb, ub, zb, rb, sb as lists, for the Python run_block.

        Made once per buffer (sb is made again when the signals change): a list gives a row for a
        fifth of what numpy's indexing costs, and run_block reads the rows it writes either way.
        """
        buffers = (self.xb, self.yb, self.ub, self.zb, self.rb, self.sb)
        if self._rows_of is not buffers[-1]:  # the first run, or new signal buffers
            xb, yb, ub, zb, rb, sb = (list(buf) for buf in buffers)
            self._rows_of, self._rows = buffers[-1], (xb, yb, ub, zb, rb, sb)
        return self._rows

    def _input_rows(self) -> tuple[list, list, list, list, list]:
        """Return the rows of the block inputs dq, noise, mref, decay and cref as lists, for the Python run_block.

        Made once per prepared block (a list of rows costs numpy one view per row, made in C; run_block's
        indexing of the arrays cost it one per sample and input, from Python).
        """
        if self._inputs is None:
            self._inputs = (list(self.dq), list(self.noise), list(self.mref), list(self.decay), list(self.cref))
        return self._inputs

    def applied(self, k: int) -> np.ndarray:
        """Return the command applied over the period after sample k (after its act): u_{k-d}."""
        ring = self.pending.shape[0]
        return self.pending[(k + 1) % ring] if ring > 1 else self.ub[k % self.block]

    # ------------------------------------------------------------------ divergence
    def bad_state(self, j: int) -> np.ndarray:
        """Flag (N,) where the state of row j is bad (non-finite, or a component with |x| >= state_limit)."""
        with np.errstate(invalid="ignore"):
            return ~(np.abs(self.xb[j]) < self.state_limit).all(axis=1)

    def bad_command(self, j: int) -> np.ndarray:
        """Flag (N,) where the command of row j is bad (non-finite, or |u| >= command_limit)."""
        c_limit = np.inf if self.command_limit is None else self.command_limit
        with np.errstate(invalid="ignore"):
            return ~(np.abs(self.ub[j]) < c_limit)

    def warnings_each(self) -> np.ndarray:
        """Return the plant's warnings so far per element (N,) (its total on each without a count per plant)."""
        each = getattr(self.plant, "warnings_each", None)
        return each() if each is not None else np.full(self.N, self.plant.warnings())

    def check(self, nb: int, k0: int) -> None:
        """Raise SimulationDiverged at the first bad sample of rows 0 .. nb - 1 (samples k0 ..)."""
        _check_block(self.xb[:nb], self.ub[:nb], self.plant, k0, self.h, self.state_limit, self.command_limit)


class _HeldController:
    """What :func:`~udesmc.simulation.kernel.role_states` asks of a controller, for a Held state."""

    kernel_signals = ()

    def __init__(self, held):
        self.held = held

    def kernel(self):
        """Return the Held state."""
        return self.held


def _check_block(xb, ub, plant, k0: int, h: float, state_limit: float, command_limit: float | None) -> None:
    """Raise SimulationDiverged at the first bad sample of the block (state or command)."""
    warnings = plant.warnings()
    c_limit = np.inf if command_limit is None else command_limit
    if (
        not warnings
        and np.isfinite(ub).all()
        and np.abs(ub).max() < c_limit
        and np.isfinite(xb).all()
        and np.abs(xb).max() < state_limit
    ):
        return
    names = "[" + ", ".join(getattr(plant, "state_names", ())) + "]"
    unit = getattr(plant, "input_unit", "")
    unit = f" {unit}" if unit else ""
    plant_text = getattr(plant, "warning_text", lambda: "")()
    state_hit = first_bad_sample(xb.transpose(1, 0, 2), state_limit)  # (run, k)
    command_hit = first_bad_sample(ub.T, c_limit)
    if state_hit is None and command_hit is None:  # only warnings: MuJoCo flagged a step without a bad sample
        raise errors.SimulationDiverged(
            (k0 + len(xb) - 1) * h,
            xb[-1, 0],
            where=f"state {names} of plant 0 at the end of the block",
            detail=plant_text or f"{warnings} plant warnings",
        )
    if command_hit is None or (state_hit is not None and state_hit[1] <= command_hit[1]):
        run, k = state_hit
        raise errors.SimulationDiverged((k0 + k) * h, xb[k, run], where=f"state {names} of plant {run}")
    run, k = command_hit
    allowed = f"|u| < {command_limit:g}{unit}" if command_limit is not None else "a finite command"
    later = first_bad_sample(xb[k + 1 :, run : run + 1].transpose(1, 0, 2), state_limit)
    if later is not None:
        k_x = k + 1 + later[1]
        detail = (
            f"the state leaves its bound |x| < {state_limit:g} at t = {(k0 + k_x) * h:.6g} s: "
            f"{errors.fmt_value(xb[k_x, run])}"
        )
    elif warnings:
        detail = f"the plant did not apply it ({plant_text or f'{warnings} plant warnings'})"
    else:
        detail = None
    raise errors.SimulationDiverged(
        (k0 + k) * h,
        xb[k, run],
        where=f"command of plant {run}",
        value=ub[k, run],
        body=f"command u = {float(ub[k, run]):.4g}{unit} of plant {run}, beyond "
        f"{allowed}, at state {names} = {errors.fmt_value(xb[k, run])}",
        detail=detail,
    )
