"""Bad input: a ConfigError (a ValueError) naming the parameter, its value and the allowed range; the command
line prints one line and exits with 2; a diverging simulation stops with SimulationDiverged naming the time
and the state."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from udesmc import cli
from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.control.integrators import IntegratorChain
from udesmc.errors import ConfigError, SimulationDiverged
from udesmc.plants import UncertainLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear
from udesmc.simulation.loop import STATE_LIMIT

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
S = np.array([4.0, 1.0])

BAD_NUMBERS = [0.0, -1.0, math.nan, math.inf, -math.inf]


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


@pytest.mark.parametrize(
    "field,label",
    [("tau", "tau"), ("eps", "eps"), ("k", "k"), ("alpha", "alpha"), ("sample_time", "sample_time"), ("rho", "rho")],
)
@pytest.mark.parametrize("value", BAD_NUMBERS)
def test_positive_parameters_reject_nonpositive_and_nonfinite(field, label, value):
    """tau, eps, k, alpha, sample time, rho <= 0 or not finite: the message names parameter, value, range."""
    with pytest.raises(ConfigError) as info:
        ControllerConfig(**{field: value})
    msg = str(info.value)
    assert msg.startswith(f"{label} = {value!r}"), msg
    assert "allowed: finite and > 0" in msg


@pytest.mark.parametrize("allow_zero", [False, True])
@pytest.mark.parametrize(
    "value", [2.5, 1e-300, 0.0, -0.0, -1.5, math.inf, -math.inf, math.nan, 3, True, np.float64(0.5)]
)
def test_positive_and_finite_give_every_value_the_answer_of_their_array_path(value, allow_zero):
    """A plain float takes a shortcut; the answer (value returned, or the message) is the array path's, here the
    same value as a (1,) array (the message shows the value; the array path returns an array)."""
    from udesmc import errors

    for check, kw in ((errors.positive, {"allow_zero": allow_zero}), (errors.finite, {})):
        try:
            got = check("x", value, **kw)
        except ConfigError as exc:
            with pytest.raises(ConfigError):
                check("x", np.array([value], dtype=float), **kw)
            assert str(exc).startswith(f"x = {value!r} is not allowed; allowed: finite"), str(exc)
            continue
        expected = check("x", np.array([value], dtype=float), **kw)
        assert type(got) is float and np.array_equal(np.array([got]), expected)
        assert math.copysign(1.0, got) == math.copysign(1.0, float(value))  # -0.0 keeps its sign


def test_per_element_array_with_one_bad_entry():
    """An (N,) array with one bad entry is rejected, and the message shows the array."""
    with pytest.raises(ConfigError, match=r"eps = \[ *0.1, -1\. *\]"):
        ControllerConfig(eps=np.array([0.1, -1.0]))


def test_non_numeric_parameter():
    with pytest.raises(ConfigError, match=r"k = 'abc' is not a number"):
        ControllerConfig(k="abc")


@pytest.mark.parametrize(
    "field,value,allowed",
    [
        ("law", "sat2", "'sign', 'sat', 'ude1', 'ude2', 'proposed'"),
        ("surface", "mod", "'conventional', 'modified'"),
        ("gate_variable", "sigma*", "'sigma', 'sigma_star'"),
        ("integrator_policy", "hold", "'integrate', 'freeze', 'reset', 'bumpless'"),
        ("integrator_rule", "rk4", "'foh', 'zoh', 'bilinear', 'euler', 'backward_diff'"),
    ],
)
def test_unknown_option_names(field, value, allowed):
    """Unknown option names: ConfigError naming the option, the value and the allowed names."""
    with pytest.raises(ConfigError) as info:
        ControllerConfig(**{field: value})
    msg = str(info.value)
    assert msg.startswith(f"{field} = {value!r} is not allowed") and allowed in msg, msg


def test_unknown_option_inside_tuple():
    with pytest.raises(ConfigError, match=r"integrator_policy = 'hold'"):
        ControllerConfig(integrator_policy=("freeze", "hold"))


def test_ude_order_not_allowed():
    with pytest.raises(ConfigError, match=r"ude_order = 3 is not allowed; allowed: 1, 2"):
        ControllerConfig(ude_order=3)
    with pytest.raises(ConfigError, match=r"ude_order = 0"):
        IntegratorChain(0, 1e-3, "foh", 1)


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(kind="square"), r"disturbance.kind = 'square' is not allowed; allowed: 'sinusoidal'"),
        (dict(frequency_rad_s=0.0), r"disturbance.frequency_rad_s = 0.0 is not allowed"),
        (dict(frequency_rad_s=math.nan), r"disturbance.frequency_rad_s = nan"),
        (dict(amplitude=math.inf), r"disturbance.amplitude = inf is not allowed; allowed: finite reals"),
        (dict(phase_rad=math.nan), r"disturbance.phase_rad = nan"),
    ],
)
def test_bad_disturbance(kw, match):
    with pytest.raises(ConfigError, match=match):
        Disturbance(**kw)


def test_empty_disturbance_bank():
    with pytest.raises(ConfigError, match=r"disturbances = \[\]"):
        DisturbanceBank([])


@pytest.mark.parametrize(
    "args,match",
    [
        ((np.zeros((2, 3)), B, S), r"A has shape \(2, 3\); allowed: \(2, 2\)"),
        ((np.zeros(2), B, S), r"A has shape \(2,\)"),
        ((A, [0.0, 1.0, 0.0], S), r"b has shape \(3,\); allowed: \(2,\)"),
        ((A, B, [4.0, 1.0, 0.0]), r"s has shape \(3,\); allowed: \(2,\)"),
        ((A, B, [1.0, 0.0]), r"s b = 0.0 is not allowed; allowed: s b != 0"),
    ],
)
def test_controller_wrong_shapes(args, match):
    with pytest.raises(ConfigError, match=match):
        SlidingModeController(ControllerConfig(), *args)


def test_controller_bad_batch():
    with pytest.raises(ConfigError, match=r"batch = 0 is not allowed"):
        SlidingModeController(ControllerConfig(), A, B, S, batch=0)


def test_option_tuple_of_wrong_length():
    cfg = ControllerConfig(gate_variable=("sigma", "sigma_star", "sigma"))
    with pytest.raises(ConfigError, match=r"gate_variable has 3 entries; allowed: 1 or 2"):
        SlidingModeController(cfg, A, B, S, batch=2)


def test_parameter_array_of_wrong_length():
    """k of shape (3,) with batch = 2: ConfigError naming k and its shape."""
    with pytest.raises(ConfigError, match=r"k has shape \(3,\)"):
        SlidingModeController(ControllerConfig(k=np.array([1.0, 2.0, 3.0])), A, B, S, batch=2)


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(delta_A=np.zeros((3, 3))), r"delta_A has shape \(3, 3\)"),
        (dict(delta_b=np.zeros(3)), r"delta_b has shape \(3,\)"),
    ],
)
def test_plant_wrong_shapes(kw, match):
    with pytest.raises(ConfigError, match=match):
        UncertainLinearPlant(A, B, **kw)
    with pytest.raises(ConfigError, match=r"b has shape \(3,\)"):
        UncertainLinearPlant(A, [0.0, 1.0, 0.0])


def _sim(x0=(1.0, 0.0), t_final=0.1, sample_time=1e-3, **kw):
    ctrl = SlidingModeController(ControllerConfig(sample_time=sample_time), A, B, S)
    return simulate_linear(UncertainLinearPlant(A, B), ctrl, DisturbanceBank([Disturbance()]), x0, t_final, **kw)


def test_sample_time_not_integer_multiple_of_integration_step():
    """dm_control habit: the control period must be an integer multiple of the physics step."""
    with pytest.raises(
        ConfigError,
        match=r"sample_time = 0.001 is not allowed; allowed: a positive integer "
        r"multiple of integration_step = 0.0003",
    ):
        _sim(integration_step=3e-4)
    with pytest.raises(ConfigError, match=r"integration_step = 0.002"):  # larger than the sample time
        _sim(integration_step=2e-3)
    assert _sim(integration_step=2.5e-4).x.shape == (1, 101, 2)  # 4 substeps: accepted


@pytest.mark.parametrize(
    "kw,match",
    [
        (dict(t_final=0.0), r"t_final = 0.0 is not allowed"),
        (dict(t_final=math.nan), r"t_final = nan"),
        (dict(integration_step=-1e-4), r"integration_step = -0.0001"),
        (dict(x0=(math.nan, 0.0)), r"x0 = \(nan, 0.0\) is not allowed; allowed: finite reals"),
        (dict(decimate=0), r"decimate = 0"),
        (dict(record=("x", "bogus")), r"record = \['bogus'\]"),
    ],
)
def test_simulation_bad_input(kw, match):
    with pytest.raises(ConfigError, match=match):
        _sim(**kw)


def test_simulation_x0_wrong_shape():
    with pytest.raises(ConfigError, match=r"^x0 has shape \(3,\); allowed: \(2,\) or \(1, 2\)$"):
        _sim(x0=(1.0, 0.0, 0.0))


def test_rho_function_returning_bad_values():
    """A bound function rho(x, t) returning a non-positive value is reported with the time."""
    cfg = ControllerConfig(law="sign", rho=lambda x, t: -1.0, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, B, S)
    with pytest.raises(ConfigError, match=r"rho\(x, t\) at t = 0.0 returned"):
        ctrl.step(0.0, np.array([[1.0, 0.0]]))


# --------------------------------------------------------------------------- divergence
def _unstable(a21, t_final):
    """Open-loop unstable plant x'' = a21 x + x' + u, a controller that believes A = 0 and a tiny gain."""
    plant = UncertainLinearPlant(np.array([[0.0, 1.0], [a21, 1.0]]), B)
    cfg = ControllerConfig(law="sat", rho=1e-3, k=0.01, sample_time=1e-2)
    ctrl = SlidingModeController(cfg, np.zeros((2, 2)), B, S)
    return simulate_linear(plant, ctrl, DisturbanceBank([Disturbance()]), [1.0, 0.0], t_final)


