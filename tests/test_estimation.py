"""The estimators between the sensors and the law (udesmc.estimation, docs/estimation.md), from first principles."""

import math

import numpy as np
import pytest

from udesmc import errors, jit
from udesmc.control.model_following import ModelFollowingSMC
from udesmc.estimation import estimated, levant, linear, observer, rule, split_law
from udesmc.estimation.estimated import EstimatedController
from udesmc.lti import zoh
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.simulation import kernel
from udesmc.testbed import config as cfgmod
from udesmc.testbed.config import TestbedConfig
from udesmc.testbed.scenario import build, run_scenarios, true_parameters

NOMINAL = RigParameters.paper()
Q_RIG = 2 * math.pi / 4096
RIG = [
    "controller.sample_time=0.001",
    "sensors.encoder_counts=4096",
    'sensors.velocity="highpass"',
    "plant.voltage_limit=10.0",
    "plant.engine=analytic",
]


def _cfg(*sets, t_final=1.0):
    return cfgmod.apply_overrides(TestbedConfig(), [*RIG, f"run.t_final={t_final}", *sets])


def _eso(h, w, order=1):
    Az, Bz = analytic.phase_variable_model(NOMINAL)
    return observer.eso_design(Az, Bz[:, 0], analytic.phase_variable_transform(NOMINAL), h, w, order)


# --------------------------------------------------------------------------------------------- ESO
@pytest.mark.parametrize("order", [1, 2, 3])
@pytest.mark.parametrize("h,w", [(1e-3, 20.0), (1e-3, 73.0), (2e-3, 70.0), (1e-4, 300.0)])
def test_eso_error_dynamics_have_every_pole_at_exp_minus_w_h(h, w, order):
    """The characteristic polynomial of Phi - Phi M C is (z - exp(-w h))^n, coefficient by coefficient, and
    (Phi - Phi M C - lam I)^n vanishes (a repeated pole: the eigenvalues themselves scatter by eps^(1/n))."""
    d = _eso(h, w, order)
    lam = math.exp(-w * h)
    F = d.error_matrix
    n = F.shape[0]
    assert n == 4 + order
    np.testing.assert_allclose(np.poly(F), np.poly(np.full(n, lam)), rtol=0, atol=1e-9)
    nil = np.linalg.matrix_power(F - lam * np.eye(n), n)
    assert np.abs(nil).max() <= 1e-9 * max(1.0, np.abs(F).max()) ** n


def test_eso_filter_gain_is_the_predictor_gain_mapped_back_by_phi():
    """The filter form's M and Ackermann's predictor gain L agree: Phi M = L gives the same error matrix."""
    d = _eso(1e-3, 73.0)
    L = observer.place_repeated(d.Phi, d.C[0], math.exp(-0.073))
    np.testing.assert_allclose(d.Phi @ d.M[:, 0], L, rtol=1e-12, atol=0)
    np.testing.assert_allclose(d.error_matrix, d.Phi - np.outer(L, d.C[0]), rtol=0, atol=1e-12)


def test_eso_estimates_a_constant_lumped_uncertainty_without_error():
    """On its own model with e constant the ESO converges to z and e exactly (the extended state's job)."""
    e_true = 0.7
    d = _eso(1e-3, 73.0)
    st = observer.new_observer_state([d], np.array([[1.0], [1.0], [0.0], [0.0]]), 1, 0.0, 0)
    T_inv = np.linalg.inv(analytic.phase_variable_transform(NOMINAL))
    xe = np.zeros(5)
    xe[4] = e_true
    for k in range(3000):
        u = 0.5 * math.sin(0.01 * k)
        x = T_inv @ xe[:4]
        observer.observe(st, np.array([[x[0], x[1], 0.0, 0.0]]))
        observer.predict(st, np.array([u]))
        xe = d.Phi @ xe + d.Gam * u
    assert st.ehat[0] == pytest.approx(e_true, abs=1e-9)


