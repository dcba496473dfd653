"""Sec. 5 numerical example: the paper's claims as named tests, the ultimate bound (40) as a
property, the sat law against solve_ivp, pinned values, and the command end to end.

Short runs: t_final = 3 pi, RMS window [2 pi, 3 pi] (the last half period of a 1 rad/s
disturbance, after the reaching phase), sample time = integration step = 2e-4 s. The Table 1-3 ones are the
quick report's half-step runs (fixture ``short_runs``).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from udesmc import metrics
from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.plants import UncertainLinearPlant
from udesmc.reports import load_definition
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DELTA_A = np.array([[0.0, 0.0], [-1.0, -2.0]])
DELTA_B = np.array([0.0, -0.4])
S = np.array([4.0, 1.0])
X0 = np.array([1.0, 0.0])
K = 5.0
SB = float(S @ B)
RHO = 5.0
D_TRUE, E_TRUE = np.array([-1.0, -2.0]), -0.4  # Delta-A = b D, Delta-b = b E, by hand

H = 2e-4
T_FINAL = 3 * math.pi
WINDOW = (2 * math.pi, 3 * math.pi)
SIN = Disturbance("sinusoidal", 2.0, 1.0)
SAW = Disturbance("sawtooth", 2.0, 1.0)
EPS_VALUES = (0.02, 0.2, 2.0)
TAU_VALUES = (1e-3, 1e-2, 1e-1)


def plant():
    return UncertainLinearPlant(A, B, DELTA_A, DELTA_B)


# --------------------------------------------------------------------------- shared short runs
@pytest.fixture(scope="module")
def short_runs(quick_report):
    """RMS of sigma of the short runs of the module docstring: {run name: value}.

    They are the quick report's step-convergence runs (its Table 1 and 2 runs and Table 3's ude2 run at half its
    step, ``assumptions.step_convergence.runs[].rms_half_step``), which the report runs anyway; made here before
    from the controller directly, they were the same runs (the same four pinned values below). Checked first: the
    report ran them with this module's plant, gains, disturbances, step, run length and window, and the
    definition's Table 2 and 3 runs are eps = 0.02 with the first-order UDE, Table 3 at tau = 1 ms.
    """
    _, data = quick_report
    a, d = data["assumptions"], load_definition("section5")
    for name, value in (("A", A), ("b", B), ("delta_A", DELTA_A), ("delta_b", DELTA_B), ("s", S), ("x0", X0)):
        np.testing.assert_array_equal(a[name], value, err_msg=name)
    assert (a["k"], a["rho"]) == (K, RHO)
    for dist in (SIN, SAW):
        assert (a["disturbances"][dist.kind]["kind"], a["disturbances"][dist.kind]["amplitude"]) == (dist.kind, 2.0)
        assert a["disturbances"][dist.kind]["frequency_rad_s"] == 1.0
    assert a["sample_time"] / 2 == H and a["integration_step"] / 2 == H
    assert a["t_final"] == T_FINAL and tuple(a["rms_window"]) == WINDOW
    assert d["table2"]["eps"] == d["table3"]["eps"] == 0.02 and d["table2"]["ude_order"] == 1
    assert d["table3"]["tau"] == 1e-3 and d["table3"]["runs"]["ude2"]["ude_order"] == 2
    return {r["run"]: r["rms_half_step"] for r in a["step_convergence"]["runs"]}


@pytest.fixture(scope="module")
def table1(short_runs):
    """Sat law, eps in (0.02, 0.2, 2), sinusoidal and sawtooth: {(kind, eps): RMS sigma}."""
    return {(d.kind, e): short_runs[f"sat/{d.kind}/{e:g}"] for d in (SIN, SAW) for e in EPS_VALUES}


@pytest.fixture(scope="module")
def table2_3(short_runs):
    """Proposed law, eps = 0.02: first order with tau in TAU_VALUES (both kinds), second order tau = 1 ms."""
    out = {(d.kind, t, 1): short_runs[f"proposed/table2/{d.kind}/{t:g}"] for d in (SIN, SAW) for t in TAU_VALUES}
    out[("sinusoidal", 1e-3, 2)] = short_runs["proposed/table3/ude2"]
    return out


# --------------------------------------------------------------------------- paper claims
def test_claim_rms_sigma_grows_with_eps_table1(table1):
    """Claim (Sec. 5, Table 1): RMS of sigma grows with the boundary layer width eps (sat law).

    Strictly, by at least 2x per decade of eps (a boundary layer's in-layer sigma scales ~ eps).
    """
    for kind in ("sinusoidal", "sawtooth"):
        r = [table1[(kind, e)] for e in EPS_VALUES]
        assert r[1] > 2 * r[0] and r[2] > 2 * r[1], f"{kind}: RMS sigma vs eps {EPS_VALUES} = {r}"


def test_claim_rms_sigma_grows_with_tau_table2(table2_3):
    """Claim (Sec. 5, Table 2): RMS of sigma grows with the UDE time constant tau (proposed law, eps = 0.02).

    At least 2x from 1 ms to 10 ms (measured 10x, 9x) and 1.5x from 10 ms to 100 ms (measured
    4.2x, 1.9x: at 100 ms sigma reaches the layer edge, where the switching branch caps it).
    """
    for kind in ("sinusoidal", "sawtooth"):
        r = [table2_3[(kind, t, 1)] for t in TAU_VALUES]
        assert r[1] > 2 * r[0] and r[2] > 1.5 * r[1], f"{kind}: RMS sigma vs tau {TAU_VALUES} = {r}"


def test_claim_ude2_below_ude1_below_sat_table3(table1, table2_3):
    """Claim (Sec. 5, Table 3): at eps = 0.02, tau = 1 ms, sinusoidal: ude2 < ude1 < sat in RMS of sigma.

    Each by at least a factor 2 (the paper's ratios are 2.3 and 3.0).
    """
    sat = table1[("sinusoidal", 0.02)]
    ude1 = table2_3[("sinusoidal", 1e-3, 1)]
    ude2 = table2_3[("sinusoidal", 1e-3, 2)]
    assert 2 * ude2 < ude1 and 2 * ude1 < sat, f"sat {sat:.3g}, ude1 {ude1:.3g}, ude2 {ude2:.3g}"


def test_claim_modified_surface_lowers_initial_control_fig3():
    """Claim (Sec. 3.1, Fig. 3): the modified surface removes the large initial control of the UDE-SMC.

    First-order UDE (eq. 18 vs eq. 25), tau = 1 ms: on the conventional surface
    u_n(0) = -sigma(0)/(tau s b) = -4000, so peak |u| is within 5 % of 4000 (the eq. 7 part adds
    about 20); on the modified surface sigma*(0) = 0 and peak |u| stays below 100. A failure of the
    first means eq. (18) is not what runs; of the second, that eq. (21) does not remove sigma(0).
    """
    cfg = ControllerConfig(law="ude1", surface=("conventional", "modified"), k=K, tau=1e-3, sample_time=H)
    ctrl = SlidingModeController(cfg, A, B, S, batch=2)
    traj = simulate_linear(plant(), ctrl, DisturbanceBank([SIN, SIN]), X0, 1.0)
    conv, mod = metrics.peak_abs(traj.u)
    assert conv == pytest.approx(4000.0, rel=0.05), f"conventional peak |u| = {conv:.4g}"
    assert mod < 100.0, f"modified peak |u| = {mod:.4g}"
    assert metrics.initial_abs(traj.u)[1] < 30.0


# --------------------------------------------------------------------------- pinned values
def test_pinned_rms_values(table1, table2_3):
    """Pinned RMS of sigma from the short runs above (h = 2e-4, t_final = 3 pi, window [2 pi, 3 pi]).

    Pins, made on 2026-12-13 by printing the fixtures' values (`print(table1, table2_3)` in this test, run
    with `pytest -q -n 0 -s tests/test_section5.py::test_pinned_rms_values`), when the fixtures ran these runs
    with the controller directly; the report's runs give the same values (three to the last digit, the ude2 one
    within 4e-15 relative). Relative tolerance 1e-6: the runs are deterministic; only BLAS rounding may differ
    across machines. A failure means the numerics of the controller or plant changed, or the report's runs did:
    find out why before re-pinning.
    """
    pinned = {("sinusoidal", 0.02): PIN_SAT_SIN_002, ("sawtooth", 0.2): PIN_SAT_SAW_02}
    for key, value in pinned.items():
        assert table1[key] == pytest.approx(value, rel=1e-6), f"sat {key}: {table1[key]!r}"
    assert table2_3[("sinusoidal", 1e-3, 1)] == pytest.approx(PIN_UDE1_SIN_1MS, rel=1e-6)
    assert table2_3[("sinusoidal", 1e-3, 2)] == pytest.approx(PIN_UDE2_SIN_1MS, rel=1e-6)


# printed from the fixtures table1 / table2_3 on 2026-12-13
PIN_SAT_SIN_002 = 0.009211738634055232
PIN_SAT_SAW_02 = 0.05991430240585983
PIN_UDE1_SIN_1MS = 0.0004623343677241967
PIN_UDE2_SIN_1MS = 4.622493002543103e-07


# --------------------------------------------------------------------------- bound (40)
def _sum_of_sines(amps, freqs, phases):
    """v_i(t) = sum_j a_ij sin(w_ij t + p_ij): scalar t -> (N,), times (M,) -> (N, M)."""
    amps, freqs, phases = (np.asarray(a, float) for a in (amps, freqs, phases))

    def v(t):
        t = np.asarray(t, float)
        arg = freqs[..., None] * np.atleast_1d(t) + phases[..., None]
        out = np.sum(amps[..., None] * np.sin(arg), axis=1)
        return out[:, 0] if t.ndim == 0 else out

    return v


_tone = st.tuples(st.floats(0.1, 2.0), st.floats(0.1, 3.0), st.floats(0.0, 2 * math.pi))


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.lists(_tone, min_size=3, max_size=3), min_size=3, max_size=3))
def test_ultimate_bound_40_holds_for_slow_disturbances(tones):
    """Sec. 4, eq. (40): |sigma| <= |sb| mu / (k (1/tau - |sb|/2)) after the transient.

    Three runs per example, each with v = a sum of three sinusoids of random amplitude (0.1-2),
    frequency (0.1-3 rad/s) and phase: slowly varying and smooth, so Assumption 3 holds with
    j = 1. mu = sup|de/dt| of e = D x + E u + v (computed in the test from the simulated x, u, v)
    over [3 s, 6 s]; the bound is checked over [4 s, 6 s], when sigma(0) e^{-alpha t} < 1e-8 and
    the reaching transient has decayed. Proposed law, tau = 1 ms, eps = 0.02, h = 2e-4; the runs
    must stay inside the layer (the bound is derived for the UDE branch). No extra tolerance: the
    claim is an inequality. A failure means the bound of Sec. 4 does not hold for our loop.
    """
    tau = 1e-3
    arr = np.array(tones)  # (3 runs, 3 tones, 3)
    v = _sum_of_sines(arr[..., 0], arr[..., 1], arr[..., 2])
    cfg = ControllerConfig(law="proposed", k=K, rho=RHO, tau=tau, sample_time=H)
    ctrl = SlidingModeController(cfg, A, B, S, batch=3)
    traj = simulate_linear(plant(), ctrl, v, X0, 6.0)
    e = traj.x @ D_TRUE + E_TRUE * traj.u + traj.disturbance
    mu = np.max(np.abs(np.diff(e[:, traj.window(3.0)], axis=1)), axis=1) / H
    bound = abs(SB) * mu / (K * (1 / tau - abs(SB) / 2))
    w = traj.window(4.0)
    assert np.all(traj.signals["branch"][:, w] == 0), "left the layer: the bound's premise (UDE branch) does not hold"
    measured = metrics.peak_abs(traj.signals["sigma"][:, w])
    assert np.all(measured <= bound), f"sup|sigma| {measured} exceeds bound (40) {bound}"


# --------------------------------------------------------------------------- solve_ivp
def test_sat_law_matches_solve_ivp():
    """Two independent implementations of the sat-law closed loop (eq. 7 + eq. 9, standard reading) agree.

    Reference: the continuous closed loop x' = (A + dA) x + (b + db) u(x) + b 2 sin t, written here
    independently, with solve_ivp (DOP853, rtol 1e-10, atol 1e-12); eps = 0.2, rho = 5, over 1 s: the reaching
    phase, the entry into the layer (at 0.65 s, for good) and the in-layer loop after it. Ours: the sampled loop at
    h = 4e-5 and 2e-5 (ZOH control, exact plant step).

    Tolerance, derived: the ZOH control lags the continuous one by u'(t)(t - t_k), h/2 u' on
    average; that input error passes through b_t and is forgotten at the slowest closed-loop rate,
    the sliding mode x1' = -4 x1 (time constant 1/4 s). So |x_h - x| <= (h/2) sup|u'| |b_t| / 4,
    with sup|u'| from the reference (about 100 /s): 1.5e-4 at h = 2e-5 (measured 3e-5). And the
    error is first order: halving h halves it (ratio 1.9-2.1), and the Richardson extrapolation
    2 x_{h/2} - x_h agrees to O(h^2): below 1e-7 (measured 4e-9). The largest error is at 0.13 s, where u
    changes fastest: over 2 s the three measured figures (3.0e-5, ratio 2.0001, 3.8e-9) and sup|u'| are identical
    (checked once). A failure means the two implementations describe different systems.
    """
    rho, eps, t_end = 5.0, 0.2, 1.0
    At, bt = A + DELTA_A, B + DELTA_B

    def u_cont(x):
        sig = S @ x
        return -(S @ A @ x + K * sig) / SB - rho * np.clip(sig * SB / eps, -1.0, 1.0)

    def rhs(t, x):
        return At @ x + bt * u_cont(x) + B * 2.0 * np.sin(t)

    ref = solve_ivp(rhs, (0.0, t_end), X0, method="DOP853", rtol=1e-10, atol=1e-12, dense_output=True)
    assert ref.success
    tq = np.linspace(0.0, t_end, 101)  # every 10 ms
    x_ref = ref.sol(tq).T
    tt = np.linspace(0.0, t_end, 10001)  # every 0.1 ms
    u_ref = np.array([u_cont(x) for x in ref.sol(tt).T])
    du_max = np.max(np.abs(np.diff(u_ref))) / (tt[1] - tt[0])

    got = {}
    for h in (4e-5, 2e-5):
        cfg = ControllerConfig(law="sat", k=K, rho=rho, eps=eps, sample_time=h)
        ctrl = SlidingModeController(cfg, A, B, S)
        traj = simulate_linear(plant(), ctrl, DisturbanceBank([SIN]), X0, t_end, record=("x",))
        got[h] = traj.x[0, np.round(tq / h).astype(int)]
    err = {h: np.max(np.abs(x - x_ref)) for h, x in got.items()}
    tol = 2e-5 / 2 * du_max * np.linalg.norm(bt) / 4.0
    assert err[2e-5] <= tol, f"max |x - x_ivp| = {err[2e-5]:.3g} > derived O(h) tolerance {tol:.3g}"
    ratio = err[4e-5] / err[2e-5]
    assert 1.9 < ratio < 2.1, f"error is not first order in h: ratio {ratio:.3g}"
    rich = np.max(np.abs(2 * got[2e-5] - got[4e-5] - x_ref))
    assert rich < 1e-7, f"Richardson-extrapolated error {rich:.3g}"


# --------------------------------------------------------------------------- end to end
TOP_KEYS = {
    "assumptions",
    "table1",
    "table2",
    "table3",
    "fig3",
    "bounds",
    "ablation",
    "calibration",
    "paper",
    "readings",
}
ASSUMPTION_KEYS = {
    "rho",
    "alpha",
    "k",
    "s",
    "x0",
    "disturbances",
    "t_final",
    "rms_window",
    "sample_time",
    "integration_step",
    "gate_variable",
    "integrator_policy",
}


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    """``udesmc reproduce section5 --quick --workers 1 --out DIR`` once per module, through the command line in this
    process.

    In this process (as ``full_report`` below), not as a child ``udesmc``: the same command and report, without a
    second interpreter's imports. The console script itself (with its default two workers) is run by
    tests/test_errors.py and tests/test_bad_input.py. One worker: the same batches and numbers (each batch is
    deterministic and map_or_serial keeps their order), without a pool's start-up beside the suite's own workers.
    """
    from udesmc.cli import main

    out = tmp_path_factory.mktemp("section5")
    assert main(["reproduce", "section5", "--quick", "--workers", "1", "--out", str(out)]) == 0
    return out, json.loads((out / "section5.json").read_text())


def test_reproduce_refuses_a_workers_count_below_1_in_one_line_and_writes_nothing(tmp_path, capsys):
    """``udesmc reproduce section5 --workers 0``: exit code 2, one line naming --workers, its value and the allowed
    range, and no output folder."""
    from udesmc.cli import main

    out = tmp_path / "never"
    assert main(["reproduce", "section5", "--quick", "--workers", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--workers = 0 is not allowed; allowed: an integer 1 <= n <=" in err, err
    assert not out.exists()


def test_e2e_json_top_level_keys(quick_report):
    """section5.json has exactly the report's top-level keys."""
    _, data = quick_report
    assert set(data) == TOP_KEYS


