"""The Sec. 5 report: ``section5.md`` and the figures, from a :class:`Section5Analysis`.

Every number in the prose is read from the definition (``d``), the setup
(``s``) or the analysis; nothing is typed in.
"""

from __future__ import annotations

import math

from udesmc import __version__
from udesmc.reports import fmt, md_table, short_json
from udesmc.reproduce.section5_analysis import DECADE, STEP_CHANGE_TARGET, Section5Analysis, ratio_per_decade
from udesmc.reproduce.section5_runs import READINGS, Setup, key

__all__ = ["markdown"]


def _ratio(ours, paper):
    return ours / paper if paper else float("nan")


def _compare_rows(ours: dict, paper: dict, label: str) -> str:
    """Our table beside the paper's; '-' where the paper has no value (a definition with other eps or tau)."""
    rows = []
    for dn, row in ours.items():
        if isinstance(row, dict):
            prow = paper.get(dn, {})
            for k, ov in row.items():
                pv = prow.get(k)
                rows.append([dn, k, pv, ov, _ratio(ov, pv)])
        else:
            pv = paper.get(dn)
            rows.append([dn, "", pv, row, _ratio(row, pv)])
    first, second = label.split("|")
    return md_table([first, second, "paper", "ours", "ours/paper"], rows)


def _claim(ok: bool) -> str:
    return "holds" if ok else "**fails**"


def _increasing(row: dict, values) -> bool:
    vals = [row[key(v)] for v in values]
    return all(a < b for a, b in zip(vals[:-1], vals[1:], strict=True))


def _times(v: float) -> str:
    """Format a factor for prose: 4 significant digits, no exponent below 1e6 ("1000x", "2.971x")."""
    return f"{v:.0f}x" if 1e3 <= abs(v) < 1e6 else f"{fmt(v, 4)}x"


def _ude_name(order: int) -> str:
    return {1: "first-order", 2: "second-order"}[order]


def _largest(table: dict) -> float:
    """Return the largest finite value of a {disturbance: {key: value}} table (NaN if none)."""
    return max((v for row in table.values() for v in row.values() if math.isfinite(v)), default=float("nan"))


