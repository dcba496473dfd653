"""The rig's sliding dynamics as linear loop models, and the chatter they predict.

The loop u_n -> sigma of the model-following SMC on the rig: the true plant in
the nominal phase variables, with the equivalent control u_eq of eq. (7) fed
back through the loop's delay (and the motor's L/R lag with inductance). Two
models of it: a continuous one with the ZOH as a delay h/2
(:func:`rig_loop_response`) and the exact sampled one (:func:`rig_sampled_response`,
and in state-space form :func:`rig_sampled_loop`). :func:`predict_rig` turns them into
the limit cycle of the sign or sat law; the formulas are those of
:mod:`udesmc.chatter.prediction` and, where the disturbance biases the relay,
:mod:`udesmc.chatter.biased` (docs/chatter-metrics.md).
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import metrics
from udesmc.chatter import biased as biased_cycles
from udesmc.chatter import prediction
from udesmc.rig import analytic
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.testbed.config import TestbedConfig
from udesmc.testbed.scenario import CHATTER_WINDOW_START, design, resolved_eps, true_parameters

__all__ = [
    "PREDICTED_LAWS",
    "predict_rig",
    "rig_critical_eps",
    "rig_loop_response",
    "rig_sampled_loop",
    "rig_sampled_response",
]

#: the laws whose limit cycle the describing function and the LPRS predict
PREDICTED_LAWS = ("sign", "sat")


def rig_loop_response(cfg: TestbedConfig, lag: float | None = None) -> prediction.Response:
    """Return W(j w) from u_n to sigma for the rig config.

    The loop is its true plant in the nominal phase variables, u_eq of eq. (7) fed back through the
    delay Delta = (n_compute + 1/2) h + actuator delay and, with inductance, a first-order lag L_m/R_m.
    """
    des = design(cfg)
    true = true_parameters(cfg)
    At, Bt = analytic.theta_alpha_model(true)
    Az = des.T @ At @ np.linalg.inv(des.T)
    bz = des.T @ Bt[:, 0]
    h = cfg.controller.sample_time
    delay = (cfg.plant.computation_delay_samples + 0.5) * h + cfg.plant.actuator_delay
    if lag is None:
        lag = true.armature_inductance / true.armature_resistance if cfg.plant.inductance else 0.0
    return prediction.sliding_loop_response(Az, bz, des.s, des.A, des.B, cfg.controller.k, lag, delay)


def _sampled_parts(cfg: TestbedConfig):
    des = design(cfg)
    At, Bt = analytic.theta_alpha_model(true_parameters(cfg))
    Az = des.T @ At @ np.linalg.inv(des.T)
    bz = des.T @ Bt[:, 0]
    h = cfg.controller.sample_time
    d = cfg.plant.computation_delay_samples + int(round(cfg.plant.actuator_delay / h))
    return (Az, bz, des.s, des.A, des.B, cfg.controller.k, h, d)


def rig_sampled_response(cfg: TestbedConfig) -> prediction.Response:
    """Return W_d(e^{j omega h}) of the sampled rig loop.

    The loop is the exact ZOH of the true plant, a delay of n_compute + actuator_delay/h samples
    (rounded), and u_eq of eq. (7) at the samples.
    """
    return prediction.sampled_loop_response(*_sampled_parts(cfg))


def rig_sampled_loop(cfg: TestbedConfig) -> biased_cycles.SampledLoop:
    """Return the loop of :func:`rig_sampled_response` in state-space form, with the disturbance's input."""
    return biased_cycles.SampledLoop.of_plant(*_sampled_parts(cfg))


def disturbance_bias(cfg: TestbedConfig):
    """d(t) of the config as a function of an array of times (the relay's bias), or None without one.

    Once the step has settled the plant rests and the lumped uncertainty the sliding loop sees is
    the matched disturbance d itself (docs/chatter-metrics.md, "Cycles with a bias").
    """
    dc = cfg.disturbance
    if dc.kind == "zero" or dc.amplitude == 0:
        return None
    bank = DisturbanceBank([Disturbance(dc.kind, dc.amplitude, dc.frequency_rad_s)])
    return lambda t: bank(t)[0]


def metrics_window(cfg: TestbedConfig) -> tuple[float, float, int]:
    """(t0, t1, Welch segment in samples) of the chatter metrics of a run of ``cfg``."""
    t1 = cfg.run.t_final
    t0 = min(CHATTER_WINDOW_START, t1 / 2)
    return t0, t1, metrics.welch_segment(int(round((t1 - t0) / cfg.controller.sample_time)) + 1)


def rig_critical_eps(cfg: TestbedConfig, f_min_hz: float) -> float | None:
    """eps* = s b phi*_d: the sat law's layer width above which the sampled in-layer loop is stable."""
    theta_min = 2 * math.pi * f_min_hz * cfg.controller.sample_time
    _, star = prediction.sampled_critical_boundary_layer(rig_sampled_response(cfg), cfg.controller.rho, theta_min)
    return None if star is None else star * design(cfg).sb