def test_e2e_table_keys(quick_report):
    """Table keys are the definition's eps and tau values; every value a finite positive RMS."""
    _, data = quick_report
    for name, keys in (("table1", {"0.02", "0.2", "2"}), ("table2", {"0.001", "0.01", "0.1"})):
        assert set(data[name]) == {"sinusoidal", "sawtooth"}, name
        for kind, row in data[name].items():
            assert set(row) == keys, (name, kind)
            assert all(math.isfinite(v) and v > 0 for v in row.values())
    assert set(data["table3"]) == {"sat", "ude1", "ude2"}
    assert set(data["fig3"]) == {"conventional_peak_control", "modified_peak_control"}
    assert set(data["bounds"]) == {
        "sigma_bound",
        "sigma_max_measured",
        "estimation_error_bound",
        "estimation_error_max_measured",
    }
    assert set(data["paper"]) == {"table1", "table2", "table3"}
    assert data["paper"]["table3"] == {"sat": 4.524e-4, "ude1": 1.926e-4, "ude2": 6.475e-5}


def test_e2e_assumptions_and_ablation(quick_report):
    """Assumptions list at least the open values of the paper; ablation entries have exactly the four keys,
    one per (gate_variable, integrator_policy) combination."""
    _, data = quick_report
    missing = ASSUMPTION_KEYS - set(data["assumptions"])
    assert not missing, f"assumptions lack {sorted(missing)}"
    abl = data["ablation"]
    for entry in abl:
        assert set(entry) == {"gate_variable", "integrator_policy", "rms_sigma", "peak_control"}
    combos = {(e["gate_variable"], e["integrator_policy"]) for e in abl}
    assert combos == {(g, p) for g in ("sigma", "sigma_star") for p in ("integrate", "freeze", "reset", "bumpless")}


