"""Exceptions and argument checks shared by every layer.

Every check raises :class:`ConfigError` (a ``ValueError``) whose message names
the parameter, its value and what is allowed; the command line turns it into
one line on stderr and exit code 2. :class:`SimulationDiverged` (and
:class:`NonFiniteResult`) is exit code 3; :class:`ControllerCodeError` (an
exception inside a user's controller) shows the user's traceback and is exit
code 4. :class:`OutputError` (an output file that cannot be written: a full file
system, an I/O error, a write that does not finish) is exit code 5, one line naming
the file and the error. :class:`Interrupted` is what the command line's SIGINT/SIGTERM
handler raises: exit code 128 + the signal number, one line.
"""

from __future__ import annotations

import difflib
import errno
import math
import os
import traceback
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = [
    "NAME_MAX",
    "ConfigError",
    "ControllerCodeError",
    "ControllerOutputError",
    "Interrupted",
    "NonFiniteResult",
    "SimulationDiverged",
    "check_finite_metrics",
    "choice",
    "finite",
    "fmt_value",
    "integer",
    "integer_multiple",
    "out_folder",
    "positive",
    "shape",
]


class ConfigError(ValueError):
    """A parameter has a value outside its allowed set."""


class SimulationDiverged(RuntimeError):
    """The simulated state or command left its bound or became non-finite.

    Parameters
    ----------
    time : float
        Time of the first bad sample, s.
    state : array
        The true state at that sample.
    where : str
        What went bad (``"state ..."`` or ``"command ..."``), printed before ``value``.
    value : array, optional
        The bad value printed after ``where`` (default: ``state``).
    detail : str, optional
        Appended to the message after "; ".
    body : str, optional
        The whole text after "at t = ... s: " in place of ``where = value``.
    """

    def __init__(
        self, time: float, state, where: str = "state", value=None, detail: str | None = None, body: str | None = None
    ):
        self.time = float(time)
        self.state = np.asarray(state)
        self.where, self.value, self.detail, self.body = where, value, detail, body
        if body is None:
            with np.printoptions(precision=4, threshold=12):
                body = f"{where} = " + np.array2string(
                    np.asarray(self.state if value is None else value), separator=", "
                )
        tail = f"; {detail}" if detail else ""
        super().__init__(f"simulation diverged at t = {self.time:.6g} s: {body}{tail}")

    def __reduce__(self):  # pickles across a worker pool (the default would call __init__(message))
        return (type(self), (self.time, self.state, self.where, self.value, self.detail, self.body))


class NonFiniteResult(RuntimeError):
    """A run finished, but one of its metrics is not a finite number (exit code 3, like a divergence)."""


class OutputError(RuntimeError):
    """An output file could not be written (exit code 5): the message names the file and the OS error.

    Parameters
    ----------
    path : str or os.PathLike
        The file the command was writing (the report member, not its hidden partial file).
    reason : OSError or str
        The operating system's error (its ``strerror`` and errno name are shown), or a
        sentence saying what went wrong (a write that did not finish).
    kept : str
        What is on disk afterwards, appended after "; " (default: nothing of this report).

    Attributes
    ----------
    errno : int or None
        The OS error number (None for a write that did not finish).
    """

    def __init__(self, path, reason, kept: str = "nothing written"):
        self.path, self.kept = str(path), kept
        if isinstance(reason, OSError):
            self.errno = reason.errno
            name = errno.errorcode.get(reason.errno, "") if reason.errno is not None else ""
            text = reason.strerror or str(reason) or type(reason).__name__
            self.reason = f"{text} ({name})" if name else text
        else:
            self.errno, self.reason = None, str(reason)
        super().__init__(str(self))

    def __str__(self) -> str:
        """Return the one line: the file, the error and what was kept."""
        return f"cannot write {self.path!r}: {self.reason}" + (f"; {self.kept}" if self.kept else "")

    def __reduce__(self):
        """Pickle by the message's parts (a worker process sends it back)."""
        return (_rebuild_output_error, (self.path, self.errno, self.reason, self.kept))


def _rebuild_output_error(path, errno_value, reason, kept):
    """Unpickle an :class:`OutputError` (its text is kept as it was)."""
    err = OutputError(path, reason, kept)
    err.errno = errno_value
    return err


class Interrupted(BaseException):
    """The process received SIGINT or SIGTERM (raised by the command line's signal handler).

    A ``BaseException`` like ``KeyboardInterrupt``, so that ``except Exception`` does not
    swallow it while every ``finally`` and ``with`` on the way out still runs. ``detail``
    is what the interrupted command kept (set on the way out by the command, e.g.
    ``"at t = 3.2 s of 10 s; nothing written"``).
    """

    def __init__(self, signum: int, detail: str | None = None):
        super().__init__(signum)
        self.signum, self.detail = int(signum), detail

    @property
    def exit_code(self) -> int:
        """128 + the signal number: 130 for SIGINT, 143 for SIGTERM (the shell's convention)."""
        return 128 + self.signum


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
    """Return ``value`` as it appears in an error message (arrays shortened)."""
    if isinstance(value, np.ndarray):
        with np.printoptions(precision=4, threshold=8):
            return np.array2string(value, separator=", ")
    return repr(value)


