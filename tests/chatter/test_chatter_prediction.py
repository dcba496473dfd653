"""Chatter prediction numerics: describing functions, harmonic balance, LPRS, the sampled loop.

Checked three ways: residuals of the defining equations, two independent implementations
against each other (LPRS closed form vs Boiko's series; sampled vs continuous loop), and
pinned reference values of the formulas in docs/chatter-metrics.md.
"""

import math

import numpy as np
import pytest

from udesmc.chatter import prediction
from udesmc.rig import analytic
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import design, true_parameters


def test_describing_functions_closed_forms():
    assert prediction.relay_df(2.0, 3.0) == pytest.approx(4 * 3 / (math.pi * 2))
    # saturation: the linear gain c/phi below the limit, continuous at A = phi, 4c/(pi A) far above
    assert prediction.saturation_df(0.5, 2.0, 1.0) == pytest.approx(2.0)
    assert prediction.saturation_df(1.0 + 1e-9, 2.0, 1.0) == pytest.approx(2.0, rel=1e-4)
    assert prediction.saturation_df(1e4, 2.0, 1.0) == pytest.approx(prediction.relay_df(1e4, 2.0), rel=1e-4)
    # hysteresis: imaginary part -4cb/(pi A^2), magnitude 4c/(pi A)
    n = prediction.hysteresis_df(2.0, 1.0, 0.5)
    assert n.imag == pytest.approx(-4 * 0.5 / (math.pi * 4))
    assert abs(n) == pytest.approx(4 / (math.pi * 2))


def test_harmonic_balance_of_lag_and_delay_gives_68_9_hz_and_solves_the_phase_condition():
    """W = b e^{-s Delta}/(s (tau_a s + 1)), b = c = 1, tau_a = 5 ms, Delta = 1 ms: 68.9 Hz, A = 1.23e-3."""
    W = prediction.first_order_lag_delay(1.0, 0.0, 5e-3, 1e-3)
    lc = prediction.harmonic_balance_relay(W, 1.0)
    assert lc.f_hz == pytest.approx(68.9, rel=2e-3)
    assert lc.amplitude == pytest.approx(1.23e-3, rel=5e-3)
    # residual of W(j Omega) N(A) = -1
    assert abs(W(np.array([lc.omega]))[0] * prediction.relay_df(lc.amplitude, 1.0) + 1) < 1e-9
    # the closed-form phase condition atan(Omega tau_a) + Omega Delta = pi/2
    assert math.atan(lc.omega * 5e-3) + lc.omega * 1e-3 == pytest.approx(math.pi / 2, abs=1e-9)


def test_lprs_period_of_delayed_first_order_plant_is_0_7332_s_and_describing_function_0_744_s():
    """k e^{-0.2 s}/(s + 1): the LPRS period 0.7332 s and the describing function's 0.744 s (pins of
    docs/chatter-metrics.md's worked example; that 0.7332 s is the relay loop's simulated period is checked in
    test_chatter_biased.py, test_continuous_biased_relay_reduces_to_the_lprs_and_matches_a_relay_loop_simulation)."""
    W = prediction.first_order_lag_delay(1.0, 1.0, 0.0, 0.2)
    assert 1 / prediction.lprs_relay(W, 1.0).f_hz == pytest.approx(0.7332, abs=2e-4)
    assert 1 / prediction.harmonic_balance_relay(W, 1.0).f_hz == pytest.approx(0.744, abs=1e-3)


def test_lprs_closed_form_equals_series():
    """Two implementations of J(omega) for a delay-free plant 2 * 20/((s + 3)(s + 20))."""
    A = np.array([[-3.0, 1.0], [0.0, -20.0]])
    B = np.array([0.0, 20.0])
    C = np.array([2.0, 0.0])
    W = prediction.first_order_lag_delay(2.0, 3.0, 0.05, 0.0)
    for w in (5.0, 50.0, 300.0):
        assert prediction.lprs_series(W, w) == pytest.approx(
            prediction.lprs_closed_form(A, B, C, w), rel=1e-6, abs=1e-9
        )


