"""A chatter frequency only where there is a cycle (udesmc.metrics.has_cycle / cycle_frequency), and the
chatter study's statuses by the project's one rule (udesmc.chatter.running.classify, case_metrics)."""

import numpy as np
import pytest

from udesmc import metrics
from udesmc.chatter.running import RigRow, case_metrics, classify

RULE = metrics.StatusRule()


def _row(hf_ratio, hf_rms, theta=0.5, u=5.0):
    return RigRow(
        "ok",
        {
            "hf_ratio": hf_ratio,
            "hf_rms_volts": hf_rms,
            "f_dominant_hz": 3.9,
            "max_abs_theta": theta,
            "max_abs_control": u,
        },
    )


def test_cycle_needs_the_ratio_and_the_volt_floor():
    ratio = np.array([0.04, 0.9, 0.9, 0.06])
    rms = np.array([3.0, 0.02, 3.0, 0.2])
    assert metrics.has_cycle(RULE, ratio, rms).tolist() == [False, False, True, True]
    assert metrics.cycle_frequency(RULE, [4.0, 300.0, 302.0, 23.4], ratio, rms) == [None, None, 302.0, 23.4]


def test_a_tone_above_the_cutoff_is_a_cycle_and_the_slow_motion_is_not():
    """2 V at 300 Hz on a 1 V, 3.9 Hz swing: E_HF about 0.8 (0.78: Welch segments of 2 swing periods) and
    sqrt(2) V RMS above 20 Hz, the chatter frequency is the tone's; the swing alone has no cycle (its Welch
    peak stays f_dominant_hz only)."""
    dt = 1e-3
    t = np.arange(4000) * dt
    slow = np.sin(2 * np.pi * 3.9 * t)
    fast = slow + 2.0 * np.sin(2 * np.pi * 300.0 * t)
    u = np.stack([slow, fast])
    ratio = metrics.high_frequency_ratio(u, dt, 20.0)
    rms = metrics.high_frequency_rms(u, dt, 20.0)
    f = metrics.cycle_frequency(RULE, metrics.dominant_frequency(u, dt), ratio, rms)
    assert f[0] is None
    assert f[1] == pytest.approx(300.0, abs=2.0)
    assert rms[1] == pytest.approx(np.sqrt(2), rel=0.02) and ratio[1] == pytest.approx(0.8, abs=0.03)


def test_case_metrics_report_f_ch_only_for_a_cycle_and_keep_the_dominant_frequency():
    quiet, dither, cycle = _row(1e-5, 1e-5), _row(0.98, 0.023), _row(1.0, 4.7)
    for row, st in ((quiet, "stable"), (dither, "stable"), (cycle, "chatters")):
        m = case_metrics(row, RULE)
        assert classify(row, RULE) == st
        assert m["f_dominant_hz"] == 3.9 and m["e_hf"] == row.metrics["hf_ratio"]
        assert (m["f_ch_hz"] is None) == (st != "chatters")
    # divergence: the watchdog, the command limit, a simulation that raised
    assert classify(_row(0.0, 0.0, theta=2.0), RULE) == "diverges"
    assert classify(_row(0.0, 0.0, u=150.0), RULE) == "diverges"
    assert classify(RigRow("diverges", diverged_at_s=0.1), RULE) == "diverges"
    assert case_metrics(RigRow("diverges"), RULE) is None