def _readings_section(d: dict, s: Setup, r: Section5Analysis) -> list[str]:
    """Table 1 under each reading of eq. (9), its ratio per decade of eps, and what Table 1 would need."""
    s_b = s.sb
    paper, eps_values = r.paper["table1"], list(d["table1"]["eps"])
    readings = r.readings
    rows = [
        [dn, key(eps), paper.get(dn, {}).get(key(eps))] + [readings[n]["table1"][dn][key(eps)] for n in READINGS]
        for dn in d["table1"]["disturbances"]
        for eps in eps_values
    ]
    decade_rows = [
        [dn, span, r.paper_ratio_per_decade.get(dn, {}).get(span)]
        + [readings[n]["ratio_per_decade"][dn][span] for n in READINGS]
        for dn in d["table1"]["disturbances"]
        for span in readings[READINGS[0]]["ratio_per_decade"][dn]
    ]
    over = r.paper_faster_than_a_layer()
    std_max = _largest(readings["standard"]["ratio_per_decade"])
    lines = [
        "## Readings of eq. (9)",
        "",
        "Eq. (9) prints the inside-layer term as -rho/eps. Each reading below runs Table 1 under the "
        f"project's defaults (rho = {fmt(r.assumptions['rho'])}, the disturbances, window and steps above); "
        "`ControllerConfig.sat_reading` names them.",
        "",
        md_table(["reading", "law"], [[f"`{n}`", readings[n]["formula"]] for n in READINGS]),
        "",
        "### Table 1 (RMS of sigma)",
        "",
        md_table(["disturbance", "eps", "paper"] + list(READINGS), rows),
        "",
        "### Ratio per decade of eps, (RMS(eps2)/RMS(eps1))^(1/log10(eps2/eps1))",
        "",
        md_table(["disturbance", "eps1-eps2", "paper"] + list(READINGS), decade_rows),
        "",
    ]
    step_rows = [
        [dn, key(eps)]
        + [readings[n]["edge_step_over_eps"][key(eps)] for n in READINGS]
        + [readings[n]["fraction_outside"][dn][key(eps)] for n in READINGS]
        for dn in d["table1"]["disturbances"]
        for eps in eps_values
    ]
    coarse = [
        f"`{n}` at eps = {key(eps)}"
        for n in READINGS
        for eps in eps_values
        if readings[n]["edge_step_over_eps"][key(eps)] >= 1.0
    ]
    lines += [
        "### Sampling and the layer edge",
        "",
        "Edge step: h (1+E) (s b)^2 abs(u_n just inside the edge) / eps, how far sigma s b moves in one "
        "sample, in layer widths (below 1 the sampled layer follows the continuous one; from 2 on one sample "
        "crosses the whole layer). Outside: the fraction of the RMS window spent outside the layer.",
        "",
        md_table(
            ["disturbance", "eps"] + [f"edge step {n}" for n in READINGS] + [f"outside {n}" for n in READINGS],
            step_rows,
        ),
        "",
        (
            "Limited by the sample time (edge step >= 1): " + ", ".join(coarse) + "; these entries describe the "
            "sampled law, not the continuous one."
        )
        if coarse
        else "Every edge step is below 1: the sampled layers follow the continuous ones.",
        "",
    ]
    periods = ", ".join(f"{dn} {fmt(v, 3)}" for dn, v in r.periods_in_window.items())
    lines += [
        f"Disturbance periods in the RMS window: {periods}. The bound below is stated for whole periods "
        "(half periods suffice for a sinusoid).",
        "",
    ]
    pinned = [
        f"eps = {key(eps)}: {fmt(readings['constant']['table1'][dn][key(eps)] * abs(s_b) / eps, 3)}"
        for dn in d["table1"]["disturbances"][:1]
        for eps in eps_values
        if readings["constant"]["fraction_outside"][dn][key(eps)] > 0
        and readings["constant"]["edge_step_over_eps"][key(eps)] < 1.0
    ]
    if pinned:
        lines += [
            "The `constant` reading has no feedback inside the layer: it drives sigma s b to the lower edge "
            "-eps and switches there (the fraction outside above), so its RMS stays near eps/abs(s b) "
            f"(RMS abs(s b)/eps, {d['table1']['disturbances'][0]}: {', '.join(pinned)}).",
            "",
        ]
    if over:
        listed = "; ".join(f"{dn} {span}: {fmt(v, 3)}x" for dn, span, v in over)
        need = "; ".join(f"{dn} {span}: rho(eps2)/rho(eps1) = {fmt(DECADE / v, 3)}" for dn, span, v in over)
        gain_max = _largest(readings["gain"]["ratio_per_decade"])
        lines += [
            f"**What Table 1 would need.** The paper's Table 1 grows faster than 10x per decade of eps in "
            f"{listed}. With the standard reading and a rho that does not depend on eps this cannot happen: "
            "inside the layer the loop is linear, and its RMS of sigma over whole disturbance periods grows at "
            "most 10x per decade of eps, for every rho, disturbance and frequency (derivation in "
            f"`docs/section5.md`; {fmt(std_max, 3)}x is the largest in our standard column). A setup that "
            "reproduces Table 1 therefore needs one of:",
            "",
            "- an eps-dependent rho: deep in the layer RMS(sigma) is proportional to eps/rho, so rho would have "
            f"to fall with eps ({need}). The `gain` reading is such a setup: its switching gain rho/eps falls "
            "10x per decade, deep in the layer RMS(sigma) is proportional to eps^2/rho, up to 100x per decade "
            f"(largest here {fmt(gain_max, 3)}x);",
            "- different measures per column: the mean square of sigma of a standard layer grows up to 100x per "
            "decade, so a sinusoidal column in mean square beside a sawtooth column in RMS could show both "
            "growths. The paper calls both columns RMS.",
            "",
        ]
    else:
        lines += [
            "The paper's Table 1 grows at most 10x per decade of eps in every column of this definition, "
            "as a standard boundary layer with rho independent of eps does.",
            "",
        ]
    return lines


