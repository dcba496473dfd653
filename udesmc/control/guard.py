"""A user's controller behind a guard: its mistakes become clear errors, its exceptions keep their traceback.

:func:`build_controller` constructs the class named by ``controller.law``. The
built-in laws are returned as they are (their step is the loop's hot path). A
user's class is wrapped in :class:`GuardedController`, which

* turns an exception raised in the user's ``__init__``, ``reset`` or ``step``
  into :class:`~udesmc.errors.ControllerCodeError` (exit code 4; the command
  line prints the user's traceback). A :class:`~udesmc.errors.ConfigError` or
  :class:`~udesmc.errors.SimulationDiverged` raised on purpose passes through;
* checks every command ``step`` returns: shape (N,) (a scalar is accepted for
  N = 1 only as a 0-d array or float) and finite values, else
  :class:`~udesmc.errors.ControllerOutputError` (a ``ConfigError``: one line
  naming the controller and the time, exit code 2). A non-finite command
  computed from a non-finite measurement is the plant's divergence, not the
  controller's fault: :class:`~udesmc.errors.SimulationDiverged` (exit 3);
* checks once, on the first step, that ``signals`` maps names to (N,) arrays.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from udesmc import errors
from udesmc.control.protocol import ControllerContext
from udesmc.control.registry import controller_class, is_builtin

__all__ = ["GuardedController", "build_controller"]

_PASS_THROUGH = (errors.ConfigError, errors.SimulationDiverged, errors.ControllerCodeError)


def build_controller(spec: str, context: ControllerContext, base_dir=None):
    """Build the controller ``spec`` as ``Cls(context)``: a built-in as is, a user's class guarded."""
    cls = controller_class(spec, base_dir)
    if is_builtin(spec):
        return cls(context)
    return GuardedController(spec, cls, context)


class GuardedController:
    """A user's controller class, constructed and stepped under checks (see the module docstring).

    Parameters
    ----------
    spec : str
        ``controller.law`` as given (named in every message).
    cls : type
        The user's class.
    context : ControllerContext
        Handed to ``cls``.
    """

    def __init__(self, spec: str, cls: type, context: ControllerContext):
        self.spec, self.batch = spec, int(context.batch)
        try:
            inner = cls(context)
        except _PASS_THROUGH:
            raise
        except Exception as exc:  # noqa: BLE001 - the user's code: shown with its traceback
            raise errors.ControllerCodeError(spec, "__init__", exc) from exc
        missing = [name for name in ("sample_time", "signals") if not hasattr(inner, name)]
        if missing:
            raise errors.ConfigError(
                f"controller.law = {spec!r}: the instance has no {' or '.join(missing)} "
                "attribute; allowed: a class per udesmc.control.protocol.Controller"
            )
        self.inner = inner
        self.sample_time = inner.sample_time
        self._checked_signals = False

    @property
    def signals(self) -> Mapping[str, np.ndarray]:
        """Return the user's controller's signals (name -> (N,) arrays of the last step)."""
        return self.inner.signals

    def reset(self) -> None:
        """Reset the user's controller; an exception from its code is a ControllerCodeError."""
        try:
            self.inner.reset()
        except _PASS_THROUGH:
            raise
        except Exception as exc:  # noqa: BLE001
            raise errors.ControllerCodeError(self.spec, "reset", exc) from exc
        self._checked_signals = False

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Step the user's controller at time ``t`` with output ``y`` and return its checked command (N,)."""
        try:
            u = self.inner.step(t, y)
        except _PASS_THROUGH:
            raise
        except Exception as exc:  # noqa: BLE001
            raise errors.ControllerCodeError(self.spec, "step", exc, time=t) from exc
        u = self._check_command(t, y, u)
        if not self._checked_signals:
            self._check_signals(t)
        return u

    def _check_command(self, t: float, y: np.ndarray, u) -> np.ndarray:
        N = self.batch
        try:
            arr = np.asarray(u, dtype=float)
        except (TypeError, ValueError):
            raise errors.ControllerOutputError(
                f"controller {self.spec!r}: step at t = {t:.6g} s returned {type(u).__name__} {errors.fmt_value(u)}; "
                f"allowed: an array of shape ({N},), V"
            ) from None
        if arr.shape != (N,):
            if N == 1 and arr.shape == ():
                arr = arr.reshape(1)
            else:
                raise errors.ControllerOutputError(
                    f"controller {self.spec!r}: step at t = {t:.6g} s returned shape {arr.shape}; "
                    f"allowed: ({N},) (one command per run, V)"
                )
        if not np.all(np.isfinite(arr)):
            run = int(np.argmax(~np.isfinite(arr)))
            if not np.all(np.isfinite(y[run])):
                raise errors.SimulationDiverged(
                    t, y[run], where=f"measured state of run {run} (the controller's command is {float(arr[run])!r})"
                )
            with np.printoptions(precision=4, linewidth=10**6):
                meas = np.array2string(np.asarray(y[run]), separator=", ")
            raise errors.ControllerOutputError(
                f"controller {self.spec!r}: step at t = {t:.6g} s returned {float(arr[run])!r} for run {run} from the "
                f"finite measurement {meas}; allowed: finite commands, V"
            )
        return arr

    def _check_signals(self, t: float) -> None:
        sigs = self.inner.signals
        if not isinstance(sigs, Mapping):
            raise errors.ControllerOutputError(
                f"controller {self.spec!r}: signals is {type(sigs).__name__}; "
                "allowed: a mapping of names to arrays of shape (N,)"
            )
        for name, value in sigs.items():
            shape = np.shape(value)
            if not isinstance(name, str) or not name or shape not in ((self.batch,), ()):
                raise errors.ControllerOutputError(
                    f"controller {self.spec!r}: signals[{name!r}] after the step at t = {t:.6g} s has shape "
                    f"{shape}; allowed: a non-empty name and shape ({self.batch},)"
                )
        self._checked_signals = True
