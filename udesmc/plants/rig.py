"""The flexible-joint rig as a steppable plant: MuJoCo, or the paper's linear model.

Both plants share one interface, used by :func:`udesmc.simulation.rig.simulate_rig`:

* ``batch``, ``timestep`` (s), ``voltage_limit`` (V or None);
* ``reset(x0)``: set the state [theta, alpha, theta', alpha'] (N, 4);
* ``state(out)``: write the true state into ``out`` (N, 4);
* ``step(voltage, disturbance)``: one physics step with the commanded voltage
  (N,) held and the matched disturbance voltage (N,) applied as a torque.

The input is the motor voltage in volts, clamped to +-voltage_limit (the
amplifier) where a limit is set; the disturbance is not clamped (it is not a
voltage the amplifier produces: it models load torques in volt units, eq. 2).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from scipy import linalg

from udesmc import errors
from udesmc.rig import analytic
from udesmc.rig.builder import ModelOptions, build_model
from udesmc.rig.parameters import RigParameters, disturbance_torque_per_volt


class MujocoRig:
    """N MuJoCo rigs (one MjData each; models may differ per plant).

    Parameters
    ----------
    params : sequence of RigParameters
        The true parameters of each plant (N entries).
    options : ModelOptions
        Model switches (spring, inductance, friction, delay, voltage limit,
        timestep, integrator), shared by the batch.
    """

    def __init__(self, params: Sequence[RigParameters], options: ModelOptions):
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
        self.timestep = float(self.models[0].opt.timestep)
        self.voltage_limit = options.voltage_limit
        m = self.models[0]
        theta, alpha = m.joint("theta"), m.joint("alpha")
        # resolved once by name; the hot loop then uses the addresses
        self._qpos = np.array([theta.qposadr[0], alpha.qposadr[0]])
        self._qvel = np.array([theta.dofadr[0], alpha.dofadr[0]])
        self._theta_dof = int(theta.dofadr[0])
        self._motor = m.actuator("motor").id
        self._torque_per_volt = np.array([disturbance_torque_per_volt(p) for p in self.params])

    def reset(self, x0=None) -> None:
        x0 = np.zeros((self.batch, 4)) if x0 is None else np.broadcast_to(np.asarray(x0, float), (self.batch, 4))
        for m, d, x in zip(self.models, self.datas, x0):
            mujoco.mj_resetData(m, d)
            d.qpos[self._qpos] = x[:2]
            d.qvel[self._qvel] = x[2:]
            mujoco.mj_forward(m, d)

    def state(self, out: np.ndarray) -> np.ndarray:
        for i, d in enumerate(self.datas):
            out[i, :2] = d.qpos[self._qpos]
            out[i, 2:] = d.qvel[self._qvel]
        return out

    def step(self, voltage: np.ndarray, disturbance: np.ndarray) -> None:
        tpv, dof, act = self._torque_per_volt, self._theta_dof, self._motor
        for i, (m, d) in enumerate(zip(self.models, self.datas)):
            d.ctrl[act] = voltage[i]          # MuJoCo clamps to ctrlrange
            d.qfrc_applied[dof] = disturbance[i] * tpv[i]
            mujoco.mj_step(m, d)

    def warnings(self) -> int:
        """Total MuJoCo warnings raised so far (all plants)."""
        return int(sum(int(w.number) for d in self.datas for w in d.warning))


class AnalyticRig:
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
            M = np.zeros((5, 5))
            M[:4, :4], M[:4, 4] = A * self.timestep, B[:, 0] * self.timestep
            E = linalg.expm(M)
            phi.append(E[:4, :4])
            gam.append(E[:4, 4])
        self._phiT = np.stack(phi).transpose(0, 2, 1)
        self._gam = np.stack(gam)
        self._shared = len(set(self.params)) == 1
        self.x = np.zeros((self.batch, 4))

    def reset(self, x0=None) -> None:
        self.x = np.zeros((self.batch, 4)) if x0 is None else np.array(np.broadcast_to(np.asarray(x0, float), (self.batch, 4)))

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

    def warnings(self) -> int:
        return 0