def test_e2e_files_written(quick_report):
    """section5.md and the PNG figures exist and are not empty; the Markdown shows the tables."""
    out, _ = quick_report
    md = (out / "section5.md").read_text()
    assert "Table 1" in md and "Table 2" in md and "Table 3" in md and "Fig. 3" in md
    pngs = sorted(out.glob("*.png"))
    assert len(pngs) >= 4, [p.name for p in pngs]
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p.name


def test_e2e_step_halving_changes_rms_below_1_percent(quick_report):
    """Halving the step changes every reported RMS value by less than 1 %: recomputed here from each run's RMS at
    the step and at half the step, and compared with the report's per-run and largest changes."""
    _, data = quick_report
    conv = data["assumptions"]["step_convergence"]
    changes = [abs(r["rms_half_step"] - r["rms"]) / abs(r["rms"]) for r in conv["runs"]]
    for r, change in zip(conv["runs"], changes, strict=True):
        assert r["relative_change"] == pytest.approx(change, rel=1e-9, abs=1e-15), r["run"]
    assert len(changes) >= 12 and conv["max_relative_change"] == pytest.approx(max(changes), rel=1e-12)
    assert max(changes) < 0.01, f"step halving changes an RMS value by {100 * max(changes):.3g} %"


def test_e2e_calibration_best_point_and_objective_recomputed_from_its_table(quick_report):
    """The calibration's objective, mean over Table 1 of log10(ours/paper)^2, recomputed from its fitted Table 1
    and the paper's, equals the reported best objective within 0.1 % (the grid is searched at its own sample time,
    2e-4 s, the fitted Table 1 rerun at the report's: measured 1e-5 relative in quick mode), and no runner-up is
    better."""
    _, data = quick_report
    cal, paper = data["calibration"], data["paper"]["table1"]
    logs = [math.log10(cal["table1"][k][e] / paper[k][e]) for k in paper for e in paper[k]]
    assert sum(x * x for x in logs) / len(logs) == pytest.approx(cal["best_objective"], rel=1e-3)
    assert all(r["objective"] >= cal["best_objective"] for r in cal["runner_up"])
    assert cal["grid_points"] == math.prod(len(v) for v in cal["grid"].values())