@pytest.mark.parametrize("order", [2, 3])
def test_the_generalised_eso_tracks_a_polynomial_uncertainty_of_its_order_without_error(order):
    """With e'' = 0 (order 2) or e''' = 0 (order 3) in its model the ESO follows a ramp or a parabola of e
    with no steady error; one order lower it lags (the constant-e ESO lags a ramp by 5 e'/w, which the law's
    compliance turns into tracking error: docs/estimation.md)."""
    h, w = 1e-3, 40.0
    Az, Bz = analytic.phase_variable_model(NOMINAL)
    T_inv = np.linalg.inv(analytic.phase_variable_transform(NOMINAL))
    Ae, Be = observer._extended(Az, Bz[:, 0], order)
    Phi_world, Gam_world = zoh(Ae, Be, h)  # the world: e a polynomial of degree order - 1

    def final_error(model_order):
        st = observer.new_observer_state([_eso(h, w, model_order)], np.array([[1.0], [1.0], [0.0], [0.0]]), 1, 0.0, 0)
        xe = np.zeros(4 + order)
        xe[4 : 4 + order] = [0.3, 2.5, -1.2][:order]  # e = 0.3 V + 2.5 V/s t (- 0.6 V/s^2 t^2)
        for k in range(4000):
            u = 0.5 * math.sin(0.01 * k)
            x = T_inv @ xe[:4]
            observer.observe(st, np.array([[x[0], x[1], 0.0, 0.0]]))
            err = st.ehat[0] - xe[4]
            observer.predict(st, np.array([u]))
            xe = Phi_world @ xe + Gam_world * u
        return err, xe[4]

    err, e_end = final_error(order)
    assert abs(err) <= 1e-6 * max(1.0, abs(e_end))
    lag, _ = final_error(order - 1)
    assert abs(lag) > 1e-3


# ------------------------------------------------------------------------------------------ Kalman
@pytest.mark.parametrize("order,h,bound", [(1, 1e-3, 20.0), (2, 1e-3, 20.0), (2, 2e-3, 500.0)])
def test_kalman_gain_is_the_dare_solution(order, h, bound):
    """P solves the filter Riccati equation (its residual is round-off against |P|), and the gain equals the one of
    an independent solution: the Riccati recursion iterated from P = 0 until it stops changing."""
    d = rule.kalman_for(NOMINAL, h, Q_RIG, bound, order)
    Q, R = observer.kalman_noise(h, Q_RIG, bound, order)
    assert observer.riccati_residual(d, Q, R) <= 1e-10 * np.abs(d.P).max()
    Phi, C = d.Phi, d.C
    P = np.zeros_like(Phi)
    for _ in range(200_000):
        S = C @ P @ C.T + R
        P_next = Phi @ P @ Phi.T - Phi @ P @ C.T @ np.linalg.solve(S, C @ P @ Phi.T) + Q
        if np.abs(P_next - P).max() <= 1e-15 * np.abs(P_next).max():
            P = P_next
            break
        P = P_next
    M_iter = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    np.testing.assert_allclose(d.M, M_iter, rtol=1e-6, atol=1e-9 * np.abs(d.M).max())
    assert np.abs(np.linalg.eigvals(d.error_matrix)).max() < 1.0  # the steady-state filter is stable


# ------------------------------------------------------------------------------------------ Levant
def _levant_errors(h, L=1.0, t_final=20.0):
    st = levant.new_levant_state(L, np.eye(4), h, 1)
    worst = np.zeros(4)
    for k in range(int(round(t_final / h))):
        t = k * h
        levant.differentiate(st, np.array([[math.sin(t), 0.0, 0.0, 0.0]]))
        if t >= t_final / 2:  # after the finite-time convergence
            true = np.array([math.sin(t), math.cos(t), -math.sin(t), -math.cos(t)])
            worst = np.maximum(worst, np.abs(st.zhat[0] - true))
    return worst


