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

import ctypes
import ctypes.util
import os
from collections.abc import Sequence

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from udesmc import errors, jit
from udesmc.lti import zoh
from udesmc.rig import analytic
from udesmc.rig.builder import ModelOptions, build_model
from udesmc.rig.parameters import RigParameters, disturbance_torque_per_volt

__all__ = [
    "ROLLOUT_MIN_BATCH",
    "STATE_NAMES",
    "STEPPING",
    "AnalyticRig",
    "MujocoRig",
    "MujocoState",
    "mujoco_advance",
    "mujoco_read",
]

#: the state of both rig plants
STATE_NAMES = ("theta", "alpha", "theta_dot", "alpha_dot")
#: how a MujocoRig advances its N plants (see MujocoRig)
STEPPING = ("auto", "loop", "rollout")
#: "auto" uses mujoco.rollout from this batch size up (below it the Python loop is faster)
ROLLOUT_MIN_BATCH = 8
_ROLLOUT_CONTROL = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED)
_FULL_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _mj_step_address() -> int | None:
    """Address of MuJoCo's C ``mj_step`` in the library the ``mujoco`` package loaded (None if not found)."""
    folder = os.path.dirname(mujoco.__file__)
    names = sorted(
        f
        for f in os.listdir(folder)
        if f.startswith(("libmujoco", "mujoco")) and (".so" in f or f.endswith((".dylib", ".dll")))
    )
    candidates = [os.path.join(folder, f) for f in names] + [ctypes.util.find_library("mujoco")]
    for path in filter(None, candidates):
        try:
            return ctypes.cast(ctypes.CDLL(path).mj_step, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
    return None


_MJ_STEP = _mj_step_address()


@jit.kernel
def mujoco_read(st, out):
    """The true state [theta, alpha, theta', alpha'] of every plant into ``out`` (N, 4)."""
    iq, iv = st.iq, st.iv
    for i in range(out.shape[0]):
        out[i, 0] = jit.get(st.qpos, i, iq)
        out[i, 1] = jit.get(st.qpos, i, iq + 1)
        out[i, 2] = jit.get(st.qvel, i, iv)
        out[i, 3] = jit.get(st.qvel, i, iv + 1)


@jit.kernel
def mujoco_advance(st, voltage, disturbance):
    """One control period: ``disturbance.shape[1]`` calls of MuJoCo's ``mj_step`` per plant with the
    voltage held (MuJoCo clamps it to ctrlrange) and the disturbance torque on theta.
    """
    act, dof = st.act, st.dof
    for j in range(disturbance.shape[1]):
        for i in range(voltage.shape[0]):
            jit.put(st.ctrl, i, act, voltage[i])
            jit.put(st.qfrc, i, dof, disturbance[i, j] * st.tpv[i])
            jit.c_call(st.fptr, st.models[i], st.datas[i])


#: kernel state of MujocoRig's loop stepping: mj_step's address, each plant's mjModel/mjData addresses and
#: qpos, qvel, ctrl, qfrc_applied arrays, the theta/alpha offsets, the motor and theta dof, torque per volt
MujocoState = jit.state(
    "MujocoState", "fptr models datas qpos qvel ctrl qfrc iq iv act dof tpv", read=mujoco_read, advance=mujoco_advance
)


def _as_slice(addresses):
    """[a, a + 1] as slice(a, a + 2): basic indexing is several times cheaper than an index array."""
    a, b = (int(v) for v in addresses)
    return slice(a, a + 2) if b == a + 1 else np.array([a, b])


def _shift(index, offset: int):
    return slice(index.start + offset, index.stop + offset) if isinstance(index, slice) else index + offset


class _Rig:
    """What both rig plants share: the state (theta, alpha, theta_dot, alpha_dot), volts in, the
    amplifier limit, and the disturbance sampled at the start of every physics step (MuJoCo applies it
    there; the analytic rig holds it over the step).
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
        """The times within a control period (s) at which d is sampled: the start of each physics step."""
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
    stepping : {"auto", "loop", "rollout"}
        ``"loop"``: one MjData per plant, ``mj_step`` in a Python loop.
        ``"rollout"``: ``mujoco.rollout`` with a persistent thread pool; one
        call per control period advances all N plants ``substeps`` physics
        steps with the voltage held, from a full-physics state vector per
        plant (time, qpos, qvel, act, actuator history). Same results as the
        loop to round-off when the model has no constraints; with constraints
        (Coulomb/LuGre friction loss) the solver warm start is not carried
        between periods, so results agree only to the solver tolerance and
        ``"auto"`` keeps the loop. ``"auto"`` (default): rollout for
        N >= ``ROLLOUT_MIN_BATCH`` and no constraints, else the loop.
    threads : int or None
        Rollout threads (None: the CPU count, capped at 8 and at N).
    """

    def __init__(
        self, params: Sequence[RigParameters], options: ModelOptions, stepping: str = "auto", threads: int | None = None
    ):
        if len(params) == 0:
            raise errors.ConfigError("params = [] is not allowed; allowed: at least one RigParameters")
        self.params, self.options = tuple(params), options
        self.batch = len(self.params)
        cache: dict[RigParameters, mujoco.MjModel] = {}
        self.models = []
        for p in self.params:
            if p not in cache:
                cache[p] = build_model(p, options)
            self.models.append(cache[p])
        self.datas = [mujoco.MjData(m) for m in self.models]
        for model in self.models:
            # a diverging run must show as a non-finite state at its first bad step, not as
            # MuJoCo's silent reset to the initial state (the loop reports the first bad sample)
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self.timestep = float(self.models[0].opt.timestep)
        self.voltage_limit = options.voltage_limit or None  # 0 = no limit (the convention of udesmc.rig.effects)
        m = self.models[0]
        theta, alpha = m.joint("theta"), m.joint("alpha")
        # resolved once by name; the hot loop then uses the addresses
        self._qpos = _as_slice([theta.qposadr[0], alpha.qposadr[0]])
        self._qvel = _as_slice([theta.dofadr[0], alpha.dofadr[0]])
        self._theta_dof = int(theta.dofadr[0])
        self._motor = m.actuator("motor").id
        if not (isinstance(self._qpos, slice) and isinstance(self._qvel, slice)):
            raise errors.ConfigError("joints theta and alpha must be adjacent in qpos and qvel (the builder's layout)")
        # views into each MjData (its buffers never move), read and written in place every step
        self._io = [(d.qpos[self._qpos], d.qvel[self._qvel], d.ctrl, d.qfrc_applied) for d in self.datas]
        self._torque_per_volt = np.array([disturbance_torque_per_volt(p) for p in self.params])
        errors.choice("stepping", stepping, STEPPING)
        constrained = bool(
            m.dof_frictionloss.any()
            or m.jnt_limited.any()
            or m.neq
            or m.tendon_limited.any()
            or (m.geom_contype | m.geom_conaffinity).any()
        )
        if stepping == "auto":
            stepping = "rollout" if self.batch >= ROLLOUT_MIN_BATCH and not constrained else "loop"
        self.stepping = stepping
        self._kernel = None
        if stepping == "loop" and _MJ_STEP is not None:
            lists = [
                [d.qpos for d in self.datas],
                [d.qvel for d in self.datas],
                [d.ctrl for d in self.datas],
                [d.qfrc_applied for d in self.datas],
            ]
            self._kernel = MujocoState(
                _MJ_STEP,
                np.array([mm._address for mm in self.models], dtype=np.int64),
                np.array([d._address for d in self.datas], dtype=np.int64),
                *lists,
                self._qpos.start,
                self._qvel.start,
                int(self._motor),
                self._theta_dof,
                self._torque_per_volt,
            )
        if stepping == "rollout":
            if threads is None:
                threads = min(os.cpu_count() or 1, 8, self.batch)
            if not isinstance(threads, (int, np.integer)) or threads < 0:
                raise errors.ConfigError(f"threads = {threads!r} is not allowed; allowed: an integer >= 0")
            self.threads = int(threads)
            self._pool = mj_rollout.Rollout(nthread=self.threads)
            self._thread_datas = [mujoco.MjData(m) for _ in range(max(1, self.threads))]
            nstate = mujoco.mj_stateSize(m, _FULL_STATE)
            self._full = np.zeros((self.batch, nstate))
            # offsets in the full-physics state vector: [time, qpos, qvel, act, ...]
            self._state_pos = _shift(self._qpos, 1)
            self._state_vel = _shift(self._qvel, 1 + m.nq)
            self._ctrl_buf = np.zeros((self.batch, 0, m.nu + m.nv))
            self._out_buf = np.zeros((self.batch, 0, nstate))

    def reset(self, x0=None) -> None:
        x0 = np.zeros((self.batch, 4)) if x0 is None else np.broadcast_to(np.asarray(x0, float), (self.batch, 4))
        for i, (m, d, x) in enumerate(zip(self.models, self.datas, x0)):
            mujoco.mj_resetData(m, d)
            d.qpos[self._qpos] = x[:2]
            d.qvel[self._qvel] = x[2:]
            mujoco.mj_forward(m, d)
            if self.stepping == "rollout":
                mujoco.mj_getState(m, d, self._full[i], _FULL_STATE)

    def state(self, out: np.ndarray) -> np.ndarray:
        if self.stepping == "rollout":
            out[:, :2] = self._full[:, self._state_pos]
            out[:, 2:] = self._full[:, self._state_vel]
            return out
        if self._kernel is not None:
            mujoco_read(self._kernel, out)
            return out
        for i, (qpos, qvel, _, _) in enumerate(self._io):
            out[i, :2] = qpos
            out[i, 2:] = qvel
        return out

    def kernel(self):
        """The kernel state of the compiled loop (the loop stepping; None with rollout): the arrays of
        each MjData by address (:func:`udesmc.jit.get`); the plant keeps the MjData alive.
        """
        if self._kernel is None:
            return None
        k = self._kernel
        return k._replace(
            qpos=jit.addresses(k.qpos),
            qvel=jit.addresses(k.qvel),
            ctrl=jit.addresses(k.ctrl),
            qfrc=jit.addresses(k.qfrc),
        )

    def step(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        self.advance(voltage, np.asarray(disturbance)[:, None])

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: ``disturbance.shape[1]`` physics steps with ``voltage`` held."""
        tpv, dof, act = self._torque_per_volt, self._theta_dof, self._motor
        if self.stepping == "rollout":
            substeps = disturbance.shape[1]
            if self._ctrl_buf.shape[1] != substeps:
                self._ctrl_buf = np.zeros((self.batch, substeps, self._ctrl_buf.shape[2]))
                self._out_buf = np.zeros((self.batch, substeps, self._full.shape[1]))
            ctrl = self._ctrl_buf
            ctrl[:, :, act] = voltage[:, None]  # MuJoCo clamps to ctrlrange
            ctrl[:, :, self.models[0].nu + dof] = disturbance * tpv[:, None]  # qfrc_applied on theta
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
            return
        if self._kernel is not None:
            mujoco_advance(self._kernel, voltage, disturbance)
            return
        for j in range(disturbance.shape[1]):
            dj = disturbance[:, j]
            for i, (m, d, (_, _, ctrl, qfrc)) in enumerate(zip(self.models, self.datas, self._io)):
                ctrl[act] = voltage[i]  # MuJoCo clamps to ctrlrange
                qfrc[dof] = dj[i] * tpv[i]
                mujoco.mj_step(m, d)

    def warnings(self) -> int:
        """Total MuJoCo warnings raised so far (all plants; with rollout, those
        raised in the rollout threads' data).
        """
        datas = self.datas + (self._thread_datas if self.stepping == "rollout" else [])
        return int(sum(int(d.warning.number.sum()) for d in datas))

    def warning_text(self) -> str:
        """MuJoCo's own text of each kind of warning raised so far, with its count ("" if none)."""
        datas = self.datas + (self._thread_datas if self.stepping == "rollout" else [])
        kinds: dict[int, list[int]] = {}
        for d in datas:
            for i, w in enumerate(d.warning):
                if w.number:
                    entry = kinds.setdefault(i, [0, int(w.lastinfo)])
                    entry[0] += int(w.number)
        texts = (
            mujoco.mju_warningText(i, info).replace(" The simulation is unstable.", "").rstrip(".")
            for i, (_, info) in sorted(kinds.items())
        )
        return "; ".join(f"MuJoCo: {t} ({n} warnings)" for t, (n, _) in zip(texts, (kinds[i] for i in sorted(kinds))))

    def close(self) -> None:
        """Stop the rollout thread pool (if any)."""
        if self.stepping == "rollout":
            self._pool.close()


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
        self.params = tuple(params)
        self.batch = len(self.params)
        self.timestep = float(errors.positive("timestep", timestep))
        self.voltage_limit = None if voltage_limit is None else float(errors.positive("voltage_limit", voltage_limit))
        phi, gam = [], []
        for p in self.params:
            A, B = analytic.theta_alpha_model(p)
            p_h, g_h = zoh(A, B[:, 0], self.timestep)
            phi.append(p_h)
            gam.append(g_h)
        self._phiT = np.stack(phi).transpose(0, 2, 1)
        self._gam = np.stack(gam)
        self._shared = len(set(self.params)) == 1
        self.x = np.zeros((self.batch, 4))

    def reset(self, x0=None) -> None:
        self.x = (
            np.zeros((self.batch, 4))
            if x0 is None
            else np.array(np.broadcast_to(np.asarray(x0, float), (self.batch, 4)))
        )

    def state(self, out: np.ndarray) -> np.ndarray:
        out[:] = self.x
        return out

    def step(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        v = voltage if self.voltage_limit is None else np.clip(voltage, -self.voltage_limit, self.voltage_limit)
        v = v + disturbance
        if self._shared:
            self.x = self.x @ self._phiT[0] + v[:, None] * self._gam[0]
        else:
            self.x = np.einsum("nj,nji->ni", self.x, self._phiT) + v[:, None] * self._gam

    def advance(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: ``disturbance.shape[1]`` exact steps with ``voltage`` held."""
        for dj in disturbance.T:
            self.step(voltage, dj)

    def warnings(self) -> int:
        return 0

    def close(self) -> None:
        pass
