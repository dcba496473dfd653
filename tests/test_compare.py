"""``udesmc compare`` and its linear loop check.

A failure means the sampled loop matrix disagrees with the simulated sensor chain, the linear
verdicts on Quanser's LQR or on the SMC family's linear part changed, or compare.json lost a key
the comparison promises per controller and scenario.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from udesmc.cli import main
from udesmc.compare import linear
from udesmc.compare.report import write_report
from udesmc.compare.runner import run_compare
from udesmc.control.lqr import QUANSER_Q, lqr_gain
from udesmc.lti import zoh
from udesmc.reports import load_definition
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.sensors import SensorConfig, Sensors

REPO = Path(__file__).resolve().parents[1]
A, B = analytic.theta_alpha_model(RigParameters.paper())
K, _ = lqr_gain(A, B[:, 0], np.diag(QUANSER_Q), 1.0)


def test_loop_matrix_equals_the_simulated_plant_and_sensor_chain():
    """M^k X0 against stepping the ZOH plant, udesmc.sensors.Sensors (high-pass velocities) and u = -G y:
    the same states after 300 samples (rel. 1e-9), for the LQR and the SMC's linear gain."""
    h, fc = 2e-3, 23.8732
    x0 = np.array([0.1, -0.02, 0.0, 0.0])
    Phi, Gam = zoh(A, B[:, 0], h)
    for G in (K, linear.smc_linear_gain(RigParameters.paper())):
        sensors = Sensors(SensorConfig(velocity="highpass", highpass_cutoff_hz=fc), h, 1)
        sensors.reset(x0[None, :])
        M = linear.loop_matrix(A, B[:, 0], G, h, fc)
        X = np.concatenate([x0, sensors._xf[0, 0], sensors._xf[0, 1]])  # noqa: SLF001 - the filter's start
        x = x0.copy()
        for _ in range(300):
            y = sensors.measure(x[None, :])[0]
            x = Phi @ x + Gam * -(G @ y)
            X = M @ X
        np.testing.assert_allclose(X[:4], x, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("rate", [1000.0, 500.0])
@pytest.mark.parametrize("fc", [23.8732, 50.0])
def test_quanser_lqr_is_stable_through_the_high_pass_velocities_with_eigenvalue_0_99(rate, fc):
    """Nominal plant: largest closed-loop eigenvalue 0.99 in magnitude (0.985-0.9999) at 500 Hz and 1 kHz."""
    lam = linear.largest_eigenvalue(linear.loop_matrix(A, B[:, 0], K, 1 / rate, fc), 1 / rate)
    assert 0.985 < lam["abs"] < 0.9999


def test_smc_linear_part_is_destabilised_by_the_filter_not_by_sampling():
    """The SMC family's linear gain (u_eq + (1/tau) sigma/(s b), tau = 1 ms) at 1 kHz: stable with true
    velocities, unstable (|eig| > 1.02, at tens of Hz) through the 23.87 Hz filter; its velocity gains are
    more than 10x the LQR's."""
    G = linear.smc_linear_gain(RigParameters.paper())
    h = 1e-3
    assert linear.largest_eigenvalue(linear.loop_matrix(A, B[:, 0], G, h), h)["abs"] < 1.0
    lam = linear.largest_eigenvalue(linear.loop_matrix(A, B[:, 0], G, h, 23.8732), h)
    assert lam["abs"] > 1.02 and 20.0 < lam["hz"] < 60.0
    assert np.all(np.abs(G[2:]) > 10 * np.abs(K[2:]))


def _tiny_definition():
    d = copy.deepcopy(load_definition("compare"))
    fast = ["plant.engine=analytic", "plant.timestep=0.001", "run.t_final=1.0"]
    d["controllers"]["laws"] = ["lqr", "implicit_smc"]
    d["scenarios"] = {
        "paper": {**d["scenarios"]["paper"], "set": ["controller.sample_time=0.001", *fast]},
        "rig_1khz": {**d["scenarios"]["rig_1khz"], "set": d["scenarios"]["rig_1khz"]["set"] + fast},
    }
    d["sampling_alone"] = {"laws": ["sign"], "set": d["sampling_alone"]["set"] + fast[:1] + ["run.t_final=1.0"]}
    d["filter_probe"]["variants"] = {"chain": []}
    d["linear_check"]["rates_hz"] = [1000.0]
    d["estimators"] = {"rows": ["ude1+kalman"], "scenarios": ["rig_1khz"], "ablation": {}}
    return d


def test_compare_writes_every_promised_key_per_controller_and_scenario(tmp_path, monkeypatch):
    """A two-scenario, three-controller comparison (one a plugin) writes compare.json, compare.md and the
    figure; each controllers[name][scenario] holds status, model-following RMS (None for the LQR and the
    plugin, which track r), RMS(y - r), the step metrics, TV_u, E_HF, max |u|, the saturation fraction."""
    monkeypatch.chdir(REPO)
    res = run_compare(["experiments/controllers/pd.py:PD"], quick=False, workers=1, definition=_tiny_definition())
    paths = write_report(res, tmp_path / "cmp")
    assert sorted(p.name for p in paths) == [
        "compare.json",
        "compare.md",
        "compare_estimators.png",
        "compare_steps.png",
    ]
    data = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert set(data["controllers"]) == {"lqr", "implicit_smc", "experiments/controllers/pd.py:PD"}
    for name, per in data["controllers"].items():
        assert set(per) == {"paper", "rig_1khz"}
        for entry in per.values():
            assert {
                "status",
                "model_following_rms",
                "rms_y_minus_r",
                "step",
                "tv_u",
                "e_hf",
                "hf_rms_volts",
                "max_abs_u",
                "saturation_fraction",
            } <= set(entry)
            assert set(entry["step"]) == {"rise_time_s", "settling_time_s", "overshoot", "peak_abs_alpha"}
            assert entry["status"] in ("stable", "chatters", "diverges")
            assert (entry["model_following_rms"] is None) == (name != "implicit_smc")
    assert data["real_rig_check"] == {"rig_1khz": data["controllers"]["lqr"]["rig_1khz"]["status"]}
    assert data["sampling_alone"]["runs"]["sign"]["status"] == "chatters"
    md = (tmp_path / "cmp" / "compare.md").read_text()
    assert "## Sampling alone" in md and "## Real-rig check" in md and "compare_steps.png" in md
    row = data["estimators"]["runs"]["ude1+kalman"]["rig_1khz"]
    assert row["prediction"]["status"] in ("stable", "chatters", "unstable", "diverges")
    assert row["agrees"] == (row["prediction"]["status"] == row["status"])
    assert row["prediction"]["estimator"]["name"] == "kalman" and "## Laws behind an estimator" in md


@pytest.mark.parametrize("spec, needle", [("lqr", "'package.module:Class'"), ("nothere.py:X", "no file")])
def test_compare_bad_controller_is_one_line_with_exit_2(tmp_path, capsys, spec, needle):
    assert main(["compare", "--controller", spec, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and not (tmp_path / "o").exists()
