"""Closed loop of the flexible-joint rig: the loop core plus what the rig's reports need.

:func:`simulate_rig` runs :func:`udesmc.simulation.loop.closed_loop` with the
rig's sensors, the matched disturbance d(t) (volts, applied at every physics
step), the reference model and the computation delay, then derives from the
recorded true state and command:

* ``extra["z"]``: the phase variables z = T x = [y, y', y'', y'''] of the
  nominal model (eq. 46), in which the reference model (eq. 48) is written;
* ``extra["voltage"]``: the voltage applied after the delay and the plant's
  +-voltage_limit; ``extra["saturated"]``: where the command exceeded it;
* ``extra["e_true"]``: the true lumped uncertainty e of eq. (3) in the nominal
  phase-variable model (:func:`lumped_uncertainty`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.simulation.loop import closed_loop
from udesmc.simulation.trajectory import Trajectory

__all__ = ["lumped_uncertainty", "simulate_parts", "simulate_rig"]


def simulate_rig(
    plant,
    controller,
    sensors,
    disturbance,
    t_final: float,
    *,
    nominal: RigParameters,
    reference_model=None,
    x0=None,
    progress: Callable[[float], None] | None = None,
    delay_samples: int = 0,
    record=None,
    on_block: Callable[[Trajectory, int, int], None] | None = None,
) -> Trajectory:
    """Run N closed loops of the rig ``plant`` (MujocoRig or AnalyticRig) under ``controller``.

    Parameters
    ----------
    plant : MujocoRig or AnalyticRig
    controller : udesmc.control.protocol.Controller
    sensors : udesmc.sensors.Sensors
    disturbance : callable
        d(t) in volts: times (M,) -> (N, M).
    t_final : float
        Run length, s.
    nominal : RigParameters
        The design model's parameters (for z = T x and the true lumped e).
    reference_model : udesmc.signals.ReferenceModel, optional
        The model the plant is to follow (recorded as ``extra["z_m"]``, ``extra["reference"]``).
    x0 : array (4,) or (N, 4), optional
        Initial [theta, alpha, theta', alpha'] (default rest).
    delay_samples : int
        The voltage computed at sample k is applied from sample k + delay_samples
        (0 V before the first one arrives).
    record : collection of str, optional
        What the returned trajectory keeps (:func:`~udesmc.simulation.loop.closed_loop`);
        its derived series (the module docstring) need ``x`` and ``u``. ``()``: nothing
        (what ``on_block`` takes is all that is kept).
    on_block : callable, optional
        ``on_block(block, c0, c1)`` once per block of the loop, ``block`` a Trajectory of
        the samples c0 .. c1 - 1 alone (its own arrays) with the ``extra`` of the module
        docstring (for streaming a run while it is simulated, or metrics computed online).

    Returns
    -------
    Trajectory
        ``x`` is the true [theta, alpha, theta', alpha'], ``u`` the commanded
        voltage (as computed, before any delay); ``extra`` as in the module docstring.
    """
    models = _Models(nominal, plant.params)  # the matrices once, not per block
    hook = None
    if on_block is not None:
        carry = np.zeros((plant.batch, delay_samples))  # the last commands of the block before

        def hook(view: Trajectory, c0: int, c1: int) -> None:
            block = Trajectory(
                view.t.copy(),
                view.x.copy(),
                view.u.copy(),
                view.disturbance.copy(),
                signals={k: v.copy() for k, v in view.signals.items()},
                extra={k: v.copy() for k, v in view.extra.items()},
            )
            applied = block.u
            if delay_samples:
                both = np.concatenate([carry, block.u], axis=1)
                applied = both[:, : block.u.shape[1]]
                carry[:] = both[:, both.shape[1] - delay_samples :]
            _derive(block, applied, plant, nominal, models)
            on_block(block, c0, c1)

    traj = closed_loop(
        plant,
        controller,
        t_final,
        sensors=sensors,
        disturbance=disturbance,
        reference_model=reference_model,
        x0=x0,
        delay_samples=delay_samples,
        progress=progress,
        record=record,
        on_block=hook,
    )
    if traj.x.shape[1] == traj.t.size and traj.u.shape[1] == traj.t.size:
        _derive(traj, _applied(traj.u, 0, traj.u.shape[1], delay_samples), plant, nominal, models)
    return traj


def simulate_parts(parts, t_final: float, **options) -> Trajectory:
    """Run :func:`simulate_rig` on the parts of a batch (a :class:`udesmc.testbed.scenario.Assembly`).

    ``parts`` holds ``plant``, ``controller``, ``sensors``, ``disturbance``, ``reference_model`` and ``design``
    (whose ``nominal`` parameters the loop reports in); ``options`` are :func:`simulate_rig`'s other keywords.
    """
    return simulate_rig(
        parts.plant,
        parts.controller,
        parts.sensors,
        parts.disturbance,
        t_final,
        nominal=parts.design.nominal,
        reference_model=parts.reference_model,
        **options,
    )


def _applied(u: np.ndarray, c0: int, c1: int, delay: int) -> np.ndarray:
    """Return the command applied at samples c0 .. c1 - 1: u of ``delay`` samples earlier, 0 before the first."""
    if not delay:
        return u[:, c0:c1]
    out = np.zeros((u.shape[0], c1 - c0))
    lo = max(c0, delay)
    if lo < c1:
        out[:, lo - c0 :] = u[:, lo - delay : c1 - delay]
    return out


class _Models:
    """The nominal T, A_z, B_z and each true plant's (A_t, B_t) of :func:`lumped_uncertainty`."""

    def __init__(self, nominal: RigParameters, true: Sequence[RigParameters]):
        self.T = analytic.phase_variable_transform(nominal)
        self.Az, Bz = analytic.phase_variable_model(nominal)
        self.Bz = Bz[:, 0]
        self.true = [analytic.theta_alpha_model(p) for p in true]


