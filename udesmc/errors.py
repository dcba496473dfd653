"""Exceptions and argument checks shared by every layer.

Every check raises :class:`ConfigError` (a ``ValueError``) whose message names
the parameter, its value and what is allowed; the command line turns it into
one line on stderr and exit code 2. :class:`SimulationDiverged` is exit code 3;
:class:`ControllerCodeError` (an exception inside a user's controller) shows the
user's traceback and is exit code 4.
"""

from __future__ import annotations

import difflib
import math
import traceback
from collections.abc import Iterable
from pathlib import Path

import numpy as np


class ConfigError(ValueError):
    """A parameter has a value outside its allowed set."""


class SimulationDiverged(RuntimeError):
    """The simulated state left every plausible bound or became non-finite."""

    def __init__(self, time: float, state, where: str = "state"):
        self.time = float(time)
        self.state = np.asarray(state)
        with np.printoptions(precision=4, threshold=12):
            text = np.array2string(self.state, separator=", ")
        super().__init__(f"simulation diverged at t = {self.time:.6g} s: {where} = {text}")


class ControllerOutputError(ConfigError):
    """A controller's ``step`` returned a command of the wrong shape or with non-finite values."""


class ControllerCodeError(RuntimeError):
    """An exception raised inside a user's controller code (import, ``__init__``, ``reset`` or ``step``).

    Parameters
    ----------
    spec : str
        The ``controller.law`` that names the class.
    where : str
        What was running: ``"import"``, ``"__init__"``, ``"reset"`` or ``"step"``.
    original : BaseException
        The exception the user's code raised (also the ``__cause__``).
    time : float, optional
        The sample time of the failing ``step``, s.

    Attributes
    ----------
    traceback_text : str
        The original exception's formatted traceback, kept as text so that the
        error keeps it when pickled (a sweep's worker process sends it back).
    """

    def __init__(self, spec: str, where: str, original: BaseException, time: float | None = None):
        self.spec, self.where, self.original, self.time = spec, where, original, time
        self.traceback_text = "".join(traceback.format_exception(type(original), original, original.__traceback__))
        self.__cause__ = original
        super().__init__(self._message())

    def _message(self) -> str:
        at = f" at t = {self.time:.6g} s" if self.time is not None else ""
        return f"controller {self.spec!r} raised {type(self.original).__name__} in {self.where}{at}: {self.original}"

    def __reduce__(self):
        return (_rebuild_controller_code_error, (self.spec, self.where, self.time, self.traceback_text, str(self)))


def _rebuild_controller_code_error(spec, where, time, traceback_text, message):
    """Unpickle a :class:`ControllerCodeError` (the original exception may not pickle; its text does)."""
    err = ControllerCodeError.__new__(ControllerCodeError)
    RuntimeError.__init__(err, message)
    err.spec, err.where, err.time, err.traceback_text, err.original = spec, where, time, traceback_text, None
    return err


def fmt_value(value) -> str:
    """A value as it appears in an error message (arrays shortened)."""
    if isinstance(value, np.ndarray):
        with np.printoptions(precision=4, threshold=8):
            return np.array2string(value, separator=", ")
    return repr(value)


def positive(name: str, value, *, allow_zero: bool = False) -> np.ndarray | float:
    """Return ``value`` if it is finite and > 0 (>= 0 with ``allow_zero``) everywhere."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {fmt_value(value)} is not a number; allowed: a finite real > 0") from None
    ok = np.isfinite(arr) & ((arr >= 0) if allow_zero else (arr > 0))
    if not np.all(ok):
        rng = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{name} = {fmt_value(value)} is not allowed; allowed: finite and {rng}")
    return float(arr) if arr.ndim == 0 else arr


def finite(name: str, value) -> np.ndarray | float:
    """Return ``value`` if every entry is a finite real number."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} = {fmt_value(value)} is not a number; allowed: finite reals") from None
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} = {fmt_value(value)} is not allowed; allowed: finite reals")
    return float(arr) if arr.ndim == 0 else arr


def choice(name: str, value, allowed: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``allowed``; suggest the closest otherwise."""
    allowed = list(allowed)
    if value in allowed:
        return value
    hint = difflib.get_close_matches(str(value), allowed, n=1)
    extra = f" (did you mean {hint[0]!r}?)" if hint else ""
    raise ConfigError(f"{name} = {value!r} is not allowed; allowed: {', '.join(map(repr, allowed))}{extra}")


def shape(name: str, value, expected: tuple) -> np.ndarray:
    """Return ``value`` as a float array if its shape is ``expected`` (None = any size)."""
    arr = np.asarray(value, dtype=float)
    ok = arr.ndim == len(expected) and all(e is None or e == s for e, s in zip(expected, arr.shape))
    if not ok:
        want = "(" + ", ".join("N" if e is None else str(e) for e in expected) + ("," if len(expected) == 1 else "") + ")"
        raise ConfigError(f"{name} has shape {arr.shape}; allowed: {want}")
    return arr


def integer_multiple(name: str, value: float, base: float, base_name: str, rtol: float = 1e-9) -> int:
    """Return n = value/base if it is a positive integer (within rtol), else raise."""
    ratio = value / base
    n = round(ratio)
    if n < 1 or not math.isclose(ratio, n, rel_tol=rtol, abs_tol=rtol):
        raise ConfigError(
            f"{name} = {value!r} is not allowed; allowed: a positive integer multiple of {base_name} = {base!r}"
        )
    return int(n)


def out_folder(out, name: str = "--out") -> Path:
    """``out`` as a Path if it is, or can be created as, a folder (checked before any work)."""
    path = Path(out)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                what = "it is a file" if p == path else f"{str(p)!r} is a file"
                raise ConfigError(f"{name} = {str(out)!r} is not allowed; allowed: a folder ({what})")
            break
    return path
