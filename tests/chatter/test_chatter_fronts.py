"""The trade-off fronts (udesmc.chatter.fronts, fronts_analysis, fronts_report).

The analysis is checked on hand-made points whose Pareto sets, fronts, dominance and
hypervolumes are worked out by hand below; the plan's configurations against the same
configurations built from "key=value" strings; one small fronts run (two effects, three laws,
a user's plugin, 0.6 s runs) checks the files, the JSON layout and the batching.
"""

import copy
import json
import math
import textwrap

import numpy as np
import pytest

from udesmc import metrics
from udesmc.chatter import fronts, fronts_analysis, plan
from udesmc.chatter.fronts_report import claim_lines, verdict
from udesmc.chatter.study import run_chatter
from udesmc.errors import ConfigError
from udesmc.estimation import split_law
from udesmc.testbed.config import TestbedConfig, apply_overrides
from udesmc.testbed.scenario import run_scenarios


def P(x, y, status="stable"):
    return fronts_analysis.FrontPoint(x, y, status)


# ---------------------------------------------------------------- analysis on hand-made points
def test_pareto_keeps_the_points_no_other_beats_and_ignores_diverging_ones():
    pts = [
        P(1.0, 10.0),
        P(2.0, 5.0),
        P(3.0, 6.0, "chatters"),
        P(0.5, 1.0, "diverges"),
        P(2.0, 5.0),
        P(4.0, 1.0, "chatters"),
    ]
    # 2 is beaten by 1 (and 4); 3 diverges; 1 and its duplicate 4 do not beat each other; 5 is the least chatter
    assert fronts_analysis.pareto_indices(pts) == [0, 1, 4, 5]


def test_front_is_the_least_chatter_at_or_below_an_accuracy():
    pts = [P(1.0, 10.0), P(2.0, 5.0), P(3.0, 6.0, "chatters"), P(0.5, 1.0, "diverges")]
    assert fronts_analysis.front_value(pts, 0.9) == math.inf  # below the best non-diverging accuracy
    assert fronts_analysis.front_value(pts, 1.0) == 10.0
    assert fronts_analysis.front_value(pts, 2.5) == 5.0
    assert fronts_analysis.front_value(pts, 100.0) == 5.0  # constant beyond the last point


def test_dominance_over_the_common_stable_range_with_a_tie_band():
    b = [P(1.0, 10.0), P(2.0, 8.0), P(4.0, 6.0)]
    below = [P(1.0, 9.0), P(2.0, 7.0), P(3.0, 4.0)]  # nowhere above b on [1, 3], below by > 5 % at 1
    assert fronts_analysis.dominates(below, b) is True and fronts_analysis.dominates(b, below) is False
    equal = [P(1.0, 10.0), P(2.0, 8.0), P(4.0, 6.0)]
    assert fronts_analysis.dominates(equal, b, 0.05) is False and fronts_analysis.dominates(b, equal, 0.05) is False
    crossing = [P(1.0, 12.0), P(2.0, 4.0)]  # above b at 1, below at 2
    assert (
        fronts_analysis.dominates(crossing, b, 0.05) is False and fronts_analysis.dominates(b, crossing, 0.05) is False
    )
    # 3 % above at x = 1 and 40 % below from x = 2: dominance within a 5 % band, not without one
    nearly = [P(1.0, 10.3), P(2.0, 4.8)]
    assert fronts_analysis.dominates(nearly, b, 0.05) is True and fronts_analysis.dominates(nearly, b, 0.0) is False
    # disjoint stable ranges: no verdict either way
    far = [P(10.0, 1.0), P(20.0, 0.5)]
    assert fronts_analysis.dominates(far, b) is None and fronts_analysis.dominates(b, far) is None


def test_an_absolute_floor_turns_small_differences_at_low_chatter_into_ties():
    """1.3 against 1.2 V/s is 8 % apart (beyond a 5 % band) but below a 1.3 V/s floor: a tie, not dominance."""
    a, b = [P(1.0, 1.2), P(2.0, 1.2)], [P(1.0, 1.3), P(2.0, 1.3)]
    assert fronts_analysis.dominates(a, b, 0.05) is True
    assert (
        fronts_analysis.dominates(a, b, 0.05, floor=1.3) is False
        and fronts_analysis.dominates(b, a, 0.05, floor=1.3) is False
    )
    assert fronts_analysis.analyse_effect({"a": a, "b": b}, 0.05, 10.0, 1e3, floor=1.3)["ties"] == [["a", "b"]]
    # a real chatter difference (100 against 10 V/s) is dominance with or without the floor
    c = [P(1.0, 100.0), P(2.0, 100.0)]
    assert fronts_analysis.dominates(a, c, 0.05, floor=1.3) is True


