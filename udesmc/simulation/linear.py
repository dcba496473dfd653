"""Sampled-data closed loop of an :class:`UncertainLinearPlant` and a controller (Sec. 5)."""

from __future__ import annotations

from typing import cast

from udesmc import errors
from udesmc.plants.linear import SampledLinearPlant, UncertainLinearPlant
from udesmc.simulation.loop import closed_loop
from udesmc.simulation.trajectory import Trajectory

__all__ = ["simulate_linear"]


def simulate_linear(
    plant: UncertainLinearPlant,
    controller,
    disturbance,
    x0,
    t_final: float,
    integration_step: float | None = None,
    *,
    record=None,
    decimate: int = 1,
) -> Trajectory:
    """Run N closed loops from x0 until t_final (:func:`udesmc.simulation.loop.closed_loop`).

    The controller samples every ``controller.sample_time`` seconds and its
    output is held (ZOH); the plant advances exactly in ``integration_step``
    steps, which must divide the sample time (default: the sample time).

    Parameters
    ----------
    plant : UncertainLinearPlant
    controller : udesmc.control.protocol.Controller
        Its ``batch`` sets the number of runs N; it sees the state (ideal sensors).
    disturbance : callable
        v(t): times of shape (M,) give (N, M) (a :class:`~udesmc.signals.DisturbanceBank`).
    x0 : array (n,) or (N, n)
    t_final : float
    integration_step : float, optional
    record : collection of str, optional
        What to keep (see :func:`~udesmc.simulation.loop.closed_loop`); ``"e_true"``
        adds the true lumped uncertainty e = D x + E u + v (eq. 3), computed
        after the run from x, u and v (so they are kept too).
    decimate : int

    Returns
    -------
    Trajectory
        ``extra["e_true"]`` holds e (N, K) when recorded.
    """
    # scalars (a controller's sample_time is a float): errors.positive returns them as floats
    h = cast(float, errors.positive("sample_time", controller.sample_time))
    delta = h if integration_step is None else cast(float, errors.positive("integration_step", integration_step))
    errors.integer_multiple("sample_time", h, delta, "integration_step")
    stepper = SampledLinearPlant(plant, controller.batch, delta)
    want_e = record is None or "e_true" in record
    loop_record = (
        None if record is None else set(record) - {"e_true"} | ({"x", "u", "disturbance"} if want_e else set())
    )
    traj = closed_loop(
        stepper, controller, t_final, disturbance=disturbance, x0=x0, record=loop_record, decimate=decimate
    )
    if want_e:
        traj.extra["e_true"] = plant.lumped_uncertainty(traj.x, traj.u, traj.disturbance)
    return traj
