"""python-control's describing-function analysis agrees with the chatter study's harmonic balance.

Every continuous-loop case of the chatter study (``experiments/chatter.toml``) whose prediction uses
the saturation describing function is solved twice:

* ours: ``udesmc.chatter.prediction.harmonic_balance_sat`` on the loop response
  ``prediction.sliding_loop_response`` (exact delay e^{-j w D});
* python-control's: the same loop assembled with ``control.interconnect`` from the plant's state
  space, the equivalent-control gain, a first-order lag and an order-8 Pade delay, and solved by
  ``control.describing_function_response`` with ``control.saturation_nonlinearity``.

c sat(sigma/phi) is python-control's unit saturation after scaling: with s' = sigma/phi the loop is
H = (c/phi) W and F = sat(s'), so python-control's amplitude a is A/phi. The cases are the sat law's
[prediction.linear] cases (Sec. 5 plant with lag and delay) and the continuous alternative of the
sat law's rig predictions ([prediction.rig] variants and the catalogue's ``predict = true``
effects), built here from the study's definition the way the study builds them; a pinned test
checks that this reconstruction gives the numbers ``udesmc chatter --quick`` reported.
"""

from __future__ import annotations

import functools
import math

import control
import numpy as np
import pytest

from udesmc.chatter import plan, prediction
from udesmc.rig import analytic
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import design, resolved_eps, true_parameters

#: the Sec. 5 plant as printed: nominal A, b, the uncertainty dA, db and the sliding vector s
SEC5_A = np.array([[0.0, 1.0], [-2.0, -3.0]])
SEC5_B = np.array([0.0, 1.0])
SEC5_DA = np.array([[0.0, 0.0], [-1.0, -2.0]])
SEC5_DB = np.array([0.0, -0.4])
SEC5_S = np.array([4.0, 1.0])
#: Pade order of python-control's delay: phase error far below 1e-6 up to w D ~ 3 (every crossover here)
PADE_ORDER = 8
#: agreement asked of the two solutions: the README's "within 0.12 % in amplitude and 0.07 % in frequency"
#: (measured: 0.115 % and 0.063 % at the worst case, sec5_linear lag 2 ms delay 0.5 ms: where python-control's
#: refinement of its grid intersection with scipy.optimize.minimize stops; the loop responses agree to 1e-6)
RTOL_AMPLITUDE, RTOL_FREQUENCY = 0.0012, 0.0007
#: `udesmc chatter --quick` (chatter.json): (f_ch_hz, amplitude) of the sat law's continuous harmonic balance
QUICK_REPORTED = {
    "sec5_linear/lag=5ms,delay=1ms": (68.72008585396281, 0.0007391386778326415),
    "sec5_linear/lag=0ms,delay=1ms": (247.6262662386039, 0.00048746036345524225),
    "sec5_linear/lag=2ms,delay=0.5ms": (151.37115345351376, 0.0003708603435973546),
    "rig_prediction/delay_10_samples": (237.9568731052055, 74.67748806533932),
    "rig_prediction/h_1ms_delay_1": (166.54582639687473, 106.83424564712422),
    "rig_prediction/mujoco_actuator_delay": (237.95687310520555, 74.67748806533932),
}


def _loop_gain(s, A_n, b_n, k):
    """The equivalent control of eq. (7) on the conventional surface: u_eq = K x."""
    return -(s @ A_n + k * s) / float(s @ b_n)


def _case(name, W, plant, s_row, K_row, lag, delay, c, phi, w_range):
    return {
        "name": name,
        "W": W,
        "plant": plant,
        "s": s_row,
        "K": K_row,
        "lag": lag,
        "delay": delay,
        "c": c,
        "phi": phi,
        "w_range": w_range,
    }


def _sec5_cases(d):
    pl = d["prediction"]["linear"]
    h, k, c = pl["sample_time"], pl["k"], pl["rho"]
    plant = control.ss(SEC5_A + SEC5_DA, (SEC5_B + SEC5_DB).reshape(-1, 1), np.eye(2), np.zeros((2, 1)))
    K = _loop_gain(SEC5_S, SEC5_A, SEC5_B, k)
    out = []
    for lag, delay in pl["cases"]:
        loop_delay = round(delay / h) * h + h / 2  # the study's loop delay model: delay + h/2 (ZOH)
        W = prediction.sliding_loop_response(
            SEC5_A + SEC5_DA, SEC5_B + SEC5_DB, SEC5_S, SEC5_A, SEC5_B, k, lag, loop_delay
        )
        phi = pl["sat_fraction"] * prediction.critical_boundary_layer(W, c)
        out.append(
            _case(
                f"sec5_linear/lag={lag * 1e3:g}ms,delay={delay * 1e3:g}ms",
                W,
                plant,
                SEC5_S,
                K,
                lag,
                loop_delay,
                c,
                phi,
                (1e-1, 1e6),
            )
        )
    return out