def test_disturbance_floor_is_the_tv_of_d_over_the_window():
    """d = 2 sin t over [2, 6] s: (2/4) (int_2^{3 pi/2} -cos t dt + int_{3 pi/2}^6 cos t dt) = 1.315 V/s."""
    cfg = apply_overrides(TestbedConfig(), ["run.t_final=6.0"])
    want = 0.5 * ((-math.sin(1.5 * math.pi) + math.sin(2.0)) + (math.sin(6.0) - math.sin(1.5 * math.pi)))
    assert fronts.disturbance_tv(cfg) == pytest.approx(want, rel=1e-6) == pytest.approx(1.315, abs=1e-3)


def test_dominance_range_is_set_by_stable_points_only():
    """A chattering point of B at an accuracy A's stable points do not reach leaves the range [1, 2]."""
    a = [P(1.0, 5.0), P(2.0, 4.0)]
    b = [P(0.1, 0.5, "chatters"), P(1.0, 6.0), P(2.0, 6.0)]
    assert fronts_analysis.stable_range(b) == (1.0, 2.0)
    # B's chattering point lies below A's front on [1, 2] (F_B = 0.5 there): B dominates, by its front
    assert fronts_analysis.dominates(b, a) is True and fronts_analysis.dominates(a, b) is False
    b_stable_only = [P(1.0, 6.0), P(2.0, 6.0)]
    assert fronts_analysis.dominates(a, b_stable_only) is True


def test_summary_is_the_hypervolume_in_log_axes():
    ref = (1.0, 1000.0)
    # one point (0.01, 10): width log10(1/0.01) = 2 decades, height log10(1000/10) = 2 decades
    assert fronts_analysis.summary([P(0.01, 10.0)], *ref) == pytest.approx(4.0)
    # (0.01, 100) then (0.1, 10): 1 x 1 + 1 x 2 = 3; a diverging point and one beyond x_ref add nothing
    pts = [P(0.01, 100.0), P(0.1, 10.0), P(0.001, 1.0, "diverges"), P(2.0, 1.0)]
    assert fronts_analysis.summary(pts, *ref) == pytest.approx(3.0)
    # chatter above the reference level adds nothing; no eligible point: no summary
    assert fronts_analysis.summary([P(0.01, 1e4)], *ref) == 0.0
    assert fronts_analysis.summary([P(0.01, 1.0, "diverges")], *ref) is None
    # better accuracy at equal chatter, or less chatter at equal accuracy, gives a larger summary
    assert (
        fronts_analysis.summary([P(0.001, 10.0)], *ref)
        > fronts_analysis.summary([P(0.01, 10.0)], *ref)
        > fronts_analysis.summary([P(0.01, 20.0)], *ref)
    )


def test_analyse_effect_lists_dominance_ties_and_pairs_without_overlap():
    laws = {
        "a": [P(1.0, 5.0), P(2.0, 4.0)],
        "b": [P(1.0, 6.0), P(2.0, 6.0)],
        "c": [P(1.0, 6.1), P(2.0, 6.1)],
        "d": [P(50.0, 1.0)],
        "e": [P(1.0, 1.0, "diverges")],
    }
    an = fronts_analysis.analyse_effect(laws, 0.05, 100.0, 1e3)
    assert an["dominance"] == [["a", "b"], ["a", "c"]]
    assert an["ties"] == [["b", "c"]]
    assert ["a", "d"] in an["no_common_stable_range"] and ["a", "e"] in an["no_common_stable_range"]
    assert an["laws"]["e"]["summary"] is None and an["laws"]["e"]["pareto"] == []


