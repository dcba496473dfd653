"""Regression of chatter per unmodelled effect (`udesmc chatter --quick`, MuJoCo rig, 1 kHz base).

Every threshold comes from the measured quick values (in the comments; the full run's in
brackets where they differ) with the stated margin. Where the paper's claim ("the proposed
law reduces chatter against the sat law", Sec. 7) fails on an effect, the test asserts what
was measured and is named for it. Chatter metric: TV_u (total variation rate of the applied
voltage); status from E_HF (docs/assumptions.md, "Chatter study").
"""

import pytest

from udesmc.chatter import plan
from udesmc.chatter.running import run_rig_job

# effect -> measured TV_u of the sign law (V/s, quick); asserted >= half of it, and E_HF > 0.15
SIGN_TV = {
    "ideal": 6470,
    "zoh_500hz": 3260,
    "zoh_2khz": 12900,
    "zoh_10khz": 64300,
    "compute_delay": 3140,
    "actuator_delay": 3130,
    "inductance": 6470,
    "encoder": 6480,
    "noise": 6480,
    "highpass_velocity": 501,
    "encoder_highpass": 503,
    "voltage_limit": 6470,
    "coulomb": 6420,
    "lugre": 6630,
    "cogging": 6490,
    "springs": 6470,
    "parameter_error": 6400,
    "realistic": 334,
    "realistic_1khz": 390,
}

#: neither law chatters (E_HF <= 2.4e-4 for both), TV_u ratio proposed/sat 1.01-1.014
CALM = [
    "ideal",
    "zoh_2khz",
    "zoh_10khz",
    "inductance",
    "voltage_limit",
    "coulomb",
    "lugre",
    "springs",
    "parameter_error",
]
#: both chatter and the ratio is 1.00 +- 0.02: the layer is left (relay outside it for both laws) or the
#: in-layer gains coincide (eps = rho tau_layer (sb)^2 makes sat's gain the UDE's proportional gain)
TIE = ["noise", "highpass_velocity", "encoder_highpass", "realistic", "realistic_1khz"]


def _m(study, effect, law):
    return study["by"][(effect, law)]["metrics"]


def _ratio(study, effect):
    return _m(study, effect, "proposed")["tv_rate"] / _m(study, effect, "sat")["tv_rate"]


def test_report_files_and_schema(quick_study):
    names = sorted(p.name for p in quick_study["paths"])
    assert names == ["chatter.json", "chatter.md", "chatter_feasibility.png"]
    js = quick_study["json"]
    assert set(js) == {"cases", "feasibility", "scaling", "status_rule"}
    for case in js["cases"]:
        assert {"dynamics", "parameters", "controller", "metrics", "prediction"} <= set(case)
        if case["metrics"] is not None:
            assert {
                "rms_sigma",
                "amplitude",
                "f_ch_hz",
                "f_dominant_hz",
                "tv_rate",
                "hf_ratio",
                "e_hf",
                "zero_crossing_rate",
                "tracking_rms",
                "max_abs_control",
            } <= set(case["metrics"])
        if case["prediction"] is not None:
            assert {"f_ch_hz", "amplitude", "method"} <= set(case["prediction"])
    # every effect of the catalogue with every law
    effects = {c["dynamics"] for c in js["cases"] if "/" not in c["dynamics"]}
    assert effects == set(SIGN_TV)
    for e in effects:
        assert {c["controller"] for c in js["cases"] if c["dynamics"] == e} == {
            "sign",
            "sat",
            "ude1",
            "ude2",
            "proposed",
        }


@pytest.mark.parametrize("effect", sorted(SIGN_TV))
def test_sign_law_chatters(quick_study, effect):
    c = quick_study["by"][(effect, "sign")]
    assert c["status"] == "chatters"
    assert c["metrics"]["hf_ratio"] > 0.15  # measured >= 0.34
    assert c["metrics"]["tv_rate"] >= 0.5 * SIGN_TV[effect]


@pytest.mark.parametrize("effect", CALM)
def test_no_chatter_to_reduce_and_proposed_tracks_better(quick_study, effect):
    """Paper claim moot: neither law chatters; the proposed law's RMS sigma and tracking error are lower
    (measured RMS e_y 0.0034-0.0036 rad vs sat 0.024-0.026 rad)."""
    sat, prop = _m(quick_study, effect, "sat"), _m(quick_study, effect, "proposed")
    assert quick_study["by"][(effect, "sat")]["status"] == "stable"
    assert quick_study["by"][(effect, "proposed")]["status"] == "stable"
    assert _ratio(quick_study, effect) == pytest.approx(1.0, abs=0.05)
    assert prop["tracking_rms"]["x1"] < 0.5 * sat["tracking_rms"]["x1"]
    assert prop["rms_sigma"] < 0.5 * sat["rms_sigma"]