def test_levant_error_shrinks_with_the_sample_time_at_its_theoretical_order():
    """On f = sin t (|f''''| <= L = 1) the error of z_i falls as h^(4 - i) (Levant 2003): halving h divides the
    error of y, y', y'', y''' by 2^4, 2^3, 2^2, 2^1 (measured slopes within 0.3 of 4, 3, 2, 1)."""
    errs = [_levant_errors(h) for h in (0.02, 0.01, 0.005)]
    for coarse, fine in zip(errs[:-1], errs[1:], strict=True):
        slopes = np.log2(coarse / fine)
        np.testing.assert_allclose(slopes, [4.0, 3.0, 2.0, 1.0], atol=0.3)


def test_levant_bound_from_the_bandwidth_is_q_w_to_the_fourth():
    assert levant.lipschitz_from_bandwidth(50.0, Q_RIG) == pytest.approx(Q_RIG * 50.0**4, rel=1e-15)


# ------------------------------------------------------------------------------- "measured" = today
#: pins: made at main 444e78d (before the estimators) with `git archive 444e78d udesmc | tar -x -C SRC` and
#: `PYTHONPATH=SRC python -c ...` running these configs on the numpy path: sum(u), u at the last sample, sum of
#: the law's e_hat signal and theta at the last sample (analytic rig, 1 kHz, 4096 counts, high-pass, 1 s)
MEASURED_PINS = {
    "ude1": (-4904.360633823874, -22.22066678607581, 4952.913581477304, 0.0996365154025029),
    "proposed": (-818.8498340095964, -4.925793844416248, 4937.7010964274705, 0.188179236047508),
    "sat": (-825.0637303135446, -4.931124169137986, 0.0, 0.18854832699423704),
}


@pytest.mark.parametrize("law", sorted(MEASURED_PINS))
def test_estimator_measured_gives_the_numbers_of_main_to_the_bit(law):
    cfg = _cfg(f"controller.law={law}", 'controller.estimator="measured"')
    assert not isinstance(build([cfg]).controller, EstimatedController)  # the bare law, as before
    with jit.disabled():
        tr = run_scenarios([cfg]).trajectory
    got = (float(tr.u[0].sum()), float(tr.u[0, -1]), float(tr.signals["e_hat"][0].sum()), float(tr.x[0, -1, 0]))
    assert got == MEASURED_PINS[law]


# --------------------------------------------------------------------------------- the wrapper
def test_replace_puts_minus_e_hat_in_place_of_the_ude_term():
    """ude1+kalman, replace: u_n = -e_hat of the estimator at every sample, u = u_eq + u_n, no UDE."""
    with jit.disabled():
        tr = run_scenarios([_cfg("controller.law=ude1", "controller.estimator=kalman")]).trajectory
    s = tr.signals
    np.testing.assert_array_equal(s["u_n"], -s["est_e"])
    np.testing.assert_array_equal(s["e_hat"], s["est_e"])
    np.testing.assert_array_equal(tr.u, s["u_eq"] + s["u_n"])


def test_both_adds_e_hat_to_the_ude_estimate():
    with jit.disabled():
        tr = run_scenarios(
            [_cfg("controller.law=ude1", "controller.estimator=kalman", 'controller.estimator_combine="both"')]
        ).trajectory
    s = tr.signals
    np.testing.assert_allclose(s["u_n"], -s["e_hat"], rtol=0, atol=0)
    assert np.abs(s["e_hat"] - s["est_e"]).max() > 1e-6  # the UDE's share is there


def test_the_estimator_reads_only_the_positions():
    """The sensors' velocity filter does not reach a law behind an estimator: the 23.87 Hz and 50 Hz filters give
    the same command."""
    with jit.disabled():
        a = run_scenarios([_cfg("controller.estimator=eso")]).trajectory
        b = run_scenarios([_cfg("controller.estimator=eso", "sensors.highpass_cutoff_hz=50.0")]).trajectory
    np.testing.assert_array_equal(a.u, b.u)


