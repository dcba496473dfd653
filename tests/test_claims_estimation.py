"""The README's claims about the laws behind an estimator, made from runs of `udesmc compare`'s scenarios.

Each test runs the row as `udesmc compare` runs it (the `[estimators]` rows of experiments/compare.toml on the
MuJoCo rig, 10 s, the estimator at its defaults) and checks the README's sentence against it.
"""

import numpy as np
import pytest

from udesmc import metrics
from udesmc.compare.estimator_check import agrees, predict_row
from udesmc.compare.estimators import row_config
from udesmc.reports import load_definition
from udesmc.testbed.scenario import response_metrics, run_scenarios

pytestmark = pytest.mark.claims

DEFINITION = load_definition("compare")
RULE = metrics.StatusRule(**DEFINITION["status"])


def _run(law: str, estimator: str, scenario: str):
    cfg = row_config(DEFINITION, scenario, law, estimator, quick=False)
    res = run_scenarios([cfg])
    r = response_metrics(res.trajectory, cfg, RULE)[0]
    m = res.metrics[0]
    return cfg, {
        "status": r["status"],
        "rms": m["tracking_rms"]["x1"],
        "saturated": m["saturation_fraction"],
        "hf": r["hf_rms_volts"],
    }


@pytest.mark.parametrize("scenario", ["rig_1khz", "rig_500hz"])
@pytest.mark.parametrize("law", ["proposed", "ude1"])
def test_behind_the_kalman_filter_the_paper_laws_are_stable_and_accurate_on_the_rig_chain(law, scenario):
    """README: behind the Kalman filter the proposed law and the UDE are stable on the rig's chain at 1 kHz and
    500 Hz with RMS(y - y_m) <= 0.03 rad, at most 5 % of samples saturated and at most 0.1 V RMS above 20 Hz,
    and the linear check predicts it."""
    cfg, run = _run(law, "kalman", scenario)
    assert run["status"] == "stable"
    assert run["rms"] <= 0.03
    assert run["saturated"] <= 0.05
    assert run["hf"] <= 0.1
    assert agrees(predict_row(cfg, RULE)["status"], run["status"])


def test_behind_the_eso_on_y_the_ude_is_stable_but_misses_the_tracking_spec_as_the_linear_check_predicts():
    """README: the ESO on y (the rule's bandwidth) keeps the UDE stable on the 1 kHz chain but its tracking error
    exceeds 0.03 rad, and the linear check's predicted RMS(y - y_m) is as large (within a factor of 2)."""
    cfg, run = _run("ude1", "eso", "rig_1khz")
    pred = predict_row(cfg, RULE)
    assert run["status"] == "stable" and pred["status"] == "stable"
    assert run["rms"] > 0.03
    assert 0.5 <= pred["rms_y_minus_ym"] / run["rms"] <= 2.0
    assert np.isfinite(pred["max_abs_eigenvalue"]) and pred["max_abs_eigenvalue"] < 1.0


def test_behind_the_kalman_filter_the_proposed_law_meets_the_monte_carlo_spec_on_sampled_plants():
    """README: over plants of the 40 % uncertainty set on the 1 kHz chain the proposed law behind the Kalman
    filter meets the Monte Carlo specification (RMS(y - y_m) <= 0.025 rad, <= 5 % saturated) on every plant,
    none diverging (4 plants here; `udesmc montecarlo --n 64` in the README)."""
    from udesmc.scale.montecarlo import run_montecarlo
    from udesmc.testbed import config as cfgmod

    base = cfgmod.apply_overrides(cfgmod.TestbedConfig(), DEFINITION["scenarios"]["rig_1khz"]["set"])
    res = run_montecarlo(n=4, seed=0, controllers=("proposed+kalman",), base=base, workers=1)
    c = res["controllers"]["proposed+kalman"]
    assert c["diverged"] == 0
    assert c["fraction_meeting_spec"] == 1.0
