"""The closed-loop testbed: MuJoCo against the analytic plant, the delay buffer, sample-time
and batching rules, divergence, and the recording of ``udesmc run`` read back through
``rerun.chunk.RrdReader``.

Short runs: 0.5-1 s at controller sample time = physics step = 2e-4 s.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from udesmc.errors import ConfigError, SimulationDiverged
from udesmc.plants.rig import AnalyticRig
from udesmc.recording import read_recording_summary
from udesmc.reports import jsonable
from udesmc.simulation.loop import COMMAND_LIMIT, STATE_LIMIT
from udesmc.simulation.rig import simulate_rig
from udesmc.testbed import config as cfgmod
from udesmc.testbed.run import run
from udesmc.testbed.scenario import build, run_scenarios

H = 2e-4
SHORT = ["run.t_final=1", f"controller.sample_time={H}", f"plant.timestep={H}"]
SERIES = [
    "tracking/y",
    "tracking/y_m",
    "tracking/r",
    "tracking/error",
    "angles/theta",
    "angles/alpha",
    "control/voltage",
    "control/u_eq",
    "control/u_n",
    "sliding/sigma",
    "estimator/e_hat",
    "estimator/e_true",
    "estimator/error",
    "disturbance/d",
]
SCENE = ["rig/chassis", "rig/link", "rig/springs"]


def config(*sets):
    return cfgmod.apply_overrides(cfgmod.TestbedConfig(), [*SHORT, *sets])


# --------------------------------------------------------------------------- MuJoCo vs analytic
@pytest.fixture(scope="module", params=["proposed", "sat"])
def both_plants(request):
    """The Sec. 6 scenario (40 % uncertainty, d = 2 sin t) with every extra effect off:
    no voltage limit, ideal sensors, linear spring, no delay; 1 s."""
    c = config("plant.voltage_limit=0", f"controller.law={request.param}")
    assert c.sensors.ideal and c.plant.spring == "linear" and c.plant.friction == "none"
    return request.param, run_scenarios([c], engine="mujoco"), run_scenarios([c], engine="analytic")


def test_mujoco_closed_loop_matches_the_analytic_plant(both_plants):
    """Same controller, same scenario: tracking error z - z_m and voltage agree within 1e-7
    relative to their peak. Measured about 4e-11 (x4) and 7e-14 (V): RK4 at 2e-4 s on a
    linear plant against the exact ZOH solution; 1e-7 leaves three decades of margin for
    round-off and integrator changes while a modelling difference (a gain, a sign, a missing
    damping term) shows at 1e-3 or more. A failure means the MJCF rig is not eq. (41)
    with the true parameters, or the loop treats the two plants differently."""
    law, mj, an = both_plants
    e_mj = mj.trajectory.extra["z"] - mj.trajectory.extra["z_m"]
    e_an = an.trajectory.extra["z"] - an.trajectory.extra["z_m"]
    for j in range(4):
        peak = np.abs(e_an[..., j]).max()
        assert peak > 0, "the scenario must produce a tracking error"
        assert np.abs(e_mj[..., j] - e_an[..., j]).max() <= 1e-7 * peak, f"x{j + 1} ({law})"
    v_mj, v_an = mj.trajectory.extra["voltage"], an.trajectory.extra["voltage"]
    assert np.abs(v_mj - v_an).max() <= 1e-7 * np.abs(v_an).max()
    for key in ("x1", "x2", "x3", "x4"):
        assert mj.metrics[0]["tracking_rms"][key] == pytest.approx(an.metrics[0]["tracking_rms"][key], rel=1e-7)


def test_analytic_plant_step_is_the_exact_zoh_solution(both_plants):
    """One-step residual of the analytic plant inside the loop: x_{k+1} = Phi x_k + Gamma (V_k + d_k)
    with Phi, Gamma from expm of the true eq. (41) (1e-10 relative)."""
    from scipy import linalg

    from udesmc.rig import analytic
    from udesmc.testbed.scenario import true_parameters

    law, _, an = both_plants
    A, B = analytic.theta_alpha_model(true_parameters(an.configs[0]))
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A * H, B[:, 0] * H
    E = linalg.expm(M)
    x = an.trajectory.x[0]
    v = an.trajectory.extra["voltage"][0] + an.trajectory.disturbance[0]
    pred = x[:-1] @ E[:4, :4].T + v[:-1, None] * E[:4, 4]
    np.testing.assert_allclose(pred, x[1:], rtol=0, atol=1e-10 * np.abs(x).max())


# --------------------------------------------------------------------------- delay buffer
class SpyRig(AnalyticRig):
    """AnalyticRig that records the voltage of every physics step."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.applied = []

    def step(self, voltage, disturbance):
        self.applied.append(np.array(voltage))
        super().step(voltage, disturbance)


