"""Multiple shooting: cutting a span of the record into windows, and each window's initial state.

A span [A, B] is cut into ``floor((B - A) / W)`` windows of ``K = round(W / h)`` samples after
their first (h the sampling period); a tail shorter than a window is left out. A window
starts from the measured positions at its first sample and velocities from a
Savitzky-Golay filter (:func:`scipy.signal.savgol_filter`, cubic, over
:data:`SMOOTHING_WINDOW_S` = 40 ms, at least 5 samples; non-causal: it uses samples on both
sides) of the measured positions, or the record's own velocity columns where it has them.
Each window starts at the quietest sample within the first quarter of its slot
(:func:`quietness`): a window that starts on a transient (a step of the reference, a
saturated voltage) would start from a biased velocity, since the cubic fit then straddles the
kink.
The residual of a window is the measured positions minus the simulated ones at its K later
samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d
from scipy.signal import savgol_filter

from udesmc.errors import ConfigError
from udesmc.identify.data import Record

__all__ = [
    "SMOOTHING_ORDER",
    "SMOOTHING_WINDOW_S",
    "Smoothed",
    "Windows",
    "cut",
    "quietness",
    "smooth",
    "smoothing_samples",
]

#: length of the Savitzky-Golay smoothing window, s
SMOOTHING_WINDOW_S = 0.04
#: polynomial order of the Savitzky-Golay filter
SMOOTHING_ORDER = 3


@dataclass(frozen=True)
class Smoothed:
    """The record's positions and velocities as the windows start from them (rad, rad/s), (T, 2) each."""

    positions: np.ndarray
    velocities: np.ndarray
    window_samples: int
    velocity_source: str


def smoothing_samples(step: float) -> int:
    """Odd number of samples of the smoothing window at sampling period ``step``."""
    n = int(round(SMOOTHING_WINDOW_S / step))
    n = max(n, SMOOTHING_ORDER + 2)
    return n + 1 if n % 2 == 0 else n


def smooth(record: Record) -> Smoothed:
    """Smoothed positions and their velocities (or the record's velocity columns), see the module docstring."""
    n = smoothing_samples(record.step)
    pos = np.column_stack([record.theta, record.alpha])
    smooth_pos = savgol_filter(pos, n, SMOOTHING_ORDER, deriv=0, axis=0, mode="interp")
    if record.theta_dot is not None and record.alpha_dot is not None:
        vel, source = np.column_stack([record.theta_dot, record.alpha_dot]), "the record's velocity columns"
    else:
        vel = savgol_filter(pos, n, SMOOTHING_ORDER, deriv=1, delta=record.step, axis=0, mode="interp")
        source = f"Savitzky-Golay derivative (scipy.signal.savgol_filter, order {SMOOTHING_ORDER}, {n} samples)"
    return Smoothed(smooth_pos, vel, n, source)


@dataclass(frozen=True)
class Windows:
    """The windows of one span: first sample of each, samples per window after the first, the span."""

    starts: np.ndarray
    length: int
    span: tuple[float, float]

    @property
    def count(self) -> int:
        """Number of windows."""
        return int(self.starts.size)

    def samples(self) -> np.ndarray:
        """(n, K) indices of the residual samples of every window (its first sample excluded)."""
        return self.starts[:, None] + np.arange(1, self.length + 1)[None, :]


def quietness(record: Record, smoothed: Smoothed) -> np.ndarray:
    """Return (T,) how badly a window would start at each sample.

    The largest |acceleration| of either angle within the smoothing window around it, each angle's in
    units of its RMS acceleration, plus the voltage steps there in units of their RMS (a window that
    starts on a transient gets a biased initial velocity).
    """
    n = smoothed.window_samples
    pos = np.column_stack([record.theta, record.alpha])
    acc = np.abs(savgol_filter(pos, n, SMOOTHING_ORDER, deriv=2, delta=record.step, axis=0, mode="interp"))
    acc = acc / np.maximum(np.sqrt(np.mean(acc**2, axis=0)), 1e-300)
    steps = np.abs(np.diff(record.voltage, prepend=record.voltage[0]))
    steps = steps / max(float(np.sqrt(np.mean(steps**2))), 1e-300)
    score = acc.sum(axis=1) + steps
    return maximum_filter1d(score, size=n, mode="nearest")


def cut(record: Record, span: tuple[float, float], window_s: float, name: str, score=None) -> Windows:
    """Return the windows of ``span`` (``name``: how the span is called in messages).

    Windows follow each other without overlap; each starts at the sample of least ``score``
    (:func:`quietness`) within the first quarter of the window after the end of the one before
    (without ``score``: back to back from the span's start).
    """
    if not (isinstance(window_s, (int, float)) and math.isfinite(window_s) and window_s > 0):
        raise ConfigError(f"--window {window_s!r} is not allowed; allowed: a duration > 0 s")
    k = int(round(window_s / record.step))
    if k < 2:
        raise ConfigError(
            f"--window {window_s!r} is not allowed; allowed: at least 2 samples ({2 * record.step:g} s at this "
            "record's "
            f"step)"
        )
    t0 = float(record.t[0])
    first = max(0, int(math.ceil((span[0] - t0) / record.step - 1e-6)))
    last = min(record.t.size - 1, int(math.floor((span[1] - t0) / record.step + 1e-6)))
    if (last - first) // k < 1:
        raise ConfigError(
            f"--window {window_s!r} is not allowed with {name} {span[0]:g}:{span[1]:g}; allowed: at most the span's "
            f"length, {(last - first) * record.step:g} s"
        )
    starts, s = [], first
    while s + k <= last:
        if score is not None:
            reach = min(s + k // 4, last - k)
            s = s + int(np.argmin(score[s : reach + 1]))
        starts.append(s)
        s += k
    return Windows(np.array(starts), k, (float(span[0]), float(span[1])))