def test_e2e_report_claims_consistent(quick_report):
    """The report's own numbers satisfy the paper's orderings (same claims as the short-run tests)."""
    _, data = quick_report
    t1, t3, f3 = data["table1"], data["table3"], data["fig3"]
    for kind in ("sinusoidal", "sawtooth"):
        assert t1[kind]["0.02"] < t1[kind]["0.2"] < t1[kind]["2"]
    assert t3["ude2"] < t3["ude1"] < t3["sat"]
    assert f3["modified_peak_control"] < f3["conventional_peak_control"] / 50


def test_e2e_readings_of_eq9(quick_report):
    """readings[name].table1[dist][eps] and .ratio_per_decade for the three readings of eq. (9).

    The standard reading is Table 1 itself (the same runs); the ratios per decade are
    (RMS(eps2)/RMS(eps1))^(1/log10(eps2/eps1)) of its rows, and the Markdown has the section.
    """
    out, data = quick_report
    readings = data["readings"]
    assert set(readings) == {"standard", "gain", "constant"}
    assert readings["standard"]["table1"] == data["table1"]
    for name, r in readings.items():
        assert set(r["table1"]) == {"sinusoidal", "sawtooth"}, name
        for kind, row in r["table1"].items():
            assert set(row) == {"0.02", "0.2", "2"}
            assert all(math.isfinite(v) and v > 0 for v in row.values()), (name, kind)
            rpd = r["ratio_per_decade"][kind]
            assert set(rpd) == {"0.02-0.2", "0.2-2"}
            assert rpd["0.02-0.2"] == pytest.approx(row["0.2"] / row["0.02"], rel=1e-12)
            assert rpd["0.2-2"] == pytest.approx(row["2"] / row["0.2"], rel=1e-12)
    for kind in ("sinusoidal", "sawtooth"):
        assert max(readings["standard"]["ratio_per_decade"][kind].values()) < 10.0
    md = (out / "section5.md").read_text()
    assert "## Readings of eq. (9)" in md and "provably not from a standard boundary layer" in md