@pytest.mark.parametrize("n", [0, 1, 3])
def test_computation_delay_shifts_the_applied_voltage_by_exactly_n_samples(n):
    """plant.computation_delay_samples = n: the plant receives at sample k the voltage computed
    at sample k - n, and 0 V before (bit for bit); Trajectory's "voltage" says the same."""
    c = config(
        "plant.engine=analytic", "plant.voltage_limit=0", "run.t_final=0.1", f"plant.computation_delay_samples={n}"
    )
    parts = build([c])
    spy = SpyRig(parts.plant.params, parts.plant.timestep, None)
    tr = simulate_rig(
        spy,
        parts.controller,
        parts.sensors,
        parts.disturbance,
        c.run.t_final,
        nominal=parts.design.nominal,
        reference_model=parts.reference_model,
        delay_samples=n,
    )
    applied = np.array(spy.applied)[:, 0]
    u = tr.u[0]
    assert applied.size == u.size - 1
    np.testing.assert_array_equal(applied[:n], 0.0)
    np.testing.assert_array_equal(applied[n:], u[: u.size - 1 - n])
    np.testing.assert_array_equal(tr.extra["voltage"][0, :-1], applied)
    assert np.abs(u).max() > 0.1, "the controller must act"


def test_delay_through_run_scenarios_on_mujoco():
    """The config path: the MuJoCo run with computation_delay_samples = 2 reports its applied
    voltage as the command shifted by 2 samples, and its trajectory differs from the undelayed
    one (the delay reaches the plant: |delta x1| > 1e-9 rad)."""
    d0 = run_scenarios([config("run.t_final=0.2")]).trajectory
    d2 = run_scenarios([config("run.t_final=0.2", "plant.computation_delay_samples=2")]).trajectory
    np.testing.assert_array_equal(d2.extra["voltage"][0, 2:], np.clip(d2.u[0, :-2], -10, 10))
    np.testing.assert_array_equal(d2.extra["voltage"][0, :2], 0.0)
    assert np.abs(d2.x[0, :, 0] - d0.x[0, :, 0]).max() > 1e-9


# --------------------------------------------------------------------------- sample time and batches
@pytest.mark.parametrize("sample_time", [1.5e-4, 2.5e-4, 5e-5])
def test_sample_time_not_a_multiple_of_the_physics_step_fails_at_construction(sample_time):
    """controller.sample_time must be an integer multiple of plant.timestep (1e-4): ConfigError
    from build() naming controller.sample_time, before any simulation."""
    c = cfgmod.apply_overrides(cfgmod.TestbedConfig(), [f"controller.sample_time={sample_time}", "run.t_final=0.1"])
    with pytest.raises(
        ConfigError,
        match=rf"^controller.sample_time = {sample_time!r} is not allowed; "
        r"allowed: a positive integer multiple of plant.timestep = 0.0001$",
    ):
        build([c])


def test_sample_time_multiple_of_the_physics_step_runs_with_zoh():
    """h = 3 x timestep: the voltage is held over the 3 physics steps (the MuJoCo run equals
    the analytic one within 1e-7 relative, which steps at the physics step as well)."""
    c = cfgmod.apply_overrides(
        cfgmod.TestbedConfig(),
        ["controller.sample_time=3e-4", "plant.timestep=1e-4", "run.t_final=0.3", "plant.voltage_limit=0"],
    )
    mj, an = run_scenarios([c]).trajectory, run_scenarios([c], engine="analytic").trajectory
    assert mj.u.shape[1] == 1001
    np.testing.assert_allclose(mj.x, an.x, rtol=0, atol=1e-7 * np.abs(an.x).max())


@pytest.mark.parametrize(
    "field",
    [
        "controller.law=sat",
        "run.t_final=0.5",
        "plant.voltage_limit=0",
        "sensors.encoder_counts=4096",
        "reference.amplitude=0.3",
    ],
)
def test_batch_of_configs_differing_in_a_non_per_run_field_is_a_config_error(field):
    """A field that is not per run differing between the configs of one batch: ConfigError naming
    the second config and the field."""
    with pytest.raises(ConfigError, match=rf"^config 1: {field.split('=')[0]} = .* differs from "):
        run_scenarios([config(), config(field)])


