"""The chatter study's plan (udesmc.chatter.plan) and report prose (udesmc.chatter.report).

The plan derives its configurations with dataclasses.replace; they are checked against the
same configurations built from "key=value" strings (the testbed's --set parser), a second
implementation. The report's prose is checked to follow the definition and the result: a
changed number in either changes the text.
"""

import copy
from pathlib import Path

import pytest

from udesmc.chatter import plan
from udesmc.chatter.report import markdown
from udesmc.testbed.config import TestbedConfig, apply_overrides


@pytest.fixture(scope="module")
def d():
    return plan.load_chatter_definition()


def _from_strings(*lists):
    return apply_overrides(TestbedConfig(), [s for lst in lists for s in lst])


@pytest.mark.parametrize("quick", [False, True])
def test_catalogue_configs_equal_the_set_string_derivation(d, quick):
    tasks = plan.catalogue_tasks(plan.Definition.parse(d, quick))
    assert len(tasks) == len(d["quick"]["effects"] if quick and "effects" in d["quick"] else d["effects"]) * len(
        d["controllers"]["laws"]
    )
    for t in tasks:
        extra = [f"run.t_final={d['quick']['t_final']}"] if quick else []
        want = _from_strings(
            d["base"]["set"], d["effects"][t.key.effect]["set"], [f"controller.law={t.key.law}"], extra
        )
        assert t.job.configs == (want,), t.key


@pytest.mark.parametrize("quick", [False, True])
def test_feasibility_and_scaling_configs_equal_the_set_string_derivation(d, quick):
    f, sc, q = d["feasibility"], d["scaling"], d["quick"]
    defn = plan.Definition.parse(d, quick)
    for t in plan.feasibility_tasks(defn):
        k = t.key
        h = 1.0 / k.rate_hz
        assert [c.controller.tau for c in t.job.configs] == list(k.taus)
        for tau, cfg in zip(k.taus, t.job.configs, strict=True):
            want = _from_strings(
                d["base"]["set"],
                f["set"],
                [f"plant.engine={f['engine']}"],
                [f"run.t_final={q['feasibility_t_final']}"] if quick else [],
                [
                    f"controller.law={k.law}",
                    f"controller.sample_time={h}",
                    f"plant.computation_delay_samples={k.compute_delay_samples}",
                    f"plant.timestep={min(h, 5e-4)}",
                    f"controller.tau={tau}",
                ],
            )
            assert cfg == want, k
    keys = [t.key for t in plan.scaling_tasks(defn)]
    hs = q["scaling_sample_times"] if quick else sc["sample_times"]
    assert keys == [plan.ScalingKey(law, h) for law in sc["laws"] for h in hs]
    for t in plan.scaling_tasks(defn):
        h = t.key.sample_time
        want = _from_strings(
            d["base"]["set"],
            sc["set"],
            [f"plant.engine={sc['engine']}"],
            [f"run.t_final={q['t_final']}"] if quick else [],
            [f"controller.law={t.key.law}", f"controller.sample_time={h}", f"plant.timestep={min(h, 5e-4)}"],
        )
        assert t.job.configs == (want,), t.key


def test_rig_variants_run_on_the_engine_their_config_names(d, quick_study):
    """The delay and low-rate variants run on [prediction.rig].engine, the MuJoCo one on MuJoCo, and the
    result's parameters report the engine each case ran on."""
    defn = plan.Definition.parse(d, quick=True)
    engines = {name: cfg.plant.engine for name, cfg in plan.rig_variants(defn)}
    assert engines.pop("mujoco_actuator_delay") == "mujoco"
    assert set(engines.values()) == {d["prediction"]["rig"]["engine"]}
    for c in quick_study["json"]["cases"]:
        if c["dynamics"].startswith("rig_prediction/"):
            want = "mujoco" if c["dynamics"].endswith("mujoco_actuator_delay") else d["prediction"]["rig"]["engine"]
            assert c["parameters"]["engine"] == want, c["dynamics"]


