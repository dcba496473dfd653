"""Model-following form of the laws (Sec. 6): reference model (48), sliding vector by pole
placement, and the error dynamics e' = A e + w + B u that the controller hands to the SMC.

Residual tests: each equation is evaluated on the controller's own numbers and must vanish to
round-off (relative 1e-12 unless stated). A failure means the controller builds e or w from a
different model than the one its docstring states, so the law acts on the wrong system.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg

from udesmc.control import ControllerConfig
from udesmc.control.model_following import ModelFollowingController, sliding_vector_from_poles
from udesmc.errors import ConfigError
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.signals import reference_model
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios

H = 2e-4
POLES = (-10.0, -10.0, -10.0)


# --------------------------------------------------------------------------- reference model (48)
def test_unity_dc_reference_model_has_unit_dc_gain_and_documented_poles():
    """unity_dc (eq. 48 with its last row read so that y_m -> r; docs/paper-errata.md): y_m -> r
    for constant r, i.e. -C A_m^-1 B_m = 1 with C = e_1, and poles -81.1, -1.76 +- 1.60j, -0.35
    as the docstring prints them: each within half a unit of its last printed digit (0.05 for
    -81.1, i.e. 81.14 rounds to 81.1; 0.005 for the others). A failure means the reading of
    eq. (48) changed and the tracking claims change meaning."""
    A_m, B_m = reference_model("unity_dc")
    dc = -np.linalg.solve(A_m, B_m)[0]
    assert dc == pytest.approx(1.0, abs=1e-12)
    poles = np.sort_complex(np.linalg.eigvals(A_m))
    expected = {-81.1: 0.05, -1.76 + 1.60j: 0.005, -1.76 - 1.60j: 0.005, -0.35: 0.005}
    for pole, tol in expected.items():
        nearest = poles[np.argmin(np.abs(poles - pole))]
        assert abs(nearest.real - pole.real) <= tol and abs(nearest.imag - pole.imag) <= tol, (pole, poles)
    assert np.all(poles.real < 0), "the reference model must be stable"


def test_default_reference_model_is_unity_dc():
    A_default, B_default = reference_model()
    A_u, B_u = reference_model("unity_dc")
    np.testing.assert_array_equal(A_default, A_u)
    np.testing.assert_array_equal(B_default, B_u)


def test_printed_reference_model_is_an_integrator():
    """printed (eq. 48 as printed, last row [0, -560, -320, -85]): one pole at 0 (|p| < 1e-9),
    so a constant r ramps y_m; the companion form and the input gain 160 are unchanged."""
    A_m, B_m = reference_model("printed")
    np.testing.assert_array_equal(A_m[3], [0.0, -560.0, -320.0, -85.0])
    np.testing.assert_array_equal(B_m, [0.0, 0.0, 0.0, 160.0])
    np.testing.assert_array_equal(A_m[:3], np.eye(4)[1:])
    poles = np.linalg.eigvals(A_m)
    assert np.min(np.abs(poles)) < 1e-9
    assert np.sum(np.abs(poles) < 1e-9) == 1, "exactly one integrator"


def test_unknown_reference_model_is_a_config_error():
    with pytest.raises(ConfigError, match=r"^reference_model = 'unity' is not allowed; allowed: 'unity_dc', 'printed'"):
        reference_model("unity")


# --------------------------------------------------------------------------- sliding vector
@pytest.mark.parametrize("poles", [(-10.0, -10.0, -10.0), (-3.0, -2 + 1j, -2 - 1j), (-1.0, -5.0, -40.0), (-7.0,)])
def test_sliding_vector_polynomial_has_exactly_the_given_roots(poles):
    """s = [c_0, ..., 1]: the polynomial sum c_i lambda^i has exactly the given roots
    (residual |p(root)| <= 1e-9 |c|, and the computed roots equal the poles within 1e-6
    relative; the triple root is ill-conditioned, checked through the residual and the
    coefficients). A failure means the sliding dynamics on sigma = 0 are not the designed ones."""
    s = sliding_vector_from_poles(poles)
    assert s.shape == (len(poles) + 1,)
    assert s[-1] == 1.0
    coeffs = s[::-1]  # highest power first, for numpy.polyval
    for p in poles:
        assert abs(np.polyval(coeffs, p)) <= 1e-9 * np.abs(s).sum()
    np.testing.assert_allclose(coeffs, np.real(np.poly(poles)), rtol=1e-12)
    if len(set(poles)) == len(poles):
        np.testing.assert_allclose(
            np.sort_complex(np.roots(coeffs)), np.sort_complex(np.array(poles, complex)), rtol=1e-6
        )


def test_default_sliding_vector_is_the_triple_pole_at_minus_10():
    """(lambda + 10)^3 = lambda^3 + 30 lambda^2 + 300 lambda + 1000."""
    np.testing.assert_allclose(sliding_vector_from_poles(POLES), [1000.0, 300.0, 30.0, 1.0], rtol=1e-14)


@pytest.mark.parametrize("poles", [(0.0, -1.0, -2.0), (1.0, -1.0, -2.0), (-1.0, 0.5j, -0.5j), ()])
def test_sliding_poles_not_in_left_half_plane_raise_config_error(poles):
    """Re >= 0 (or no pole at all) gives no stable sliding motion: ConfigError naming the parameter."""
    with pytest.raises(ConfigError, match=r"^sliding_poles = .* is not allowed; allowed: poles with Re < 0$"):
        sliding_vector_from_poles(poles)


def test_sliding_poles_without_their_conjugate_raise_config_error():
    with pytest.raises(ConfigError, match=r"^sliding_poles = .* is not allowed; allowed: conjugate pairs$"):
        sliding_vector_from_poles((-1.0, -2 + 1j, -3.0))


# --------------------------------------------------------------------------- error dynamics (46)
def _controller(law="sat", batch=3, reference=0.5, variant="unity_dc", k=5.0, alpha=5.0):
    nom = RigParameters.paper()
    A, B = analytic.phase_variable_model(nom)
    T = analytic.phase_variable_transform(nom)
    s = sliding_vector_from_poles(POLES)
    A_m, B_m = reference_model(variant)
    sb = float(s @ B[:, 0])
    cfg = ControllerConfig(law=law, k=k, eps=5.0 * 1e-3 * sb * sb, tau=1e-3, rho=5.0, alpha=alpha, sample_time=H)
    ctrl = ModelFollowingController(cfg, A, B[:, 0], s, T, A_m, B_m, lambda t: np.full(batch, reference), batch=batch)
    return ctrl, A, B[:, 0], T, s, A_m, B_m


def _spy(ctrl):
    """Record the (e, s w) the model-following layer hands to the SMC: its input map applied to
    the input vector v_in = [x, z_m, r] of each step (e = v_in E, s w = v_in drift)."""
    calls = []
    inner = ctrl.smc.advance
    imap = ctrl.smc.inputs

    def advance(t, sigma_drift=None):
        assert sigma_drift is None, "the model-following layer passes its drift through the input map"
        v_in = ctrl.smc.v[:, ctrl.smc._cols["in"]].copy()
        calls.append((v_in @ imap.error, v_in @ imap.drift))
        return inner(t)

    ctrl.smc.advance = advance
    return calls


def test_error_and_drift_satisfy_the_error_dynamics_on_the_nominal_plant():
    """For random plant states x, model states z_m and the held r: the controller's e and w
    satisfy (A z + B u) - (A_m z_m + B_m r) = A e + w + B u (nominal plant z' = A z + B u,
    model (48)), with e = T x - z_m. Residual <= 1e-12 relative to the terms."""
    ctrl, A, B, T, s, A_m, B_m = _controller(batch=4)
    calls = _spy(ctrl)
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 4))
    z_m = rng.normal(size=(4, 4))
    ctrl.reset(z_m0=z_m)  # the first step after a reset uses z_m as given
    u = ctrl.step(0.0, x).copy()
    err, s_drift = calls[-1]
    z = x @ T.T
    r = ctrl.r
    np.testing.assert_allclose(err, z - z_m, rtol=0, atol=1e-12 * np.abs(z).max())
    drift = z_m @ (A - A_m).T - r[:, None] * B_m  # w of the error dynamics, written independently
    np.testing.assert_allclose(s_drift, drift @ s, rtol=1e-12, atol=1e-12 * np.abs(drift @ s).max())
    lhs = (z @ A.T + u[:, None] * B) - (z_m @ A_m.T + r[:, None] * B_m)
    rhs = err @ A.T + drift + u[:, None] * B
    scale = np.abs(z @ A.T).max() + np.abs(u[:, None] * B).max()
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("law", ["sat", "proposed"])
def test_equivalent_control_makes_sigma_star_decay_at_rate_k(law):
    """With u = u_eq (no uncertainty), s (A e + w + B u_eq) is sigma' and must equal
    -k sigma* - alpha (sigma - sigma*) (eq. 21-24; for the conventional surface of the sat law
    sigma* = sigma, i.e. sigma' = -k sigma). k = 5 and alpha = 3 differ, so a k in place of
    alpha (or the reverse) shows. Residual <= 1e-9 relative. A failure means u_eq is not the
    equivalent control of the error dynamics the controller states."""
    k, alpha = 5.0, 3.0
    ctrl, A, B, T, s, A_m, B_m = _controller(law=law, batch=3, k=k, alpha=alpha)
    calls = _spy(ctrl)
    rng = np.random.default_rng(2)
    for n in range(5):
        x = rng.normal(scale=0.1, size=(3, 4))
        ctrl.step(n * H, x)
        err, s_drift = calls[-1]
        sig = ctrl.signals
        sigma_dot = (err @ A.T + sig["u_eq"][:, None] * B) @ s + s_drift
        expected = -k * sig["sigma_star"] - alpha * (sig["sigma"] - sig["sigma_star"])
        np.testing.assert_allclose(sig["sigma"], err @ s, rtol=1e-12)
        scale = np.abs(err @ A.T @ s).max() + np.abs(s_drift).max()
        np.testing.assert_allclose(sigma_dot, expected, rtol=0, atol=1e-9 * scale)


def test_reference_model_is_advanced_exactly_with_zoh_on_r():
    """Between samples z_m follows z_m' = A_m z_m + B_m r with r held: after n samples
    z_m = expm-based ZOH solution (1e-12 relative per component; measured 1.2e-15)."""
    ctrl, *_, A_m, B_m = _controller(batch=2, reference=0.5)
    x = np.zeros((2, 4))
    n = 50
    for k in range(n + 1):
        ctrl.step(k * H, x)
    M = np.zeros((5, 5))
    M[:4, :4], M[:4, 4] = A_m * (n * H), B_m * 0.5 * (n * H)
    expected = linalg.expm(M)[:4, 4]  # z_m(0) = 0, constant r = 0.5
    np.testing.assert_allclose(ctrl.z_m, np.broadcast_to(expected, (2, 4)), rtol=1e-12, atol=0)


@pytest.mark.parametrize("engine", ["analytic", "mujoco"])
@pytest.mark.parametrize("law", ["sat", "proposed"])
def test_nominal_plant_without_disturbance_tracks_the_model_essentially_exactly(engine, law):
    """No uncertainty (plant.uncertainty = {}), d = 0, no voltage limit, 1 s at h = 2e-4 s:
    the true lumped uncertainty is zero (|e| < 1e-12 V), y - y_m stays below 1e-5 of the
    0.5 rad step (measured: 1.4e-7 rad, a sampling effect of the step in r), and sigma stays
    below 1e-3 (measured 3.6e-4, from the first samples after the step). A failure means z = T x, the model or
    the design model disagree with the plant even when there is nothing to reject."""
    c = cfgmod.apply_overrides(
        cfgmod.TestbedConfig(),
        [
            "plant.uncertainty={}",
            "disturbance.amplitude=0",
            "plant.voltage_limit=0",
            "run.t_final=1",
            f"controller.sample_time={H}",
            f"plant.timestep={H}",
            f"controller.law={law}",
        ],
    )
    tr = run_scenarios([c], engine=engine).trajectory
    err = tr.extra["z"] - tr.extra["z_m"]
    assert np.abs(tr.extra["e_true"]).max() < 1e-12
    assert np.abs(err[..., 0]).max() < 1e-5 * 0.5
    assert np.abs(tr.signals["sigma"]).max() < 1e-3
    assert np.abs(tr.extra["z_m"][..., 0]).max() > 0.05, "the model must actually move in 1 s"
