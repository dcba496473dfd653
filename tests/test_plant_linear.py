"""The uncertain LTI plant's exact sampled map against solve_ivp, and its batching."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from udesmc.plants import UncertainLinearPlant

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DELTA_A = np.array([[0.0, 0.0], [-1.0, -2.0]])
DELTA_B = np.array([0.0, -0.4])
A_TRUE, B_TRUE = A + DELTA_A, B + DELTA_B


def v_smooth(t):
    return 0.5 + np.sin(3.0 * t) + 0.3 * np.cos(11.0 * t)


def propagate(plant, x0, u_held, h, substeps, v):
    """x[k+1] = Phi x + Gamma u[k] + sum_q Psi_q v(t_k + node_q), for a single run (N = 1)."""
    phi, gam, psi, nodes = plant.sample_map(h / substeps, substeps, 1)
    x = np.array(x0, float)
    out = [x.copy()]
    for k, uk in enumerate(u_held):
        tk = k * h
        x = phi @ x + gam * uk + v(tk + nodes) @ psi
        out.append(x.copy())
    return np.array(out)


def reference(x0, u_held, h, v):
    """solve_ivp (DOP853, rtol 1e-12, atol 1e-14) of x' = A_t x + b_t u + b v(t), piece by piece."""
    x = np.array(x0, float)
    out = [x.copy()]
    for k, uk in enumerate(u_held):
        sol = solve_ivp(
            lambda t, y, uk=uk: A_TRUE @ y + B_TRUE * uk + B * v(t),
            (k * h, (k + 1) * h),
            x,
            method="DOP853",
            rtol=1e-12,
            atol=1e-14,
        )
        x = sol.y[:, -1]
        out.append(x.copy())
    return np.array(out)


@pytest.mark.parametrize("substeps", [1, 4])
def test_exact_step_matches_solve_ivp_open_loop(substeps):
    """Open loop, held u and a smooth disturbance: the exact ZOH map + 3-point Gauss-Legendre
    quadrature equals solve_ivp over 40 samples of h = 0.05 s, within the quadrature's error.

    The LTI part is exact (expm); GL3 over a step delta has error
    delta^7 (3!)^4 / (7 (6!)^3) sup|f^(6)| with f = e^{A_t (delta - s)} b v, bounded here by
    sup|v^(6)| (1 + ...) ~ 0.3 * 11^6 + 3^6 (the expm factor's derivatives add < 10 %, so x2 margin).
    Summed over the steps: about 2e-8 for delta = 0.05 (8e-10 measured), and the 1e-11 floor
    for delta = 0.0125.
    A failure above that means Phi, Gamma or the disturbance weights are wrong.
    """
    h = 0.05
    u_held = np.sin(np.arange(40) * 0.7) * 3.0
    plant = UncertainLinearPlant(A, B, DELTA_A, DELTA_B)
    got = propagate(plant, [1.0, 0.0], u_held, h, substeps, v_smooth)
    want = reference([1.0, 0.0], u_held, h, v_smooth)
    err = np.max(np.abs(got - want))
    delta = h / substeps
    gl3 = delta**7 * 6**4 / (7 * 720**3) * 2 * (0.3 * 11**6 + 3**6)
    tol = 40 * substeps * gl3 + 1e-11
    assert err < tol, f"exact step differs from solve_ivp by {err:.3g} (allowed {tol:.3g})"


def test_sample_map_composes_substeps():
    """The map over m substeps equals m single substeps applied in turn (1e-13 relative)."""
    plant = UncertainLinearPlant(A, B, DELTA_A, DELTA_B)
    h, m = 0.02, 5
    u_held = np.array([1.5, -2.0, 0.3])
    coarse = propagate(plant, [0.3, -0.2], u_held, h, m, v_smooth)
    fine = propagate(plant, [0.3, -0.2], np.repeat(u_held, m), h / m, 1, v_smooth)[::m]
    np.testing.assert_allclose(coarse, fine, rtol=1e-13, atol=1e-14)


def test_batched_uncertainty_per_element():
    """delta_A of shape (N, n, n), delta_b (N, n): each element gets its own exact map (1e-14)."""
    dA = np.stack([DELTA_A, 0.5 * DELTA_A, np.zeros((2, 2))])
    db = np.stack([DELTA_B, 0.5 * DELTA_B, np.zeros(2)])
    batched = UncertainLinearPlant(A, B, dA, db)
    phi, gam, psi, _ = batched.sample_map(0.01, 2, 3)
    assert phi.shape == (3, 2, 2) and gam.shape == (3, 2) and psi.shape == (3, 6, 2)
    for i in range(3):
        single = UncertainLinearPlant(A, B, dA[i], db[i])
        p1, g1, q1, _ = single.sample_map(0.01, 2, 1)
        np.testing.assert_allclose(phi[i], p1, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(gam[i], g1, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(psi[i], q1, rtol=1e-14, atol=1e-15)


def test_batched_lumped_uncertainty_is_the_matched_decomposition():
    """With a 3-D delta_A (one per element), e = D x + E u + v with D = [-1, -2], E = -0.4 for the
    Sec. 5 plant (1e-14); test_control checks the 2-D path."""
    plant = UncertainLinearPlant(A, B, DELTA_A[None], DELTA_B)
    assert plant.matched
    x = np.array([[1.0, 0.0]])
    e = plant.lumped_uncertainty(x, np.array([2.0]), np.array([0.5]))
    np.testing.assert_allclose(e, [-1.0 - 0.8 + 0.5], rtol=0, atol=1e-14)