class _Recorder:
    """A plugin that records what it is given (a proportional law on the link angle)."""

    def __init__(self, ctx):
        self.sample_time, self.ctx, self.seen, self.signals = ctx.sample_time, ctx, [], {}
        self.reference = ctx.reference

    def reset(self):
        self.seen.clear()

    def step(self, t, y):
        est = self.ctx.estimate
        self.seen.append(
            (y.copy(), est.x_hat.copy(), est.z_hat.copy(), None if est.e_hat is None else est.e_hat.copy())
        )
        return 5.0 * (self.reference(t) - (y[:, 0] + y[:, 1]))


def test_a_plugin_receives_x_hat_as_y_and_the_whole_estimate_in_its_context(monkeypatch):
    import sys
    import types

    mod = types.ModuleType("estimation_plugin_probe")
    mod.Recorder = _Recorder
    monkeypatch.setitem(sys.modules, "estimation_plugin_probe", mod)
    parts = build([_cfg("controller.law=estimation_plugin_probe:Recorder", "controller.estimator=kalman")])
    ctrl = parts.controller
    assert isinstance(ctrl, EstimatedController) and ctrl.info["combine"] == "feed"
    ctrl.reset()
    y = np.array([[0.01, 0.0, 0.3, 0.0]])
    ctrl.step(0.0, y)
    ctrl.step(0.001, y)
    inner = ctrl.inner.inner  # behind the plugin guard
    seen_y, x_hat, z_hat, e_hat = inner.seen[-1]
    np.testing.assert_array_equal(seen_y, x_hat)
    np.testing.assert_array_equal(x_hat, ctrl.est_state.xhat)
    np.testing.assert_allclose(z_hat, x_hat @ analytic.phase_variable_transform(NOMINAL).T, rtol=1e-12, atol=1e-15)
    assert e_hat is not None and inner.ctx.estimate.name == "kalman"
    assert not np.array_equal(seen_y, y)  # the sensors' own output (with its velocities) is not what it gets


@pytest.mark.parametrize(
    "sets,message",
    [
        (["controller.estimator=foo"], "controller.estimator = 'foo' is not allowed"),
        (['controller.estimator_combine="sideways"'], "controller.estimator_combine = 'sideways' is not allowed"),
        (["controller.estimator=levant", 'controller.estimator_combine="replace"'], "has no estimate of e"),
        (["controller.law=lqr", "controller.estimator=eso", 'controller.estimator_combine="replace"'], "lqr"),
        (["controller.disturbance_order=4"], "controller.disturbance_order = 4 is not allowed; allowed: 0, 1, 2, 3"),
        (["controller.observer_bandwidth=-1"], "controller.observer_bandwidth"),
    ],
)
def test_a_bad_estimator_setting_is_a_one_line_error_naming_it(sets, message):
    with pytest.raises(errors.ConfigError, match=message.replace("(", r"\(")) as info:
        build([_cfg(*sets)])
    assert "\n" not in str(info.value)


def test_law_plus_estimator_splits_only_on_an_estimator_name():
    assert split_law("proposed+eso") == ("proposed", "eso")
    assert split_law("dir+x/file.py:Cls+kalman") == ("dir+x/file.py:Cls", "kalman")
    assert split_law("dir+x/file.py:Cls") == ("dir+x/file.py:Cls", "measured")
    assert split_law("sat") == ("sat", "measured")


