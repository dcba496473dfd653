"""A measured record of the rig: reading a CSV file and checking it before any work.

The file has a header row and one row per sample with at least the columns ``t`` (s),
``voltage`` (the commanded motor voltage, V), ``theta`` and ``alpha`` (rad), and optionally
``theta_dot`` and ``alpha_dot`` (rad/s). Other headers (a QUARC export's ``Time``, ``Vm``,
...) are mapped with ``columns`` (``--columns t=Time,voltage=Vm``); angles in degrees are
read with ``units="deg"`` (QUARC's scopes export degrees). Every check is one
:class:`~udesmc.errors.ConfigError` line (exit code 2): a missing file or column, a
non-number, NaN or inf, times that repeat or go back, fewer than :data:`MIN_SAMPLES`
samples, a sampling step that varies by more than 1 % (:data:`STEP_TOLERANCE`), and a span
(``--train``, ``--validate``) outside the record.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from udesmc.errors import ConfigError

__all__ = [
    "MIN_SAMPLES",
    "OPTIONAL",
    "REQUIRED",
    "STEP_TOLERANCE",
    "UNITS",
    "Record",
    "check_record",
    "parse_columns",
    "parse_span",
    "read_csv",
]

#: the columns a record must have, and the optional ones
REQUIRED = ("t", "voltage", "theta", "alpha")
OPTIONAL = ("theta_dot", "alpha_dot")
#: fewest samples a record may have
MIN_SAMPLES = 100
#: largest relative deviation of one sampling step from the median step
STEP_TOLERANCE = 0.01
UNITS = ("rad", "deg")


@dataclass(frozen=True)
class Record:
    """A checked record, in SI units (angles in rad).

    Attributes
    ----------
    t, voltage, theta, alpha : numpy.ndarray
        (T,) sample times (s), commanded voltage (V), servo and link angles (rad).
    theta_dot, alpha_dot : numpy.ndarray or None
        (T,) measured velocities (rad/s), when the file has them.
    step : float
        The sampling period, s (the mean step).
    source : str
        Where the record came from (the file's path, or ``"demo"``).
    """

    t: np.ndarray
    voltage: np.ndarray
    theta: np.ndarray
    alpha: np.ndarray
    theta_dot: np.ndarray | None = None
    alpha_dot: np.ndarray | None = None
    step: float = 0.0
    source: str = ""

    @property
    def duration(self) -> float:
        """Length of the record, s."""
        return float(self.t[-1] - self.t[0])


def parse_columns(spec: str | None) -> dict[str, str]:
    """Map ``"t=Time,voltage=Vm"`` to {"t": "Time", "voltage": "Vm"} (our name -> the file's header)."""
    if not spec:
        return {}
    names = REQUIRED + OPTIONAL
    mapping: dict[str, str] = {}
    for item in spec.split(","):
        ours, sep, theirs = item.partition("=")
        ours, theirs = ours.strip(), theirs.strip()
        if not sep or not theirs:
            raise ConfigError(f"--columns {item!r} is not allowed; allowed: NAME=HEADER pairs separated by commas")
        if ours not in names:
            raise ConfigError(f"--columns name {ours!r} is not allowed; allowed: {', '.join(names)}")
        mapping[ours] = theirs
    return mapping


def check_record(
    t, voltage, theta, alpha, theta_dot=None, alpha_dot=None, *, where: str = "record", units: str = "rad"
) -> Record:
    """Check arrays of one record (the rules of the module docstring) and return it in SI units."""
    if units not in UNITS:
        raise ConfigError(f"--units {units!r} is not allowed; allowed: rad, deg")
    arrays = {
        "t": t,
        "voltage": voltage,
        "theta": theta,
        "alpha": alpha,
        "theta_dot": theta_dot,
        "alpha_dot": alpha_dot,
    }
    out: dict[str, np.ndarray] = {}
    for name, values in arrays.items():
        if values is None:
            continue
        a = np.asarray(values, dtype=float)
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ConfigError(
                f"{where}: column {name!r} row {int(bad[0]) + 1} = {float(a[bad[0]])!r} is not allowed; "
                "allowed: finite numbers"
            )
        out[name] = a
    n = out["t"].size
    if n < MIN_SAMPLES:
        raise ConfigError(f"{where}: {n} samples are not allowed; allowed: at least {MIN_SAMPLES} samples")
    steps = np.diff(out["t"])
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        kind = "repeats" if steps[k] == 0 else "goes back"
        raise ConfigError(
            f"{where}: time {kind} at row {k + 2} (t = {out['t'][k]!r} then {out['t'][k + 1]!r}); "
            "allowed: strictly increasing times"
        )
    median = float(np.median(steps))
    deviation = np.abs(steps - median) / median
    if np.any(deviation > STEP_TOLERANCE):
        k = int(np.argmax(deviation))
        raise ConfigError(
            f"{where}: the sampling step {steps[k]!r} s at row {k + 2} differs from the median step {median!r} s by "
            f"{100 * deviation[k]:.3g} %; allowed: a uniform step (within {100 * STEP_TOLERANCE:g} %)"
        )
    scale = math.pi / 180.0 if units == "deg" else 1.0
    for name in ("theta", "alpha", "theta_dot", "alpha_dot"):
        if name in out:
            out[name] = out[name] * scale
    step = float((out["t"][-1] - out["t"][0]) / (n - 1))
    return Record(
        t=out["t"],
        voltage=out["voltage"],
        theta=out["theta"],
        alpha=out["alpha"],
        theta_dot=out.get("theta_dot"),
        alpha_dot=out.get("alpha_dot"),
        step=step,
        source=where,
    )


def read_csv(path, units: str = "rad", columns: str | dict | None = None) -> Record:
    """Read and check a record from the CSV file ``path`` (see the module docstring)."""
    mapping = parse_columns(columns) if not isinstance(columns, dict) else dict(columns)
    if units not in UNITS:
        raise ConfigError(f"--units {units!r} is not allowed; allowed: rad, deg")
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"DATA.csv = {str(path)!r} is not allowed; allowed: an existing CSV file")
    try:
        text = p.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"DATA.csv = {str(path)!r} cannot be read as UTF-8 text: {exc}") from None
    rows = list(csv.reader(line for line in text.splitlines() if line.strip()))
    if not rows:
        raise ConfigError(f"DATA.csv = {str(path)!r} is empty; allowed: a header row and one row per sample")
    header = [h.strip() for h in rows[0]]
    index: dict[str, int] = {}
    for name in REQUIRED + OPTIONAL:
        wanted = mapping.get(name, name)
        if wanted in header:
            index[name] = header.index(wanted)
        elif name in REQUIRED:
            hint = f" (mapped by --columns {name}={wanted})" if name in mapping else ""
            raise ConfigError(
                f"{p.name}: column {wanted!r}{hint} is missing; allowed: a header with "
                f"{', '.join(mapping.get(c, c) for c in REQUIRED)} (headers found: {', '.join(header)}); "
                "map other headers with --columns NAME=HEADER"
            )
        elif name in mapping:
            raise ConfigError(f"{p.name}: column {wanted!r} (--columns {name}={wanted}) is missing")
    data = {name: np.empty(len(rows) - 1) for name in index}
    for r, row in enumerate(rows[1:], start=2):
        for name, col in index.items():
            try:
                data[name][r - 2] = float(row[col])
            except (IndexError, ValueError):
                value = row[col] if col < len(row) else ""
                raise ConfigError(
                    f"{p.name}: row {r} column {header[col]!r} = {value!r} is not allowed; allowed: a number"
                ) from None
    return check_record(**data, where=p.name, units=units)


def parse_span(name: str, text: str | None, record: Record, default: tuple[float, float]) -> tuple[float, float]:
    """Return the span ``"A:B"`` (s, in the record's time) of ``--train``/``--validate``, checked against the record."""
    if text is None:
        return default
    a, sep, b = str(text).partition(":")
    try:
        lo, hi = float(a), float(b)
    except ValueError:
        lo = hi = math.nan
    if not sep or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        raise ConfigError(f"{name} {text!r} is not allowed; allowed: A:B in seconds with A < B")
    t0, t1 = float(record.t[0]), float(record.t[-1])
    tol = 0.5 * record.step
    if lo < t0 - tol or hi > t1 + tol:
        raise ConfigError(
            f"{name} {text!r} is not allowed; allowed: a span inside the record, {t0:g}:{t1:g} s ({record.source})"
        )
    return lo, hi
