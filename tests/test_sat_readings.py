"""The three readings of eq. (9) (``ControllerConfig.sat_reading``): formula residuals, the two
implementations of the gain reading against each other, the constant reading's jumps at the layer
edges and where it holds sigma, and the bad-input messages.
"""

from __future__ import annotations

import numpy as np
import pytest

from udesmc import errors
from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.control.smc import SAT_READINGS
from udesmc.plants import UncertainLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DELTA_A = np.array([[0.0, 0.0], [-1.0, -2.0]])
DELTA_B = np.array([0.0, -0.4])
S = np.array([4.0, 1.0])
SB = float(S @ B)
K = 5.0


def _u_n(reading: str, sigma, rho, eps):
    """u_n of one controller step at states with s x = sigma (x = [0, sigma]), per element."""
    sigma, rho, eps = (np.broadcast_to(np.asarray(v, float), np.shape(sigma)) for v in (sigma, rho, eps))
    cfg = ControllerConfig(law="sat", sat_reading=reading, k=K, rho=rho.copy(), eps=eps.copy(), sample_time=1e-4)
    ctrl = SlidingModeController(cfg, A, B, S, batch=len(sigma))
    x = np.stack([np.zeros_like(sigma), sigma], axis=1)
    u = ctrl.step(0.0, x)
    return ctrl.signals["u_n"], ctrl.signals["branch"], u, ctrl.signals["u_eq"]


def test_each_sat_reading_is_its_formula():
    """u_n of each reading equals its formula at 400 points inside, outside and on the layer edges.

    With z = sigma s b/eps: standard -rho sat(z); gain -(rho/eps) sat(z); constant -rho/eps for
    |z| <= 1 and -rho sgn(z) outside. Also: the branch flag is |z| > 1 and u = u_eq + u_n.
    Residual below 1e-12 relative: the formulas are evaluated in the same floating-point order
    up to one rounding. A failure means a reading is not the law its docstring states.
    """
    rng = np.random.default_rng(5)
    n = 400
    eps = 10.0 ** rng.uniform(-2, 0.5, n)
    rho = 10.0 ** rng.uniform(-1, 1.5, n)
    z = np.concatenate([rng.uniform(-3, 3, n - 4), [1.0, -1.0, 0.0, 1.0 + 1e-9]])
    sigma = z * eps / SB
    z = sigma * SB / eps  # the controller's z, bit for bit
    sat = np.clip(z, -1.0, 1.0)
    expected = {
        "standard": -rho * sat,
        "gain": -(rho / eps) * sat,
        "constant": np.where(np.abs(z) <= 1.0, -rho / eps, -rho * np.sign(z)),
    }
    assert set(expected) == set(SAT_READINGS)
    for reading, want in expected.items():
        u_n, branch, u, u_eq = _u_n(reading, sigma, rho, eps)
        scale = np.maximum(1.0, np.abs(want))
        assert np.max(np.abs(u_n - want) / scale) < 1e-12, reading
        assert np.array_equal(branch, np.abs(z) > 1.0), reading
        assert np.max(np.abs(u - (u_eq + u_n)) / np.maximum(1.0, np.abs(u))) < 1e-12, reading


def test_gain_reading_is_the_standard_law_with_rho_over_eps():
    """Closed loop: sat_reading="gain" with (rho, eps) runs exactly as "standard" with (rho/eps, eps).

    Two implementations of -(rho/eps) sat(sigma s b/eps), the second by the standard branch with a
    rescaled gain; 1 s of the Sec. 5 loop, h = 2e-4, eps = 0.05 and 0.5, sinusoid and sawtooth.
    The floating-point operations are the same, so the trajectories are equal bit for bit.
    """
    eps = np.array([0.05, 0.5, 0.05, 0.5])
    rho = np.full(4, 5.0)
    dists = DisturbanceBank([Disturbance("sinusoidal", 2.0, 1.0)] * 2 + [Disturbance("sawtooth", 2.0, 3.0)] * 2)
    runs = {}
    for reading, gain in (("gain", rho), ("standard", rho / eps)):
        cfg = ControllerConfig(law="sat", sat_reading=reading, k=K, rho=gain, eps=eps, sample_time=2e-4)
        ctrl = SlidingModeController(cfg, A, B, S, batch=4)
        runs[reading] = simulate_linear(
            UncertainLinearPlant(A, B, DELTA_A, DELTA_B), ctrl, dists, np.array([1.0, 0.0]), 1.0, record=("x", "u")
        )
    assert np.array_equal(runs["gain"].x, runs["standard"].x)
    assert np.array_equal(runs["gain"].u, runs["standard"].u)


