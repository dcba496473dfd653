"""The README's chatter claims, made from runs of `udesmc chatter` (pytest -m claims).

Three kinds of run:

* the session's `udesmc chatter --quick` through :func:`udesmc.cli.main` (``tests/chatter/conftest.py``: the
  study as shipped, the fronts on sensor noise only), and `udesmc chatter --fronts --quick` likewise;
* the full `udesmc chatter` (study and fronts) through the command line: ``slow``, about 3 min on 2 cores.

Numbers are read at the README's own precision: "within 4.9 %" is <= 4.9 %, "64-67 %" is [63.5, 67.5).
"""

from __future__ import annotations

import json

import pytest

from udesmc.chatter import plan
from udesmc.cli import main

#: the catalogue's effects with a one-sample delay: there the symmetric cycle is the near one (README: 9-10 %)
DELAYED = ("compute_delay", "actuator_delay")


def _misses(cases):
    """{effect: (biased prediction's miss, symmetric cycle's miss)} of the sign law's cycles, in % of the measured
    frequency, recomputed from each case's measured and predicted frequencies."""
    out = {}
    for c in cases:
        if "/" in c["dynamics"] or c["controller"] != "sign" or c["prediction"] is None:
            continue
        p, f = c["prediction"], c["metrics"]["f_ch_hz"]
        assert p["method"].startswith("sampled relay with a bias"), c["dynamics"]
        sym = next(a for a in p["alternatives"] if a["method"].endswith("no bias"))
        out[c["dynamics"]] = (100 * abs(p["f_ch_hz"] / f - 1), 100 * abs(sym["f_ch_hz"] / f - 1))
    return out


def _check_biased_claim(cases):
    misses = _misses(cases)
    assert len(misses) == 8, sorted(misses)
    for effect, (biased, symmetric) in misses.items():
        assert biased <= 4.9, (effect, biased)
        low, high = (9, 10) if effect in DELAYED else (64, 67)
        assert low - 0.5 <= symmetric < high + 0.5, (effect, symmetric)
    return misses


@pytest.mark.claims
def test_the_study_measures_19_effects_sampled_at_500_hz_to_10_khz(quick_study):
    """README (chatter): 19 unmodelled effects, sampling among them at 500 Hz to 10 kHz."""
    cases = quick_study["json"]["cases"]
    effects = {c["dynamics"] for c in cases if "/" not in c["dynamics"]}
    assert len(effects) == 19, sorted(effects)
    d = plan.load_chatter_definition()
    base_h = next(float(s.split("=")[1]) for s in d["base"]["set"] if s.startswith("controller.sample_time="))
    rates = set()
    for name in effects:
        sets = [s for s in d["effects"][name]["set"] if s.startswith("controller.sample_time=")]
        rates.add(round(1.0 / (float(sets[0].split("=")[1]) if sets else base_h)))
    assert min(rates) == 500 and max(rates) == 10000, sorted(rates)


@pytest.mark.claims
def test_biased_cycle_predicted_within_4_9_percent_where_the_symmetric_cycle_misses_by_64_to_67_percent(quick_study):
    """README (chatter): with the Sec. 6 disturbance as a bias the sign law's cycle is predicted within 4.9 %, where
    the symmetric cycle misses by 64-67 % (9-10 % with a one-sample delay), on every effect with a prediction.
    Quick study (measured: biased within 1.1 %, symmetric 64.1-66.5 % and 9.4 %); the full run: the slow test."""
    _check_biased_claim(quick_study["json"]["cases"])


# --------------------------------------------------------------------------- the command line end to end
@pytest.fixture(scope="module")
def fronts_only(tmp_path_factory, chatter_definition):
    """`udesmc chatter --fronts --quick` through the command line, the fronts of sat and proposed on sensor noise."""
    out = tmp_path_factory.mktemp("fronts_cli")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan, "load_chatter_definition", lambda: chatter_definition(("sat", "proposed")))
        assert main(["chatter", "--fronts", "--quick", "--out", str(out)]) == 0
    return out


@pytest.mark.claims
def test_udesmc_chatter_writes_the_study_map_and_fronts_and_with_fronts_only_the_fronts(quick_study, fronts_only):
    """README (commands): `udesmc chatter` writes chatter.json, chatter.md, the feasibility map and the fronts
    (fronts.json, fronts.md, one figure per effect); `udesmc chatter --fronts` only the fronts, and its points are
    those of the same laws in the full command's fronts."""
    assert [p.name for p in quick_study["paths"]] == [
        "chatter.json",
        "chatter.md",
        "chatter_feasibility.png",
        "fronts.json",
        "fronts.md",
        "fronts_noise.png",
    ]
    assert sorted(p.name for p in fronts_only.iterdir()) == ["fronts.json", "fronts.md", "fronts_noise.png"]
    two = json.loads((fronts_only / "fronts.json").read_text())["effects"]["noise"]["laws"]
    four = quick_study["fronts"]["effects"]["noise"]["laws"]
    assert set(two) == {"sat", "proposed"} and set(four) == {"sat", "ude1", "ude2", "proposed"}
    for law in two:
        assert two[law]["points"] == four[law]["points"], law


