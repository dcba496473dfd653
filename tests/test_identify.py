"""udesmc identify: the replay against the testbed's rig, the fit on clean, demo and messy records, the files."""

import json

import numpy as np
import pytest

from udesmc import cli
from udesmc.identify import data as datamod
from udesmc.identify import demo, runner, toml_out
from udesmc.identify import fit as fitmod
from udesmc.identify import keys as keymod
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios, true_parameters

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


@pytest.mark.claims
def test_data_made_by_the_base_model_calibrates_to_it_unchanged(tmp_path, truth_session):
    base = demo.true_config()  # the base model is the rig that made the data; no noise, its velocity columns
    t, v, x = truth_session  # the session of this same config, 6 s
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


@pytest.mark.claims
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


def test_the_issue_set_with_the_link_inertia_has_the_torque_scale_as_an_exact_null_direction(truth_session):
    # the issue's set (the default plus the link inertia) on exact data of the true rig: one singular value of the
    # Jacobian vanishes, along inertias, stiffness, gain, friction and total damping scaled together (the
    # derivation: docs/identification.md, "Identifiability"), and the report's check marks them not determined
    t, v, x = truth_session
    rec = datamod.check_record(t, v, x[:, 0], x[:, 1], x[:, 2], x[:, 3], where="exact")
    issue_set = [*keymod.DEFAULT_FIT, keymod.HELD]
    problem = runner.setup(rec, demo.true_config(), issue_set, None, None, 1.0)
    rep = runner.replay_for(problem.config, problem.fit, rec, problem.smoothed, problem.train, problem.weights)
    from mujoco import minimize

    x0 = rep.params.as_vector()
    r = rep.residuals(x0)
    jac, _ = minimize.jacobian_fd(rep.residuals, x0[:, None], r[:, None], 1e-6, 0, None)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    names = [k.name for k in problem.fit]
    values = x0 * rep.scales
    relative = vt[-1] * rep.scales / values  # d(value)/value along the null direction
    relative = dict(zip(names, relative / relative[names.index("servo_inertia")], strict=True))
    assert s[-1] < 1e-6 * s[0], s  # the next smallest is far above: only one direction is lost
    assert s[-2] > 1e-4 * s[0], s
    for name in ("spring_stiffness", "servo_inertia", "link_inertia", "input_gain", "coulomb_friction"):
        assert relative[name] == pytest.approx(1.0, abs=1e-3), relative
    p = true_parameters(demo.true_config())
    assert relative["viscous_damping"] == pytest.approx(1 + p.back_emf_damping / p.viscous_damping, rel=1e-3)
    assert abs(relative["actuator_delay"]) < 1e-4, relative
    fit = fitmod.FitResult(x0, x0, jac, r, {})
    iv = fitmod.intervals(fit, (problem.train.count, problem.train.length, 2), rep.scales, rep.toolbox)
    flagged = {
        n for n, h in zip(names, iv["relative_half_width"], strict=True) if not h <= fitmod.IDENTIFIABLE_HALF_WIDTH
    }
    assert flagged == {
        "spring_stiffness",
        "viscous_damping",
        "servo_inertia",
        "link_inertia",
        "coulomb_friction",
        "input_gain",
    }, flagged


def test_the_default_fit_set_is_the_issue_set_without_the_link_inertia_and_the_help_says_so(capsys):
    assert keymod.HELD == "plant.parameters.link_inertia" and keymod.HELD not in keymod.DEFAULT_FIT
    assert demo.FIT == keymod.DEFAULT_FIT
    with pytest.raises(SystemExit):
        cli.main(["identify", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(key in text for key in keymod.DEFAULT_FIT), text
    assert "link inertia (plant.parameters.link_inertia) is held" in text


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
        tolerance = 0.2 if name.endswith("_drift") else 0.02
        assert abs(e["value"] - truth[name]) <= tolerance * scale, (name, e)
    # every truth inside its interval on this record. With the 2 % above, a pin of noise seed 3, not a coverage
    # claim: 8 honest 95 % intervals all hold the truth on about 2 records of 3 (0.95^8). Seeds 1-5 of this
    # record, 2026-12-20: 1 and 3 pass; on 2 the Coulomb friction's interval starts at 0.030012 (truth 0.03), on 5
    # the input gain's at 0.90033 (truth 0.9), and on 4 the delay's estimate is 2.25 % off. The coverage (95.0 %
    # of 80 intervals over 10 seeds of this kind of record) is benchmarks/identify_coverage.py's
    # (docs/identification.md, "Intervals and their coverage"). With the starts taken from the data, the
    # friction and the drift missed theirs on this record.
    for name, e in doc["parameters"].items():
        assert e["low95"] <= truth[name] <= e["high95"], (name, e)
    for c in ("theta", "alpha"):
        assert doc["calibrated"]["validate"]["nrmse"][c] < 0.2 * doc["baseline"]["validate"]["nrmse"][c]


def test_identify_rrd_shows_measured_against_both_models_window_by_window_in_named_views(demo_run):
    from udesmc import recording
    from udesmc.recording import read_recording_summary, read_scalars

    out, doc = demo_run
    logged = read_recording_summary(out / "identify.rrd")
    keys = [f"identify/{a}/{m}" for a in ("theta", "alpha") for m in ("measured", "baseline", "calibrated")]
    keys += [f"identify/{a}_error/{m}" for a in ("theta", "alpha") for m in ("baseline", "calibrated")]
    keys += ["identify/voltage", "identify/window"]
    assert set(logged) == {*keys, "about"}, logged
    plan = recording.view_plan(keys)
    assert sorted(k for v in plan for k in v.keys) == sorted(keys)  # every entity in exactly one view
    assert all(v.group.startswith("identify_") for v in plan), plan
    assert [v.name for v in plan][:2] == ["θ: measured, baseline and calibrated model (rad)", "θ error, baseline (rad)"]
    # the file's curves are the report's: the calibrated theta's NRMSE over each span's windows, recomputed
    t, measured = read_scalars(out / "identify.rrd", "identify/theta/measured")
    _, error = read_scalars(out / "identify.rrd", "identify/theta_error/calibrated")
    record = demo.record()
    np.testing.assert_allclose(t, record.t, rtol=0, atol=1e-9)  # the timeline holds nanoseconds
    np.testing.assert_array_equal(measured, record.theta)
    for span, (a, b) in (("train", doc["spans"]["train"]), ("validate", doc["spans"]["validate"])):
        rows = np.isfinite(error) & (error != 0) & (t >= a) & (t <= b)  # residual samples (0 at each window's start)
        nrmse = np.sqrt(np.mean(error[rows] ** 2)) / measured[rows].std()
        assert nrmse == pytest.approx(doc["calibrated"][span]["nrmse"]["theta"], rel=1e-9)
