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


# --------------------------------------------------------------------------- README claims (pytest -m claims)
#: the README's own precision: a number printed as 1.06 means [1.055, 1.065), a range "21-23 Hz" [20.5, 23.5)
def _printed(value, low, high, unit: float = 1.0):
    """``value`` rounds to a number within the README's [low, high] printed at the precision ``unit``."""
    return low - unit / 2 <= value < high + unit / 2


SMC_FAMILY = ("sign", "sat", "ude1", "proposed", "implicit_smc")
RIG_SCENARIOS = ("rig_1khz", "rig_500hz")


def _rig_chain_definition():
    """experiments/compare.toml for the compare paragraph's claims: the rig's sensor chain at 1 kHz as shipped (the
    500 Hz chain: the full run's test), the filter probe's two variants the README names; the paper scenario (whose
    parameters the linear check reads) on the fast analytic plant at 1 kHz, and no sampling-alone runs: the README
    claims nothing about them. --quick runs 3 s (the metrics' window starts at 2 s): measured, the statuses, the
    4-9 V and the 43 Hz are those of the full run (4.0-8.0 V; 43.0 Hz), the cycle 23.4 Hz (21-23 Hz in the full
    run)."""
    d = copy.deepcopy(load_definition("compare"))
    d["quick"]["set"] = ["run.t_final=3.0"]
    fast = ["plant.engine=analytic", "controller.sample_time=0.001", "plant.timestep=0.001"]
    d["scenarios"] = {
        "paper": {**d["scenarios"]["paper"], "set": d["scenarios"]["paper"]["set"] + fast},
        "rig_1khz": d["scenarios"]["rig_1khz"],
    }
    d["sampling_alone"]["laws"] = []
    d["filter_probe"]["variants"] = {k: d["filter_probe"]["variants"][k] for k in ("cutoff_50hz", "true_velocities")}
    # the laws behind an estimator have claims of their own (tests/test_claims_estimation.py)
    d["estimators"].update(rows=[], scenarios=["paper", "rig_1khz"])
    d["estimators"]["ablation"].update(rows=[], scenarios=["rig_1khz"])
    return d


@pytest.fixture(scope="module")
def quick_rig_chain(tmp_path_factory):
    """`udesmc compare --quick` through the command line with the rig-chain definition (3 s runs).

    Its figures are not drawn: the tests of this fixture read compare.json only (test_compare_writes_every_promised_key
    checks the figure of a compare run). One worker process: the runs are the same (each run is deterministic and
    map_or_serial keeps their order), without a pool's start-up beside the suite's own workers."""
    import udesmc.compare.report as report
    import udesmc.compare.runner as runner

    out = tmp_path_factory.mktemp("compare_quick")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(runner, "load_definition", lambda name: _rig_chain_definition())
        mp.setattr(report, "_figure", lambda *args, **kwargs: None)
        assert main(["compare", "--quick", "--workers", "1", "--out", str(out)]) == 0
    return json.loads((out / "compare.json").read_text())


def _python_control_largest_eigenvalue(G, h, fc, damping):
    """|z|max of the sampled loop built with python-control (not udesmc.compare.linear): the ZOH plant with outputs
    theta and alpha, each differentiated by the Tustin high-pass wc^2 s/(s^2 + 2 zeta wc s + wc^2), u = -G y."""
    import control as ct
    from scipy.linalg import block_diag

    plant_d = ct.sample_system(ct.ss(A, B, np.eye(4)[:2], np.zeros((2, 1))), h, method="zoh")
    wc = 2 * np.pi * fc
    hp = ct.sample_system(ct.ss(ct.tf([wc * wc, 0.0], [1.0, 2 * damping * wc, wc * wc])), h, method="tustin")
    gp, gv = np.asarray(G[:2]), np.asarray(G[2:])
    law = ct.ss(  # [theta, alpha] -> G [theta, alpha, hp(theta), hp(alpha)], one filter per channel
        block_diag(hp.A, hp.A),
        block_diag(hp.B, hp.B),
        np.hstack([gv[0] * hp.C, gv[1] * hp.C]),
        (gp + gv * hp.D[0, 0]).reshape(1, 2),
        dt=h,
    )
    return float(np.max(np.abs(ct.feedback(plant_d, law, sign=-1).poles())))