def test_claim_holds_at_500hz_proposed_chatters_less_than_sat(quick_study):
    """500 Hz: both chatter at the Nyquist rate (the in-layer gain 1/tau_layer = 1000 1/s is at the
    sampling limit); the proposed law's TV_u is 10 % lower (quick 0.90, full 0.91); threshold 0.95.
    Tracking stays bounded (quick 0.0036 rad, full 0.038 rad; limit 0.1 rad = 20 % of the step)."""
    assert quick_study["by"][("zoh_500hz", "sat")]["status"] == "chatters"
    assert _ratio(quick_study, "zoh_500hz") < 0.95
    assert _m(quick_study, "zoh_500hz", "proposed")["tracking_rms"]["x1"] < 0.1


@pytest.mark.parametrize("effect", ["compute_delay", "actuator_delay"])
def test_claim_fails_with_one_sample_delay_proposed_chatters_more(quick_study, effect):
    """Paper claim FAILS: with a 1 ms delay at 1 kHz the proposed law's TV_u is higher than sat's
    (quick 1.41 / 1.35, full 1.11 / 1.10); asserted > 1.05. Its UDE integral adds phase lag to a loop
    that the delay already puts at its limit; tracking stays bounded (< 0.1 rad)."""
    assert quick_study["by"][(effect, "proposed")]["status"] == "chatters"
    assert _ratio(quick_study, effect) > 1.05
    assert _m(quick_study, effect, "proposed")["tracking_rms"]["x1"] < 0.1


@pytest.fixture(scope="module")
def full_length_quantisation_and_cogging():
    """TV_u ratio proposed/sat of the encoder and cogging effects over the full run length of the definition.

    The quick run (t_final 2.5 s, window from 1.25 s) still holds the reference step's transient, which
    dominates TV_u: ratio 0.96 / 0.95 there, 1.06 / 1.06 at 3 s, 1.32 / 1.40 at 4 s and 1.24 / 1.32 at the
    definition's 6 s (run_rig_job on the catalogue configs with run.t_final changed). So the claim is
    checked on full-length runs of these two effects only (4 runs, about 5 s).
    """
    d = plan.load_chatter_definition()
    tasks = [
        t
        for t in plan.catalogue_tasks(plan.Definition.parse(d, quick=False))
        if t.key.effect in ("encoder", "cogging") and t.key.law in ("sat", "proposed")
    ]
    tv = {(t.key.effect, t.key.law): run_rig_job(t.job)[0].metrics["tv_rate"] for t in tasks}
    return {e: tv[(e, "proposed")] / tv[(e, "sat")] for e in ("encoder", "cogging")}


@pytest.mark.parametrize("effect", ["encoder", "cogging"])
def test_claim_fails_quantisation_and_cogging_proposed_chatters_more_over_the_full_run(
    full_length_quantisation_and_cogging, effect
):
    """Paper claim FAILS: the proposed law does not reduce the chatter that 4096-count quantisation or
    cogging causes; over the full run its TV_u is higher than sat's (measured 1.24 / 1.32); asserted > 1.05,
    beyond the report's tie band."""
    assert full_length_quantisation_and_cogging[effect] > 1.05


@pytest.mark.parametrize("effect", TIE)
def test_tie_when_noise_or_velocity_filter_sets_the_chatter(quick_study, effect):
    """No difference: measured ratio 1.00 (noise), 1.00 (high-pass velocity), 1.00 (realistic); +-5 %."""
    assert quick_study["by"][(effect, "sat")]["status"] == "chatters"
    assert _ratio(quick_study, effect) == pytest.approx(1.0, abs=0.05)


def test_highpass_velocity_breaks_tracking_for_every_law(quick_study):
    """Quanser's 23.87 Hz velocity filter: a 23 Hz loop oscillation and RMS e_y 0.17-0.18 rad
    (vs 0.0035-0.025 rad with ideal velocities) for sign, sat and proposed; asserted > 0.1 rad."""
    for law in ("sign", "sat", "proposed"):
        m = _m(quick_study, "highpass_velocity", law)
        assert m["tracking_rms"]["x1"] > 0.1
        assert m["f_ch_hz"] == pytest.approx(23.4, abs=3.0)


@pytest.mark.parametrize("effect", ["zoh_500hz", "compute_delay", "actuator_delay"])
def test_pure_ude_diverges_when_the_sampling_rule_fails(quick_study, effect):
    """k + 1/tau = 1005 1/s exceeds pi/(4 Delta) (785 at 500 Hz, 524 with a one-sample delay at 1 kHz):
    ude1 diverges; the proposed law survives only because its relay takes over outside the layer."""
    assert quick_study["by"][(effect, "ude1")]["status"] == "diverges"
    assert quick_study["by"][(effect, "proposed")]["status"] != "diverges"


def test_second_order_ude_needs_more_than_1khz(quick_study):
    """ude2's proportional gain 2/tau = 2000 1/s > pi/(4 h/2) = 1571 at 1 kHz: it diverges there on the
    exact plant, and is stable at 2 kHz (1571 -> 3142) and with the 40 % lower input gain (2000 x 0.6)."""
    assert quick_study["by"][("ideal", "ude2")]["status"] == "diverges"
    assert quick_study["by"][("zoh_2khz", "ude2")]["status"] == "stable"
    assert quick_study["by"][("parameter_error", "ude2")]["status"] == "stable"