def _variant_definition():
    """experiments/section5.toml with other eps and tau values, short runs and a one-point calibration grid."""
    d = load_definition("section5")
    d["quick"] = {"sample_time": 1e-3, "integration_step": 1e-3, "t_final": 2.0, "rms_window": [1.5, 2.0]}
    d["table1"]["eps"] = [0.05, 0.5]
    d["table2"]["eps"] = 0.05
    d["table2"]["tau"] = [0.005, 0.05]
    d["table3"].update(eps=0.05, tau=0.005)
    d["bounds"].update(eps=0.05, tau=0.005)
    d["ablation"].update(eps=0.05, tau=0.005, gate_variables=["sigma_star"], integrator_policies=["freeze"])
    d["fig3"].update(tau=0.005, t_final=0.5)
    d["calibration"]["quick"] = {"rho": [5.0], "amplitude": [2.0], "frequency_rad_s": [1.0]}
    return d


def test_report_follows_a_definition_with_other_eps_and_tau(tmp_path):
    """The analysis and the report run on eps = (0.05, 0.5), tau = (5, 50) ms and put those values in the prose.

    No value of the shipped definition (eps 0.02, tau 1 ms, u_n(0) = -4000) may appear in the
    prose: it is read from the definition, so u_n(0) = -sigma(0)/(tau s b) = -800 at tau = 5 ms.
    The paper has no entries at these eps and tau: its columns show '-'. The figures are not drawn (the claim is
    about section5.json and section5.md; the quick report's figures are test_e2e_files_written's).
    """
    from udesmc.reproduce import section5

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(section5, "write_figures", lambda *args: None)
        section5.reproduce(tmp_path, quick=True, workers=1, definition=_variant_definition())
    data = json.loads((tmp_path / "section5.json").read_text())
    assert set(data["table1"]["sinusoidal"]) == {"0.05", "0.5"}
    assert set(data["table2"]["sawtooth"]) == {"0.005", "0.05"}
    assert set(data["readings"]["gain"]["table1"]["sawtooth"]) == {"0.05", "0.5"}
    assert set(data["readings"]["constant"]["ratio_per_decade"]["sinusoidal"]) == {"0.05-0.5"}
    md = (tmp_path / "section5.md").read_text()
    for text in (
        "at eps = 0.05, tau = 0.005 s (Table 3)",
        "first-order UDE, eps = 0.05, RMS of sigma",
        "## Table 3: eps = 0.05, tau = 0.005 s",
        "= -800;",
        "tau = 0.005 s, sinusoidal",
        "| sinusoidal | 0.05 | - |",
        "0.05-0.5",
    ):
        assert text in md, text
    for text in ("eps = 0.02", "tau = 1 ms", "tau = 0.001", "-4000"):
        assert text not in md, text


