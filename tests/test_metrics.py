"""The chatter metrics (docs/chatter-metrics.md) on signals whose values are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from udesmc import metrics
from udesmc.errors import ConfigError

DT = 1e-3
T = np.arange(0, 10.0, DT)  # 10 s, 10000 samples


def test_rms_and_amplitude_of_sinusoid():
    """A sin over whole periods: RMS = A/sqrt(2), amplitude = A, peak = A (rel. 1e-6)."""
    amps = np.array([1.0, 0.25, 3.0])
    x = amps[:, None] * np.sin(2 * np.pi * 2.0 * T[None, :])  # 20 whole periods
    np.testing.assert_allclose(metrics.rms(x), amps / np.sqrt(2), rtol=1e-6)
    np.testing.assert_allclose(metrics.amplitude(x + 5.0), amps, rtol=1e-6)  # offset-free
    np.testing.assert_allclose(metrics.peak_abs(x), amps, rtol=1e-6)
    np.testing.assert_allclose(metrics.initial_abs(x + 1.0), 1.0, rtol=1e-15)
    # a 1-D signal is treated as N = 1
    assert metrics.rms(x[0]).shape == (1,)


@pytest.mark.parametrize("f0", [3.0, 17.0, 62.5])
def test_dominant_frequency_within_one_bin(f0):
    """Welch peak of a pure tone plus weak noise lies within one frequency bin of f0 (f_ch)."""
    rng = np.random.default_rng(0)
    u = np.sin(2 * np.pi * f0 * T) + 0.05 * rng.normal(size=T.size) + 2.0
    nperseg = 2048
    f = metrics.dominant_frequency(u[None, :], DT, nperseg=nperseg)
    bin_hz = 1.0 / (nperseg * DT)
    assert abs(f[0] - f0) <= bin_hz, f"dominant frequency {f[0]:.3f} Hz, tone {f0} Hz, bin {bin_hz:.3f} Hz"


def test_zero_crossing_rate_of_tone_is_twice_frequency():
    """A tone of f Hz crosses zero 2 f times a second (a chatter cycle of f_ch: about 2 f_ch), within 1 crossing
    / span."""
    f0 = 7.3
    x = np.sin(2 * np.pi * f0 * T + 0.1)
    zcr = metrics.zero_crossing_rate(x, DT)[0]
    span = (T.size - 1) * DT
    assert abs(zcr - 2 * f0) <= 1.0 / span, f"zero crossing rate {zcr:.3f}/s, expected {2 * f0}/s"
    # with an offset, remove_mean restores it
    zcr_off = metrics.zero_crossing_rate(x + 0.5, DT, remove_mean=True)[0]
    assert abs(zcr_off - 2 * f0) <= 1.0 / span


def test_total_variation_rate_of_triangle_wave():
    """A triangle of amplitude A and frequency f travels 4 A per period: TV rate = 4 A f (rel. 1e-3)."""
    A, f0 = 2.0, 5.0  # 50 whole periods in 10 s, sampled at the peaks (period 0.2 s = 200 samples)
    tri = A * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * f0 * T))
    tv = metrics.total_variation_rate(tri, DT)[0]
    assert tv == pytest.approx(4 * A * f0, rel=1e-3)


def test_high_frequency_ratio_of_two_tones():
    """Two tones of amplitudes a1 (2 Hz) and a2 (80 Hz): E_HF above 20 Hz = a2^2/(a1^2 + a2^2), to 0.01 absolute.

    Welch's leakage with a Hann window puts < 1 % of the energy on the wrong side of a cutoff
    far from both tones.
    """
    a1, a2 = 1.0, 0.5
    u = a1 * np.sin(2 * np.pi * 2.0 * T) + a2 * np.sin(2 * np.pi * 80.0 * T)
    ratio = metrics.high_frequency_ratio(u, DT, cutoff_hz=20.0, nperseg=2048)[0]
    assert ratio == pytest.approx(a2**2 / (a1**2 + a2**2), abs=0.01)


def test_chatter_metrics_batched_shapes_and_values():
    """chatter_metrics returns the six chatter metrics with shape (N,), each equal (bit for bit) to its
    single function on the same signal (u or sigma), and the dominant frequency 10, 20, 30 Hz within one Welch
    bin (the chatter frequency f_ch_hz is that peak where the status rule sees a cycle: cycle_frequency)."""
    N = 3
    u = np.stack([np.sin(2 * np.pi * (1 + i) * 10 * T) for i in range(N)])
    sigma = 0.1 * u
    out = metrics.chatter_metrics(u, sigma, DT, cutoff_hz=15.0)
    assert set(out) == {"rms_sigma", "amplitude", "f_dominant_hz", "tv_rate", "hf_ratio", "zero_crossing_rate"}
    for key, val in out.items():
        assert val.shape == (N,), key
    singles = {
        "rms_sigma": metrics.rms(sigma),
        "amplitude": metrics.amplitude(sigma),
        "f_dominant_hz": metrics.dominant_frequency(u, DT),
        "tv_rate": metrics.total_variation_rate(u, DT),
        "hf_ratio": metrics.high_frequency_ratio(u, DT, 15.0),
        "zero_crossing_rate": metrics.zero_crossing_rate(sigma, DT),
    }
    for key, want in singles.items():
        np.testing.assert_array_equal(out[key], want, err_msg=key)
    np.testing.assert_allclose(out["f_dominant_hz"], [10.0, 20.0, 30.0], atol=1.0 / (T.size // 8 * DT))


def test_metric_bad_input():
    """dt <= 0 and too-short windows raise ConfigError naming the parameter."""
    with pytest.raises(ConfigError, match=r"dt = 0"):
        metrics.total_variation_rate(np.ones(10), 0.0)
    with pytest.raises(ConfigError, match=r"at least 2 samples"):
        metrics.total_variation_rate(np.ones(1), 1e-3)
    with pytest.raises(ConfigError, match=r"at least 16 samples"):
        metrics.dominant_frequency(np.ones(8), 1e-3)
    with pytest.raises(ConfigError, match=r"cutoff_hz = -1"):
        metrics.high_frequency_ratio(np.ones(100), 1e-3, cutoff_hz=-1.0)


# ------------------------------------------------------------- step response and status rule
def test_step_metrics_of_a_first_order_lag_are_its_closed_forms():
    """y = A (1 - e^{-t/T}): rise 10-90 % = T ln 9, 2 % settling = T ln 50, overshoot 0 (within one sample)."""
    T, A = 0.2, 0.5
    t = np.arange(0, 3.0, 1e-4)
    m = metrics.step_metrics(t, A * (1 - np.exp(-t / T)), A, alpha=0.1 * np.sin(t))
    assert m["rise_time_s"] == pytest.approx(T * np.log(9), abs=2e-4)
    assert m["settling_time_s"] == pytest.approx(T * np.log(50), abs=2e-4)
    assert m["overshoot"] == 0.0 and m["peak_abs_alpha"] == pytest.approx(0.1, rel=1e-6)


def test_step_metrics_of_an_underdamped_second_order_step_give_its_overshoot():
    """Overshoot exp(-zeta pi / sqrt(1 - zeta^2)) of a standard 2nd-order step (zeta 0.3, 1e-4)."""
    from scipy import signal

    zeta, wn = 0.3, 10.0
    t = np.arange(0, 6.0, 1e-4)
    _, y = signal.step(([wn * wn], [1, 2 * zeta * wn, wn * wn]), T=t)
    m = metrics.step_metrics(t, y, 1.0)
    assert m["overshoot"] == pytest.approx(np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), abs=1e-4)
    assert m["peak_abs_alpha"] is None and m["settling_time_s"] < 6.0


def test_step_metrics_report_none_for_what_the_record_does_not_reach():
    t = np.arange(0, 1.0, 1e-3)
    m = metrics.step_metrics(t, 0.5 * t, 1.0)  # reaches 50 % only
    assert m["rise_time_s"] is None and m["settling_time_s"] is None and m["overshoot"] == 0.0


def test_high_frequency_rms_of_a_tone_above_the_cutoff_is_its_rms_and_zero_below():
    """RMS above 20 Hz of a 0.3 V, 100 Hz tone on a 2 V, 1 Hz tone: 0.3/sqrt(2) (2 %); of the 1 Hz tone alone:
    below 1 % of that."""
    slow, fast = 2.0 * np.sin(2 * np.pi * 1.0 * T), 0.3 * np.sin(2 * np.pi * 100.0 * T)
    assert metrics.high_frequency_rms(slow + fast, DT, 20.0)[0] == pytest.approx(0.3 / np.sqrt(2), rel=0.02)
    assert metrics.high_frequency_rms(slow, DT, 20.0)[0] < 0.01 * 0.3 / np.sqrt(2)


@pytest.mark.parametrize(
    "kw, expected",
    [
        (dict(diverged=True), "diverges"),
        (dict(diverged=False, hf_ratio=0.9, hf_rms=0.02, max_abs_theta=0.5, max_abs_control=6.0), "stable"),  # dither
        (dict(diverged=False, hf_ratio=0.9, hf_rms=4.5, max_abs_theta=0.5, max_abs_control=6.0), "chatters"),
        (dict(diverged=False, hf_ratio=0.01, hf_rms=4.5), "stable"),  # large but slow
        (dict(diverged=False, hf_ratio=0.9, hf_rms=4.5, max_abs_theta=2.0), "diverges"),  # watchdog
        (dict(diverged=False, hf_ratio=0.1, hf_rms=3.0, max_abs_control=4.9e4), "diverges"),
    ],
)
def test_status_rule_needs_both_the_ratio_and_the_absolute_floor_to_call_chatter(kw, expected):
    assert metrics.status(metrics.StatusRule(), **kw) == expected


def test_status_rule_rejects_bad_thresholds_and_missing_metrics():
    with pytest.raises(ConfigError, match="hf_rms_floor_volts"):
        metrics.StatusRule(hf_rms_floor_volts=-1.0)
    with pytest.raises(ConfigError, match="hf_ratio"):
        metrics.status(metrics.StatusRule(), diverged=False)