@pytest.mark.claims
def test_quanser_lqr_is_stable_and_the_smc_family_oscillates_on_the_rig_chain_ude2_diverges_super_twisting_stable(
    quick_rig_chain,
):
    """README (compare): on the real rig's sensor chain at 1 kHz, Quanser's LQR is `stable`; sign, sat, ude1,
    proposed and implicit_smc oscillate (`chatters`, 4-9 V RMS above 20 Hz); ude2 diverges; super_twisting is
    stable. From `udesmc compare --quick` (the statuses do not depend on the run length; the 500 Hz chain, the
    frequency band and the LQR's dither: the full run, the slow test below)."""
    per = quick_rig_chain["controllers"]
    for scenario in ("rig_1khz",):
        assert per["lqr"][scenario]["status"] == "stable", scenario
        assert per["super_twisting"][scenario]["status"] == "stable", scenario
        assert per["ude2"][scenario]["status"] == "diverges", scenario
        for law in SMC_FAMILY:
            entry = per[law][scenario]
            assert entry["status"] == "chatters", (law, scenario)
            assert _printed(entry["hf_rms_volts"], 4.0, 9.0), (law, scenario, entry["hf_rms_volts"])
    assert quick_rig_chain["real_rig_check"] == {"rig_1khz": "stable"}


@pytest.mark.claims
def test_the_oscillation_follows_the_filter_43_hz_with_a_50_hz_cutoff_none_with_true_velocities(quick_rig_chain):
    """README (compare): the proposed law's oscillation moves to 43 Hz with a 50 Hz cutoff and is gone with true
    velocities (`stable`, no cycle frequency)."""
    variants = quick_rig_chain["filter_probe"]["variants"]
    assert variants["cutoff_50hz"]["status"] == "chatters"
    assert _printed(variants["cutoff_50hz"]["f_ch_hz"], 43, 43), variants["cutoff_50hz"]["f_ch_hz"]
    assert variants["true_velocities"]["status"] == "stable" and variants["true_velocities"]["f_ch_hz"] is None


@pytest.mark.claims
def test_the_smc_linear_part_is_unstable_through_the_filter_at_1_06_and_the_lqr_stable_at_0_995(quick_rig_chain):
    """README (compare): largest sampled-loop eigenvalue 1.06 at 1 kHz for the SMC family's linear part, 0.995 for
    the LQR (nominal plant, 23.87 Hz filter). Recomputed here from the report's gains with python-control's own
    discretisation and feedback (not udesmc.compare.linear), and compared with the report's rows (rel. 1e-9)."""
    lc = quick_rig_chain["linear_check"]
    want = {"smc_linear_part": 1.06, "lqr": 0.995}
    for law, printed in want.items():
        (row,) = [
            r
            for r in lc["rows"]
            if r["law"] == law and r["plant"] == "nominal" and r["rate_hz"] == 1000.0 and r["cutoff_hz"] == 23.8732
        ]
        ours = _python_control_largest_eigenvalue(np.array(lc["gains"][law]), 1e-3, 23.8732, lc["damping"])
        assert ours == pytest.approx(row["max_abs_eigenvalue"], rel=1e-9), law
        digits = 2 if law == "smc_linear_part" else 3
        assert round(ours, digits) == printed, (law, ours)


@pytest.fixture(scope="module")
def full_compare(tmp_path_factory):
    """The full `udesmc compare` (10 s runs, every scenario) through the command line."""
    out = tmp_path_factory.mktemp("compare_full")
    assert main(["compare", "--out", str(out)]) == 0
    return json.loads((out / "compare.json").read_text())


@pytest.mark.slow
@pytest.mark.claims
def test_full_compare_smc_family_oscillates_at_21_to_23_hz_and_the_lqr_dithers_27_mv(full_compare):
    """README (compare, "in the full run"): every status of the quick test, the SMC family's cycle at 21-23 Hz with
    4-9 V RMS above 20 Hz on both rig scenarios, the LQR's 27 mV RMS above 20 Hz (encoder dither), 43 Hz with a
    50 Hz cutoff, none with true velocities."""
    per = full_compare["controllers"]
    for scenario in RIG_SCENARIOS:
        assert per["lqr"][scenario]["status"] == "stable" and per["super_twisting"][scenario]["status"] == "stable"
        assert per["ude2"][scenario]["status"] == "diverges"
        assert _printed(1e3 * per["lqr"][scenario]["hf_rms_volts"], 27, 27), per["lqr"][scenario]["hf_rms_volts"]
        for law in SMC_FAMILY:
            entry = per[law][scenario]
            assert entry["status"] == "chatters", (law, scenario)
            assert _printed(entry["f_ch_hz"], 21, 23), (law, scenario, entry["f_ch_hz"])
            assert _printed(entry["hf_rms_volts"], 4.0, 9.0), (law, scenario, entry["hf_rms_volts"])
    variants = full_compare["filter_probe"]["variants"]
    assert _printed(variants["cutoff_50hz"]["f_ch_hz"], 43, 43) and variants["true_velocities"]["f_ch_hz"] is None
