"""Controller tests: the discrete UDE against its closed forms, the modified surface, the residual
of eq. (24)/(31), the estimate e_hat, batch and per-element consistency.

Sec. 5 system throughout unless a test says otherwise. Each assertion states its tolerance;
the message says what a failure means.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.control.integrators import IntegratorChain
from udesmc.plants import UncertainLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DELTA_A = np.array([[0.0, 0.0], [-1.0, -2.0]])
DELTA_B = np.array([0.0, -0.4])
S = np.array([4.0, 1.0])
X0 = np.array([1.0, 0.0])
K = 5.0
SB = float(S @ B)  # = 1
# matched decomposition written out by hand: delta_A = b D, delta_b = b E (Assumption 1, eq. 2)
D_TRUE = np.array([-1.0, -2.0])
E_TRUE = -0.4


def _series(traj, name):
    """A loop series (x, u) or a controller signal of a Trajectory, by name."""
    return getattr(traj, name) if name in ("x", "u") else traj.signals[name]


def true_lumped_uncertainty(x, u, v):
    """e = D x + E u + v (eq. 3) with D, E read off the printed Delta-A, Delta-b by hand."""
    return x @ D_TRUE + E_TRUE * u + v


# --------------------------------------------------------------------------- helpers
def drive_with_sigma(config: ControllerConfig, sigma: np.ndarray, t: np.ndarray):
    """Step a controller on A = 0 with x = [0, sigma_k]; since s = [4, 1], s x = sigma_k.

    Returns the recorded (u_n, u_eq, e_hat, sigma_star) arrays of shape (K,).
    """
    ctrl = SlidingModeController(config, np.zeros((2, 2)), B, S)
    out = {f: np.empty(len(t)) for f in ("u_n", "u_eq", "e_hat", "sigma_star")}
    for i, (ti, si) in enumerate(zip(t, sigma, strict=True)):
        ctrl.step(ti, np.array([[0.0, si]]))
        for f in out:
            out[f][i] = ctrl.signals[f][0]
    return out


def ude_transfer_function(order: int, tau: float, k: float, sb: float):
    """(num, den) of u_n / sigma*: eq. (18)/(25) for order 1, eq. (30) for order 2."""
    if order == 1:
        # -(1/sb)(1/tau)(1 + k/s) = -(1/(sb tau)) (s + k)/s
        return [-1.0 / (sb * tau), -k / (sb * tau)], [1.0, 0.0]
    # -(1/sb)(2/tau + (2 tau k + 1)/(tau^2 s) + k/(tau^2 s^2))
    return [-2.0 / (sb * tau), -(2 * tau * k + 1) / (sb * tau**2), -k / (sb * tau**2)], [1.0, 0.0, 0.0]


H_UDE = 1e-3
T_UDE = np.arange(2000) * H_UDE
# a known test signal with sigma*(0) = 0: two tones and a ramp
SIGMA_TEST = 0.3 * np.sin(7.0 * T_UDE) + 0.1 * np.sin(2.0 * T_UDE) + 0.05 * T_UDE


# --------------------------------------------------------------------------- 1. closed forms
@pytest.mark.parametrize("law,order", [("ude1", 1), ("ude2", 2), ("proposed", 1), ("proposed", 2)])
@pytest.mark.parametrize("rule,interp", [("zoh", False), ("foh", True)])
@pytest.mark.parametrize("tau", [1e-3, 1e-2])
def test_discrete_ude_matches_lsim_closed_form(law, order, rule, interp, tau):
    """Eq. (18)/(25) and (30): the sampled UDE equals lsim of its transfer function.

    The "zoh" rule is exact for a held input (lsim interp=False) and "foh" for a linearly
    interpolated one (lsim interp=True), so both must agree to rounding: 1e-9 relative to
    max |u_n|. A failure means the integrator chain or the coefficients c0, c1, c2 of
    eq. (25)/(30) are wrong. The proposed law is tested with eps so large that it stays
    inside the layer, where eq. (32) is the UDE of order ``ude_order``.
    """
    cfg = ControllerConfig(
        law=law, surface="conventional", k=K, tau=tau, ude_order=order, eps=1e6, integrator_rule=rule, sample_time=H_UDE
    )
    got = drive_with_sigma(cfg, SIGMA_TEST, T_UDE)
    num, den = ude_transfer_function(order, tau, K, SB)
    _, want, _ = signal.lsim((num, den), SIGMA_TEST, T_UDE, interp=interp)
    scale = np.max(np.abs(want))
    err = np.max(np.abs(got["u_n"] - want)) / scale
    assert err < 1e-9, f"{law} order {order} rule {rule}: u_n differs from lsim by {err:.3g} of max|u_n|"
    # the UDE estimate is -u_n (eq. 15)
    np.testing.assert_allclose(got["e_hat"], -got["u_n"], rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("order", [1, 2])
def test_discrete_ude_modified_surface_matches_lsim(order):
    """Eq. (25)/(30) on the modified surface: lsim of the UDE fed sigma* = sigma - sigma(0) e^{-alpha t}.

    sigma(0) = 0.7 here, so sigma* differs from sigma; sigma*(0) = 0. Tolerance 1e-9 of max |u_n|.
    """
    tau, alpha = 2e-3, 3.0
    sig = SIGMA_TEST + 0.7 * np.cos(3.0 * T_UDE)
    cfg = ControllerConfig(
        law=f"ude{order}", surface="modified", k=K, alpha=alpha, tau=tau, integrator_rule="foh", sample_time=H_UDE
    )
    got = drive_with_sigma(cfg, sig, T_UDE)
    sig_star = sig - sig[0] * np.exp(-alpha * T_UDE)
    np.testing.assert_allclose(got["sigma_star"], sig_star, rtol=0, atol=1e-14)
    num, den = ude_transfer_function(order, tau, K, SB)
    _, want, _ = signal.lsim((num, den), sig_star, T_UDE, interp=True)
    err = np.max(np.abs(got["u_n"] - want)) / np.max(np.abs(want))
    assert err < 1e-9, f"modified surface, order {order}: u_n differs from lsim by {err:.3g} of max|u_n|"


@pytest.mark.parametrize("order", [1, 2])
def test_foh_integrals_start_at_zero_for_nonzero_initial_input(order):
    """The FOH chain's integrals equal the trapezoid integrals of sigma from t = 0, sigma(0) != 0.

    int_0^0 sigma = 0, whatever sigma(0). Tolerance 1e-12 absolute. A failure means the FOH
    state is not initialised consistently with the first input (an O(h) offset in eq. 18/30
    on the conventional surface, where sigma(0) != 0).
    """
    sig = SIGMA_TEST + 0.1  # sigma(0) = 0.1
    chain = IntegratorChain(order, H_UDE, "foh", 1)
    got = np.empty((len(sig), order))
    for i, si in enumerate(sig):
        got[i] = chain.output(np.array([si]))[0]
        chain.advance(np.array([si]))
    _, want, _ = signal.lsim(
        (
            np.zeros((order, order)) + np.diag(np.ones(order - 1), -1),
            np.eye(order)[:, :1],
            np.eye(order),
            np.zeros((order, 1)),
        ),
        sig,
        T_UDE,
        interp=True,
    )
    want = np.reshape(want, (len(sig), order))
    assert np.max(np.abs(got - want)) < 1e-12, f"FOH integrals off by {np.max(np.abs(got - want)):.3g}"


def test_zoh_chain_coefficients_are_rectangle_rule():
    """The documented "zoh" update: I1[k+1] = I1[k] + h s[k], I2[k+1] = I2[k] + h I1[k] + h^2/2 s[k]."""
    h = 0.01
    chain = IntegratorChain(2, h, "zoh", 1)
    np.testing.assert_allclose(chain.ad, [[1.0, 0.0], [h, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(chain.bd, [h, h * h / 2], rtol=1e-13)
    np.testing.assert_allclose(chain.dd, [0.0, 0.0], atol=1e-15)


# --------------------------------------------------------------------------- 2. surfaces
@settings(max_examples=50, deadline=None)
@given(x1=st.floats(-1e3, 1e3), x2=st.floats(-1e3, 1e3), t0=st.floats(0.0, 100.0), alpha=st.floats(0.1, 50.0))
def test_sigma_star_is_zero_at_start_for_any_x0(x1, x2, t0, alpha):
    """Sec. 3.1 claim: sigma*(0) = 0 for any sigma(0) (eq. 21), exactly (0 absolute tolerance).

    Holds also when the run starts at t0 != 0 (the controller measures time from its first step).
    """
    cfg = ControllerConfig(law="proposed", alpha=alpha, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, B, S)
    ctrl.step(t0, np.array([[x1, x2]]))
    assert ctrl.signals["sigma_star"][0] == 0.0, "sigma*(0) != 0: the modified surface is not reset at start"
    assert ctrl.signals["sigma"][0] == pytest.approx(4 * x1 + x2, rel=1e-15, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(x1=st.floats(-10, 10), x2=st.floats(-10, 10), alpha=st.floats(0.5, 20.0))
def test_sigma_star_tends_to_sigma(x1, x2, alpha):
    """Sec. 3.1 claim: sigma* -> sigma; the gap is exactly sigma(0) e^{-alpha t} (rel. 1e-12)."""
    cfg = ControllerConfig(law="ude1", alpha=alpha, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, B, S)
    x = np.array([[x1, x2]])
    sigma0 = 4 * x1 + x2
    ctrl.step(0.0, x)
    for t in (0.1, 1.0, 40.0 / alpha):
        ctrl.step(t, x)
        gap = ctrl.signals["sigma"][0] - ctrl.signals["sigma_star"][0]
        # rounding of sigma - (sigma - gap): a few ulp of |sigma|
        assert gap == pytest.approx(sigma0 * np.exp(-alpha * t), rel=1e-12, abs=1e-15 * max(1.0, abs(sigma0)))
    assert abs(gap) <= 1e-15 * max(1.0, abs(sigma0)), "sigma* does not approach sigma"


def test_per_element_alpha_and_surface_give_each_element_its_own_sigma_star():
    """Eq. (21)/(24) per element: alpha of shape (N,) and a tuple of surfaces in one batch give
    sigma*_i = sigma_i - sigma_i(0) e^{-alpha_i t} on the modified surface and sigma*_i = sigma_i on
    the conventional one, and u_eq_i carries alpha_i times that term (1e-12 relative).

    A failure means the batch broadcasts alpha or the surface choice wrongly (the runs of one
    batch would see another element's decay).
    """
    rng = np.random.default_rng(4)
    k = 3.0
    alpha = np.array([0.5, 4.0, 20.0, 7.0])
    modified = np.array([True, True, False, True])
    cfg = ControllerConfig(
        law="ude1",
        surface=tuple("modified" if m else "conventional" for m in modified),
        k=k,
        alpha=alpha,
        sample_time=1e-3,
    )
    ctrl = SlidingModeController(cfg, A, B, S, batch=4)
    sigma0 = None
    for t in (0.0, 0.05, 0.2, 0.6):
        x = rng.normal(size=(4, 2))
        ctrl.step(t, x)
        sigma = x @ S
        if sigma0 is None:
            sigma0 = sigma.copy()
        decay = np.where(modified, sigma0 * np.exp(-alpha * t), 0.0)
        sig_star = sigma - decay
        u_eq = -(x @ (S @ A) + alpha * decay + k * sig_star) / SB
        np.testing.assert_allclose(ctrl.signals["sigma_star"], sig_star, rtol=1e-12, atol=1e-14, err_msg=f"t = {t}")
        np.testing.assert_allclose(ctrl.signals["u_eq"], u_eq, rtol=1e-12, atol=1e-12, err_msg=f"t = {t}")
    assert np.all(np.abs(decay[modified]) > 1e-6), "the decay term must still be visible at the last step"


# --------------------------------------------------------------------------- 3. residuals
@pytest.mark.parametrize("law", ["ude1", "ude2", "proposed"])
def test_equivalent_control_residual_eq24_eq31(law):
    """Eq. (24)/(31): u_eq = -(sb)^-1 (s A x + sigma(0) alpha e^{-alpha t} + k sigma*), to 1e-12 relative.

    Random states at random (increasing) times, k, alpha not 1; the residual is computed in the
    test from the equation. Also u = u_eq + u_n (eq. 23). A failure means eq. (24) is implemented
    with a wrong term or sign.
    """
    rng = np.random.default_rng(1)
    k, alpha = 3.5, 2.5
    b2 = np.array([0.0, 2.0])  # s b = 2, so the (sb)^-1 factor is exercised
    cfg = ControllerConfig(law=law, surface="modified", k=k, alpha=alpha, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, b2, S, batch=3)
    sb = float(S @ b2)
    times = np.cumsum(rng.uniform(0.0, 0.3, 12))
    sigma0 = None
    for t in times:
        x = rng.normal(size=(3, 2))
        u = ctrl.step(t, x).copy()
        sigma = x @ S
        if sigma0 is None:
            sigma0, t_start = sigma.copy(), t
        decay = sigma0 * np.exp(-alpha * (t - t_start))
        sig_star = sigma - decay
        u_eq = -(x @ (S @ A) + alpha * decay + k * sig_star) / sb
        sig = ctrl.signals
        np.testing.assert_allclose(sig["sigma_star"], sig_star, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(sig["u_eq"], u_eq, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(u, sig["u_eq"] + sig["u_n"], rtol=1e-14, atol=1e-12)


def test_equivalent_control_residual_eq7_and_sat_eq9():
    """Eq. (7) and eq. (9) in its standard reading: u = -(sb)^-1(s A x + k sigma) - rho sat(sigma sb/eps).

    Tolerance 1e-12 relative; states span inside and outside the layer.
    """
    rho, eps = 3.0, 0.2
    b2 = np.array([0.0, -0.5])  # s b = -0.5: the sign of sb matters in sat(sigma sb / eps)
    sb = float(S @ b2)
    cfg = ControllerConfig(law="sat", k=K, rho=rho, eps=eps, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, b2, S, batch=5)
    x = np.array([[0.0, 0.01], [0.0, -0.1], [0.1, 0.0], [-1.0, 0.5], [0.0, 0.3]])
    u = ctrl.step(0.0, x)
    sigma = x @ S
    want = -(x @ (S @ A) + K * sigma) / sb - rho * np.clip(sigma * sb / eps, -1, 1)
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(ctrl.signals["branch"], (np.abs(sigma * sb) > eps).astype(np.int8))
    # the sign law, eq. (8)
    ctrl = SlidingModeController(cfg.replace(law="sign"), A, b2, S, batch=5)
    u = ctrl.step(0.0, x)
    want = -(x @ (S @ A) + K * sigma) / sb - rho * np.sign(sigma * sb)
    np.testing.assert_allclose(u, want, rtol=1e-12, atol=1e-12)


def test_rho_bound_function_is_called_with_state_and_time():
    """rho(x, t) (Assumption 2, eq. 4) is evaluated per step with the current x and t."""
    calls = []

    def rho(x, t):
        calls.append((x.copy(), t))
        return 1.0 + np.abs(x[:, 0]) + t

    cfg = ControllerConfig(law="sign", rho=rho, sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, B, S, batch=2)
    x = np.array([[1.0, 0.0], [-2.0, 0.0]])
    ctrl.step(0.5, x)
    u_n = ctrl.signals["u_n"]
    np.testing.assert_allclose(u_n, -(1.0 + np.abs(x[:, 0]) + 0.5) * np.sign(x @ S), rtol=1e-14)
    assert len(calls) == 1 and calls[0][1] == 0.5
    np.testing.assert_array_equal(calls[0][0], x)


# --------------------------------------------------------------------------- 4. estimate
def sec5_plant(uncertain=True):
    return UncertainLinearPlant(A, B, DELTA_A if uncertain else None, DELTA_B if uncertain else None)


def test_ude_estimate_converges_to_constant_disturbance():
    """Remark 1: if de/dt = 0, e~ -> 0. Nominal plant, v = 2: e = 2 exactly.

    e~(0) = 2 (e_hat(0) = 0 because sigma*(0) = 0). In continuous time e~ = 2 e^{-t/tau}, i.e.
    1e-4 after 10 tau. The sampled loop adds a first-order term that couples e~ to the slow
    sigma* mode (measured: about 57 h, 5.7e-3 at h = 1e-4, 1.1e-2 at 2e-4), so the test asserts
    (a) |e~| < 1e-2 after 10 tau at h = 1e-4, (b) that residual halves with h (ratio 1.8-2.2:
    a sampling effect, not a bias of the estimator), (c) |e~| < 1e-5 after 2 s (it decays with the
    slow modes, 1.5e-6 measured).
    A failure means the UDE does not estimate a constant lumped uncertainty.
    """
    tau = 1e-3
    residual = {}
    for h in (2e-4, 1e-4):
        cfg = ControllerConfig(law="proposed", tau=tau, sample_time=h)
        ctrl = SlidingModeController(cfg, A, B, S)
        traj = simulate_linear(sec5_plant(False), ctrl, DisturbanceBank([Disturbance("constant", 2.0)]), X0, 2.0)
        e_tilde = 2.0 - traj.signals["e_hat"][0]
        assert abs(e_tilde[0]) == pytest.approx(2.0, abs=1e-12)
        residual[h] = np.max(np.abs(e_tilde[traj.window(10 * tau)]))
        assert abs(e_tilde[-1]) < 1e-5, f"h = {h}: e~ at 2 s = {e_tilde[-1]:.3g}"
    assert residual[1e-4] < 1e-2, f"e~ after 10 tau: {residual[1e-4]:.3g}"
    ratio = residual[2e-4] / residual[1e-4]
    assert 1.8 < ratio < 2.2, f"residual e~ is not O(h): ratio {ratio:.3g} on halving h"


def test_ude_estimate_converges_with_plant_uncertainty():
    """Remark 1 with the Sec. 5 uncertainties and v = 2: e = D x + E u + v settles, e~ -> 0.

    e is computed in the test from the printed Delta-A, Delta-b (D = [-1, -2], E = -0.4).
    After 3 s (15 closed-loop time constants 1/k) |e~| < 1e-6.
    """
    cfg = ControllerConfig(law="proposed", sample_time=2e-4)
    ctrl = SlidingModeController(cfg, A, B, S)
    traj = simulate_linear(sec5_plant(), ctrl, DisturbanceBank([Disturbance("constant", 2.0)]), X0, 4.0)
    e = true_lumped_uncertainty(traj.x[0], traj.u[0], traj.disturbance[0])
    tail = traj.window(3.0)
    err = np.max(np.abs(e[tail] - traj.signals["e_hat"][0, tail]))
    assert err < 1e-6, f"e~ after 3 s = {err:.3g}: the UDE does not converge to a constant e"


@pytest.mark.parametrize("h", [2e-4, 4e-4])
def test_ude_tracks_slow_sinusoid_within_bound_39(h):
    """Sec. 4, eq. (39): |e~| <= mu/(1/tau - |sb|/2) after the transient, mu = sup|de/dt| measured.

    Sec. 5 plant, proposed law, tau = 1 ms, v = 2 sin(0.5 t). mu is taken from the simulated e
    (computed in the test) over [3 s, 6 s], the bound is checked over [4 s, 6 s] (sigma(0) e^{-alpha t}
    and the reaching transient have decayed by then). A failure means the estimate does not track
    a slow disturbance as Sec. 4 promises.
    """
    tau = 1e-3
    cfg = ControllerConfig(law="proposed", tau=tau, sample_time=h)
    ctrl = SlidingModeController(cfg, A, B, S)
    bank = DisturbanceBank([Disturbance("sinusoidal", 2.0, 0.5)])
    traj = simulate_linear(sec5_plant(), ctrl, bank, X0, 6.0)
    e = true_lumped_uncertainty(traj.x[0], traj.u[0], traj.disturbance[0])
    mu = np.max(np.abs(np.diff(e[traj.window(3.0)]))) / h
    bound = mu / (1 / tau - abs(SB) / 2)
    w = traj.window(4.0)
    measured = np.max(np.abs(e[w] - traj.signals["e_hat"][0, w]))
    assert measured <= bound, f"sup|e~| = {measured:.4g} exceeds bound (39) = {bound:.4g}"
    # and it is not vacuous: the first-order UDE's error is about tau |de/dt| (within 20 %)
    assert measured >= 0.8 * tau * mu, f"sup|e~| = {measured:.3g} is far below tau mu = {tau * mu:.3g}"


def test_plant_lumped_uncertainty_matches_printed_decomposition():
    """Assumption 1: Delta-A = b D with D = [-1, -2], Delta-b = b E with E = -0.4; e = D x + E u + v.

    Tolerance 1e-14. The plant must also report the Sec. 5 uncertainty as matched.
    """
    plant = sec5_plant()
    x = np.array([[1.0, 0.0], [0.3, -2.0]])
    u = np.array([0.5, -1.0])
    v = np.array([0.1, 0.2])
    np.testing.assert_allclose(plant.lumped_uncertainty(x, u, v), true_lumped_uncertainty(x, u, v), rtol=0, atol=1e-14)
    assert plant.matched


# --------------------------------------------------------------------------- 5. batches
def _run(cfg, x0, disturbances, t_final=0.5, batch=None):
    bank = DisturbanceBank(disturbances)
    ctrl = SlidingModeController(cfg, A, B, S, batch=batch or len(disturbances))
    return simulate_linear(sec5_plant(), ctrl, bank, x0, t_final)


BATCH_DIST = [
    Disturbance("sinusoidal", 2.0, 1.0),
    Disturbance("sawtooth", 1.0, 3.0),
    Disturbance("constant", -1.5),
    Disturbance("triangular", 0.5, 7.0, 0.3),
]
BATCH_X0 = np.array([[1.0, 0.0], [-0.5, 2.0], [0.2, 0.2], [0.0, -1.0]])
BATCH_EPS = np.array([0.02, 0.2, 2.0, 0.05])
BATCH_TAU = np.array([1e-3, 1e-2, 5e-3, 2e-3])


@pytest.mark.parametrize("law", ["sat", "ude1", "ude2", "proposed"])
def test_batch_equals_single_runs(law):
    """N different runs (x0, eps, tau, disturbance) in one batch equal the N single runs.

    Tolerance 1e-12 relative on every recorded signal. A failure means batch elements leak
    into each other (shared state, broadcasting) and the tables would be wrong.
    """
    h = 1e-3
    cfg = ControllerConfig(law=law, eps=BATCH_EPS, tau=BATCH_TAU, sample_time=h)
    batched = _run(cfg, BATCH_X0, BATCH_DIST)
    for i in range(len(BATCH_DIST)):
        single = _run(cfg.replace(eps=BATCH_EPS[i], tau=BATCH_TAU[i]), BATCH_X0[i], [BATCH_DIST[i]])
        for f in ("x", "u", "sigma", "sigma_star", "u_n", "e_hat", "branch"):
            a, b = _series(batched, f)[i], _series(single, f)[0]
            scale = max(1.0, float(np.max(np.abs(b))))
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=f"{law} run {i} field {f}")


def test_per_element_options_equal_separate_runs():
    """Tuples of gate_variable / integrator_policy / ude_order (one per element) equal separate runs.

    The proposed law from x0 = [1, 0] starts outside the layer when gating on sigma, so the policies
    act. Tolerance 1e-12 relative. A failure means per-element options are mixed up in the batch.
    """
    combos = [
        ("sigma", "integrate", 1),
        ("sigma", "freeze", 2),
        ("sigma", "reset", 1),
        ("sigma", "bumpless", 2),
        ("sigma_star", "freeze", 1),
        ("sigma_star", "integrate", 2),
    ]
    gates, policies, orders = zip(*combos, strict=True)
    h = 5e-4
    cfg = ControllerConfig(
        law="proposed", gate_variable=gates, integrator_policy=policies, ude_order=orders, sample_time=h
    )
    dist = [Disturbance("sinusoidal", 2.0, 1.0)] * len(combos)
    batched = _run(cfg, X0, dist, t_final=1.0)
    assert batched.signals["branch"][:3, 0].tolist() == [1, 1, 1], "gating on sigma should start outside the layer"
    for i, (g, p, o) in enumerate(combos):
        single = _run(cfg.replace(gate_variable=g, integrator_policy=p, ude_order=o), X0, [dist[i]], t_final=1.0)
        for f in ("x", "u", "sigma", "e_hat", "branch"):
            a, b = _series(batched, f)[i], _series(single, f)[0]
            scale = max(1.0, float(np.max(np.abs(b))))
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=f"combo {combos[i]} field {f}")


def test_second_run_of_one_controller_reproduces_the_first_bitwise():
    """The loop calls reset() before a run: a second identical run with the same controller object
    reproduces the first bit for bit (t0, sigma(0), the integrators and the layer state are
    forgotten)."""
    cfg = ControllerConfig(law="proposed", gate_variable="sigma", integrator_policy="integrate", sample_time=1e-3)
    ctrl = SlidingModeController(cfg, A, B, S)
    bank = DisturbanceBank([Disturbance()])
    first = simulate_linear(sec5_plant(), ctrl, bank, X0, 0.3)
    second = simulate_linear(sec5_plant(), ctrl, bank, X0, 0.3)
    np.testing.assert_array_equal(first.u, second.u)
