"""The Sec. 5 loop with an actuator lag and a transport delay: the plant, the loop, the predictions.

The plant (udesmc.plants.lagged) is checked against two independent implementations: an ODE
integration with its actuator lag and delayed ZOH input (scipy.integrate.solve_ivp, per control
period), and the Sec. 5 plant of udesmc.plants.linear (no lag, no delay). The delay semantics are
pinned sample by sample; the loop's (udesmc.chatter.lagged_loop) recorded sigma is checked as the
residual of sigma = s x.

The chatter predictions are checked on the quick study's Sec. 5 cases (h = 20 us, sign and sat laws,
W(s) exact: delay n h + h/2). Measured (quick): LPRS within 1.7 % in frequency and 1.1 % in
amplitude, harmonic balance within 6.7 %, saturation DF within 3.3 %; the widest scanned width that
still chatters and the narrowest calm one within 1.1 % of phi*. Tolerances: 5 % (frequency), 10 %
(LPRS amplitude), 20 % (harmonic balance), 3 % (width).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from udesmc.chatter import lagged_loop
from udesmc.control.smc import ControllerConfig, SlidingModeController
from udesmc.errors import ConfigError
from udesmc.plants import Plant, SampledLinearPlant, UncertainLinearPlant
from udesmc.plants.lagged import LaggedLinearPlant
from udesmc.simulation.loop import closed_loop

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DA = np.array([[0.0, 0.0], [-1.0, -2.0]])
DB = np.array([0.0, -0.4])
S = np.array([4.0, 1.0])


def _drive(plant, u, d):
    """States (N, K + 1, n) of ``plant`` from rest under commands u (K, N) and disturbances d (K, N)."""
    plant.disturbance_offsets(1)
    plant.reset()
    x = np.zeros((plant.batch, plant.n))
    out = [plant.state(x).copy()]
    for uk, dk in zip(u, d, strict=True):
        plant.advance(uk, dk[:, None])
        out.append(plant.state(x).copy())
    return np.stack(out, axis=1)


def _ode_reference(lag, delay, h, u, d):
    """The same plant integrated numerically, one control period at a time with the inputs held."""
    At, bt = A + DA, B + DB
    X = np.zeros(3)
    xs = [X[:2].copy()]
    for k in range(len(u)):
        ud = u[k - delay] if k >= delay else 0.0

        def f(_, X, ud=ud, dk=d[k]):
            v = X[2] if lag > 0 else ud
            dv = (ud - X[2]) / lag if lag > 0 else 0.0
            return np.concatenate([At @ X[:2] + bt * (v + dk), [dv]])

        X = solve_ivp(f, (0.0, h), X, method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
        xs.append(X[:2].copy())
    return np.array(xs)


def test_lagged_plant_is_a_plant_and_matches_ode_integration_with_lag_and_delay():
    h, K = 1e-3, 40
    lags, delays = [5e-3, 0.0, 2e-3], [3, 0, 7]
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (K, 3))
    d = np.tile(rng.uniform(-0.3, 0.3, (K, 1)), (1, 3))
    plant = LaggedLinearPlant(A + DA, B + DB, lags, delays, h)
    assert isinstance(plant, Plant)
    x = _drive(plant, u, d)
    for i in range(3):
        ref = _ode_reference(lags[i], delays[i], h, u[:, i], d[:, i])
        np.testing.assert_allclose(x[i], ref, rtol=1e-9, atol=1e-13, err_msg=f"element {i}")


def test_lagged_plant_without_lag_or_delay_equals_the_sec5_plant_in_the_closed_loop():
    """Same SMC (sat law), same constant matched disturbance v = 0.3 through the nominal b."""
    h, N = 1e-3, 2

    def controller():
        cfg = ControllerConfig(
            law="sat", surface="conventional", k=5.0, rho=1.0, eps=np.array([0.01, 0.05]), sample_time=h
        )
        return SlidingModeController(cfg, A, B, S, batch=N)

    def dist(t):
        return np.full((N, np.size(t)), 0.3)

    lagged = LaggedLinearPlant(A + DA, B + DB, 0.0, 0, h, batch=N, disturbance_input=B)
    sec5 = SampledLinearPlant(UncertainLinearPlant(A, B, DA, DB), N, h)
    a = closed_loop(lagged, controller(), 0.5, x0=[1.0, 0.0], disturbance=dist)
    b = closed_loop(sec5, controller(), 0.5, x0=[1.0, 0.0], disturbance=dist)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-12)


def test_command_reaches_the_plant_after_its_delay_in_samples():
    """A unit pulse at sample 0 moves x first at sample n + 1 for a delay of n samples (no lag)."""
    delays = [0, 2, 5]
    u = np.zeros((10, 3))
    u[0] = 1.0
    x = _drive(LaggedLinearPlant(A + DA, B + DB, 0.0, delays, 1e-3), u, np.zeros((10, 3)))
    for i, n in enumerate(delays):
        moved = np.flatnonzero(np.any(x[i] != 0.0, axis=1))
        assert moved[0] == n + 1, f"delay {n}"


@pytest.mark.parametrize(
    "kwargs,name",
    [
        ({"lags": -1e-3}, "lag"),
        ({"delay_samples": -1}, "delay_samples"),
        ({"delay_samples": 1.5}, "delay_samples"),
        ({"lags": [0.0, 1e-3], "delay_samples": [1, 2, 3]}, "lags"),
    ],
)
def test_bad_lag_or_delay_is_a_config_error_naming_it(kwargs, name):
    args = {"lags": 0.0, "delay_samples": 0, **kwargs}
    with pytest.raises(ConfigError, match=name):
        LaggedLinearPlant(A + DA, B + DB, args["lags"], args["delay_samples"], 1e-3)


def test_simulate_lagged_records_the_controllers_sigma_of_the_recorded_state():
    h = 2e-5
    cfg = ControllerConfig(law="sign", surface="conventional", k=5.0, rho=1.0, eps=np.ones(2), sample_time=h)
    ctl = SlidingModeController(cfg, A, B, S, batch=2)
    run = lagged_loop.simulate_lagged(ctl, A + DA, B + DB, [5e-3, 0.0], [50, 50], [1e-3, 0.0], 0.02)
    assert set(run.signals) == {"sigma", "u_n"}
    np.testing.assert_allclose(run.signals["sigma"], run.x @ S, rtol=1e-12, atol=1e-15)
    assert np.array_equal(run.t, np.arange(run.t.size) * h)


def test_sec5_loop_prediction_within_5_percent_and_harmonic_balance_within_20(quick_study):
    rows = [c for c in quick_study["json"]["cases"] if c["dynamics"].startswith("sec5_linear/")]
    assert len(rows) == 6
    for c in rows:
        assert c["status"] == "chatters"
        assert c["metrics"]["cycle_f_hz"] == pytest.approx(c["prediction"]["f_ch_hz"], rel=0.05), c["dynamics"]
        if c["controller"] == "sign":  # the LPRS is exact for the relay: amplitude too; the DF is approximate
            assert c["metrics"]["cycle_amplitude"] == pytest.approx(c["prediction"]["amplitude"], rel=0.10)
            hb = c["prediction"]["alternatives"][0]
            assert hb["method"].startswith("harmonic balance"), hb["method"]
            assert c["metrics"]["cycle_f_hz"] == pytest.approx(hb["f_ch_hz"], rel=0.20), c["dynamics"]


def test_sec5_critical_layer_width_separates_chattering_from_calm_widths_within_3_percent(
    quick_study, width_brackets_within
):
    """Measured: still chatters at 1.0056 / 1.0 x phi*, calm at 1.011 / 1.0056 x (the two scanned cases)."""
    rows = [c for c in quick_study["json"]["cases"] if c["dynamics"].startswith("sec5_linear/")]
    assert width_brackets_within(rows, 0.03) == 2