def _derive(traj: Trajectory, applied: np.ndarray, plant, nominal: RigParameters, models=None) -> None:
    """Add z, voltage, saturated and e_true (the module docstring) to ``traj.extra``."""
    models = models or _Models(nominal, plant.params)
    traj.extra["z"] = traj.x @ models.T.T
    lim = plant.input_limit
    volts = applied if lim is None else np.clip(applied, -lim, lim)
    traj.extra.update(
        voltage=volts, saturated=np.zeros_like(traj.u, dtype=bool) if lim is None else np.abs(applied) > lim
    )
    traj.extra["e_true"] = _lumped(traj.x, traj.u, volts, traj.disturbance, models)


def lumped_uncertainty(xta, u_cmd, v_applied, d, nominal: RigParameters, true: Sequence[RigParameters]) -> np.ndarray:
    """Return the true lumped uncertainty e of eq. (3) in the controller's phase-variable model.

    e = [z'_true - A_z z - B_z u]_4 / B_z,4, with z'_true = T (A_t x + B_t (V + d))
    from each plant's true linear model (eq. 41) and the nominal T, A_z, B_z.
    It includes the disturbance, the parameter error and the clamp V - u; it is
    the linear part only when the MuJoCo plant has extra physics switched on.
    """
    return _lumped(xta, u_cmd, v_applied, d, _Models(nominal, true))


def _lumped(xta, u_cmd, v_applied, d, m: _Models) -> np.ndarray:
    T, Az, Bz = m.T, m.Az, m.Bz
    out = np.empty(u_cmd.shape)
    for i, (At, Bt) in enumerate(m.true):
        zdot = (xta[i] @ At.T + (v_applied[i] + d[i])[:, None] * Bt[:, 0]) @ T.T
        z = xta[i] @ T.T
        out[i] = (zdot[:, 3] - z @ Az[3] - Bz[3] * u_cmd[i]) / Bz[3]
    return out
