"""Prediction vs measurement inside the quick study, feasibility rule, sample-time scaling.

Measured (quick): rig sliding-dynamics cases within 1.6 % in frequency (exact sampled loop and
continuous LPRS); the scanned widths that still chatter and that are calm lie within 0.6 % of the
predicted critical width eps*. Tolerances: 5 % (frequency), 3 % (width). The Sec. 5 loop's cases
are checked in test_chatter_linear_loop.py.
"""

import pytest


def _cases(study, prefix):
    return [c for c in study["json"]["cases"] if c["dynamics"].startswith(prefix)]


def test_rig_sliding_dynamics_prediction_within_5_percent(quick_study):
    rows = _cases(quick_study, "rig_prediction/")
    assert len(rows) >= 4
    for c in rows:
        assert c["status"] == "chatters"
        assert c["metrics"]["f_ch_hz"] == pytest.approx(c["prediction"]["f_ch_hz"], rel=0.05), c["dynamics"]
        cont = c["prediction"]["alternatives"][0]
        assert c["metrics"]["f_ch_hz"] == pytest.approx(cont["f_ch_hz"], rel=0.05), c["dynamics"]


def test_rig_critical_layer_width_separates_chattering_from_calm_widths_within_3_percent(
        quick_study, width_brackets_within):
    """Measured: still chatters at 1.0 x eps*, calm at 1.0056 x (both variants with a scan)."""
    assert width_brackets_within(_cases(quick_study, "rig_prediction/"), 0.03) == 2


def test_sat_prediction_decides_chatter_on_the_catalogue(quick_study):
    """The exact sampled loop says whether the sat law chatters at the default eps: it does at 500 Hz and
    with a one-sample delay (eps* just above eps), not otherwise; frequency within 5 % where it does."""
    for c in quick_study["json"]["cases"]:
        if "/" in c["dynamics"] or c["controller"] != "sat" or c["prediction"] is None:
            continue
        p = c["prediction"]
        assert (p["f_ch_hz"] is not None) == (c["status"] == "chatters"), c["dynamics"]
        if p["f_ch_hz"] is not None:
            assert c["metrics"]["f_ch_hz"] == pytest.approx(p["f_ch_hz"], rel=0.05), c["dynamics"]


def test_disturbance_biases_the_relay_below_the_symmetric_cycle(quick_study):
    """Known limit of the symmetric-cycle prediction: with d = 2 sin t the sign law's switching is
    asymmetric and the measured frequency (Welch peak) is 0.6-0.91 x the symmetric prediction."""
    for c in quick_study["json"]["cases"]:
        if "/" in c["dynamics"] or c["controller"] != "sign" or c["prediction"] is None:
            continue
        ratio = c["metrics"]["f_ch_hz"] / c["prediction"]["f_ch_hz"]
        assert 0.5 < ratio <= 1.0, c["dynamics"]


def test_feasibility_map_follows_the_sampling_rule(quick_study):
    """Quick map (tau 0.5, 2, 10 ms): every cell is stable exactly where k + 1/tau <= pi/(4 Delta)."""
    fea = quick_study["json"]["feasibility"]
    assert fea["rule_agreement"]["agree"] == fea["rule_agreement"]["total"] == len(fea["cells"]) == 48


def test_sign_amplitude_grows_like_h_and_sat_and_proposed_do_not_depend_on_h(quick_study):
    """Sign law: A_sigma ~ h (slope 0.996 measured; Levant). Sat and proposed: A_sigma does not depend on h
    once the in-layer loop is stable (slope ~1e-6 measured): their accuracy is set by eps and tau."""
    laws = quick_study["json"]["scaling"]["laws"]
    assert laws["sign"]["slope_log_amplitude"] == pytest.approx(1.0, abs=0.1)
    for law in ("sat", "proposed"):
        assert laws[law]["finest_regime"] == "stable"
        assert abs(laws[law]["slope_log_amplitude_finest_regime"]) < 0.05