def test_constant_reading_jumps_at_both_layer_edges_and_the_others_do_not():
    """At z = +-(1 -+ 1e-9) the constant reading jumps by rho/eps - rho (upper) and rho/eps + rho (lower).

    rho = 5, eps = 0.1: jumps of 45 and 55. The standard and gain readings are continuous there:
    their change across the edge is below (their slope) x 2e-9. A failure means the constant
    reading is not eq. (9) as printed, or a continuous reading is not continuous.
    """
    rho, eps, d = 5.0, 0.1, 1e-9
    z = np.array([1.0 - d, 1.0 + d, -1.0 + d, -1.0 - d])  # inside, outside, inside, outside
    sigma = z * eps / SB
    u_n, branch, _, _ = _u_n("constant", sigma, rho, eps)
    assert list(branch) == [False, True, False, True]
    assert u_n[0] - u_n[1] == pytest.approx(-(rho / eps - rho), rel=1e-12)  # -rho/eps -> -rho
    assert u_n[3] - u_n[2] == pytest.approx(rho / eps + rho, rel=1e-12)  # -rho/eps -> +rho
    for reading, slope in (("standard", rho), ("gain", rho / eps)):
        u_n, _, _, _ = _u_n(reading, sigma, rho, eps)
        assert abs(u_n[1] - u_n[0]) <= slope * 2 * d * 1.001, reading
        assert abs(u_n[3] - u_n[2]) <= slope * 2 * d * 1.001, reading


def test_constant_reading_holds_sigma_at_the_lower_layer_edge():
    """Closed loop with the constant reading: sigma s b stays within 2 edge steps of -eps after 2 s.

    rho = 5, eps = 0.2, h = 2e-4, 4 s, sinusoid and sawtooth of amplitude 2 at 1 rad/s. Inside
    the layer u_n = -rho/eps drives sigma s b down by at most one edge step
    h (1 + E) (s b)^2 (rho/eps)/eps = 0.015 eps per sample; below the edge u_n = +rho drives it
    back up ((1 + E) rho = 3 exceeds |v| <= 2 plus the small state terms), so it switches in a
    band of about one edge step around -eps: bound 2 edge steps. And it spends a large part of the time
    (> 30 %) outside the layer.
    A failure means the reading does not behave as its docstring says.
    """
    rho, eps, h = 5.0, 0.2, 2e-4
    cfg = ControllerConfig(law="sat", sat_reading="constant", k=K, rho=rho, eps=eps, sample_time=h)
    ctrl = SlidingModeController(cfg, A, B, S, batch=2)
    bank = DisturbanceBank([Disturbance("sinusoidal", 2.0, 1.0), Disturbance("sawtooth", 2.0, 1.0)])
    traj = simulate_linear(
        UncertainLinearPlant(A, B, DELTA_A, DELTA_B), ctrl, bank, np.array([1.0, 0.0]), 4.0, record=("sigma", "branch")
    )
    w = traj.window(2.0)
    edge_step = h * (1.0 - 0.4) * SB**2 * (rho / eps) / eps
    offset = traj.signals["sigma"][:, w] * SB / eps + 1.0
    assert np.max(np.abs(offset)) <= 2 * edge_step, np.max(np.abs(offset))
    assert np.all(traj.signals["branch"][:, w].mean(axis=1) > 0.3)


def test_bad_sat_reading_is_a_config_error_naming_it():
    """An unknown reading, or a non-standard reading with another law, is one clear ConfigError."""
    with pytest.raises(
        errors.ConfigError, match=r"sat_reading = 'printed' is not allowed; allowed: 'standard', 'gain', 'constant'"
    ):
        ControllerConfig(law="sat", sat_reading="printed")
    with pytest.raises(errors.ConfigError, match=r"sat_reading = 'gain' is not allowed with law = 'proposed'"):
        ControllerConfig(law="proposed", sat_reading="gain")
    assert ControllerConfig(law="proposed").sat_reading == "standard"