def test_claim_counts_follow_the_verdicts():
    def effect(prop, sat, ude1):
        return {
            "laws": {
                name: {"points": pts, "summary": 1.0, "stable_range_rms_e_y": rng}
                for name, (pts, rng) in (("proposed", prop), ("sat", sat), ("ude1", ude1), ("sign", sat))
            },
            "dominance": [["proposed", "sat"]],
            "ties": [["proposed", "ude1"]],
            "no_common_stable_range": [],
        }

    p = {"knobs": {}, "status": "stable", "rms_e_y": 0.01, "tv_u": 1.0, "fraction_outside_layer": 0.0}
    q = {**p, "status": "chatters", "fraction_outside_layer": 0.4}
    e = effect(([p, q], [0.01, 0.01]), ([p], [0.01, 0.01]), ([p], [0.01, 0.01]))
    r = {
        "effects": {"x": e, "y": copy.deepcopy(e)},
        "tie_band": 0.05,
        "summary_reference": {"rms_e_y": 0.5, "tv_u": 1e5},
    }
    r["effects"]["y"]["dominance"] = []
    assert verdict(e, "proposed", "sat") == "proposed dominates"
    assert verdict(r["effects"]["y"], "proposed", "sat") == "fronts cross"
    text = claim_lines(r)[0]
    assert "dominates sat's on 1, sat's dominates on 0, they tie on 0, cross on 1" in text
    assert "ties the first-order UDE's on 2 of 2" in text
    assert "the run is stable 0, chatters 2 and diverges 0 times" in text


# ---------------------------------------------------------------- plan
@pytest.mark.parametrize("quick", [False, True])
def test_front_configs_equal_the_set_string_derivation_and_each_law_is_one_batch(quick):
    d = plan.load_chatter_definition()
    defn = plan.Definition.parse(d, quick)
    rule = metrics.StatusRule(**d["classify"])
    jobs = fronts.front_jobs(defn, {}, rule)
    extra = d["fronts"]["extra_effects"]
    t_final = [f"run.t_final={d['quick']['t_final']}"] if quick else []
    need = 5 if quick else 7
    for job in jobs:
        eff = d["effects"][job.effect]["set"] if job.effect in d["effects"] else extra[job.effect]["set"]
        assert len(job.knobs) >= need, (job.effect, job.law)
        assert job.mode == ("sweep" if job.law in ("lqr", "super_twisting") else "batch")
        spec = d["fronts"]["knobs"][job.law]
        law, estimator = split_law(spec.get("law", job.law))
        law_sets = [
            f"controller.law={law}",
            *([f"controller.estimator={estimator}"] if estimator != "measured" else []),
        ]
        for k in job.knobs:
            knob = [
                f"controller.{key}={v!r}" if key in fronts.PER_RUN_KNOBS else f"controller.options.{key}={v!r}"
                for key, v in k.items()
                if key != "eps_factor"
            ]
            want = apply_overrides(
                TestbedConfig(), [*d["base"]["set"], *eff, *t_final, *law_sets, *spec.get("set", []), *knob]
            )
            assert fronts.point_config(job.base, k) == want, (job.effect, job.law, k)
        cfgs = fronts.batch_configs(job, range(len(job.knobs)))
        assert len(cfgs) == len(job.knobs)
        if job.mode == "sweep":  # one config: the sweep class with the list option
            key = next(iter(job.knobs[0]))
            assert cfgs[0].controller.options[f"{key}_per_run"] == [k[key] for k in job.knobs]
    pairs = {(j.effect, j.law) for j in jobs}
    runs_on = {law: spec.get("effects", d["fronts"]["effects"]) for law, spec in d["fronts"]["knobs"].items()}
    assert len(pairs) == len(jobs) == sum(len(effects) for effects in runs_on.values())
    assert runs_on["proposed+kalman"] == ["realistic_1khz"]  # the estimator variants on the rig-like effect
    assert len(d["fronts"]["effects"]) >= 6 and len(d["fronts"]["knobs"]) >= 5


@pytest.mark.parametrize("law,key,values", [("lqr", "R", [1.0, 0.05]), ("super_twisting", "L", [3.0, 300.0])])
def test_sweep_batch_equals_the_built_in_law_run_alone_at_each_value(law, key, values):
    """The lockstep sweep class gives each run the built-in law's command history (0.3 s, analytic plant)."""
    base = apply_overrides(
        TestbedConfig(),
        [
            "plant.engine=analytic",
            "controller.sample_time=0.001",
            "plant.timestep=0.0005",
            "run.t_final=0.3",
            f"controller.law={law}",
        ],
    )
    job = fronts.FrontJob("x", law, base, tuple({key: v} for v in values), "sweep", "r", metrics.StatusRule())
    batch = run_scenarios(fronts.batch_configs(job, range(len(values)))).trajectory
    for i, v in enumerate(values):
        alone = run_scenarios([fronts.point_config(base, {key: v})]).trajectory
        np.testing.assert_allclose(batch.u[i], alone.u[0], rtol=1e-12, atol=1e-12)