# --------------------------------------------------------------------------- compiled = numpy
@pytest.mark.compiled
def test_compiled_loop_behind_an_estimator_equals_the_numpy_path():
    # the MuJoCo engine: the compiled loop steps MuJoCo's rig (the analytic engine of RIG has no compiled body)
    cfg = _cfg("controller.law=proposed", "controller.estimator=kalman", "plant.engine=mujoco", t_final=0.5)
    before = kernel.runs()[0]
    compiled = run_scenarios([cfg]).trajectory
    assert kernel.runs()[0] > before, "closed_loop did not run the compiled body"
    with jit.disabled():
        plain = run_scenarios([cfg]).trajectory
    np.testing.assert_array_equal(compiled.u, plain.u)
    for name, values in plain.signals.items():
        np.testing.assert_array_equal(compiled.signals[name], values, err_msg=name)


def _estimator_body(st, ys, us, out):
    """The estimator alone over a block of samples: estimate, keep z_hat, predict (compiled or numpy)."""
    for k in range(ys.shape[0]):
        estimated.estimate(st, ys[k])
        out[k] = st.zhat
        estimated.predict(st, us[k])


@pytest.mark.compiled
@pytest.mark.parametrize("kind", ["eso", "levant"])
def test_compiled_estimator_kernels_equal_the_numpy_kernels(kind):
    """The estimator's kernels alone, compiled and in numpy, on the same measurements (per-element gains)."""
    rng = np.random.default_rng(3)
    T = analytic.phase_variable_transform(NOMINAL)

    def make():
        if kind == "levant":
            return levant.new_levant_state([3e5, 1e4], T, 1e-3, 2)
        d1, d2 = _eso(1e-3, 50.0), _eso(1e-3, 73.0)
        return observer.new_observer_state([d1, d2], np.array([[1.0], [1.0], [0.0], [0.0]]), 2, 10.0, 1)

    ys = np.round(rng.normal(0.0, 0.01, (400, 2, 4)) / Q_RIG) * Q_RIG
    us = rng.normal(0.0, 3.0, (400, 2))
    a, b = make(), make()
    out_a, out_b = np.zeros((400, 2, 4)), np.zeros((400, 2, 4))
    jit.compile(_estimator_body)(a, ys, us, out_a)
    with jit.disabled():
        _estimator_body(b, ys, us, out_b)
    np.testing.assert_array_equal(out_a, out_b)


# ------------------------------------------------------------------------------ the linear loop
def test_the_noise_of_the_loop_equals_a_simulation_of_it_with_white_noise():
    """The Lyapunov RMS of u equals the RMS of the same loop driven by 200 000 samples of white noise (3 %)."""
    h = 1e-3
    law = rule.law_part(NOMINAL, "ude1", "replace", h)
    A, B = analytic.theta_alpha_model(NOMINAL)
    loop = linear.closed_loop(A, B[:, 0], h, _eso(h, 73.0), rule.select_matrix("eso"), law)
    predicted = linear.noise_rms(loop, h, Q_RIG**2 / 12.0, 20.0)["total"]
    rng = np.random.default_rng(0)
    n = rng.normal(0.0, Q_RIG / math.sqrt(12.0), (200_000, 2))
    X = np.zeros(loop.A.shape[0])
    u = np.empty(len(n))
    for k in range(len(n)):
        u[k] = loop.c["u"] @ X + loop.dn["u"] @ n[k]
        X = loop.A @ X + loop.B_n @ n[k]
    assert np.sqrt(np.mean(u[20_000:] ** 2)) == pytest.approx(predicted, rel=0.03)


def test_on_the_nominal_plant_the_loop_does_not_depend_on_the_observer_bandwidth():
    """Separation: the replace loop's slowest eigenvalue on the nominal plant is the law's, at any w_o."""
    h = 1e-3
    law = rule.law_part(NOMINAL, "ude1", "replace", h)
    A, B = analytic.theta_alpha_model(NOMINAL)
    rates = [
        linear.largest_eigenvalue(linear.closed_loop(A, B[:, 0], h, _eso(h, w), rule.select_matrix("eso"), law).A, h)
        for w in (60.0, 100.0, 200.0)
    ]
    for r in rates[1:]:
        assert r["rate"] == pytest.approx(rates[0]["rate"], rel=1e-6)