def test_linear_scan_points_are_the_factors_of_the_scanned_cases(d):
    defn = plan.Definition.parse(d, quick=True)
    lin = plan.linear_plan(defn)
    sign, sat, scan = plan.linear_tasks(defn, lin)
    assert (sign.key, sat.key) == (plan.LinearLawKey("sign"), plan.LinearLawKey("sat"))
    frac = d["prediction"]["linear"]["sat_fraction"]
    assert sat.job.eps == tuple(frac * p for p in lin.phi_star)
    factors = d["prediction"]["linear"]["bisection_factors"]
    assert [(p.case, p.factor) for p in scan.key.points] == [(i, f) for i in lin.scan_cases for f in factors]
    assert scan.job.lags == tuple(lin.cases[p.case].lag for p in scan.key.points)
    assert scan.job.eps == tuple(p.factor * lin.phi_star[p.case] for p in scan.key.points)


def test_report_prose_follows_the_definition(quick_study, d):
    r = quick_study["json"]
    text = markdown(plan.Definition.parse(d, True), r, 1.0)
    assert "over t >= 1.25 s of t_final = 2.5 s" in text  # min(2 s, t_final/2) of the quick run
    assert "h = 20 us" in text and "(phi = 0.3 phi*)" in text and "then 8 widths" in text
    changed = copy.deepcopy(d)
    changed["prediction"]["linear"]["sat_fraction"] = 0.35
    changed["prediction"]["refine_points"] = 6
    changed["prediction"]["rig"]["f_min_hz"] = 12.5
    changed["report"]["tv_tie"] = 0.02
    text = markdown(plan.Definition.parse(changed, True), r, 1.0)
    for phrase in ("(phi = 0.35 phi*)", "then 6 widths", "searched above 12.5 Hz", "a tie is within 2 %"):
        assert phrase in text, phrase


def test_report_prose_follows_the_result(quick_study, d):
    r = copy.deepcopy(quick_study["json"])
    for c in r["cases"]:
        if c["dynamics"].startswith("sec5_linear/"):
            c["parameters"]["sample_time"] = 5e-5
    assert "h = 50 us" in markdown(plan.Definition.parse(d, True), r, 1.0)


def test_a_plugin_joins_every_catalogue_effect_and_runs_without_a_sliding_variable(d):
    """--controller adds the class to each effect (law = the resolved spec, key = the name as given); its row
    has no sigma metrics (None) but the voltage's, and a status by the rule."""
    from udesmc.chatter.running import RigJob, case_metrics, classify, run_rig_job
    from udesmc.metrics import StatusRule

    spec = "experiments/controllers/pd.py:PD"
    plugins = {spec: str(Path(spec).resolve())}
    defn = plan.Definition.parse(d, True, plugins)
    tasks = [t for t in plan.catalogue_tasks(defn) if t.key.law == spec]
    assert [t.key.effect for t in tasks] == list(defn.effects)
    assert all(t.job.configs[0].controller.law == plugins[spec] and t.job.predict_above_hz is None for t in tasks)
    short = plan.with_t_final(tasks[0].job.configs[0], 0.5)
    row = run_rig_job(RigJob((short,)))[0]
    m = case_metrics(row, StatusRule(**d["classify"]))
    assert m["rms_sigma"] is None and m["chatter_amplitude_hf"] is None and m["tv_rate"] > 0
    assert classify(row, StatusRule(**d["classify"])) == "stable" and m["f_ch_hz"] is None


def test_report_states_the_claim_from_the_fronts_or_says_it_was_not_judged(quick_study, d):
    r = quick_study["json"]
    defn = plan.Definition.parse(d, True)
    assert "Not judged in this run" in markdown(defn, r, 1.0)
    fronts = {
        "effects": {
            "ideal": {"laws": {}, "dominance": [], "ties": [], "no_common_stable_range": [], "tie_floor_tv_u": 1.2}
        },
        "tie_band": 0.05,
        "summary_reference": {"rms_e_y": 0.5, "tv_u": 1e5},
    }
    text = markdown(defn, r, 1.0, fronts)
    assert "## The paper's chatter claim, from the trade-off fronts" in text and "| ideal |" in text
    assert "## Per effect at one tuning point (k = 5, tau = 1 ms, rho = 5 V, eps = 1.553e+06)" in text