def test_divergence_raises_with_time_and_state():
    """An unstable loop stops with SimulationDiverged; the message names the time and the state."""
    with pytest.raises(SimulationDiverged) as info:
        _unstable(5.0, 100.0)
    exc = info.value
    assert 0.0 < exc.time <= 100.0
    assert exc.state.shape == (2,)
    assert np.all(np.isfinite(exc.state)), f"state reported as {exc.state}"
    msg = str(exc)
    assert msg.startswith(f"simulation diverged at t = {exc.time:.6g} s: state [x1, x2] of plant 0 = [")
    assert "nan" not in msg and "inf" not in msg


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_fast_divergence_reports_finite_state_near_the_limit():
    """Eigenvalue ~ 50.5 /s, h = 0.01: x grows ~1.66x per sample, so the first sample past the
    loop's state limit (1e6) has |x| < 1e6 * 1.7 and t < 0.5 s (1e6 is reached after about
    ln(1e6)/50.5 = 0.27 s)."""
    with pytest.raises(SimulationDiverged) as info:
        _unstable(2500.0, 100.0)
    exc = info.value
    assert np.all(np.isfinite(exc.state)), f"state reported as {exc.state}"
    assert STATE_LIMIT <= np.max(np.abs(exc.state)) < 1.7 * STATE_LIMIT
    assert exc.time < 0.5