def predict_rig(cfg: TestbedConfig, f_min_hz: float) -> dict | None:
    """Prediction for the sign or sat law on the rig (None for the other laws).

    Primary: the exact sampled loop (sign: Tsypkin's symmetric cycles, the one nearest the
    continuous LPRS; sat: in-layer instability + saturation DF). Alternatives: the continuous
    LPRS and harmonic balance with the ZOH as a delay h/2.
    """
    law = cfg.controller.law
    if law not in PREDICTED_LAWS:
        return None
    W, Wd = rig_loop_response(cfg), rig_sampled_response(cfg)
    c = cfg.controller.rho
    h = cfg.controller.sample_time
    w_min, w_max = 2 * math.pi * f_min_hz, 2 * math.pi / h
    sb = design(cfg).sb
    phi = resolved_eps(cfg, sb) / sb
    phi_star_c = prediction.critical_boundary_layer(W, c, w_min, w_max)
    theta_min = w_min * h
    _, phi_star_d = prediction.sampled_critical_boundary_layer(Wd, c, theta_min)
    delay = (cfg.plant.computation_delay_samples + 0.5) * h + cfg.plant.actuator_delay
    extra = {
        "critical_boundary_layer_eps": None if phi_star_d is None else phi_star_d * sb,
        "critical_boundary_layer_eps_continuous": None if phi_star_c is None else phi_star_c * sb,
        "loop": f"rig sliding dynamics: true plant, u_eq through the loop delay ({delay:.3g} s continuous model; "
        "exact ZOH and integer sample delay in the sampled model)",
    }
    if law == "sign":
        hb = prediction.harmonic_balance_relay(W, c, w_min=w_min, w_max=w_max)
        lp = prediction.lprs_relay(W, c, w_min=w_min, w_max=w_max, terms=8001)
        cont = lp if lp.exists else hb
        cycles = [cy for cy in prediction.sampled_relay_cycles(Wd, c, h, max(1, int(1.0 / (2 * h * f_min_hz))))]
        bias = disturbance_bias(cfg)
        if bias is not None:
            biased = _biased_sign(cfg, W, c, bias, w_min, w_max)
            if biased is not None:
                sym = [{**cy.as_dict(), "method": cy.method + ", no bias"} for cy in cycles[:1]]
                return {
                    **biased,
                    "alternatives": biased.pop("alternatives") + sym + [lp.as_dict(), hb.as_dict()],
                    "sampled_cycles_hz": [cy.f_hz for cy in cycles],
                    **extra,
                }
        if not cycles:
            return {**cont.as_dict(), "alternatives": [hb.as_dict()], **extra}
        ref = cont.f_hz if cont.exists else cycles[0].f_hz
        assert ref is not None, "an existing cycle has a frequency"

        def log_distance(cy: prediction.LimitCycle) -> float:
            assert cy.f_hz is not None, "a sampled relay cycle has a frequency"
            return abs(math.log(cy.f_hz / ref))

        best = min(cycles, key=log_distance)
        return {
            **best.as_dict(),
            "alternatives": [lp.as_dict(), hb.as_dict()],
            "sampled_cycles_hz": [cy.f_hz for cy in cycles],
            **extra,
        }
    sat = prediction.sampled_harmonic_balance_sat(Wd, c, phi, h, theta_min)
    hbc = prediction.harmonic_balance_sat(W, c, phi, w_min, w_max)
    out = sat.as_dict()
    if not sat.exists:
        star = extra["critical_boundary_layer_eps"]
        out["method"] += (
            ": no limit cycle" if star is None else f": no limit cycle (eps = {phi * sb:.4g} > eps* = {star:.4g})"
        )
    return {**out, "alternatives": [hbc.as_dict()], **extra}


def _biased_sign(cfg: TestbedConfig, W, c: float, bias, w_min: float, w_max: float) -> dict | None:
    """Predict the sign law's cycle with the disturbance as a slowly varying bias over the metrics window.

    Primary: the exact sampled loop, quasi-static over d(t) (:func:`udesmc.chatter.biased.windowed_cycle`);
    alternative: the continuous loop's asymmetric relay cycle at the bias of the predicted peak.
    """
    t0, t1, nperseg = metrics_window(cfg)
    loop = rig_sampled_loop(cfg)
    win = biased_cycles.windowed_cycle(loop, c, bias, t0, t1, nperseg)
    if win is None:
        return None
    e_peak = win["at_peak"]["bias_v"]
    cont = biased_cycles.biased_relay_continuous(W, c, e_peak, w_min, w_max, relay_sign=loop.relay_sign)
    alt = {
        "f_ch_hz": None if cont is None else cont[0],
        "amplitude": None if cont is None else cont[1],
        "method": f"continuous relay with a bias of {e_peak:.3g} V (Tsypkin's switching conditions, "
        "ZOH as a delay h/2)",
        "duty_cycle": None if cont is None else cont[2],
    }
    return {**win, "alternatives": [alt]}