def test_lprs_hysteresis_condition():
    """With hysteresis b the frequency solves Im J = -pi b/(4 c), and the frequency drops."""
    W = prediction.first_order_lag_delay(1.0, 0.0, 5e-3, 1e-3)
    ideal = prediction.lprs_relay(W, 1.0)
    hyst = prediction.lprs_relay(W, 1.0, b=2e-4)
    assert prediction.lprs_series(W, hyst.omega).imag == pytest.approx(-math.pi * 2e-4 / 4, rel=1e-5)
    assert hyst.f_hz < ideal.f_hz


def test_sliding_loop_response_ideal_is_first_order():
    """Exact model, no lag or delay: u_eq cancels the plant and W = s b/(j w + k)."""
    A = np.array([[0.0, 1.0], [-2.0, -3.0]])
    b = np.array([0.0, 1.0])
    s = np.array([4.0, 1.0])
    W = prediction.sliding_loop_response(A, b, s, A, b, 5.0)
    w = np.array([0.3, 7.0, 900.0])
    np.testing.assert_allclose(W(w), 1.0 / (1j * w + 5.0), rtol=1e-10)


def _rig_models(h, delay_samples):
    cfg = cfgmod.from_dict({"plant": {"uncertainty": {}}})
    des = design(cfg)
    At, Bt = analytic.theta_alpha_model(true_parameters(cfg))
    Az = des.T @ At @ np.linalg.inv(des.T)
    bz = des.T @ Bt[:, 0]
    Wc = prediction.sliding_loop_response(Az, bz, des.s, des.A, des.B, 5.0, 0.0, (delay_samples + 0.5) * h)
    Wd = prediction.sampled_loop_response(Az, bz, des.s, des.A, des.B, 5.0, h, delay_samples)
    return Wc, Wd, des


def test_sampled_loop_approaches_continuous_with_half_sample_delay():
    """At 10 kHz the exact ZOH loop equals the continuous loop with the ZOH as a delay h/2 (1 % below 500 Hz)."""
    h = 1e-4
    Wc, Wd, _ = _rig_models(h, 10)
    w = 2 * math.pi * np.array([20.0, 100.0, 238.0, 500.0])
    np.testing.assert_allclose(Wd(w * h), Wc(w), rtol=0.01)


def test_sampled_relay_cycle_on_the_rig_loop():
    """Rig loop at 10 kHz with a 10-sample delay: a symmetric cycle near 238 Hz, as the continuous LPRS says."""
    h = 1e-4
    Wc, Wd, _ = _rig_models(h, 10)
    cycles = prediction.sampled_relay_cycles(Wd, 5.0, h, 500)
    lprs = prediction.lprs_relay(Wc, 5.0, w_min=2 * math.pi * 10, w_max=2 * math.pi / h)
    best = min(cycles, key=lambda c: abs(c.f_hz - lprs.f_hz))
    assert best.f_hz == pytest.approx(lprs.f_hz, rel=0.01)
    assert best.amplitude == pytest.approx(lprs.amplitude, rel=0.02)


def test_sampled_critical_layer_at_nyquist_for_undelayed_slow_sampling():
    """At 500 Hz without delay the in-layer sat/UDE loop (gain 1/tau_layer = 1000 1/s) is at its Nyquist
    limit: the -180 deg crossing is at theta = pi (250 Hz) and eps* is within 1 % of the default eps."""
    h = 2e-3
    _, Wd, des = _rig_models(h, 0)
    th, star = prediction.sampled_critical_boundary_layer(Wd, 5.0, 2 * math.pi * 10 * h)
    assert th == pytest.approx(math.pi, rel=1e-6)
    eps_default = 5.0 * 1e-3 * des.sb**2
    assert star * des.sb == pytest.approx(eps_default, rel=0.01)


def test_stability_rule():
    assert prediction.stability_rule(5.0, 1e-3, 1e-3, 0.0)  # 1005 <= 1571
    assert not prediction.stability_rule(5.0, 1e-3, 1e-3, 1e-3)  # 1005 > 524
    assert not prediction.stability_rule(5.0, 1e-3, 2e-3, 0.0)  # 1005 > 785