# --------------------------------------------------------------------------- README claims (pytest -m claims)
def _per_decade(row: dict, lo: str, hi: str) -> float:
    """(RMS(hi) / RMS(lo))^(1 / log10(hi / lo)): the growth per decade of a table row."""
    return (row[hi] / row[lo]) ** (1.0 / math.log10(float(hi) / float(lo)))


def _check_qualitative_claims(data):
    """The README's first Sec. 5 bullet from a report's raw numbers (not from its own verdicts)."""
    t1, t2, t3, f3 = data["table1"], data["table2"], data["table3"], data["fig3"]
    for kind in ("sinusoidal", "sawtooth"):
        assert t1[kind]["0.02"] < t1[kind]["0.2"] < t1[kind]["2"], kind  # grows with eps
        assert t2[kind]["0.001"] < t2[kind]["0.01"] < t2[kind]["0.1"], kind  # grows with tau
    assert t3["ude2"] < t3["ude1"] < t3["sat"]
    assert round(f3["conventional_peak_control"]) == 4018 and round(f3["modified_peak_control"]) == 27, f3
    # bounds (39)-(40), recomputed from mu (the report's measured sup |de/dt|) and the definition's tau, k, s b
    a, d = data["assumptions"], load_definition("section5")
    tau, k = d["bounds"]["tau"], a["k"]
    sb = abs(float(np.dot(a["s"], a["b"])))
    mu = a["bounds_mu"]["mu_measured_sup_de_dt"]
    sigma_bound = sb * mu / (k * (1.0 / tau - sb / 2.0))
    error_bound = mu / (1.0 / tau - sb / 2.0)
    b = data["bounds"]
    assert b["sigma_bound"] == pytest.approx(sigma_bound, rel=1e-12)
    assert b["estimation_error_bound"] == pytest.approx(error_bound, rel=1e-12)
    assert b["sigma_max_measured"] <= sigma_bound and b["estimation_error_max_measured"] <= error_bound, b