def test_bad_plugin_spec_or_effect_name_is_one_clear_config_error():
    with pytest.raises(ConfigError, match="--controller = 'sat' is not allowed"):
        fronts.check_plugins(["sat"])
    d = copy.deepcopy(plan.load_chatter_definition())
    d["fronts"]["effects"] = ["ideal", "nonsense"]
    with pytest.raises(ConfigError, match="fronts.effects: 'nonsense'"):
        fronts.front_effects(plan.Definition.parse(d, True))


# ---------------------------------------------------------------- one small run
PLUGIN = textwrap.dedent('''
    import numpy as np

    class Gain:
        """u = kp (r - theta) - kd theta' (a plugin with a declared fronts knob)."""
        fronts_knob = {"option": "kp", "values": [2.0, 4.0, 8.0]}

        def __init__(self, ctx):
            self.sample_time, self.reference = ctx.sample_time, ctx.reference
            self.kp, self.kd = float(ctx.options.get("kp", 4.0)), 0.2
            self.signals = {}

        def reset(self):
            pass

        def step(self, t, y):
            return self.kp * (self.reference(t) - y[:, 0]) - self.kd * y[:, 2]
''')


@pytest.fixture(scope="module")
def small_fronts(tmp_path_factory):
    """Two effects (ideal, 500 Hz), sign / proposed / lqr and a plugin, 0.6 s runs (about 4 s)."""
    tmp = tmp_path_factory.mktemp("fronts")
    (tmp / "gain.py").write_text(PLUGIN)
    d = copy.deepcopy(plan.load_chatter_definition())
    d["quick"]["t_final"] = 0.6
    d["fronts"]["effects"] = ["ideal", "zoh_500hz"]
    k = d["fronts"]["knobs"]
    d["fronts"]["knobs"] = {
        "sign": {**k["sign"], "quick": [0.5, 3.0, 5.0]},
        "proposed": {**k["proposed"], "quick_factors": [0.3, 1.0], "quick_taus": [0.001, 0.01]},
        "lqr": {**k["lqr"], "quick": [1.0, 0.1]},
    }
    spec = f"{tmp / 'gain.py'}:Gain"
    paths = run_chatter(out=tmp / "out", quick=True, workers=1, controllers=[spec], parts=("fronts",), definition=d)
    return {"paths": paths, "json": json.loads((tmp / "out" / "fronts.json").read_text()), "spec": spec}


def test_small_fronts_run_writes_json_markdown_and_one_figure_per_effect(small_fronts):
    assert sorted(p.name for p in small_fronts["paths"]) == [
        "fronts.json",
        "fronts.md",
        "fronts_ideal.png",
        "fronts_zoh_500hz.png",
    ]


def test_fronts_json_layout_points_pareto_summary_dominance(small_fronts):
    r = small_fronts["json"]
    spec = small_fronts["spec"]
    assert list(r["effects"]) == ["ideal", "zoh_500hz"] and r["laws"] == ["sign", "proposed", "lqr", spec]
    for e in r["effects"].values():
        assert set(e["laws"]) == set(r["laws"])
        for pair in e["dominance"]:
            assert len(pair) == 2 and set(pair) <= set(r["laws"])
        for L in e["laws"].values():
            assert {"points", "pareto", "summary"} <= set(L)
            for p in L["points"]:
                assert set(fronts.POINT_KEYS) <= set(p)
                assert p["status"] in ("stable", "chatters", "diverges")
            assert all(0 <= i < len(L["points"]) and L["points"][i]["status"] != "diverges" for i in L["pareto"])
        assert [p["knobs"] for p in e["laws"]["sign"]["points"]] == [{"rho": 0.5}, {"rho": 3.0}, {"rho": 5.0}]
        assert [p["knobs"] for p in e["laws"][spec]["points"]] == [{"kp": 2.0}, {"kp": 4.0}, {"kp": 8.0}]
        assert e["laws"][spec]["e_y_target"] == "r" and e["laws"]["proposed"]["e_y_target"] == "y_m"
        assert len(e["laws"]["proposed"]["points"]) == 4
        # the sign law's relay acts in every sample; the LQR has no switching branch
        assert all(p["fraction_outside_layer"] == 1.0 for p in e["laws"]["sign"]["points"] if p["rms_e_y"] is not None)
        assert all(p["fraction_outside_layer"] == 0.0 for p in e["laws"]["lqr"]["points"])


def test_fronts_markdown_states_the_claim_and_every_effect(small_fronts, tmp_path):
    text = next(p for p in small_fronts["paths"] if p.name == "fronts.md").read_text()
    assert "## The paper's claim" in text and "## ideal" in text and "## zoh_500hz" in text
    assert "![ideal](fronts_ideal.png)" in text