# --------------------------------------------------------------------------- command line
def test_cli_unknown_artifact(capsys):
    """``udesmc reproduce nosuch``: exit 2 and one line on stderr."""
    with pytest.raises(SystemExit) as info:
        cli.main(["reproduce", "nosuch"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'nosuch'" in err, err


def test_cli_out_is_an_existing_file(tmp_path):
    """``--out`` naming an existing file: exit 2, one line naming --out, no traceback (subprocess),
    before any work (the output folder is checked first: well under the quick study's run time)."""
    target = tmp_path / "afile"
    target.write_text("keep me")
    exe = Path(sys.executable).with_name("udesmc")
    proc = subprocess.run(
        [str(exe), "reproduce", "section5", "--quick", "--out", str(target)], capture_output=True, text=True, timeout=30
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "--out" in proc.stderr and str(target) in proc.stderr
    assert target.read_text() == "keep me"


def test_report_writer_out_below_an_existing_file(tmp_path):
    """The writer behind every --out: a folder that cannot be created is a ConfigError naming --out.

    Tested on ReportWriter directly (fast); the CLI maps ConfigError to exit 2 (test above).
    """
    from udesmc.reports import ReportWriter

    target = tmp_path / "afile"
    target.write_text("")
    with pytest.raises(ConfigError, match=r"^--out = .*sub' is not allowed; allowed: a folder"):
        writer = ReportWriter(target / "sub")
        writer.text("x.md", "x")
        writer.commit()


def test_cli_missing_command(capsys):
    with pytest.raises(SystemExit) as info:
        cli.main([])
    assert info.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1