def markdown(d: dict, s: Setup, r: Section5Analysis, results, elapsed: float, quick: bool) -> str:
    """``section5.md``."""
    p, a = r.paper, r.assumptions
    t1, t2, t3 = r.table1, r.table2, r.table3
    d1, d2, d3, dab, db = d["table1"], d["table2"], d["table3"], d["ablation"], d["bounds"]
    t3_setting = f"eps = {fmt(d3['eps'])}, tau = {fmt(d3['tau'])} s"
    lines = [
        "# Section 5 reproduction: numerical example",
        "",
        f"Command: `udesmc reproduce section5{' --quick' if quick else ''}` "
        f"(udesmc {__version__}; {elapsed:.1f} s). All numbers below come from this run.",
        "",
    ]
    if quick:
        lines += [
            f"**Quick mode**: sample time {s.sample_time:g} s, run length {s.t_final:g} s; numbers differ slightly "
            "from the full run.",
            "",
        ]
    sat_grows = all(_increasing(t1[dn], d1["eps"]) for dn in t1)
    tau_grows = all(_increasing(t2[dn], d2["tau"]) for dn in t2)
    b = r.bounds
    bounds_hold = (
        b["sigma_max_measured"] <= b["sigma_bound"]
        and b["estimation_error_max_measured"] <= b["estimation_error_bound"]
    )
    over = r.paper_faster_than_a_layer()
    lines += [
        "## Summary",
        "",
        "- Paper's claims, checked on our runs (defaults, not calibrated):",
        f"  - RMS of sigma grows with eps (Table 1): {_claim(sat_grows)}",
        f"  - RMS of sigma grows with tau (Table 2): {_claim(tau_grows)}",
        f"  - second-order UDE < first-order UDE < sat at {t3_setting} (Table 3): "
        f"{_claim(t3['ude2'] < t3['ude1'] < t3['sat'])}",
        f"  - the modified surface lowers the initial control (Fig. 3): "
        f"{_claim(r.fig3['modified_peak_control'] < r.fig3['conventional_peak_control'])}",
        f"  - ultimate bounds (39)-(40) hold after the transient: {_claim(bounds_hold)}",
    ]
    if over:
        growth = ", ".join(f"{fmt(v, 3)}x ({dn}, eps {span})" for dn, span, v in over)
        lines += [
            "- Table 1 is **provably not from a standard boundary layer**: with rho independent of eps, the "
            "RMS of sigma over whole disturbance periods grows at most 10x per decade of eps inside the layer "
            f"(`docs/section5.md`), and the paper's Table 1 grows {growth}. See the readings of eq. (9) below."
        ]
    lines += [
        f"- The paper's {'other ' if over else ''}absolute numbers are not reproduced with physically "
        f"motivated defaults{' either' if over else ''}: "
        "the paper omits rho, alpha, the disturbance amplitude and frequency, the run length and the RMS "
        "window (`docs/paper-errata.md`). See the ratios and the calibration below.",
        "",
    ]
    ude2_ratio = t3["ude1"] / t3["ude2"]
    paper_ude_ratio = p["table3"]["ude1"] / p["table3"]["ude2"]
    omega = s.disturbances[d3["disturbance"]].frequency_rad_s
    lines += [
        "## Table 1: sat boundary layer, RMS of sigma",
        "",
        _compare_rows(t1, p["table1"], "disturbance|eps"),
        "",
        f"## Table 2: proposed law (eq. 31-32), {_ude_name(d2['ude_order'])} UDE, eps = {fmt(d2['eps'])}, RMS of sigma",
        "",
        _compare_rows(t2, p["table2"], "disturbance|tau [s]"),
        "",
        "Ratio per decade of tau: "
        + "; ".join(
            f"{dn} {span}: paper {_times(paper_rate)}, ours {_times(ratio_per_decade(t2[dn], d2['tau'])[span])}"
            for dn in t2
            for span, paper_rate in ratio_per_decade(p["table2"].get(dn, {}), d2["tau"]).items()
        )
        + ". Inside the layer sigma of the first-order UDE is proportional to tau while w tau << 1, about 10x "
        "per decade (`docs/section5.md`).",
        "",
        f"## Table 3: {t3_setting}, {d3['disturbance']}, RMS of sigma",
        "",
        _compare_rows(t3, p["table3"], "law|"),
        "",
        "Second-order UDE: its filter (eq. 26) rejects ramps, so for a "
        f"{fmt(omega)} rad/s {d3['disturbance']} disturbance its estimation error is tau^2 |e''| instead of "
        f"tau |e'|, 1/(tau w) = {_times(1.0 / (d3['tau'] * omega))} smaller at tau = {fmt(d3['tau'])} s; "
        f"measured ude1/ude2 = {_times(ude2_ratio)}, against the paper's {_times(paper_ude_ratio)}.",
        "",
    ]
    f3 = r.fig3
    tau_f3 = d["fig3"]["tau"]
    lines += [
        "## Fig. 3: peak control of the first-order UDE-SMC",
        "",
        md_table(
            ["surface", "peak abs(u)"],
            [
                ["conventional (eq. 18)", f3["conventional_peak_control"]],
                ["modified (eq. 25)", f3["modified_peak_control"]],
            ],
        ),
        "",
        f"With sigma(0) = {fmt(s.sigma0)} and tau = {fmt(tau_f3)} s the conventional surface starts with "
        f"u_n(0) = -sigma(0)/(tau s b) = {fmt(-s.sigma0 / (tau_f3 * s.sb))}; sigma*(0) = 0 removes it. "
        "![Fig. 3](section5_fig3_initial_control.png)",
        "",
    ]
    mu = a["bounds_mu"]
    lines += [
        f"## Ultimate bounds (39)-(40), proposed law, tau = {fmt(db['tau'])} s, {db['disturbance']}",
        "",
        f"mu = sup |de/dt| over the window = {fmt(mu['mu_measured_sup_de_dt'])} (from the simulated e; "
        f"sup |dv/dt| = {fmt(mu['sup_dv_dt'])}, and since e = Dx + Eu + v with u ~ -e, e ~ v/(1+E) gives "
        f"{fmt(mu['sup_dv_dt_over_1_plus_E'])}).",
        "",
        md_table(
            ["quantity", "bound", "measured sup (window)", "holds"],
            [
                [
                    "abs(sigma) (40)",
                    b["sigma_bound"],
                    b["sigma_max_measured"],
                    "yes" if b["sigma_max_measured"] <= b["sigma_bound"] else "**no**",
                ],
                [
                    "abs(e~) (39)",
                    b["estimation_error_bound"],
                    b["estimation_error_max_measured"],
                    "yes" if b["estimation_error_max_measured"] <= b["estimation_error_bound"] else "**no**",
                ],
            ],
        ),
        "",
    ]
    rows = []
    for e in r.ablation:
        ic, ee = r.ablation_extra[(e["gate_variable"], e["integrator_policy"])]
        rows.append([e["gate_variable"], e["integrator_policy"], e["rms_sigma"], e["peak_control"], ic, ee])
    starts_outside = abs(s.sigma0 * s.sb) > dab["eps"]
    lines += [
        "## Ablation over the open choices of eq. (32)",
        "",
        f"Proposed law, {_ude_name(dab['ude_order'])} UDE, eps = {fmt(dab['eps'])}, tau = {fmt(dab['tau'])} s, "
        f"{dab['disturbance']}. Default: gate_variable = `{a['gate_variable']}`, "
        f"integrator_policy = `{a['integrator_policy']}`.",
        "",
        md_table(
            ["gate_variable", "integrator_policy", "RMS sigma", "peak abs(u)", "abs(u(0))", "sup abs(e~) (window)"],
            rows,
        ),
        "",
    ]
    if starts_outside:
        lines += [
            f"Gating on sigma (as printed) starts outside the layer, since abs(sigma(0) s b) = "
            f"{fmt(abs(s.sigma0 * s.sb))} > eps = {fmt(dab['eps'])}: the law switches with rho until sigma "
            "enters, while the UDE acts on sigma*, which is then far from zero; integrating sigma* during that "
            "phase winds up and gives the large peak. Gating on sigma* starts (and stays) inside, so the policy "
            "never acts and the control is the UDE's from t = 0.",
            "",
        ]
    cal = r.calibration
    bst = cal["best"]
    lines += [
        "## Calibration (separate, clearly labelled)",
        "",
        f"Fitted to **Table 1 only** over a grid of {cal['grid_points']} points of {', '.join(cal['parameters'])} "
        f"(objective: {cal['objective']}). Best: rho = {fmt(bst['rho'])}, amplitude = {fmt(bst['amplitude'])}, "
        f"frequency = {fmt(bst['frequency_rad_s'])} rad/s; objective {fmt(cal['best_objective'])} "
        f"(typical factor {fmt(10 ** math.sqrt(cal['best_objective']))} off per entry). "
        "Tables 2 and 3 with the same values are an out-of-sample check."
        + (
            ""
            if math.isfinite(cal["best_objective"])
            else " The paper has no Table 1 entry at this definition's eps, so nothing was fitted."
        ),
        "",
        "### Table 1 (fitted)",
        "",
        _compare_rows(cal["table1"], p["table1"], "disturbance|eps"),
        "",
        "### Table 2 (out of sample)",
        "",
        _compare_rows(cal["table2"], p["table2"], "disturbance|tau [s]"),
        "",
        "### Table 3 (out of sample)",
        "",
        _compare_rows(cal["table3"], p["table3"], "law|"),
        "",
    ]
    lines += _readings_section(d, s, r)
    sc = a["step_convergence"]
    lines += [
        "## Numerical convergence",
        "",
        f"Every table entry rerun at half the sample time and half the integration step: the largest relative "
        f"change of an RMS value is {fmt(100 * sc['max_relative_change'], 3)} % "
        f"(target < {fmt(100 * STEP_CHANGE_TARGET)} %).",
        "",
        md_table(
            ["run", "RMS", "RMS at half step", "relative change"],
            [[c["run"], c["rms"], c["rms_half_step"], c["relative_change"]] for c in sc["runs"]],
        ),
        "",
        "The continuous-time cross-check against `scipy.integrate.solve_ivp` is a test "
        "(`tests/test_section5.py::test_sat_law_matches_solve_ivp`).",
        "",
    ]
    lines += [
        "## Figures",
        "",
        "![Fig. 2](section5_fig2_sat.png)",
        "",
        "![Fig. 4](section5_fig4_ude1.png)",
        "",
        "![Fig. 5](section5_fig5_ude2.png)",
        "",
    ]
    lines += [
        "## Assumptions (values used)",
        "",
        md_table(
            ["parameter", "value"],
            [[k, f"`{short_json(v, 160)}`"] for k, v in a.items() if k not in ("step_convergence",)],
        ),
        "",
        "Reasons for each are in `docs/assumptions.md`.",
        "",
    ]
    lines += [
        "## Batch timings",
        "",
        md_table(
            ["batch", "runs", "seconds"],
            [[k, str(len(v.metrics.get("rms_sigma", []))), v.seconds] for k, v in results.items()],
        ),
        "",
    ]
    return "\n".join(lines)