@pytest.mark.parametrize("engine", ["mujoco", "analytic"])
def test_two_taus_in_one_batch_equal_two_separate_runs(engine):
    """Per-run batching: tau = 10 ms and 1 ms in one run_scenarios call give the same
    trajectories and voltages as the two runs made separately (within 1e-12 relative)."""
    cs = [config("run.t_final=0.5", "controller.tau=0.01"), config("run.t_final=0.5", "controller.tau=0.001")]
    batch = run_scenarios(cs, engine=engine)
    assert batch.batch == 2
    for i, c in enumerate(cs):
        alone = run_scenarios([c], engine=engine)
        for name, a, b in (
            ("x", batch.trajectory.x[i], alone.trajectory.x[0]),
            ("u", batch.trajectory.u[i], alone.trajectory.u[0]),
            ("sigma", batch.trajectory.signals["sigma"][i], alone.trajectory.signals["sigma"][0]),
        ):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max(), err_msg=f"{name}, run {i}")
    assert not np.allclose(batch.trajectory.u[0], batch.trajectory.u[1]), "the two taus must differ"


def test_two_uncertainties_in_one_batch_equal_two_separate_runs():
    """plant.uncertainty is per run: per-plant models in the analytic batch (1e-12 relative)."""
    cs = [
        config("run.t_final=0.5", "plant.engine=analytic"),
        config("run.t_final=0.5", "plant.engine=analytic", "plant.uncertainty={}"),
    ]
    batch = run_scenarios(cs)
    for i, c in enumerate(cs):
        alone = run_scenarios([c])
        np.testing.assert_allclose(
            batch.trajectory.x[i], alone.trajectory.x[0], rtol=0, atol=1e-12 * np.abs(alone.trajectory.x[0]).max()
        )


# --------------------------------------------------------------------------- divergence
DIVERGING = ["controller.k=1e4", "controller.sample_time=0.01", "plant.voltage_limit=0", "run.t_final=2"]


@pytest.mark.parametrize("engine", ["analytic", "mujoco"])
def test_diverging_run_raises_simulation_diverged_at_the_first_bad_sample(engine, tmp_path, monkeypatch):
    """k = 1e4 1/s at h = 10 ms (k h = 100: the discrete reaching law is unstable), no voltage
    limit, 2 s: SimulationDiverged naming the time and the state. The command grows about 100x
    per sample and passes the loop's 1e6 V command limit at t = 0.05 s, and the state then passes
    its 1e6 limit at t = 0.06 s (measured on both plants). The reported time must be the first
    bad sample (the command's, <= 0.1 s), not the end of the check block (2 s), with the state at
    that sample (finite), and the message must name the sample where the state leaves its bound.

    On MuJoCo this is also the regression test for MuJoCo's own instability reset: MuJoCo resets
    the data after a bad qacc/ctrl warning, so a check of the final state alone sees a small
    state and the run "succeeds" although |z| passed 1e10 on the way."""
    monkeypatch.chdir(tmp_path)  # no MUJOCO_LOG.TXT where the tests run
    c = cfgmod.apply_overrides(cfgmod.TestbedConfig(), DIVERGING + [f"plant.engine={engine}"])
    with np.errstate(all="ignore"), pytest.raises(SimulationDiverged) as info:
        res = run_scenarios([c])
        peak = float(np.abs(res.trajectory.x).max())
        pytest.fail(f"no SimulationDiverged although max |[theta, alpha, theta', alpha']| = {peak:.3g}")
    exc = info.value
    assert 0 < exc.time <= 0.1, exc
    assert exc.state.shape == (4,) and np.all(np.isfinite(exc.state)), exc
    assert exc.where.startswith("command") and COMMAND_LIMIT <= abs(exc.value) < 1e4 * COMMAND_LIMIT, exc
    assert np.abs(exc.state).max() < STATE_LIMIT, exc  # the command went bad first
    text = str(exc)
    assert text.startswith(f"simulation diverged at t = {exc.time:.6g} s: command u = ") and "theta" in text
    later = float(text.split("the state leaves its bound |x| < 1e+06 at t = ")[1].split(" s")[0])
    assert exc.time < later <= exc.time + 0.02, text


# --------------------------------------------------------------------------- recording of `udesmc run`
@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    sets = [*SHORT, "controller.tau=0.002"]
    paths, text = run(assignments=sets, out=out, progress=False)
    return out, sets, paths, text


