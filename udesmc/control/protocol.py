"""The controller protocol: what the closed loop knows of a controller, and what a controller is given.

Every controller, built-in or brought by a user, is a class constructed as
``Cls(context)`` with a :class:`ControllerContext`, and then satisfies
:class:`Controller`. The closed loop (:func:`udesmc.simulation.loop.closed_loop`)
calls nothing else: ``reset()`` once before a run, then ``step(t, y)`` once
every ``sample_time`` seconds, and it records whatever ``signals`` holds after
each step under ``controller/<name>``.

A minimal controller (a proportional law on the link angle)::

    import numpy as np

    class P:
        def __init__(self, ctx):
            self.sample_time = ctx.sample_time
            self.reference = ctx.reference
            self.kp = float(ctx.options.get("kp", 5.0))
            self.signals = {}

        def reset(self):
            pass

        def step(self, t, y):
            theta, alpha = y[:, 0], y[:, 1]
            error = self.reference(t) - (theta + alpha)
            self.signals = {"error": error}
            return self.kp * error

The measured output ``y`` has shape (N, n): for the rig, n = 4 and
``y[:, j]`` is [theta, alpha, theta', alpha'] (rad, rad/s) after the sensor
model (encoder quantization, noise, Quanser's velocity filter); for the
uncertain LTI plant of Sec. 5 it is the state x. The returned command has shape
(N,) in the plant's input unit (V for the rig; the plant applies its own
+-10 V limit). A controller does no I/O and reads no global state.

Optional: a class attribute ``follows_reference_model = True`` says that the
law makes y follow the reference model y_m (the built-in sliding-mode laws set
it); reports then give RMS(y - y_m) for it. A user's class is built and stepped
behind :mod:`udesmc.control.guard`, which checks its commands.

With an estimator (``controller.estimator`` other than "measured",
``docs/estimation.md``) ``y`` is the estimator's x_hat = [theta, alpha,
theta', alpha'] instead of the sensors' output, and ``context.estimate``
(:class:`Estimate`) holds the whole estimate of the current sample: x_hat,
z_hat = [y, y', y'', y'''] and e_hat (the lumped uncertainty, V), refilled in
place before every ``step``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from udesmc.rig.parameters import RigParameters

__all__ = ["Controller", "ControllerContext", "Estimate"]


@runtime_checkable
class Controller(Protocol):
    """A sampled-data controller for N plants advanced in lockstep.

    Attributes
    ----------
    sample_time : float
        Control period h, s; an integer multiple of the plant's physics step
        (the loop checks this before it starts). The command is held (ZOH)
        over each period.
    signals : Mapping[str, numpy.ndarray]
        Named (N,) signals of the last step, recorded by the loop under
        ``controller/<name>``; may be empty. The loop reads them right after
        each ``step`` and copies what it keeps, so a controller may rebind or
        overwrite them at the next step.
    """

    sample_time: float
    signals: Mapping[str, np.ndarray]

    def reset(self) -> None:
        """Forget every internal state (integrators, filters, initial values)."""

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Command (N,) at sample time ``t`` (s) from the measured output ``y`` (N, n)."""


@dataclass(frozen=True)
class Estimate:
    """What the estimator in front of a controller delivers (``controller.estimator``, ``docs/estimation.md``).

    The arrays are the estimator's own buffers, refilled in place before every ``step``: read them
    in ``step``, copy what you keep.

    Attributes
    ----------
    name : str
        "eso", "kalman" or "levant".
    combine : str
        How the built-in laws use e_hat ("replace", "feed", "both"); a user's class is fed x_hat
        ("feed") and may use e_hat as it likes.
    x_hat : numpy.ndarray
        (N, 4) [theta, alpha, theta', alpha'] (also the ``y`` of ``step``).
    z_hat : numpy.ndarray
        (N, 4) [y, y', y'', y'''] in the nominal phase variables (eq. 46).
    e_hat : numpy.ndarray or None
        (N,) estimate of the lumped uncertainty, V (None for the differentiator, which has none).
    """

    name: str
    combine: str
    x_hat: np.ndarray
    z_hat: np.ndarray
    e_hat: np.ndarray | None


@dataclass(frozen=True)
class ControllerContext:
    """What a controller may know when it is built: ``Cls(context)``.

    Parameters
    ----------
    batch : int
        N, the number of plants the controller drives in lockstep.
    sample_time : float
        The control period h from ``controller.sample_time``, s.
    nominal : RigParameters or None
        The nominal (design) parameter set of the rig; None for plants that are
        not the rig (the Sec. 5 example).
    A, B : numpy.ndarray
        The nominal linear model x' = A x + B u in the measured coordinates:
        for the rig x = [theta, alpha, theta', alpha'] (eq. 41), A (4, 4), B (4,)
        in rad/(V s^2).
    reference : callable
        ``reference(t)`` returns the (N,) reference r(t) (rad, the commanded
        link angle y = theta + alpha).
    A_m, B_m : numpy.ndarray or None
        The reference model z_m' = A_m z_m + B_m r (eq. 48) in the phase
        variables z = [y, y', y'', y''']; None where no model applies.
    options : Mapping[str, Any]
        The ``[controller.options]`` table (shared by the batch).
    run_settings : tuple of Mapping
        The ``[controller]`` table of each of the N runs (its numbers may
        differ per run in a batch: the built-in laws read their gains k, tau,
        eps, rho, alpha per run from here).
    physics_timestep : float or None
        The plant's physics step, s (for information; the loop enforces that
        ``sample_time`` is a multiple of it).
    estimate : Estimate or None
        The estimator's output when ``controller.estimator`` is not "measured" (None otherwise).
    """

    batch: int
    sample_time: float
    nominal: RigParameters | None
    A: np.ndarray
    B: np.ndarray
    reference: Callable[[float], np.ndarray]
    A_m: np.ndarray | None = None
    B_m: np.ndarray | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    run_settings: tuple[Mapping[str, Any], ...] = ()
    physics_timestep: float | None = None
    estimate: Estimate | None = None