def _rig_models(cfg):
    des, true = design(cfg), true_parameters(cfg)
    At, Bt = analytic.theta_alpha_model(true)
    return des, true, des.T @ At @ np.linalg.inv(des.T), des.T @ Bt[:, 0]


def _rig_critical_eps(cfg, f_min_hz):
    """eps* of the sampled loop: the study's width scale for the sat law's rig cases."""
    des, _, Az, bz = _rig_models(cfg)
    h = cfg.controller.sample_time
    n = cfg.plant.computation_delay_samples + int(round(cfg.plant.actuator_delay / h))
    Wd = prediction.sampled_loop_response(Az, bz, des.s, des.A, des.B, cfg.controller.k, h, n)
    _, star = prediction.sampled_critical_boundary_layer(Wd, cfg.controller.rho, 2 * math.pi * f_min_hz * h)
    return None if star is None else star * des.sb


def _rig_case(name, cfg, f_min_hz):
    des, true, Az, bz = _rig_models(cfg)
    h, k = cfg.controller.sample_time, cfg.controller.k
    delay = (cfg.plant.computation_delay_samples + 0.5) * h + cfg.plant.actuator_delay
    lag = true.armature_inductance / true.armature_resistance if cfg.plant.inductance else 0.0
    W = prediction.sliding_loop_response(Az, bz, des.s, des.A, des.B, k, lag, delay)
    K = _loop_gain(des.s, des.A, des.B, k)
    plant = analytic.state_space(true)  # theta-alpha coordinates; sigma = s T x, u_eq = K T x
    return _case(
        name,
        W,
        plant,
        des.s @ des.T,
        K @ des.T,
        lag,
        delay,
        cfg.controller.rho,
        resolved_eps(cfg, des.sb) / des.sb,
        (2 * math.pi * f_min_hz, 2 * math.pi / h),
    )


def _rig_prediction_cases(d):
    """The sat cases of the study's rig predictions, built by the study's own plan (full definition)."""
    pr = d["prediction"]["rig"]
    out = []
    for name, cfg in plan.rig_variants(plan.Definition.parse(d, quick=False)):
        eps_star = _rig_critical_eps(plan.with_controller(cfg, law="sign"), pr["f_min_hz"])
        if eps_star is None:  # the study runs no sat case there
            continue
        sat = plan.with_controller(cfg, law="sat", eps=float(pr["sat_fraction"] * eps_star))
        out.append(_rig_case(f"rig_prediction/{name}", sat, pr["f_min_hz"]))
    return out


def _catalogue_cases(d):
    base = cfgmod.apply_overrides(cfgmod.TestbedConfig(), d["base"]["set"])
    return [
        _rig_case(
            name, cfgmod.apply_overrides(base, e["set"] + ["controller.law=sat"]), d["prediction"]["rig"]["f_min_hz"]
        )
        for name, e in d["effects"].items()
        if e.get("predict")
    ]


@functools.cache
def _cases():
    d = plan.load_chatter_definition()
    cases = _sec5_cases(d) + _rig_prediction_cases(d) + _catalogue_cases(d)
    for case in cases:
        case["ours"] = prediction.harmonic_balance_sat(case["W"], case["c"], case["phi"], *case["w_range"])
    return {case["name"]: case for case in cases}


def _python_control_loop(case):
    """W: u_n -> sigma with u = u_n + K x, V = e^{-s D}/(lag s + 1) u (Pade), sigma = s x."""
    plant = case["plant"]
    G = control.ss(
        plant.A,
        plant.B,
        np.vstack([case["s"], case["K"]]),
        np.zeros((2, 1)),
        inputs=["v"],
        outputs=["sigma", "Kx"],
        name="plant",
    )
    num, den = control.pade(case["delay"], PADE_ORDER)
    act = control.tf(num, den) * (control.tf(1, [case["lag"], 1]) if case["lag"] else 1)
    act = control.ss(act, inputs=["u"], outputs=["v"], name="actuator")
    junction = control.summing_junction(inputs=["u_n", "Kx"], output="u")
    return control.interconnect([G, act, junction], inputs="u_n", outputs="sigma")