def positive(name: str, value, *, allow_zero: bool = False) -> np.ndarray | float:
    """Return ``value`` if it is finite and > 0 (>= 0 with ``allow_zero``) everywhere."""
    if type(value) is float and math.isfinite(value) and (value >= 0.0 if allow_zero else value > 0.0):
        return value  # a plain float that passes (most calls): what the array path returns, without the array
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
    if type(value) is float and math.isfinite(value):
        return value  # a plain float that passes: what the array path returns, without the array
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
    ok = arr.ndim == len(expected) and all(e is None or e == s for e, s in zip(expected, arr.shape, strict=True))
    if not ok:
        want = (
            "(" + ", ".join("N" if e is None else str(e) for e in expected) + ("," if len(expected) == 1 else "") + ")"
        )
        raise ConfigError(f"{name} has shape {arr.shape}; allowed: {want}")
    return arr


def integer(name: str, value, low: int | None = None, high: int | None = None) -> int:
    """Return ``value`` if it is an int (not a bool) with ``low <= value <= high`` (None: no bound)."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if ok and (low is None or value >= low) and (high is None or value <= high):
        return int(value)
    if low is not None and high is not None:
        rng = f"an integer {low} <= n <= {high}"
    elif low is not None:
        rng = f"an integer >= {low}"
    else:
        rng = "an integer" if high is None else f"an integer <= {high}"
    return _raise(f"{name} = {_short(value)} is not allowed; allowed: {rng}")


def _short(value, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters (a 5000-digit number stays one readable line)."""
    try:
        text = repr(value)
    except ValueError:  # an int beyond sys.get_int_max_str_digits()
        return f"<an integer of about {int(value.bit_length() * 0.30103)} digits>"
    return text if len(text) <= limit else f"{text[: limit - 3]}... ({len(text)} characters)"


def _raise(message: str):
    raise ConfigError(message)


def check_finite_metrics(metrics, what: str = "metric") -> None:
    """Raise :class:`NonFiniteResult` if a float in the nested dict/list ``metrics`` is NaN or infinite.

    The error names the first such float by its path. None is allowed: a metric that is not defined
    for this run.
    """

    def walk(value, path):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{path}.{k}" if path else str(k))
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                walk(v, f"{path}[{i}]")
        elif isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
            raise NonFiniteResult(
                f"{what} {path} = {float(value)!r} is not a finite number; the run is not "
                "written (a metric that is not defined is null, never NaN or inf)"
            )

    walk(metrics, "")


def integer_multiple(name: str, value: float, base: float, base_name: str, rtol: float = 1e-9) -> int:
    """Return n = value/base if it is a positive integer (within rtol), else raise."""
    ratio = value / base
    if not math.isfinite(ratio):
        raise ConfigError(
            f"{name} = {value!r} is not allowed; allowed: a positive integer multiple of {base_name} = {base!r}"
        )
    n = round(ratio)
    if n < 1 or not math.isclose(ratio, n, rel_tol=rtol, abs_tol=rtol):
        raise ConfigError(
            f"{name} = {value!r} is not allowed; allowed: a positive integer multiple of {base_name} = {base!r}"
        )
    return int(n)


#: longest file or folder name most file systems take (ext4, xfs, btrfs, tmpfs: 255 bytes)
NAME_MAX = 255


def out_folder(out, name: str = "--out") -> Path:
    """``out`` as a Path if it is, or can be created as, a folder (checked before any work).

    Rejects an empty path, a name longer than ``NAME_MAX`` bytes and a path through a
    file; whether the folder can be created and written is found out by creating it
    (:class:`udesmc.reports.OutputFolder`).
    """
    text = str(out) if out is not None else ""
    if not text.strip() or "\x00" in text:
        raise ConfigError(f"{name} = {text!r} is not allowed; allowed: a folder path (not empty)")
    path = Path(out)
    for part in path.parts:
        if len(os.fsencode(part)) > NAME_MAX:
            raise ConfigError(
                f"{name} = {_short(text, 60)} is not allowed; allowed: a folder path whose names "
                f"have at most {NAME_MAX} bytes (one has {len(os.fsencode(part))})"
            )
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                what = "it is a file" if p == path else f"{str(p)!r} is a file"
                raise ConfigError(f"{name} = {str(out)!r} is not allowed; allowed: a folder ({what})")
            break
    return path