def test_the_rule_takes_the_fastest_eso_within_the_noise_budget():
    h = 1e-3
    w = rule.eso_bandwidth(NOMINAL, h, Q_RIG)
    law = rule.law_part(NOMINAL, "proposed", "replace", h)
    budget = rule.NOISE_SHARE * 0.1

    def noise(bandwidth):
        return rule.observer_noise(_eso(h, bandwidth), rule.select_matrix("eso"), NOMINAL, law, h, Q_RIG)["above"]

    assert noise(w) <= budget < noise(1.01 * w)


@pytest.mark.parametrize("h", [1e-3, 2e-3])
def test_the_separation_rule_is_the_fixed_point_of_the_noise_budget_and_the_ratio(h):
    """w_c = w_o / N, and w_o is the fastest ESO whose noise with the law at w_o / N fits the budget (the
    attempt of docs/estimation.md)."""
    ratio, order = 2.5, 2
    w_o, w_c = rule.separated_bandwidths(NOMINAL, h, Q_RIG, ratio, order)
    assert w_c == pytest.approx(w_o / ratio, rel=1e-12)
    budget = rule.NOISE_SHARE * 0.1

    def noise(w):
        law = rule.law_part(NOMINAL, "proposed", "replace", h, 5.0, 1e-3, 5.0, 0.0, (-w / ratio,) * 3)
        return rule.observer_noise(_eso(h, w, order), rule.select_matrix("eso"), NOMINAL, law, h, Q_RIG)["above"]

    assert noise(w_o) <= budget < noise(1.01 * w_o)
    # the stiffer law takes its share of the budget: the observer is slower than the rule's at the paper's gains
    assert w_o < rule.eso_bandwidth(NOMINAL, h, Q_RIG, order=order)


def test_the_sec6_plant_is_what_the_linear_check_closes_the_loop_on():
    cfg = _cfg("controller.estimator=kalman")
    assert true_parameters(cfg) == NOMINAL.scaled(**cfg.plant.uncertainty)
    assert isinstance(build([cfg]).controller.inner, ModelFollowingSMC)


# ------------------------------------------------------------------------------------ recording
def test_the_recording_shows_each_estimate_against_the_true_value_in_a_view_of_its_own():
    """Behind an estimator the recorded series hold z_hat and e_hat beside z and e, and the view plan has one
    view per pair in the row "estimation"; without an estimator neither the series nor the views exist."""
    from udesmc.recording.catalog import view_plan
    from udesmc.testbed.scenario import recording_series

    with jit.disabled():
        est = run_scenarios([_cfg("controller.estimator=kalman", t_final=0.2)]).trajectory
        bare = run_scenarios([_cfg(t_final=0.2)]).trajectory
    series = recording_series(est, 0)
    for stem, j in (("y", 0), ("y_dot", 1), ("y_ddot", 2), ("y_dddot", 3)):
        np.testing.assert_array_equal(series[f"estimation/{stem}"], est.extra["z"][0, :, j])
        np.testing.assert_array_equal(series[f"estimation/{stem}_hat"], est.signals[f"est_{stem}"][0])
    np.testing.assert_array_equal(series["estimation/e"], est.extra["e_true"][0])
    np.testing.assert_array_equal(series["estimation/e_hat"], est.signals["est_e"][0])
    views = [v for v in view_plan(series, voltage_limit=10.0) if v.group == "estimation"]
    assert [v.keys for v in views] == [
        (f"estimation/{s}", f"estimation/{s}_hat") for s in ("y", "y_dot", "y_ddot", "y_dddot", "e")
    ]
    plain = recording_series(bare, 0)
    assert not any(k.startswith("estimation/") for k in plain)
    assert not [v for v in view_plan(plain, voltage_limit=10.0) if v.group == "estimation"]