@pytest.mark.claims
def test_the_proposed_front_dominates_sat_on_sensor_noise_with_its_relay_idle_at_its_best_tuning(quick_study):
    """README (chatter fronts): on sensor noise the proposed law's front dominates sat's (and not the other way);
    at its most accurate stable tuning its relay acts in 0 % of the samples; where the relay acts in more than
    1 % of the samples no tuning is stable; the second-order UDE has the best front (largest summary). From
    `udesmc chatter --quick`'s fronts on that effect (the quick fronts give the full run's verdicts there)."""
    effect = quick_study["fronts"]["effects"]["noise"]
    assert ["proposed", "sat"] in effect["dominance"] and ["sat", "proposed"] not in effect["dominance"]
    _check_relay_claims({"noise": effect})
    summaries = {law: L["summary"] for law, L in effect["laws"].items()}
    assert max(summaries, key=summaries.get) == "ude2", summaries


def _check_relay_claims(effects):
    """Per effect, from the points: the proposed law's most accurate stable point has its relay idle (0 %), and no
    point whose relay acts in more than 1 % of the samples is stable. Returns the statuses of those points."""
    statuses = []
    for name, effect in effects.items():
        points = effect["laws"]["proposed"]["points"]
        stable = [p for p in points if p["status"] == "stable"]
        best = min(stable, key=lambda p: p["rms_e_y"])
        assert best["fraction_outside_layer"] == 0.0, (name, best)
        statuses += [p["status"] for p in points if (p["fraction_outside_layer"] or 0) > 0.01]
    assert "stable" not in statuses
    return statuses


# --------------------------------------------------------------------------- the full run
def _verdict(effect, a, b):
    if [a, b] in effect["dominance"]:
        return "dominates"
    if [b, a] in effect["dominance"]:
        return "dominated"
    if [a, b] in effect["ties"] or [b, a] in effect["ties"]:
        return "tie"
    if [a, b] in effect["no_common_stable_range"] or [b, a] in effect["no_common_stable_range"]:
        return "no verdict"
    return "cross"


@pytest.mark.slow
@pytest.mark.claims
def test_full_chatter_proposed_beats_sat_on_3_effects_never_beats_ude1_and_ude2_has_the_best_front(tmp_path):
    """README (chatter, "full run, `udesmc chatter`"), from the full study and fronts through the command line:
    the biased-cycle claim; the proposed law's front dominates sat's on the rig's sensor chain, sensor noise and
    the realistic combination, ties on ideal, 500 Hz, the 1 ms delay and the springs, crosses on Coulomb friction
    with cogging, and sat's dominates nowhere; against the first-order UDE it ties on 4, is dominated on 3 and
    crosses on 1; its relay is idle at its most accurate stable tuning, and every tuning whose relay acts in more
    than 1 % of the samples chatters (47 of 48) or diverges (1); of the laws on the sensors' signals ude2 has the
    largest summary on all 8 effects, and on the realistic combination proposed+kalman's is larger still."""
    out = tmp_path / "chatter"
    assert main(["chatter", "--out", str(out)]) == 0
    _check_biased_claim(json.loads((out / "chatter.json").read_text())["cases"])
    effects = json.loads((out / "fronts.json").read_text())["effects"]
    assert len(effects) == 8
    vs_sat = {name: _verdict(e, "proposed", "sat") for name, e in effects.items()}
    assert vs_sat == {
        "ideal": "tie",
        "zoh_500hz": "tie",
        "encoder_highpass": "dominates",
        "actuator_delay": "tie",
        "noise": "dominates",
        "coulomb_cogging": "cross",
        "springs": "tie",
        "realistic_1khz": "dominates",
    }
    vs_ude1 = sorted(_verdict(e, "proposed", "ude1") for e in effects.values())
    assert vs_ude1 == ["cross"] + ["dominated"] * 3 + ["tie"] * 4
    statuses = _check_relay_claims(effects)
    assert (statuses.count("chatters"), statuses.count("diverges"), len(statuses)) == (47, 1, 48)
    for name, e in effects.items():
        summaries = {law: L["summary"] for law, L in e["laws"].items() if L["summary"] is not None}
        measured = {law: v for law, v in summaries.items() if "+" not in law}  # the laws on the sensors' signals
        assert max(measured, key=measured.get) == "ude2", (name, summaries)
        if name == "realistic_1khz":  # the only effect with estimator variants: the Kalman filter's front is best
            assert max(summaries, key=summaries.get) == "proposed+kalman", summaries
