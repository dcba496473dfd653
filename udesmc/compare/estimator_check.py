"""The linear check of a law behind an estimator: the predicted status of a ``LAW+ESTIMATOR`` row of ``udesmc compare``.

For the ESO and the Kalman filter the loop of plant, encoders, estimator and the law's linear part is
linear (:mod:`udesmc.estimation.linear`), built from the very controller the run uses (its observer
design and its product matrix) and the run's true plant:

1. **eigenvalues**: the largest |lambda| of the loop on the true plant (and on the nominal one);
   |lambda| >= 1 predicts ``unstable``: the run chatters (a cycle bounded by the +-10 V limit) or
   diverges, which of the two a linear check cannot tell;
2. **noise**: the RMS of the command above 20 Hz for white quantisation noise q^2/12 per encoder (the
   run's encoders; none for ideal sensors): at or above the status rule's floor predicts ``chatters``;
   an amplitude (sqrt(2) x RMS) beyond the voltage limit predicts ``unstable`` (the applied voltage is then
   saturated noise and no linear loop is left), beyond the rule's divergence threshold (100 V commanded,
   without a limit) ``diverges``;
3. **forced response**: the loop's response to the run's reference step and disturbance (the law's
   reference model included) gives the sliding variable, the command and the tracking error; where the
   law has a relay (sign; proposed outside its layer |sigma* s b| > eps), a predicted excursion beyond the
   layer in the status window (sigma's forced response plus three times its noise RMS) predicts
   ``chatters``: the relay then switches at the sample rate.

Otherwise the prediction is ``stable``. The forced response also predicts RMS(y - y_m), max |u| and the
share of samples beyond the voltage limit.

Levant's differentiator is not linear, so its check is not an eigenvalue problem. Its prediction: (1) the
law's loop on the exact state (eigenvalues, as above) for stability, and (2) the differentiator's accuracy
|z_i - y^(i)| <= mu_i L rho^(4 - i), rho = max(h, (eps/L)^(1/4)) with eps = q/2 the quantisation bound
(Levant 2003, Theorem 6; mu_i = 1, an order of magnitude), carried through the law's gains on z: its
amplitude over sqrt(2) against the floor predicts ``chatters``.
"""

from __future__ import annotations

import math
from typing import cast

import numpy as np

from udesmc import metrics
from udesmc.control.model_following import ModelFollowingSMC
from udesmc.estimation import linear, rule
from udesmc.estimation.estimated import EstimatedController
from udesmc.lti import zoh
from udesmc.plants import Plant
from udesmc.rig import analytic
from udesmc.signals import Disturbance, DisturbanceBank, Reference
from udesmc.testbed.config import TestbedConfig
from udesmc.testbed.scenario import CHATTER_WINDOW_START, build, true_parameters

__all__ = ["agrees", "predict_row"]

#: sigma's noise is taken at three times its RMS when the relay's layer is checked
NOISE_SIGMAS = 3.0


def agrees(predicted: str, simulated: str) -> bool:
    """Whether a prediction matches the simulated status: ``unstable`` matches ``chatters`` and ``diverges``."""
    if predicted == "unstable":
        return simulated in ("chatters", "diverges")
    return predicted == simulated


def _law_linear(inner, combine: str) -> tuple[linear.LawLinearPart | None, dict]:
    """Return the linear part of the wrapped law and its relay (``layer``: eps, inf without relay)."""
    if isinstance(inner, ModelFollowingSMC) and type(inner).step is ModelFollowingSMC.step:
        smc = inner.engine.smc
        st = smc.kernel_state
        law = inner.law
        eps = float(smc.eps[0])
        rho = float(smc._rho[0]) if smc._rho is not None else math.nan  # noqa: SLF001
        lin = rule.law_part_from_matrix(st.M[0], st.order, st.sb, law, combine, rho, eps)
        relay = {"sign": 0.0, "proposed": eps}.get(law, math.inf)
        return lin, {"layer": relay, "sb": float(st.sb)}
    K = getattr(inner, "K", None)
    if K is not None and np.shape(K) == (4,):  # Quanser's LQR: u = -K x_hat + K_1 r
        D_w = np.zeros(5)
        D_w[4] = float(K[0])
        return linear.LawLinearPart(
            np.zeros((0, 0)), np.zeros((0, 4)), np.zeros(0), -np.asarray(K, float), 0.0, np.zeros((0, 5)), D_w
        ), {"layer": math.inf, "sb": math.nan}
    return None, {}


def _exogenous(config: TestbedConfig, inner, h: float, samples: int):
    """(w (K, 5) = [z_m, r], d (K,), t (K,)) at the samples: the law's reference model and the disturbance."""
    t = np.arange(samples) * h
    ref = config.reference
    r = Reference(ref.kind, ref.amplitude, ref.frequency_rad_s).at(t)
    dc = config.disturbance
    d = DisturbanceBank([Disturbance(dc.kind, dc.amplitude, dc.frequency_rad_s)])(t)[0]
    w = np.zeros((samples, 5))
    w[:, 4] = r
    design = getattr(inner, "design", None)
    if design is not None:
        Ad, Bd = zoh(design.A_m, design.B_m, h)
        z = np.zeros(4)
        for k in range(samples):
            w[k, :4] = z
            z = Ad @ z + Bd * r[k]
    return w, d, t


def _noise_variance(config: TestbedConfig) -> float:
    """Return the white-noise variance of one encoder in the run: q^2/12 plus the position noise's."""
    s = config.sensors
    q = 2 * math.pi / s.encoder_counts if s.encoder_counts else 0.0
    return q * q / 12.0 + s.noise_std_rad**2