def _check_paper_ratio_claims(data):
    """The README's second and third Sec. 5 bullets that need no full run: the paper's per-decade growth (80.6x,
    14.4x; Table 2: 88x, 29x) computed here from the paper's tables in the report, and our Table 1 at 0.29-20x the
    paper's, computed from both tables."""
    paper = data["paper"]
    sin1, sin2 = paper["table1"]["sinusoidal"], paper["table2"]["sinusoidal"]
    assert round(_per_decade(sin1, "0.02", "0.2"), 1) == 80.6 and round(_per_decade(sin1, "0.2", "2"), 1) == 14.4
    assert round(_per_decade(sin2, "0.001", "0.01")) == 88 and round(_per_decade(sin2, "0.01", "0.1")) == 29
    ratios = [
        data["table1"][k][e] / paper["table1"][k][e] for k in ("sinusoidal", "sawtooth") for e in ("0.02", "0.2", "2")
    ]
    assert round(min(ratios), 2) == 0.29 and round(max(ratios)) == 20, ratios
    for kind, row in data["readings"]["standard"]["ratio_per_decade"].items():  # ours: within the 10x bound
        assert max(row.values()) < 10.0, kind


@pytest.mark.claims
def test_section5_paper_claims_hold_and_fig3_peaks_are_4018_and_27_v_and_bounds_39_40_hold(quick_report):
    """README (Sec. 5): RMS of sigma grows with eps and with tau; ude2 < ude1 < sat at eps = 0.02, tau = 1 ms; peak
    |u| 4018 V on the conventional surface against 27 V on the modified one; bounds (39)-(40) hold (recomputed from
    the report's mu). From `udesmc reproduce section5 --quick` (robust to it: the full run gives 4018 and 27.39 V)."""
    _, data = quick_report
    _check_qualitative_claims(data)


