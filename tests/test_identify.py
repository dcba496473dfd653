"""udesmc identify: the replay against the testbed's rig, the fit on clean, demo and messy records, the files."""

import json

import numpy as np
import pytest

from udesmc import cli
from udesmc.identify import data as datamod
from udesmc.identify import demo, runner, toml_out
from udesmc.identify import keys as keymod
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios

FILES = {
    "identify.json",
    "identify.md",
    "identify_train.png",
    "identify_validate.png",
    "identify.rrd",
    "calibrated.toml",
}


def _session(config, seconds):
    """The true trajectory of a lab session of ``config`` (LQR on the square wave, 500 Hz)."""
    traj = run_scenarios([cfgmod.apply_overrides(config, [f"run.t_final={seconds!r}"])]).trajectory
    return traj.t, traj.extra["voltage"][0], traj.x[0]


@pytest.fixture(scope="module")
def truth_session():
    return _session(demo.true_config(), 6.0)


def test_replay_of_the_true_rig_reproduces_the_testbed_run_to_round_off(truth_session):
    # two implementations: the testbed's closed loop (MujocoRig) and the toolbox's batched rollout of the windows
    t, v, x = truth_session
    rec = datamod.check_record(t, v, x[:, 0], x[:, 1], x[:, 2], x[:, 3], where="exact")
    problem = runner.setup(rec, demo.base_config(), demo.FIT, None, None, 1.0)
    rep = runner.replay_for(problem.config, problem.fit, rec, problem.smoothed, problem.train, problem.weights)
    true = demo.true_config()
    x_true = np.array([keymod.initial_value(true, k.key) for k in problem.fit]) / rep.scales
    score = runner.nrmse(rep.measured(), rep.predict(x_true))
    assert max(score.values()) < 1e-10, score


def test_data_made_by_the_base_model_calibrates_to_it_unchanged(tmp_path):
    base = demo.true_config()  # the base model is the rig that made the data; no noise, its velocity columns
    t, v, x = _session(base, 6.0)
    path = tmp_path / "clean.csv"
    header = "t,voltage,theta,alpha,theta_dot,alpha_dot"
    np.savetxt(path, np.column_stack([t, v, x]), delimiter=",", header=header, comments="")
    config = tmp_path / "base.toml"
    config.write_text(toml_out.dumps(base))
    out = tmp_path / "out"
    rc = cli.main(
        ["identify", str(path), "--config", str(config), "--out", str(out), *sum((["--fit", k] for k in demo.FIT), [])]
    )
    assert rc == 0
    doc = json.loads((out / "identify.json").read_text())
    for span in ("train", "validate"):
        assert max(doc["calibrated"][span]["nrmse"].values()) < 1e-3, doc["calibrated"]
    for name, entry in doc["parameters"].items():
        assert entry["value"] == pytest.approx(entry["initial"], rel=1e-3, abs=1e-6), name


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    assert cli.main(["identify", "--demo", "--out", str(out)]) == 0
    return out, json.loads((out / "identify.json").read_text())


def test_demo_recovers_every_identifiable_parameter_within_5_percent_with_the_truth_in_its_interval(demo_run):
    out, doc = demo_run
    assert {p.name for p in out.iterdir()} >= FILES
    identifiable = [e for e in doc["parameters"].values() if e["identifiable"]]
    assert len(identifiable) == len(demo.FIT)
    for e in identifiable:
        assert e["value"] == pytest.approx(e["truth"], rel=0.05), e
        assert e["low95"] <= e["truth"] <= e["high95"], e
    for span in ("train", "validate"):
        for c in ("theta", "alpha"):
            assert doc["calibrated"][span]["nrmse"][c] < 0.2 * doc["baseline"][span]["nrmse"][c]
    assert doc["truth"] and doc["window_s"] == 1.0 and doc["spans"]["train"] == [0.0, 5.0]
    assert len(doc["correlation"]["matrix"]) == len(demo.FIT)


def test_calibrated_toml_reads_back_as_the_calibrated_config_and_runs(demo_run, tmp_path):
    out, doc = demo_run
    config = cfgmod.load_toml(out / "calibrated.toml")
    for e in doc["parameters"].values():
        assert keymod.initial_value(config, e["key"]) == pytest.approx(e["value"], rel=1e-12)
    rc = cli.main(
        ["run", "--config", str(out / "calibrated.toml"), "--set", "run.t_final=0.5", "--out", str(tmp_path / "r")]
    )
    assert rc == 0


