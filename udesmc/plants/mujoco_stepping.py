"""How N MuJoCo rigs advance one control period: the engines behind :class:`udesmc.plants.rig.MujocoRig`.

Every engine holds N simulations (one model per plant, the same layout), sets
the motor's ``ctrl`` to the held voltage and ``qfrc_applied`` on theta to the
disturbance torque before each physics step, and reads [theta, alpha,
theta', alpha'] back. They give the same numbers (``tests/scale/test_batched.py``):

``"batch"`` (:class:`BatchEngine`)
    MuJoCo's supported batched stepper :class:`mujoco.batch.Batch`: each
    simulation is a row of its integration state (qpos, qvel, act, actuator
    history, warm start, ctrl, qfrc_applied), stepped on ``threads`` threads
    that include the caller's, bit-identical to ``mj_step`` on one MjData per
    plant at any thread count. qpos, qvel, ctrl and qfrc_applied are live
    (N, ...) views of the rows (``Batch.bind``).
``"loop"`` (:class:`LoopEngine`)
    One MjData per plant, ``mj_step`` one plant after the other: from Python
    (``mujoco.mj_step`` on the engine's :data:`DataState`, which the Python
    closed loop also runs as the plant's role state), or from the compiled loop
    by C address (:mod:`udesmc.plants.mujoco_address`).
``"rollout"`` (:class:`RolloutEngine`)
    ``mujoco.rollout`` on a persistent pool of ``threads`` threads besides the
    caller's, from a full-physics state vector per plant carried between calls
    (without the solver's warm start: equal only for unconstrained models).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import batch as mj_batch
from mujoco import rollout as mj_rollout

from udesmc import jit
from udesmc.plants import mujoco_address

__all__ = ["BatchEngine", "DataState", "Layout", "LoopEngine", "RolloutEngine"]

_ROLLOUT_CONTROL = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
_FULL_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


class Layout:
    """Where the rig's quantities sit in every model of a batch (resolved once by name)."""

    def __init__(self, model: mujoco.MjModel, torque_per_volt: np.ndarray):
        theta, alpha = model.joint("theta"), model.joint("alpha")
        self.iq, self.iv = int(theta.qposadr[0]), int(theta.dofadr[0])
        if int(alpha.qposadr[0]) != self.iq + 1 or int(alpha.dofadr[0]) != self.iv + 1:
            raise ValueError("joints theta and alpha must be adjacent in qpos and qvel (the builder's layout)")
        self.act = int(model.actuator("motor").id)
        self.dof = self.iv
        self.tpv = np.asarray(torque_per_volt, dtype=float)


def _reset_row(m, d, layout: Layout, x0_row: np.ndarray) -> None:
    """Reset one plant to ``x0_row`` [theta, alpha, theta', alpha']: mj_resetData, the state, mj_forward."""
    mujoco.mj_resetData(m, d)
    d.qpos[layout.iq : layout.iq + 2] = x0_row[:2]
    d.qvel[layout.iv : layout.iv + 2] = x0_row[2:]
    mujoco.mj_forward(m, d)


def _warnings_each(warning_counts) -> np.ndarray:
    """(N,) total warnings per simulation from a sequence of (nwarning,) counts."""
    return np.array([int(np.sum(c)) for c in warning_counts], dtype=np.int64)


def _read_data(st, out):
    """Write [theta, alpha, theta', alpha'] of every plant of the :data:`DataState` ``st`` into ``out`` (N, 4)."""
    for i in range(out.shape[0]):
        out[i, :2] = st.pos[i]
        out[i, 2:] = st.vel[i]


def _advance_data(st, voltage, disturbance):
    """Advance every plant of ``st`` ``disturbance.shape[1]`` calls of ``mujoco.mj_step``, ``voltage`` (N,) held.

    The voltage goes into ``ctrl`` (MuJoCo clamps it to ctrlrange), the disturbance torque into
    ``qfrc_applied`` on theta before each step.
    """
    act, dof, tpv, ctrl, qfrc, models, datas = st.act, st.dof, st.tpv, st.ctrl, st.qfrc, st.models, st.datas
    if voltage.shape[0] == 1:  # one plant: its arrays taken once (the same writes before every step)
        ctrl0, qfrc0, model0, data0, v0, tpv0 = ctrl[0], qfrc[0], models[0], datas[0], voltage[0], tpv[0]
        for j in range(disturbance.shape[1]):
            ctrl0[act] = v0
            qfrc0[dof] = disturbance[0, j] * tpv0
            mujoco.mj_step(model0, data0)
        return
    for j in range(disturbance.shape[1]):
        for i in range(voltage.shape[0]):
            ctrl[i][act] = voltage[i]
            qfrc[i][dof] = disturbance[i, j] * tpv[i]
            mujoco.mj_step(models[i], datas[i])