@pytest.mark.claims
def test_section5_paper_table1_grows_80_6x_and_14_4x_per_decade_and_ours_is_0_29_to_20x_the_paper(quick_report):
    """README (Sec. 5): the paper's sinusoidal Table 1 grows 80.6x and 14.4x per decade of eps, its Table 2 88x and
    29x per decade of tau; our Table 1 is 0.29-20x the paper's (quick: 0.294-20.4; full: 0.294-20.4)."""
    _, data = quick_report
    _check_paper_ratio_claims(data)


@pytest.fixture(scope="module")
def full_report(tmp_path_factory):
    """The full `udesmc reproduce section5` through the command line (about 2 min under load)."""
    from udesmc.cli import main

    out = tmp_path_factory.mktemp("section5_full")
    assert main(["reproduce", "section5", "--out", str(out)]) == 0
    return json.loads((out / "section5.json").read_text())


@pytest.mark.slow
@pytest.mark.claims
def test_full_section5_gain_reading_grows_95_6x_and_the_calibration_misses_by_4_2_per_entry(full_report):
    """README (Sec. 5, "from the full run"): every claim of the quick tests above, the `gain` reading's growth over
    the first decade of eps (95.6x, recomputed from its Table 1), and the best calibration point's miss per entry,
    10^sqrt(mean over Table 1 of log10(ours/paper)^2) = 4.2, recomputed from its fitted Table 1 and the paper's."""
    _check_qualitative_claims(full_report)
    _check_paper_ratio_claims(full_report)
    gain = full_report["readings"]["gain"]["table1"]["sinusoidal"]
    assert round(_per_decade(gain, "0.02", "0.2"), 1) == 95.6
    cal, paper = full_report["calibration"], full_report["paper"]["table1"]
    logs = [math.log10(cal["table1"][k][e] / paper[k][e]) for k in paper for e in paper[k]]
    objective = sum(x * x for x in logs) / len(logs)
    assert objective == pytest.approx(cal["best_objective"], rel=1e-3)  # the grid's own sample time, as above
    assert round(10 ** math.sqrt(objective), 1) == 4.2
