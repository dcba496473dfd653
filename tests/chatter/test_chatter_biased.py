"""Relay cycles with a bias (udesmc.chatter.biased): derivations, special cases and simulation.

Checked three ways (docs/chatter-metrics.md, "Cycles with a bias"): closed forms of the
integrator loops (the discrete duty cycle (c - e0)/(2c), the continuous period
tau (2 + a1/a2 + a2/a1)); the unbiased special case against the symmetric-cycle search and the
LPRS; and simulations through the project's closed loop (the Sec. 5 plant with a delay and a
constant disturbance, the SMC engine, udesmc.simulation.loop.closed_loop) and a plain
Euler relay loop.
"""

import math

import numpy as np
import pytest

from udesmc.chatter import biased, prediction
from udesmc.chatter.plan import SEC5_A, SEC5_B, SEC5_DA, SEC5_DB, SEC5_S
from udesmc.chatter.rig_loop import rig_sampled_loop, rig_sampled_response
from udesmc.control.smc import ControllerConfig, SlidingModeController
from udesmc.plants.lagged import LaggedLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation.loop import closed_loop
from udesmc.testbed import config as cfgmod


def _rig(sets):
    base = ["controller.sample_time=0.001", "plant.timestep=0.0005", "plant.uncertainty={}", "plant.voltage_limit=0"]
    return cfgmod.apply_overrides(cfgmod.TestbedConfig(), base + sets + ["controller.law=sign"])


def _leaky_integrator(h, k=1e-3, d=0):
    """sigma' = -k sigma + (u + e0): the sliding dynamics with an exact model (k small: nearly an integrator)."""
    return biased.SampledLoop.of_plant(np.zeros((1, 1)), [1.0], [1.0], np.zeros((1, 1)), [1.0], k, h, d)


@pytest.mark.parametrize("delay", [0, 2])
def test_state_space_loop_equals_the_modal_frequency_response(delay):
    """Two implementations of W_d (shift register vs Sherman-Morrison, modal): equal to 1e-10 relative."""
    cfg = _rig([f"plant.computation_delay_samples={delay}"])
    loop, Wd = rig_sampled_loop(cfg), rig_sampled_response(cfg)
    th = np.linspace(0.05, math.pi, 17)
    assert np.max(np.abs(loop.response(th) - Wd(th)) / np.abs(Wd(th))) < 1e-10
    # the bias input: the same transfer at DC (z = 1 makes the delay the identity)
    assert abs(loop.response(1e-7, "e") / loop.response(1e-7) - 1) < 1e-5


def test_integrator_duty_cycle_and_amplitude_follow_the_closed_form():
    """sigma[n+1] = sigma[n] + h (u_n + e0): a fraction p = (c - e0)/(2c) of the samples has u_n = +c, the
    cycle rate is min(p, 1 - p)/h, and an irrational rotation fills the invariant interval of length 2 c h
    (amplitude c h)."""
    h, c = 1e-3, 1.0
    e0 = c * (math.sqrt(2) - 1)  # irrational duty: quasi-periodic
    cy = biased.biased_sampled_cycles(_leaky_integrator(h), c, [e0, -e0], 0.05, 2.0)
    p = (c - e0) / (2 * c)
    assert cy[0].duty == pytest.approx(p, abs=2e-3)
    assert cy[0].f_hz == pytest.approx(p / h, rel=2e-3)
    assert cy[1].f_hz == pytest.approx(p / h, rel=2e-3)  # -e0: the mirror pattern, the same rate
    assert cy[0].pattern is None and cy[0].amplitude == pytest.approx(c * h, rel=0.01)
    # with the leak k = 5 1/s of the rig's sliding variable, +-- (duty 1/3) locks over an interval of
    # biases within k h c of c/3 (Tsypkin's condition with the bias term: the admissible DC offsets of
    # sigma, about h c wide, divided by the DC gain 1/k); its middle settles on +-- at 1/(3 h)
    k = 5.0
    leaky = _leaky_integrator(h, k=k)
    lo, hi = leaky.periodic_solution([1, -1, -1], c)[1]
    assert 0 < hi - lo < k * h * c and abs(0.5 * (lo + hi) - c / 3) < k * h * c
    mid = biased.biased_sampled_cycles(leaky, c, [0.5 * (lo + hi)])[0]
    assert mid.pattern in ("+--", "-+-", "--+") and mid.f_hz == pytest.approx(1 / (3 * h), rel=1e-9)
    assert mid.bias_interval == pytest.approx((lo, hi), rel=1e-9)