def test_validate_model_data_prints_the_baseline_nrmse_of_identify(tmp_path, capfd, truth_session):
    t, v, x = truth_session
    path = tmp_path / "rec.csv"
    np.savetxt(
        path, np.column_stack([t, v, x[:, 0], x[:, 1]]), delimiter=",", header="t,voltage,theta,alpha", comments=""
    )
    assert cli.main(["validate-model", "--data", str(path)]) == 0
    text = capfd.readouterr().out
    problem = runner.setup(datamod.read_csv(path), runner.default_base(), (), None, None, 1.0)
    score = runner.baseline(problem)
    for span in ("train", "validate"):
        assert f"baseline.{span}.nrmse  theta {score[span]['nrmse']['theta']:.4g}" in text


def test_the_default_fit_set_reports_the_torque_scale_as_not_determined(truth_session):
    t, v, x = truth_session
    rec = datamod.check_record(t, v, x[:, 0], x[:, 1], where="exact")
    problem = runner.setup(rec, demo.true_config(), (), None, None, 1.0)
    rep = runner.replay_for(problem.config, problem.fit, rec, problem.smoothed, problem.train, problem.weights)
    from mujoco import minimize

    x0 = rep.params.as_vector()
    r = rep.residuals(x0)
    jac, _ = minimize.jacobian_fd(rep.residuals, x0[:, None], r[:, None], 1e-6, 0, None)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    direction = dict(zip([k.name for k in problem.fit], vt[-1] / np.sign(vt[-1][2]), strict=False))
    assert s[-1] < 1e-4 * s[0]  # a direction the data do not see: all torques and inertias scaled together
    for name in ("spring_stiffness", "servo_inertia", "link_inertia", "input_gain", "coulomb_friction"):
        assert direction[name] > 0.05, direction
    assert abs(direction["actuator_delay"]) < 1e-3, direction


def test_a_messy_quarc_record_in_degrees_is_identified_with_its_offset(tmp_path, truth_session):
    # quantised (4096 counts), noisy, an alpha offset, a slow theta drift, friction and delay; QUARC headers
    t, v, x = truth_session
    rng = np.random.default_rng(3)
    q = 2 * np.pi / 4096
    theta = np.round((x[:, 0] + 0.002 * t + rng.normal(0, 2e-4, t.size)) / q) * q
    alpha = np.round((x[:, 1] + 0.01 + rng.normal(0, 2e-4, t.size)) / q) * q
    path = tmp_path / "quarc.csv"
    np.savetxt(
        path,
        np.column_stack([t, v, np.degrees(theta), np.degrees(alpha)]),
        delimiter=",",
        header="Time,Vm,Servo angle,Link angle",
        comments="",
    )
    base = tmp_path / "base.toml"
    base.write_text(toml_out.dumps(demo.base_config()))
    out = tmp_path / "out"
    fit = [*demo.FIT, "record.alpha_offset", "record.theta_drift"]
    argv = ["identify", str(path), "--config", str(base), "--units", "deg", "--train", "0:3", "--validate", "3:6"]
    argv += ["--columns", "t=Time,voltage=Vm,theta=Servo angle,alpha=Link angle", "--out", str(out)]
    assert cli.main([*argv, *sum((["--fit", k] for k in fit), [])]) == 0
    doc = json.loads((out / "identify.json").read_text())
    true = demo.true_config()
    truth = {keymod.FitKey(k, 0, 0, 1).name: keymod.initial_value(true, k) for k in demo.FIT} | {
        "alpha_offset": 0.01,
        "theta_drift": 0.002,
    }
    for name, e in doc["parameters"].items():
        assert e["identifiable"], name
        scale = 0.01 if name.endswith("_offset") else 0.002 if name.endswith("_drift") else abs(truth[name])
        tolerance = 0.6 if name.endswith("_drift") else 0.05
        assert abs(e["value"] - truth[name]) <= tolerance * scale, (name, e)
    # on this 3 s training span the friction (1.1 % low, +-0.6 % interval) and the drift (half the truth)
    # miss their intervals: docs/identification.md, "Limits"; the others are asserted
    for name in ("alpha_offset", "spring_stiffness", "input_gain", "servo_inertia"):
        e = doc["parameters"][name]
        assert e["low95"] <= truth[name] <= e["high95"], (name, e)
    for c in ("theta", "alpha"):
        assert doc["calibrated"]["validate"]["nrmse"][c] < 0.2 * doc["baseline"]["validate"]["nrmse"][c]
