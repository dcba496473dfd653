"""Performance and chatter metrics on batched arrays, and the one status rule.

Definitions: ``docs/chatter-metrics.md``.

Every function takes signals of shape (N, K) (or (K,), treated as N = 1)
sampled at a uniform step ``dt`` over the window of interest, and returns
shape (N,). :func:`step_metrics` gives the step-response figures of one run;
:class:`StatusRule` and :func:`status` decide stable / chatters / diverges
(``docs/status-rule.md``); :func:`cycle_frequency` reports a chatter frequency only where
the rule's high-frequency test finds a cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from udesmc import errors

__all__ = [
    "STATUSES",
    "StatusRule",
    "amplitude",
    "chatter_metrics",
    "cycle_frequency",
    "dominant_frequency",
    "has_cycle",
    "high_frequency_ratio",
    "high_frequency_rms",
    "initial_abs",
    "peak_abs",
    "rms",
    "status",
    "step_metrics",
    "total_variation_rate",
    "welch_psd",
    "welch_segment",
    "zero_crossing_rate",
]


def _as2d(x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return x[None, :] if x.ndim == 1 else x


def rms(x) -> np.ndarray:
    """Root mean square sqrt(mean(x^2)) over the last axis (Tables 1-3 use sigma)."""
    x = _as2d(x)
    return np.sqrt(np.mean(x * x, axis=-1))


def amplitude(x) -> np.ndarray:
    """Chatter amplitude (max x - min x)/2."""
    x = _as2d(x)
    return 0.5 * (x.max(axis=-1) - x.min(axis=-1))


def peak_abs(x) -> np.ndarray:
    """Max |x|."""
    return np.abs(_as2d(x)).max(axis=-1)


def initial_abs(x) -> np.ndarray:
    """|x[0]|, e.g. the initial control."""
    return np.abs(_as2d(x)[:, 0])


def total_variation_rate(u, dt: float) -> np.ndarray:
    """TV_u = sum |u[k+1] - u[k]| / (t1 - t0), in units of u per second."""
    u = _as2d(u)
    errors.positive("dt", dt)
    span = (u.shape[-1] - 1) * dt
    if span <= 0:
        raise errors.ConfigError(f"window of {u.shape[-1]} samples is too short; allowed: at least 2 samples")
    return np.abs(np.diff(u, axis=-1)).sum(axis=-1) / span


def welch_segment(n_samples: int, nperseg: int | None = None) -> int:
    """Return the Welch segment length the functions here use for a window of ``n_samples``.

    It is min(K, nperseg or max(256, K // 8)); the bin width is 1/(segment dt).
    """
    return min(n_samples, nperseg or max(256, n_samples // 8))


def welch_psd(u, dt: float, nperseg: int | None = None):
    """Return (f, psd) of u: :func:`scipy.signal.welch` with the settings of every spectral metric here.

    The settings: Hann window, segment :func:`welch_segment`, half overlap, linear detrend per segment.
    """
    u = _as2d(u)
    errors.positive("dt", dt)
    K = u.shape[-1]
    if K < 16:
        raise errors.ConfigError(f"window of {K} samples is too short; allowed: at least 16 samples")
    # scipy-stubs 1.17.1.5 spell welch's detrend "literal" where SciPy takes "linear" (scipy.signal.detrend's type)
    return signal.welch(  # type: ignore[call-overload]
        u, fs=1.0 / dt, window="hann", nperseg=welch_segment(K, nperseg), detrend="linear", axis=-1
    )


_welch = welch_psd


def _spectrum(u, dt: float, nperseg: int | None, spectrum):
    """Return ``spectrum`` (the (f, psd) of :func:`welch_psd` of u, computed once by a caller) or compute it."""
    return _welch(u, dt, nperseg) if spectrum is None else spectrum


def dominant_frequency(u, dt: float, nperseg: int | None = None, f_min: float = 0.0, spectrum=None) -> np.ndarray:
    """Frequency (Hz) of the largest peak of the Welch spectrum of u - mean(u), above ``f_min``.

    ``spectrum``: u's (f, psd) from :func:`welch_psd` with the same ``dt`` and ``nperseg``, when the caller has it.
    """
    f, p = _spectrum(u, dt, nperseg, spectrum)
    p = np.where(f[None, :] > f_min, p, -np.inf)
    p[:, 0] = -np.inf  # the DC bin after detrending
    return f[np.argmax(p, axis=-1)]


def high_frequency_ratio(u, dt: float, cutoff_hz: float, nperseg: int | None = None, spectrum=None) -> np.ndarray:
    """E_HF: energy of u above ``cutoff_hz`` over the total energy of u - mean(u) (``spectrum``: as above)."""
    errors.positive("cutoff_hz", cutoff_hz)
    f, p = _spectrum(u, dt, nperseg, spectrum)
    total = p[:, 1:].sum(axis=-1)
    hf = p[:, f > cutoff_hz].sum(axis=-1)
    return np.divide(hf, total, out=np.zeros_like(total), where=total > 0)


def high_frequency_rms(u, dt: float, cutoff_hz: float, nperseg: int | None = None, spectrum=None) -> np.ndarray:
    """RMS of u above ``cutoff_hz``: sqrt of the Welch power spectral density integrated over f > cutoff.

    In the unit of u (V for the command). E_HF is the ratio of the same energy
    to the total; this is its absolute size, which separates encoder dither (a
    few mV) from a limit cycle (volts). ``spectrum``: as in :func:`dominant_frequency`.
    """
    errors.positive("cutoff_hz", cutoff_hz)
    f, p = _spectrum(u, dt, nperseg, spectrum)
    df = f[1] - f[0]
    return np.sqrt(p[:, f > cutoff_hz].sum(axis=-1) * df)


def zero_crossing_rate(x, dt: float, remove_mean: bool = False) -> np.ndarray:
    """Sign changes of x (or of x - mean(x)) per second."""
    x = _as2d(x)
    errors.positive("dt", dt)
    if remove_mean:
        x = x - x.mean(axis=-1, keepdims=True)
    s = np.sign(x)
    changes = np.count_nonzero(s[:, 1:] * s[:, :-1] < 0, axis=-1)
    return changes / ((x.shape[-1] - 1) * dt)


def chatter_metrics(u, sigma, dt: float, cutoff_hz: float, spectrum=None) -> dict[str, np.ndarray]:
    """Return the chatter metrics of ``docs/chatter-metrics.md`` by name, each of shape (N,).

    ``f_dominant_hz`` is the Welch peak of u; the chatter frequency ``f_ch_hz`` is that peak only
    where the status rule sees a cycle (:func:`cycle_frequency`, which needs the rule's thresholds).
    u's Welch spectrum is computed once for both spectral metrics (``spectrum``: u's
    ``welch_psd(u, dt)``, when the caller has it).
    """
    spectrum = _spectrum(u, dt, None, spectrum)
    return {
        "rms_sigma": rms(sigma),
        "amplitude": amplitude(sigma),
        "f_dominant_hz": dominant_frequency(u, dt, spectrum=spectrum),
        "tv_rate": total_variation_rate(u, dt),
        "hf_ratio": high_frequency_ratio(u, dt, cutoff_hz, spectrum=spectrum),
        "zero_crossing_rate": zero_crossing_rate(sigma, dt),
    }


def step_metrics(t, y, final: float, alpha=None, band: float = 0.02) -> dict:
    """Step-response figures of one run of y (K,) towards the constant ``final`` from y(0).

    ``rise_time_s``: the 10 % to 90 % rise time; ``settling_time_s``: the first
    time after which |y - final| stays within ``band`` |final - y(0)| (2 %) to
    the end of the record; ``overshoot``: max over the run of (y - final)/(final - y(0)),
    a fraction (0 if y never passes final); ``peak_abs_alpha``: max |alpha| (rad)
    when ``alpha`` is given. A time the record does not reach is None.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    span = float(final) - float(y[0])
    out = {
        "rise_time_s": None,
        "settling_time_s": None,
        "overshoot": None,
        "peak_abs_alpha": None if alpha is None else float(np.max(np.abs(alpha))),
    }
    if span == 0.0 or not np.all(np.isfinite(y)):
        return out
    frac = (y - y[0]) / span

    def first(level):
        hit = np.nonzero(frac >= level)[0]
        return float(t[hit[0]]) if hit.size else None

    t10, t90 = first(0.1), first(0.9)
    out["rise_time_s"] = t90 - t10 if t10 is not None and t90 is not None else None
    outside = np.nonzero(np.abs(frac - 1.0) > band)[0]
    if outside.size == 0:
        out["settling_time_s"] = float(t[0])
    elif outside[-1] + 1 < t.size:
        out["settling_time_s"] = float(t[outside[-1] + 1])
    out["overshoot"] = float(max(0.0, np.max(frac) - 1.0))
    return out


STATUSES = ("stable", "chatters", "diverges")


@dataclass(frozen=True)
class StatusRule:
    """The thresholds of :func:`status` (reasons in ``docs/status-rule.md``).

    Parameters
    ----------
    hf_ratio_chatters : float
        E_HF (energy of u above the cutoff over all of u - mean u) above which a run may chatter.
    hf_rms_floor_volts : float
        The RMS of u above the cutoff must exceed this too: 0.1 V, 1 % of Quanser's +-10 V DAC
        range, above the encoder dither of a settled loop and far below a limit cycle.
    watchdog_rad : float
        |theta| above this is divergence (Quanser's +-90 deg watchdog would trip).
    control_diverges_volts : float
        A commanded |u| above this is divergence (10 x the DAC limit: an unstable loop whose growth
        the mechanics have not yet turned into a large angle).
    """

    hf_ratio_chatters: float = 0.05
    hf_rms_floor_volts: float = 0.1
    watchdog_rad: float = math.pi / 2
    control_diverges_volts: float = 100.0

    def __post_init__(self):
        errors.positive("hf_ratio_chatters", self.hf_ratio_chatters)
        errors.positive("hf_rms_floor_volts", self.hf_rms_floor_volts, allow_zero=True)
        errors.positive("watchdog_rad", self.watchdog_rad)
        errors.positive("control_diverges_volts", self.control_diverges_volts)


def status(
    rule: StatusRule, *, diverged: bool, hf_ratio=None, hf_rms=None, max_abs_theta=None, max_abs_control=None
) -> str:
    """``"diverges"``, ``"chatters"`` or ``"stable"`` for one run.

    diverges: ``diverged`` (the simulation raised SimulationDiverged), or max |theta| above the
    watchdog, or a commanded |u| above ``control_diverges_volts``; chatters: E_HF above
    ``hf_ratio_chatters`` AND the RMS of u above the cutoff above ``hf_rms_floor_volts``;
    stable otherwise.
    """
    if diverged:
        return "diverges"
    if max_abs_theta is not None and max_abs_theta > rule.watchdog_rad:
        return "diverges"
    if max_abs_control is not None and max_abs_control > rule.control_diverges_volts:
        return "diverges"
    if hf_ratio is None or hf_rms is None:
        raise errors.ConfigError("status: hf_ratio and hf_rms are needed for a run that did not diverge")
    return "chatters" if hf_ratio > rule.hf_ratio_chatters and hf_rms > rule.hf_rms_floor_volts else "stable"


def has_cycle(rule: StatusRule, hf_ratio, hf_rms) -> np.ndarray:
    """Whether u holds a high-frequency cycle: the ``chatters`` test of :func:`status` on its own.

    True where E_HF > ``rule.hf_ratio_chatters`` and the RMS of u above the cutoff
    > ``rule.hf_rms_floor_volts`` (arrays of shape (N,), or scalars). It ignores the
    divergence tests: a growing oscillation is a cycle too.
    """
    hf_ratio, hf_rms = np.asarray(hf_ratio, dtype=float), np.asarray(hf_rms, dtype=float)
    return (hf_ratio > rule.hf_ratio_chatters) & (hf_rms > rule.hf_rms_floor_volts)


def cycle_frequency(rule: StatusRule, f_dominant, hf_ratio, hf_rms) -> list:
    """Return the chatter frequency per run: the dominant frequency where :func:`has_cycle`, else None.

    ``f_dominant`` is the Welch peak of u (:func:`dominant_frequency`); below the rule's
    thresholds that peak is the slow motion (the link mode, the reference step), not a cycle,
    and the chatter frequency is not defined (None, JSON null).
    """
    f = np.atleast_1d(np.asarray(f_dominant, dtype=float))
    cyc = np.broadcast_to(has_cycle(rule, hf_ratio, hf_rms), f.shape)
    return [float(x) if c else None for x, c in zip(f, cyc, strict=True)]