def test_unbiased_special_case_is_the_symmetric_sampled_cycle():
    """e0 = 0 on the rig loop with a one-sample delay at 1 kHz: the settled pattern is +++---, the symmetric
    cycle of sampled_relay_cycles (166.7 Hz, same amplitude); Tsypkin's interval of that pattern is
    symmetric about 0 and its periodic solution is the symmetric search's."""
    cfg = _rig(["plant.computation_delay_samples=1"])
    loop, Wd = rig_sampled_loop(cfg), rig_sampled_response(cfg)
    sym = prediction.sampled_relay_cycles(Wd, 5.0, 1e-3, 10)
    assert [round(cy.f_hz, 3) for cy in sym] == [166.667]
    cy = biased.biased_sampled_cycles(loop, 5.0, [0.0])[0]
    assert cy.pattern in ("+++---", "---+++", "-+++--", "--+++-", "+---++", "++---+")
    assert cy.f_hz == pytest.approx(sym[0].f_hz, rel=1e-9)
    sigma, (lo, hi) = loop.periodic_solution([1, 1, 1, -1, -1, -1], 5.0, 0.0)
    assert lo == pytest.approx(-hi, rel=1e-9) and lo < 0 < hi
    assert np.max(np.abs(sigma)) == pytest.approx(sym[0].amplitude, rel=1e-9)
    assert cy.amplitude == pytest.approx(sym[0].amplitude, rel=1e-6)


def test_biased_pattern_matches_the_closed_loop_simulation_of_the_sec5_plant():
    """Sec. 5 true plant, sign law (conventional surface, k = 5, rho = 1), h = 0.2 ms, a 2-sample delay
    and a constant disturbance e0 (0, 0.3, 0.6): the SMC engine in udesmc's closed loop switches at the
    rate, duty cycle and amplitude the exact discrete map predicts (within 0.5 %)."""
    h, c, n_delay = 2e-4, 1.0, 2
    biases = [0.0, 0.3, 0.6]
    A_t, b_t = SEC5_A + SEC5_DA, SEC5_B + SEC5_DB
    cfg = ControllerConfig(law="sign", surface="conventional", k=5.0, rho=c, eps=1.0, sample_time=h)
    ctl = SlidingModeController(cfg, SEC5_A, SEC5_B, SEC5_S, batch=len(biases))
    plant = LaggedLinearPlant(A_t, b_t, 0.0, n_delay, h, batch=len(biases))
    dist = DisturbanceBank([Disturbance("constant", e) for e in biases])
    run = closed_loop(plant, ctl, 2.0, disturbance=dist, x0=[1e-5, 0.0], record=("u_n", "sigma"))
    w = run.window(1.4)
    loop = biased.SampledLoop.of_plant(A_t, b_t, SEC5_S, SEC5_A, SEC5_B, 5.0, h, n_delay)
    pred = biased.biased_sampled_cycles(loop, c, biases, keep_s=0.6)
    for i, e0 in enumerate(biases):
        q = np.sign(run.signals["u_n"][i, w])
        starts = np.nonzero((q[1:] > 0) & (q[:-1] < 0))[0]
        f = (starts.size - 1) / ((starts[-1] - starts[0]) * h)
        s = run.signals["sigma"][i, w]
        assert f == pytest.approx(pred[i].f_hz, rel=5e-3), e0
        assert np.mean(q > 0) == pytest.approx(pred[i].duty, abs=5e-3), e0
        assert 0.5 * np.ptp(s) == pytest.approx(pred[i].amplitude, rel=5e-3), e0
    assert pred[1].f_hz < pred[0].f_hz and pred[2].f_hz < pred[1].f_hz  # the bias slows the cycle


