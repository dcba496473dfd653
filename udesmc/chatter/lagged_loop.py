"""The Sec. 5 loop with an unmodelled actuator lag and transport delay, and its measured limit cycle.

The prediction checks need a loop where the theory applies cleanly: the
unchanged :class:`~udesmc.control.smc.SlidingModeController` around a linear
plant behind a first-order actuator and a delay of whole samples
(:class:`udesmc.plants.lagged.LaggedLinearPlant`, exact ZOH), run by the one
closed-loop core :func:`udesmc.simulation.loop.closed_loop`. Each batch element
may have its own lag and delay. :func:`measured_cycle` reduces a run to the
frequency, amplitude and persistence of its oscillation.
"""

from __future__ import annotations

import numpy as np

from udesmc import metrics
from udesmc.control.smc import SlidingModeController
from udesmc.plants.lagged import LaggedLinearPlant
from udesmc.simulation.loop import closed_loop
from udesmc.simulation.trajectory import Trajectory

__all__ = ["RECORD", "SUSTAINED_RATIO", "measured_cycle", "simulate_lagged"]

#: an oscillation is sustained when the last quarter of the window keeps at least this
#: fraction of the peak-to-peak of the quarter before it
SUSTAINED_RATIO = 0.9
#: what a lagged run records: the state, the command and the controller's sigma and u_n
RECORD = ("x", "u", "sigma", "u_n")


def simulate_lagged(
    controller: SlidingModeController, A_true, b_true, lags, delay_samples, x0, t_final: float
) -> Trajectory:
    """Run the ``controller.batch`` loops, element i with lags[i] (s) and delay_samples[i] (samples).

    Returns the :class:`~udesmc.simulation.trajectory.Trajectory` with x, u and
    the controller's ``sigma`` and ``u_n`` (no disturbance).
    """
    plant = LaggedLinearPlant(A_true, b_true, lags, delay_samples, controller.sample_time, batch=controller.batch)
    return closed_loop(plant, controller, t_final, x0=x0, record=RECORD)


def measured_cycle(run: Trajectory, t0: float) -> dict:
    """Frequency (Welch peak of u_n, Hz), sigma amplitude and a sustained-oscillation flag after t0.

    ``sustained``: the peak-to-peak of sigma in the last quarter of the window
    is at least ``SUSTAINED_RATIO`` of that in the quarter before it (a decaying
    transient fails this; a limit cycle passes).
    """
    w = run.window(t0)
    dt = float(run.t[1] - run.t[0])
    s, u = run.signals["sigma"][:, w], run.signals["u_n"][:, w]
    K = s.shape[1]
    q = K // 4
    late = np.ptp(s[:, -q:], axis=1)
    before = np.ptp(s[:, -2 * q : -q], axis=1)
    f = metrics.dominant_frequency(u, dt, nperseg=min(K, 1 << int(np.log2(K))))
    return {
        "f_ch_hz": f,
        "amplitude": metrics.amplitude(s[:, -q:]),
        "sustained": (late >= SUSTAINED_RATIO * before) & (late > 1e-9),
    }
