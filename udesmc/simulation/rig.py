"""Closed loop of the flexible-joint rig: observe -> control -> actuate -> step physics.

The controller runs every ``sample_time`` seconds, an integer multiple of the
plant's physics timestep (checked at the start); its voltage is held (ZOH) over
the physics steps in between. The matched disturbance d(t) (volts) is applied at
every physics step. Everything is written into preallocated arrays; nothing is
printed or logged inside the loop (an optional ``progress`` callback is called
once per block of samples).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from udesmc import errors
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.sensors import Sensors
from udesmc.simulation.trajectory import Trajectory, first_bad_sample

#: |state| above this (rad or rad/s) is taken as divergence
DIVERGENCE_LIMIT = 1e6
#: samples between progress callbacks and divergence checks
BLOCK = 1000


def simulate_rig(plant, controller, sensors: Sensors, disturbance, t_final: float, *,
                 nominal: RigParameters, x0=None, progress: Callable[[float], None] | None = None,
                 delay_samples: int = 0) -> Trajectory:
    """Run N closed loops of ``plant`` under a model-following ``controller``.

    Parameters
    ----------
    plant : MujocoRig or AnalyticRig
        See :mod:`udesmc.plants.rig`.
    controller : ModelFollowingController
        Its ``config.sample_time`` is the control period.
    sensors : Sensors
        Measurement model (ideal by default).
    disturbance : callable
        d(t) in volts: scalar t -> (N,), times (M,) -> (N, M).
    t_final : float
        Run length, s.
    nominal : RigParameters
        The design model's parameters (for z = T x and the true lumped e).
    x0 : array (4,) or (N, 4), optional
        Initial [theta, alpha, theta', alpha'] (default rest).
    delay_samples : int
        Computation/transport delay: the voltage computed at sample k is applied
        from sample k + delay_samples (0 V before the first one arrives).

    Returns
    -------
    Trajectory
        ``x`` is the plant's z = T x (phase variables, nominal T), ``u`` the
        commanded voltage (as computed, before any delay); ``extra`` holds ``theta_alpha`` (N, K, 4, true),
        ``z_m`` (N, K, 4), ``reference`` (N, K), ``voltage`` (applied, N, K)
        and ``saturated`` (N, K, bool).
    """
    h = controller.config.sample_time
    errors.positive("t_final", t_final)
    substeps = errors.integer_multiple("sample_time", h, plant.timestep, "physics timestep")
    N = plant.batch
    if controller.batch != N or sensors.batch != N:
        raise errors.ConfigError(f"batch sizes differ: plant {N}, controller {controller.batch}, sensors {sensors.batch}")
    samples = int(round(t_final / h)) + 1
    traj = Trajectory.allocate(N, samples, 4, h)
    xta = np.zeros((N, samples, 4))
    z_m = np.zeros((N, samples, 4))
    ref = np.zeros((N, samples))
    plant.reset(x0)
    controller.reset()
    x_true = np.zeros((N, 4))
    plant.state(x_true)
    sensors.reset(x_true)
    sig = controller.signals
    dt_phys = plant.timestep
    if not isinstance(delay_samples, (int, np.integer)) or delay_samples < 0:
        raise errors.ConfigError(f"delay_samples = {delay_samples!r} is not allowed; allowed: an integer >= 0")
    # ring buffer of the last delay_samples + 1 commands
    pending = np.zeros((delay_samples + 1, N))
    t_all = np.arange(samples) * h
    for k0 in range(0, samples, BLOCK):
        k1 = min(samples, k0 + BLOCK)
        tk = t_all[k0:k1]
        traj.disturbance[:, k0:k1] = disturbance(tk)
        if substeps > 1:
            d_phys = disturbance((tk[:, None] + dt_phys * np.arange(substeps)[None, :]).ravel())
            d_phys = np.ascontiguousarray(d_phys.reshape(N, k1 - k0, substeps).transpose(1, 2, 0))
        else:
            d_phys = np.ascontiguousarray(traj.disturbance[:, k0:k1].T)[:, None, :]
        for k in range(k0, k1):
            plant.state(x_true)
            u = controller.step(k * h, sensors.measure(x_true))
            xta[:, k] = x_true
            z_m[:, k] = controller.z_m
            ref[:, k] = controller.r
            traj.u[:, k] = u
            traj.sigma[:, k] = sig.sigma
            traj.sigma_star[:, k] = sig.sigma_star
            traj.u_eq[:, k] = sig.u_eq
            traj.u_n[:, k] = sig.u_n
            traj.e_hat[:, k] = sig.e_hat
            traj.branch[:, k] = sig.branch
            if k + 1 == samples:
                break
            if delay_samples:
                pending[k % (delay_samples + 1)] = u
                u = pending[(k + 1) % (delay_samples + 1)]
            plant.advance(u, d_phys[k - k0])  # one control period: substeps physics steps
        plant.state(x_true)
        warnings = plant.warnings()
        if not (np.all(np.isfinite(x_true)) and np.max(np.abs(x_true)) < DIVERGENCE_LIMIT) or warnings:
            _raise_diverged(xta, k0, x_true, min(k1, samples - 1) * h, h, warnings)
        if progress is not None:
            progress(k1 / samples)
    T = analytic.phase_variable_transform(nominal)
    traj.x[:] = xta @ T.T
    lim = plant.voltage_limit
    applied = traj.u
    if delay_samples:
        applied = np.zeros_like(traj.u)
        applied[:, delay_samples:] = traj.u[:, :-delay_samples]
    volts = applied if lim is None else np.clip(applied, -lim, lim)
    traj.extra.update(theta_alpha=xta, z_m=z_m, reference=ref, voltage=volts,
                      saturated=np.zeros_like(traj.u, dtype=bool) if lim is None else np.abs(applied) > lim)
    traj.e_true[:] = lumped_uncertainty(xta, traj.u, volts, traj.disturbance, nominal, plant_params(plant))
    return traj


def _raise_diverged(xta, k0, x_now, t_end, h, warnings):
    """Raise with the first recorded sample beyond the limit; MuJoCo warnings
    (e.g. a bad qacc, after which MuJoCo silently resets the state) count as divergence."""
    where = "[theta, alpha, theta', alpha']"
    hit = first_bad_sample(xta[:, k0:], DIVERGENCE_LIMIT)
    if hit is not None:
        run, k = hit
        raise errors.SimulationDiverged((k0 + k) * h, xta[run, k0 + k], where=f"{where} of plant {run}")
    hit = first_bad_sample(x_now[:, None, :], DIVERGENCE_LIMIT)
    run = hit[0] if hit else 0
    extra = f" ({warnings} MuJoCo warnings)" if warnings else ""
    raise errors.SimulationDiverged(t_end, x_now[run], where=f"{where} of plant {run}{extra}")


def plant_params(plant) -> Sequence[RigParameters]:
    return plant.params


def lumped_uncertainty(xta, u_cmd, v_applied, d, nominal: RigParameters, true: Sequence[RigParameters]) -> np.ndarray:
    """True lumped uncertainty e of eq. (3) in the controller's phase-variable model.

    e = [z'_true - A_z z - B_z u]_4 / B_z,4, with z'_true = T (A_t x + B_t (V + d))
    from each plant's true linear model (eq. 41) and the nominal T, A_z, B_z.
    It includes the disturbance, the parameter error and the clamp V - u; it is
    the linear part only when the MuJoCo plant has extra physics switched on.
    """
    T = analytic.phase_variable_transform(nominal)
    Az, Bz = analytic.phase_variable_model(nominal)
    Bz = Bz[:, 0]
    out = np.empty(u_cmd.shape)
    for i, p in enumerate(true):
        At, Bt = analytic.theta_alpha_model(p)
        zdot = (xta[i] @ At.T + (v_applied[i] + d[i])[:, None] * Bt[:, 0]) @ T.T
        z = xta[i] @ T.T
        out[i] = (zdot[:, 3] - z @ Az[3] - Bz[3] * u_cmd[i]) / Bz[3]
    return out