#: the loop engine's plants stepped from Python, the role state of the Python closed loop (no compiled
#: form): each plant's MjModel and MjData, the views qpos[theta, alpha], qvel[theta, alpha], ctrl and
#: qfrc_applied of its MjData (which never move while it lives), the motor and theta dof, torque per volt
DataState = jit.state("DataState", "models datas pos vel ctrl qfrc act dof tpv", read=_read_data, advance=_advance_data)


class LoopEngine:
    """One MjData per plant, ``mj_step`` in a loop (by C address when the compiled loop runs it)."""

    name = "loop"

    def __init__(self, models, layout: Layout):
        self.models, self.layout = list(models), layout
        self.datas = [mujoco.MjData(m) for m in self.models]
        self._rebuild_state()

    def _rebuild_state(self) -> None:
        lay = self.layout
        self.address = mujoco_address.python_state(self.models, self.datas, lay.iq, lay.iv, lay.act, lay.dof, lay.tpv)
        self.data_state = DataState(
            list(self.models),
            list(self.datas),
            [d.qpos[lay.iq : lay.iq + 2] for d in self.datas],
            [d.qvel[lay.iv : lay.iv + 2] for d in self.datas],
            [d.ctrl for d in self.datas],
            [d.qfrc_applied for d in self.datas],
            lay.act,
            lay.dof,
            lay.tpv,
        )

    def reset(self, x0: np.ndarray, ids) -> None:
        """Reset the plants ``ids`` to their rows of ``x0`` (N, 4): mj_resetData, the state, mj_forward."""
        for i in ids:
            _reset_row(self.models[i], self.datas[i], self.layout, x0[i])

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write [theta, alpha, theta', alpha'] of every plant into ``out`` (N, 4) and return it."""
        _read_data(self.data_state, out)
        return out

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """Advance every plant ``disturbance.shape[1]`` steps (``mujoco.mj_step``) with ``voltage`` (N,) held."""
        _advance_data(self.data_state, voltage, disturbance)

    def kernel(self):
        """Return the kernel state of the compiled loop, or None (this engine steps from Python)."""
        return mujoco_address.compiled_state(self.address) if self.address is not None else None  # by address

    def python_kernel(self):
        """Return the role state of the Python loop: :data:`DataState`, what :meth:`state` and :meth:`advance` run."""
        return self.data_state

    def set_model(self, i: int, model: mujoco.MjModel) -> None:
        """Run plant i on ``model`` from now on (reset it before stepping it)."""
        self.models[i] = model
        self.datas[i] = mujoco.MjData(model)
        self._rebuild_state()

    def warning_sources(self):
        """Return the MjData whose warning counters this engine reads."""
        return self.datas

    def warnings_each(self) -> np.ndarray:
        """Return the MuJoCo warnings raised so far per plant (N,)."""
        return _warnings_each(d.warning.number for d in self.datas)

    def close(self) -> None:
        """Release the engine's threads."""
        pass


