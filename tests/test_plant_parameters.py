"""``[plant.parameters]`` and ``RigParameters.input_gain``: the true plant of a config on both engines.

Short runs (0.3-0.5 s at 2e-4 s) of the Sec. 6 scenario with every extra effect off, as in
tests/test_testbed.py, and the linearisation check of ``udesmc validate-model --config``.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from udesmc import cli
from udesmc.rig import analytic
from udesmc.rig.builder import build_model
from udesmc.rig.parameters import RigParameters
from udesmc.rig.validate import linearize
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import nominal_parameters, run_scenarios, true_parameters

H = 2e-4
SHORT = ["run.t_final=0.5", f"controller.sample_time={H}", f"plant.timestep={H}", "plant.voltage_limit=0"]
FLEXIBLE_LINK = Path(__file__).resolve().parents[1] / "experiments" / "flexible_link.toml"


def config(*sets):
    return cfgmod.apply_overrides(cfgmod.TestbedConfig(), [*SHORT, *sets])


def test_plant_parameters_set_the_true_plant_before_the_uncertainty_and_leave_the_design_model():
    c = config("plant.parameters.spring_stiffness=1.3", "plant.parameters.input_gain=0.8")
    paper = RigParameters.paper()
    assert nominal_parameters(c) == paper
    true = true_parameters(c)
    assert true.spring_stiffness == pytest.approx(1.3 * c.plant.uncertainty["spring_stiffness"], rel=1e-15)
    assert true.input_gain == 0.8 and true.link_inertia == pytest.approx(1.4 * paper.link_inertia, rel=1e-15)
    assert c.plant.to_dict()["parameters"] == {"spring_stiffness": 1.3, "input_gain": 0.8}


def test_input_gain_scales_the_torque_per_volt_and_not_the_back_emf_damping_in_both_models():
    paper = RigParameters.paper()
    scaled = dataclasses.replace(paper, input_gain=0.8)
    assert scaled.motor_torque_per_volt == pytest.approx(0.8 * paper.motor_torque_per_volt, rel=1e-15)
    assert scaled.back_emf_damping == paper.back_emf_damping
    a0, b0 = analytic.theta_alpha_model(paper)
    a1, b1 = analytic.theta_alpha_model(scaled)
    np.testing.assert_array_equal(a1, a0)
    np.testing.assert_allclose(b1, 0.8 * b0, rtol=1e-15, atol=0)
    # the MuJoCo rig's linearisation: the general actuator's gain carries it, its bias (back-EMF) does not
    m0, n0 = linearize(build_model(paper))
    m1, n1 = linearize(build_model(scaled))
    np.testing.assert_allclose(m1, m0, rtol=0, atol=1e-9 * np.abs(m0).max())
    np.testing.assert_allclose(n1, 0.8 * n0, rtol=0, atol=1e-9 * np.abs(n0).max())


def test_plant_parameters_reach_both_engines_alike():
    """The flexible-link config (another link, the quanser set): MuJoCo against the analytic plant within 1e-7
    of the peak, and both away from the default rig (the parameters reached the MJCF and eq. 41)."""
    base = cfgmod.load_toml(FLEXIBLE_LINK)
    c = cfgmod.apply_overrides(base, SHORT)
    assert true_parameters(c).link_inertia == 0.0031452
    mj, an = run_scenarios([c], engine="mujoco").trajectory, run_scenarios([c], engine="analytic").trajectory
    peak = np.abs(an.x[0]).max()
    assert peak > 0
    np.testing.assert_allclose(mj.x[0], an.x[0], rtol=0, atol=1e-7 * peak)
    plain = cfgmod.apply_overrides(c, ["plant.parameters={}"])
    other = run_scenarios([plain], engine="analytic").trajectory
    assert np.abs(other.x[0] - an.x[0]).max() > 1e-3 * peak


@pytest.mark.parametrize("engine", ["mujoco", "analytic"])
def test_two_plant_parameter_sets_in_one_batch_equal_two_separate_runs(engine):
    """plant.parameters is per run (sweeps, Monte Carlo): one batch gives each run's trajectory (1e-12)."""
    cs = [config("plant.parameters.viscous_damping=0.012"), config("plant.parameters.input_gain=0.9")]
    batch = run_scenarios(cs, engine=engine)
    assert batch.batch == 2
    for i, c in enumerate(cs):
        alone = run_scenarios([c], engine=engine).trajectory
        np.testing.assert_allclose(batch.trajectory.x[i], alone.x[0], rtol=0, atol=1e-12 * np.abs(alone.x[0]).max())
    assert np.abs(batch.trajectory.x[0] - batch.trajectory.x[1]).max() > 1e-6


@pytest.mark.parametrize(
    "sets, message",
    [
        (["plant.parameters.stiffness=1.3"], "did you mean 'spring_stiffness'"),
        (["plant.parameters.link_inertia=-1"], "plant.parameters.link_inertia"),
        (["plant.parameters.link_inertia=true"], "plant.parameters.link_inertia = True is not allowed"),
        (
            ["plant.parameters.input_gain=0.9", "plant.inductance=true"],
            "plant.parameters.input_gain = 0.9 is not allowed with plant.inductance = True",
        ),
        (
            ["plant.uncertainty.input_gain=0.9", "plant.friction=lugre"],
            "plant.uncertainty.input_gain = 0.9 is not allowed with plant.friction = 'lugre'",
        ),
    ],
)
def test_a_bad_plant_parameter_exits_2_with_one_line_and_writes_nothing(sets, message, tmp_path, capfd):
    out = tmp_path / "run"
    rc = cli.main(["run", *sum((["--set", s] for s in sets), []), "--set", "run.t_final=0.1", "--out", str(out)])
    err = capfd.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_validate_model_config_checks_the_true_plant_of_a_config(tmp_path):
    path = tmp_path / "rig.toml"
    path.write_text("[plant]\nuncertainty = {}\n[plant.parameters]\ninput_gain = 0.8\nspring_stiffness = 1.6\n")
    out = tmp_path / "val"
    assert cli.main(["validate-model", "--config", str(path), "--out", str(out)]) == 0
    doc = json.loads((out / "model_validation_config.json").read_text())
    assert doc["passed"] and doc["max_relative_error"] <= 1e-3 and doc["max_relative_error_logm"] <= 1e-3
    assert doc["parameters"]["input_gain"] == 0.8 and doc["parameters"]["spring_stiffness"] == 1.6
    b0 = analytic.theta_alpha_model(RigParameters.paper())[1]
    np.testing.assert_allclose(doc["B_analytic"], 0.8 * b0, rtol=1e-12)