def predict_row(config: TestbedConfig, rule_: metrics.StatusRule) -> dict:
    """Predict one ``LAW+ESTIMATOR`` run (module docstring): ``status``, its ``reason`` and the numbers."""
    parts = build([config], engine="analytic")
    plant = cast(Plant, parts.plant)  # Assembly.plant is typed object; build() always puts a Plant there
    ctrl = parts.controller
    try:
        if not isinstance(ctrl, EstimatedController):
            return {"status": None, "reason": "no estimator"}
        h = ctrl.sample_time
        inner, info = ctrl.inner, ctrl.info
        lin, relay = _law_linear(inner, info["combine"])
        if lin is None:
            return {"status": None, "reason": f"no linear part known for {config.controller.law!r}"}
        true = true_parameters(config)
        At, Bt = analytic.theta_alpha_model(true)
        An, Bn = analytic.theta_alpha_model(parts.design.nominal)
        delay = config.plant.computation_delay_samples
        designs = ctrl.designs
        levant = designs is None
        if designs is None:
            design, select = linear.exact_state()
        else:
            design, select = designs[0], rule.select_matrix(info["name"])
        loop = linear.closed_loop(At, Bt[:, 0], h, design, select, lin, delay)
        eig = linear.largest_eigenvalue(loop.A, h)
        eig_nominal = linear.largest_eigenvalue(linear.closed_loop(An, Bn[:, 0], h, design, select, lin, delay).A, h)
        out = {
            "estimator": dict(info),
            "method": "homogeneity bound of the differentiator, exact-state loop" if levant else "sampled linear loop",
            "max_abs_eigenvalue": eig["abs"],
            "at_hz": eig["hz"],
            "max_abs_eigenvalue_nominal": eig_nominal["abs"],
        }
        floor = rule_.hf_rms_floor_volts
        var = _noise_variance(config)
        if eig["abs"] >= 1.0:
            return {**out, "status": "unstable", "reason": f"|lambda| = {eig['abs']:.4f} at {eig['hz']:.3g} Hz"}
        samples = int(round(config.run.t_final / h)) + 1
        w, d, t = _exogenous(config, inner, h, samples)
        resp = linear.response(loop, w, d)
        window = t >= min(CHATTER_WINDOW_START, t[-1] / 2)
        y_m = w[:, 0]
        lim = config.plant.voltage_limit
        out.update(
            rms_y_minus_ym=float(np.sqrt(np.mean((resp["y"] - y_m) ** 2))),
            max_abs_u=float(np.abs(resp["u"]).max()),
            saturation_fraction=float(np.mean(np.abs(resp["u"]) > lim)) if lim > 0 else 0.0,
        )
        if levant:
            noise_hf, sigma_noise = _levant_noise(ctrl, lin, config, h)
        else:
            noise_hf = linear.noise_rms(loop, h, var, rule.HF_CUTOFF_HZ)["above"] if var > 0 else 0.0
            sigma_noise = (
                linear.noise_rms(loop, h, var, 0.0, output="sigma")["total"] if var > 0 and "sigma" in resp else 0.0
            )
        out["noise_hf_rms_volts"] = noise_hf
        if lim > 0 and math.sqrt(2.0) * noise_hf > lim:
            return {
                **out,
                "status": "unstable",
                "reason": f"the quantisation noise alone ({noise_hf:.3g} V RMS) saturates the +-{lim:g} V limit: "
                "no linear loop is left",
            }
        layer = relay.get("layer", math.inf)
        if "sigma" in resp and math.isfinite(layer):
            excursion = float(np.abs(resp["sigma"][window]).max() + NOISE_SIGMAS * sigma_noise) * abs(relay["sb"])
            out["sigma_sb_peak"], out["layer_eps"] = excursion, layer
            if excursion > layer:
                return {
                    **out,
                    "status": "chatters",
                    "reason": f"the relay acts: |sigma s b| to {excursion:.3g} > {layer:.3g}",
                }
        if math.sqrt(2.0) * noise_hf > rule_.control_diverges_volts:
            return {
                **out,
                "status": "diverges",
                "reason": f"noise {noise_hf:.3g} V RMS: commands beyond {rule_.control_diverges_volts:g} V",
            }
        if noise_hf >= floor:
            return {**out, "status": "chatters", "reason": f"noise {noise_hf:.3g} V above 20 Hz >= {floor:g} V"}
        return {**out, "status": "stable", "reason": f"|lambda| = {eig['abs']:.4f}, noise {noise_hf:.3g} V"}
    finally:
        plant.close()


def _levant_noise(ctrl, lin, config: TestbedConfig, h: float) -> tuple[float, float]:
    """(RMS of u, RMS of sigma) of the differentiator's error bound (module docstring), both over sqrt(2)."""
    L = float(ctrl.info["lipschitz"][0])
    s = config.sensors
    q = 2 * math.pi / s.encoder_counts if s.encoder_counts else 0.0
    eps = q / 2.0 + 3.0 * s.noise_std_rad
    rho = max(h, (eps / L) ** 0.25) if eps > 0 else h
    delta = np.array([L * rho ** (4 - i) for i in range(4)])  # |z_i - y^(i)| bounds, i = 0..3
    Tinv = np.linalg.inv(analytic.phase_variable_transform(ctrl.inner.design.nominal))
    g_z = lin.D @ Tinv  # the law's static gains on z_hat (the integrators' share is slow)
    s_z = (lin.D_s @ Tinv) if lin.D_s is not None else np.zeros(4)
    return float(np.abs(g_z) @ delta / math.sqrt(2)), float(np.abs(s_z) @ delta / math.sqrt(2))