class BatchEngine:
    """:class:`mujoco.batch.Batch` on ``threads`` threads including the caller's (the module docstring)."""

    name = "batch"

    def __init__(self, models, layout: Layout, threads: int):
        self.models, self.layout = list(models), layout
        self.batch = mj_batch.Batch(self.models[0], len(self.models), nthread=threads)
        self.threads = self.batch.nthread
        self._set_models()
        self.qpos, self.qvel = self.batch.bind("qpos"), self.batch.bind("qvel")
        self.ctrl, self.qfrc = self.batch.bind("ctrl"), self.batch.bind("qfrc_applied")
        self._theta = slice(layout.iq, layout.iq + 2)
        self._rates = slice(layout.iv, layout.iv + 2)
        self._all = np.arange(len(self.models))

    def _set_models(self) -> None:
        first = self.models[0]
        self.batch.set_models(first if all(m is first for m in self.models) else self.models)

    def reset(self, x0: np.ndarray, ids) -> None:
        """Reset the plants ``ids`` to their rows of ``x0`` (N, 4): mj_resetData, the state, mj_forward."""
        ids = np.asarray(ids, dtype=np.int32)
        # the loop's sequence: mj_resetData, the state written, mj_forward
        self.batch.reset(None if ids.size == len(self.models) else ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.qpos[ids, self._theta] = x0[ids, :2]
        self.qvel[ids, self._rates] = x0[ids, 2:]
        self.batch.forward(None if ids.size == len(self.models) else ids)

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write [theta, alpha, theta', alpha'] of every plant into ``out`` (N, 4) and return it."""
        out[:, :2] = self.qpos[:, self._theta]
        out[:, 2:] = self.qvel[:, self._rates]
        return out

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """Advance every plant ``disturbance.shape[1]`` physics steps with ``voltage`` (N,) held."""
        lay, ctrl, qfrc, step = self.layout, self.ctrl, self.qfrc, self.batch.step
        ctrl[:, lay.act] = voltage  # MuJoCo clamps to ctrlrange
        for j in range(disturbance.shape[1]):
            qfrc[:, lay.dof] = disturbance[:, j] * lay.tpv
            step()

    def kernel(self):
        """Return the kernel state of the compiled loop, or None (this engine steps from Python)."""
        return None  # Batch.step is a Python call: the loop runs in Python around it

    def set_model(self, i: int, model: mujoco.MjModel) -> None:
        """Run plant i on ``model`` from now on (reset it before stepping it)."""
        self.models[i] = model
        self._set_models()

    def warning_sources(self):
        """Return the MjData whose warning counters this engine reads."""
        return ()

    def warnings_each(self) -> np.ndarray:
        """Return the MuJoCo warnings raised so far per plant (N,)."""
        return self.batch.warning[:, :, 1].sum(axis=1).astype(np.int64)

    def warning_kinds(self):
        """(kind, count, lastinfo) of every kind of warning raised in the batch."""
        counts = self.batch.warning[:, :, 1].sum(axis=0)
        return [
            (k, int(c), int(self.batch.warning[np.argmax(self.batch.warning[:, k, 1]), k, 0]))
            for k, c in enumerate(counts)
            if c
        ]

    def close(self) -> None:
        """Release the engine's threads."""
        self.batch = None


class RolloutEngine:
    """``mujoco.rollout`` on a persistent thread pool (the module docstring)."""

    name = "rollout"

    def __init__(self, models, layout: Layout, threads: int):
        self.models, self.layout = list(models), layout
        self.datas = [mujoco.MjData(m) for m in self.models]  # for resets and the initial state
        self.threads = int(threads)
        self._pool = mj_rollout.Rollout(nthread=self.threads)
        m = self.models[0]
        self._thread_datas = [mujoco.MjData(m) for _ in range(max(1, self.threads))]
        nstate = mujoco.mj_stateSize(m, _FULL_STATE)
        self._full = np.zeros((len(self.models), nstate))
        # offsets in the full-physics state vector: [time, qpos, qvel, act, ...]
        self._state_pos = slice(1 + layout.iq, 1 + layout.iq + 2)
        self._state_vel = slice(1 + m.nq + layout.iv, 1 + m.nq + layout.iv + 2)
        self._ctrl_buf = np.zeros((len(self.models), 0, m.nu + m.nv))
        self._out_buf = np.zeros((len(self.models), 0, nstate))

    def reset(self, x0: np.ndarray, ids) -> None:
        """Reset the plants ``ids`` to their rows of ``x0`` (N, 4): mj_resetData, the state, mj_forward."""
        for i in ids:
            m, d = self.models[i], self.datas[i]
            _reset_row(m, d, self.layout, x0[i])
            mujoco.mj_getState(m, d, self._full[i], _FULL_STATE)

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write [theta, alpha, theta', alpha'] of every plant into ``out`` (N, 4) and return it."""
        out[:, :2] = self._full[:, self._state_pos]
        out[:, 2:] = self._full[:, self._state_vel]
        return out

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """Advance every plant ``disturbance.shape[1]`` physics steps with ``voltage`` (N,) held."""
        lay = self.layout
        substeps = disturbance.shape[1]
        if self._ctrl_buf.shape[1] != substeps:
            self._ctrl_buf = np.zeros((len(self.models), substeps, self._ctrl_buf.shape[2]))
            self._out_buf = np.zeros((len(self.models), substeps, self._full.shape[1]))
        ctrl = self._ctrl_buf
        ctrl[:, :, lay.act] = voltage[:, None]  # MuJoCo clamps to ctrlrange
        ctrl[:, :, self.models[0].nu + lay.dof] = disturbance * lay.tpv[:, None]  # qfrc_applied on theta
        self._pool.rollout(
            self.models,
            self._thread_datas,
            self._full,
            ctrl,
            control_spec=_ROLLOUT_CONTROL,
            nstep=substeps,
            state=self._out_buf,
            skip_checks=True,
        )
        self._full[:] = self._out_buf[:, -1]

    def kernel(self):
        """Return the kernel state of the compiled loop, or None (this engine steps from Python)."""
        return None  # mujoco.rollout is a Python call

    def set_model(self, i: int, model: mujoco.MjModel) -> None:
        """Run plant i on ``model`` from now on (reset it before stepping it)."""
        self.models[i] = model
        self.datas[i] = mujoco.MjData(model)

    def warning_sources(self):
        """Return the MjData whose warning counters this engine reads."""
        return self.datas + self._thread_datas

    def warnings_each(self) -> np.ndarray:
        """Return the MuJoCo warnings raised so far per plant (N,)."""
        # the pool's threads share their MjData between plants: their warnings belong to no one plant
        shared = int(sum(int(d.warning.number.sum()) for d in self._thread_datas))
        each = _warnings_each(d.warning.number for d in self.datas)
        each[:] += shared
        return each

    def close(self) -> None:
        """Release the engine's threads."""
        self._pool.close()