def test_windowed_prediction_sits_at_the_turning_point_of_the_bias():
    """A bias 0.4 sin(t) over a window holding its peak: the predicted Welch peak is the bin of the peak
    bias's rate (the pattern dwells there longest), the band's centroid within 2 % of it (1.3 % measured:
    the band extends towards the faster patterns of smaller biases); a constant bias gives its own rate."""
    h, c = 1e-3, 1.0
    loop = _leaky_integrator(h)
    df = 1 / (256 * h)
    win = biased.windowed_cycle(loop, c, lambda t: 0.4 * np.sin(t), 1.0, 2.5, 256, samples=61)
    f_peak = (c - 0.4) / (2 * c) / h
    assert win["peak_bin_hz"] == pytest.approx(f_peak, abs=df / 2)
    assert win["band_hz"][0] <= win["f_ch_hz"] <= win["band_hz"][1]
    assert win["f_ch_hz"] == pytest.approx(f_peak, rel=0.02)
    assert win["bias_range_v"][1] == pytest.approx(0.4, abs=1e-3)
    const = biased.windowed_cycle(loop, c, lambda t: np.full(np.shape(t), 0.25), 0.0, 1.0, 256, samples=5)
    assert const["f_ch_hz"] == pytest.approx(biased.biased_sampled_cycles(loop, c, [0.25], 0.2, 2.0)[0].f_hz, abs=df)


def test_continuous_biased_relay_of_an_integrator_with_delay_has_the_closed_form_period():
    """W = b e^{-s tau}/s, u_n = -c sgn(sigma), bias e0: T = tau (2 + a1/a2 + a2/a1) with a1 = c + e0,
    a2 = c - e0; duty a2/(a1 + a2); amplitude b tau c (derived in docs/chatter-metrics.md)."""
    b, tau, c = 2.0, 1e-3, 1.0
    W = prediction.first_order_lag_delay(b, 0.0, 0.0, tau)
    for e0 in (0.0, 0.4):
        a1, a2 = c + e0, c - e0
        f, amp, duty = biased.biased_relay_continuous(W, c, e0, 10.0, 1e5)
        assert f == pytest.approx(1 / (tau * (2 + a1 / a2 + a2 / a1)), rel=1e-6)
        assert duty == pytest.approx(a2 / (a1 + a2), abs=1e-9)
        assert amp == pytest.approx(b * tau * c, rel=2e-3)
    assert biased.biased_relay_continuous(W, c, 1.0, 10.0, 1e5) is None  # |e0| >= c: no switching


def test_continuous_biased_relay_reduces_to_the_lprs_and_matches_a_relay_loop_simulation():
    """W = e^{-0.2 s}/(s + 1), c = 1: e0 = 0 gives the LPRS period 0.7332 s; e0 = 0.3 (finite DC gain, so the
    duty is corrected by the fixed point) against an explicit-Euler relay loop (step 0.2 ms, 40 s, last 20 s):
    period and duty within 0.5 %."""
    W = prediction.first_order_lag_delay(1.0, 1.0, 0.0, 0.2)
    f0, _, d0 = biased.biased_relay_continuous(W, 1.0, 0.0, 0.5, 100.0, terms=2001)
    assert 1 / f0 == pytest.approx(0.7332, abs=2e-4) and d0 == 0.5
    f, _, duty = biased.biased_relay_continuous(W, 1.0, 0.3, 0.5, 100.0, terms=2001)
    dt, delay = 2e-4, 0.2
    n, nd = int(40 / dt), int(round(delay / dt))
    y, u = 0.0, np.zeros(n)
    ys = np.empty(n)
    for i in range(n):
        u[i] = -1.0 if y > 0 else 1.0
        v = u[i - nd] if i >= nd else 0.0
        y += dt * (-y + v + 0.3)
        ys[i] = y
    q = u[n // 2 :]
    starts = np.nonzero((q[1:] > 0) & (q[:-1] < 0))[0]
    period = (starts[-1] - starts[0]) * dt / (starts.size - 1)
    assert 1 / f == pytest.approx(period, rel=5e-3)
    assert duty == pytest.approx(np.mean(q > 0), rel=5e-3)