def test_run_recording_reads_back_with_every_entity_and_sample_count(recorded_run):
    """run.rrd through rerun's own reader: every time series at run.record_rate_hz = 1 kHz of
    the 5 kHz loop (every 5th of t_final/sample_time + 1 = 5001 samples: 1001 rows), the rig
    scene at 60 Hz (every 83rd: 61 rows), the limit lines (2 rows), the branch as state changes
    (one: the run stays inside the layer). A failure means a signal is missing, truncated or
    not decimated by taking samples."""
    out, *_ = recorded_run
    counts = read_recording_summary(out / "run.rrd")
    samples = int(round(1.0 / H)) + 1
    for entity in SERIES:
        assert counts.get(entity) == math.ceil(samples / 5), entity
    for entity in SCENE:
        assert counts.get(entity) == math.ceil(samples / 83), entity
    assert counts["control/limit_upper"] == counts["control/limit_lower"] == 2
    assert counts["control/branch"] >= 1
    assert "rig/base" in counts and "about" in counts
    assert "sliding/sigma_star" not in counts, "sigma* equals sigma from rest: it is left out"


def test_run_summary_json_has_the_full_config_versions_and_metrics(recorded_run):
    """summary.json: "config" equals TestbedConfig with the overrides as a dict (JSON form),
    "versions" names mujoco, numpy, scipy and rerun-sdk, "metrics" the tracking RMS per state,
    all finite."""
    out, sets, paths, text = recorded_run
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"config", "derived", "versions", "metrics", "timing", "files"}
    expected = cfgmod.apply_overrides(cfgmod.TestbedConfig(), sets)
    assert summary["config"] == json.loads(json.dumps(jsonable(expected.to_dict())))
    assert cfgmod.from_dict(summary["config"]) == expected, "summary config must load back to the same config"
    for pkg in ("mujoco", "numpy", "scipy", "rerun-sdk", "udesmc", "python"):
        assert summary["versions"][pkg] not in ("", "not installed"), pkg
    assert set(summary["metrics"]["tracking_rms"]) == {"x1", "x2", "x3", "x4"}
    assert all(math.isfinite(v) and v > 0 for v in summary["metrics"]["tracking_rms"].values())
    assert sorted(p.name for p in paths) == ["run.rrd", "summary.json"]
    assert f"rerun {out / 'run.rrd'}" in text


def test_batch_of_eight_mujoco_rigs_matches_the_analytic_batch():
    """N = 8 (tau and plant.uncertainty differing per run) switches the MuJoCo plant to
    mujoco.rollout stepping; with every extra effect off each run still matches its analytic
    twin within 1e-7 relative (as the single runs above). A failure means the batched stepping
    mixes up plants, controls or disturbances between runs."""
    cs = [
        config(
            "run.t_final=0.3",
            "plant.voltage_limit=0",
            f"controller.tau={tau}",
            f"plant.uncertainty.spring_stiffness={ks}",
        )
        for tau in (1e-3, 1e-2)
        for ks in (1.0, 1.2, 1.4, 1.6)
    ]
    plant = build(cs).plant
    assert plant.batch == 8 and plant.stepping == "rollout"
    mj, an = run_scenarios(cs).trajectory, run_scenarios(cs, engine="analytic").trajectory
    for i in range(8):
        np.testing.assert_allclose(mj.x[i], an.x[i], rtol=0, atol=1e-7 * np.abs(an.x[i]).max(), err_msg=f"run {i}")
        np.testing.assert_allclose(mj.u[i], an.u[i], rtol=0, atol=1e-7 * np.abs(an.u[i]).max(), err_msg=f"run {i}")
    assert np.abs(an.x[0] - an.x[3]).max() > 1e-6, "the runs must differ"


def test_a_run_reports_a_chatter_frequency_only_for_a_cycle():
    """udesmc run and compare report f_ch_hz only where the status rule sees a cycle (E_HF > 0.05 and
    more than 0.1 V RMS above 20 Hz), and the Welch peak as f_dominant_hz in every case."""
    from udesmc.testbed.scenario import with_cycle_frequency

    calm = with_cycle_frequency({"f_dominant_hz": 3.9, "hf_ratio": 1e-9, "tv_rate": 1.4}, hf_rms_volts=1e-6)
    dither = with_cycle_frequency({"f_dominant_hz": 250.0, "hf_ratio": 0.3, "tv_rate": 9.0}, hf_rms_volts=0.01)
    cycle = with_cycle_frequency({"f_dominant_hz": 304.7, "hf_ratio": 0.9, "tv_rate": 900.0}, hf_rms_volts=2.0)
    assert (calm["f_ch_hz"], calm["f_dominant_hz"], calm["tv_rate"]) == (None, 3.9, 1.4)
    assert (dither["f_ch_hz"], dither["f_dominant_hz"]) == (None, 250.0)
    assert (cycle["f_ch_hz"], cycle["f_dominant_hz"]) == (304.7, 304.7)