def _python_control_cycles(case):
    """python-control's (A, omega) solutions of W(j omega) N(A) = -1 in the study's frequency range."""
    c, phi = case["c"], case["phi"]
    H = (c / phi) * _python_control_loop(case)
    w_min, w_max = case["w_range"]
    resp = control.describing_function_response(
        H, control.saturation_nonlinearity(1), np.geomspace(1 + 1e-6, 1e4, 30), omega=np.geomspace(w_min, w_max, 400)
    )
    return sorted(((a * phi, w) for a, w in resp.intersections), key=lambda p: p[1])


def _names(with_cycle: bool):
    return [n for n, c in _cases().items() if c["ours"].exists == with_cycle]


def test_every_kind_of_saturation_df_case_is_covered():
    names = list(_cases())
    assert sum(n.startswith("sec5_linear/") for n in names) == len(
        plan.load_chatter_definition()["prediction"]["linear"]["cases"]
    )
    assert any(n.startswith("rig_prediction/") for n in names)
    assert len(_names(True)) >= 10  # 5 Sec. 5 cases and the rig's delay and low-rate variants


@pytest.mark.parametrize("name", _names(True))
def test_python_control_finds_our_limit_cycle_within_0_12_percent_in_amplitude_and_0_07_in_frequency(name):
    case = _cases()[name]
    ours = case["ours"]
    # the two loop models agree at the predicted frequency (Pade against the exact delay)
    W_ct = complex(np.squeeze(_python_control_loop(case)(1j * ours.omega)))
    assert abs(W_ct / case["W"](np.array([ours.omega]))[0] - 1) < 1e-6
    cycles = _python_control_cycles(case)
    assert cycles, (
        f"{name}: python-control finds no intersection; ours: A = {ours.amplitude:.6g}, f = {ours.f_hz:.6g} Hz"
    )
    amplitude, omega = cycles[0]  # the lowest-frequency solution, as ours
    assert amplitude == pytest.approx(ours.amplitude, rel=RTOL_AMPLITUDE)
    assert omega == pytest.approx(ours.omega, rel=RTOL_FREQUENCY)


@pytest.mark.claims
def test_python_control_agrees_with_every_df_prediction_within_0_12_percent_in_amplitude_and_0_07_in_frequency():
    """README (interop): over every saturation-DF case of the study with a cycle, the largest relative difference
    of python-control's solution from ours is below 0.12 % in amplitude and 0.07 % in frequency (the README's
    numbers, rounded up from the worst case), and every case has a solution."""
    worst_a = worst_w = 0.0
    for name in _names(True):
        case = _cases()[name]
        cycles = _python_control_cycles(case)
        assert cycles, name
        amplitude, omega = cycles[0]
        worst_a = max(worst_a, abs(amplitude / case["ours"].amplitude - 1))
        worst_w = max(worst_w, abs(omega / case["ours"].omega - 1))
    assert worst_a < RTOL_AMPLITUDE and worst_w < RTOL_FREQUENCY, (worst_a, worst_w)


@pytest.mark.parametrize("name", _names(False))
def test_python_control_finds_no_limit_cycle_where_we_predict_none(name):
    assert _python_control_cycles(_cases()[name]) == []


@pytest.mark.parametrize("name", sorted(QUICK_REPORTED))
def test_the_reconstructed_cases_are_the_studys(name):
    f_hz, amplitude = QUICK_REPORTED[name]
    ours = _cases()[name]["ours"]
    assert ours.f_hz == pytest.approx(f_hz, rel=1e-9)
    assert ours.amplitude == pytest.approx(amplitude, rel=1e-9)


@pytest.mark.parametrize("name", [n for n in _names(True) if n.startswith("sec5_linear/")])
def test_the_critical_boundary_layer_is_c_over_python_controls_gain_margin(name):
    """phi* = c |W(j w_pi)| sets the Sec. 5 cases' phi; python-control's gain margin gives 1/|W(j w_pi)|.

    (On the rig loops the order-8 Pade delay adds phase crossovers above the study's range, where
    the minimum gain margin then lies, so the check is made on the Sec. 5 loops only.)"""
    case = _cases()[name]
    gm, _, _, w_pc, _, _ = control.stability_margins(_python_control_loop(case))
    assert case["c"] / gm == pytest.approx(prediction.critical_boundary_layer(case["W"], case["c"]), rel=1e-6)
    assert w_pc == pytest.approx(prediction.phase_crossover(case["W"]), rel=1e-6)
