"""The sampled linear loop of a state feedback through the rig's sensor chain: eigenvalues, no simulation.

A law u_k = -G y_k on the measurement y = [theta, alpha, theta_hat', alpha_hat']
with the velocities from Quanser's second-order high-pass filter of the
measured positions (:class:`udesmc.sensors.Sensors`, discretised by the bilinear
rule at the sample time h) and the plant x' = A x + B u held over each sample
(exact ZOH, :func:`udesmc.lti.zoh`) is the linear map

    X_{k+1} = M X_k,   X = [x (4), filter state of theta (2), filter state of alpha (2)],

with u_k = -(g_p + d g_v) x_pos,k - g_v c xi_k (g_p, g_v the position and
velocity gains, (a, b, c, d) the discrete filter). The loop is stable when every
eigenvalue of M lies inside the unit circle; an eigenvalue at angle phi grows
or decays at the frequency phi/(2 pi h). Quantisation is left out: it is not
linear. This is the check that tells a sensor-chain instability (an eigenvalue
outside) from a quantisation or plant effect (all inside, yet the simulation
misbehaves).
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import errors
from udesmc.control.lqr import QUANSER_Q, QUANSER_R, lqr_gain
from udesmc.control.model_following import TAU_LAYER, design
from udesmc.lti import zoh
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.sensors import SensorConfig, Sensors
from udesmc.signals import reference_model

__all__ = ["loop_matrix", "largest_eigenvalue", "smc_linear_gain", "linear_check"]


def _filter(h: float, cutoff_hz: float, damping: float):
    """Return (a, b, c, d) of the sensor layer's own discretised high-pass filter."""
    s = Sensors(SensorConfig(velocity="highpass", highpass_cutoff_hz=cutoff_hz, highpass_damping=damping), h, 1)
    return s._ad, s._bd, s._cd, s._dd  # noqa: SLF001 - the same matrices the simulation applies


def loop_matrix(A, B, G, h: float, cutoff_hz: float | None = None, damping: float = 0.9) -> np.ndarray:
    """M of the sampled loop (see the module docstring); ``cutoff_hz`` None: true velocities (M is 4x4)."""
    A = errors.shape("A", A, (4, 4))
    B = np.asarray(B, dtype=float).reshape(4)
    G = errors.shape("G", G, (4,))
    errors.positive("h", h)
    Phi, Gam = zoh(A, B, h)
    Gam = np.asarray(Gam).reshape(4)
    if cutoff_hz is None:
        return Phi - np.outer(Gam, G)
    a, b, c, d = _filter(h, cutoff_hz, damping)
    gp, gv = G[:2], G[2:]
    pos = np.eye(4)[:2]  # theta, alpha from x
    M = np.zeros((8, 8))
    M[:4, :4] = Phi + np.outer(Gam, -(gp + gv * d) @ pos)
    M[:4, 4:] = np.outer(Gam, np.concatenate([-gv[0] * c, -gv[1] * c]))
    for j in range(2):
        rows = slice(4 + 2 * j, 6 + 2 * j)
        M[rows, rows] = a
        M[rows, :4] = np.outer(b, pos[j])
    return M


def largest_eigenvalue(M: np.ndarray, h: float) -> dict:
    """Return the eigenvalue of largest magnitude: ``abs``, and its frequency ``hz`` = |angle|/(2 pi h)."""
    ev = np.linalg.eigvals(M)
    lam = ev[int(np.argmax(np.abs(ev)))]
    return {"abs": float(abs(lam)), "hz": float(abs(np.angle(lam)) / (2 * math.pi * h))}


def smc_linear_gain(
    nominal: RigParameters, sliding_poles=(-10.0, -10.0, -10.0), k: float = 5.0, tau: float = TAU_LAYER
) -> np.ndarray:
    """G of the SMC family's linear part on [theta, alpha, theta', alpha'].

    u = u_eq + u_n with u_eq = -(s A_z z + k sigma)/(s b) and the proportional part
    -(1/tau) sigma/(s b) that the sat law has inside its layer (eps = rho tau (s b)^2)
    and the UDE has as its first term: G = (s A_z + (k + 1/tau) s) T / (s b). The
    phase variables z = T x carry alpha and alpha' scaled by -K_stiff/J_arm (z3, z4).
    """
    d = design(nominal, sliding_poles, "physical", *reference_model("unity_dc"))
    return (d.s @ d.A + (k + 1.0 / tau) * d.s) @ d.T / d.sb


def linear_check(nominal: RigParameters, true: RigParameters, rates_hz, cutoffs_hz, damping: float, K=None) -> dict:
    """Largest eigenvalues of the LQR's and the SMC's linear loops, with true and filtered velocities.

    Rows for the nominal and the ``true`` (simulated) plant, each rate and each cutoff
    (None: true velocities). ``K`` defaults to Quanser's LQR on ``nominal``.
    """
    A, B = analytic.theta_alpha_model(nominal)
    if K is None:
        K, _ = lqr_gain(A, B[:, 0], np.diag(QUANSER_Q), QUANSER_R)
    gains = {"lqr": np.asarray(K, dtype=float), "smc_linear_part": smc_linear_gain(nominal)}
    plants = {"nominal": analytic.theta_alpha_model(nominal), "true": analytic.theta_alpha_model(true)}
    rows = []
    for law, G in gains.items():
        for plant, (Ap, Bp) in plants.items():
            for rate in rates_hz:
                for fc in [None, *cutoffs_hz]:
                    h = 1.0 / rate
                    lam = largest_eigenvalue(loop_matrix(Ap, Bp[:, 0], G, h, fc, damping), h)
                    rows.append(
                        {
                            "law": law,
                            "plant": plant,
                            "rate_hz": rate,
                            "cutoff_hz": fc,
                            "max_abs_eigenvalue": lam["abs"],
                            "at_hz": lam["hz"],
                            "stable": lam["abs"] < 1.0,
                        }
                    )
    return {"gains": {k: v.tolist() for k, v in gains.items()}, "damping": damping, "rows": rows}
