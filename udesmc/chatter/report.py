"""The chatter study's report: ``chatter.md`` and the feasibility figure.

:func:`markdown` renders the result of :func:`udesmc.chatter.study.run_chatter`;
every number in its prose is read from the definition (``experiments/chatter.toml``)
or from the result, and every number in its tables from the result.
:func:`feasibility_figure` draws the feasibility map with the sampling rule.
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import __version__
from udesmc.chatter.fronts_report import claim_lines
from udesmc.chatter.plan import Definition
from udesmc.chatter.report_sections import _g, _layer_widths, _linear_predictions, _rig_predictions, _signal_text
from udesmc.reports import figure, md_table
from udesmc.testbed.scenario import CHATTER_WINDOW_START, HF_CUTOFF_HZ

__all__ = ["feasibility_figure", "markdown"]


# ------------------------------------------------------------------ figure
def feasibility_figure(fea: dict):
    """Plot the status of every cell over sample rate and tau.

    One panel per law and compute delay, with the rule's boundary k + 1/tau = pi/(4 Delta).
    """
    laws = sorted({c["law"] for c in fea["cells"]})
    delays = sorted({c["compute_delay_samples"] for c in fea["cells"]})
    fig, axes = figure(len(laws), len(delays), figsize=(5 * len(delays), 4 * len(laws)), squeeze=False)
    style = {"stable": ("o", "tab:green"), "chatters": ("s", "tab:orange"), "diverges": ("x", "tab:red")}
    cell_rates = [c["rate_hz"] for c in fea["cells"]]
    rates = np.geomspace(0.8 * min(cell_rates), 1.2 * max(cell_rates), 200)
    for i, law in enumerate(laws):
        for j, nd in enumerate(delays):
            ax = axes[i][j]
            for status, (mk, col) in style.items():
                pts = [
                    c
                    for c in fea["cells"]
                    if c["law"] == law and c["compute_delay_samples"] == nd and c["status"] == status
                ]
                ax.scatter(
                    [c["rate_hz"] for c in pts], [c["tau"] * 1e3 for c in pts], marker=mk, color=col, label=status, s=50
                )
            h = 1.0 / rates
            delta = nd * h + 0.5 * h
            denom = math.pi / (4 * delta) - fea["k"]
            tau_min = np.where(denom > 0, 1.0 / np.maximum(denom, 1e-12), np.nan)
            ax.plot(rates, tau_min * 1e3, "k--", label="rule: k + 1/tau = pi/(4 Delta)")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("sample rate [Hz]")
            ax.set_ylabel("tau [ms]")
            ax.set_title(f"{law}, compute delay {nd} sample(s)")
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _verdict(s: dict, p: dict, tie: float) -> str:
    """Which law has the lower TV_u, or a tie within +-``tie`` (relative)."""
    r = p["tv_rate"] / s["tv_rate"]
    if r < 1 - tie:
        return f"proposed lower ({100 * (1 - r):.0f} %)"
    if r > 1 + tie:
        return f"sat lower ({100 * (1 - 1 / r):.0f} %)"
    return "tie"


# ------------------------------------------------------------------ sections
def _scenario(defn: Definition, r) -> list[str]:
    d = defn.d
    ideal = next(c for c in r["cases"] if c["dynamics"] == "ideal")["parameters"]
    cfg = defn.base
    ref, dist = cfg.reference, cfg.disturbance
    eps_rule = " (= rho tau_layer (s b)^2)" if cfg.controller.eps == 0 else ""
    window = min(CHATTER_WINDOW_START, ideal["t_final"] / 2)
    return [
        "## Scenario",
        "",
        f"Sec. 6 model following (reference {ref.kind} {ref.amplitude:g} rad, d = "
        f"{_signal_text(dist.kind, dist.amplitude, dist.frequency_rad_s, 'V')}, reference model (48) "
        f"`{ref.model}`) on the {cfg.plant.engine} rig; base overrides `{' '.join(d['base']['set'])}`: "
        f"{1 / ideal['sample_time']:g} Hz ZOH. Same k = {ideal['k']:g}, tau = {ideal['tau'] * 1e3:g} ms, "
        f"rho = {ideal['rho']:g} V and eps = {ideal['eps']:.4g}{eps_rule} for every law. Metrics "
        f"(docs/chatter-metrics.md) over t >= {window:g} s of t_final = {ideal['t_final']:g} s; u is the applied "
        f"voltage; E_HF above {HF_CUTOFF_HZ:g} Hz. `status`: {r['feasibility']['classification']}.",
        "",
    ]


def _tuning(r) -> str:
    ideal = next(c for c in r["cases"] if c["dynamics"] == "ideal")["parameters"]
    return f"k = {ideal['k']:g}, tau = {ideal['tau'] * 1e3:g} ms, rho = {ideal['rho']:g} V, eps = {ideal['eps']:.4g}"


def _per_effect(defn: Definition, r) -> tuple[list[str], list[list]]:
    L = [
        f"## Per effect at one tuning point ({_tuning(r)})",
        "",
        "Every law at the same single tuning; the trade-off over each law's tuning range is in the fronts "
        "(`fronts.md`, and the claim above when the fronts ran with the study).",
        "",
    ]
    summary = []
    tie = defn.d["report"]["tv_tie"]
    for name in defn.effects:
        effect = defn.d["effects"][name]
        rows = [c for c in r["cases"] if c["dynamics"] == name]
        if not rows:
            continue
        L += [f"### {name}", "", f"{effect['source']}; overrides `{' '.join(effect['set']) or '-'}`", ""]
        tab = []
        for c in rows:
            m, p = c["metrics"], c["prediction"]
            pred = (
                "-"
                if p is None
                else (
                    f"{_g(p['f_ch_hz'])} Hz, A {_g(p['amplitude'])} ({p['method'].split(':')[0]})"
                    if p["f_ch_hz"] is not None
                    else "no limit cycle"
                )
            )
            if m is None:
                tab.append([c["controller"], c["status"]] + ["-"] * 11 + [pred])
                continue
            tab.append(
                [
                    c["controller"],
                    c["status"],
                    m["rms_sigma"],
                    m["amplitude"],
                    m["chatter_amplitude_hf"],
                    m["f_ch_hz"],
                    m["f_dominant_hz"],
                    m["tv_rate"],
                    m["hf_ratio"],
                    m["hf_rms_volts"],
                    m["zero_crossing_rate"],
                    m["tracking_rms"]["x1"],
                    m["max_abs_control"],
                    pred,
                ]
            )
        L += [
            md_table(
                [
                    "law",
                    "status",
                    "RMS sigma",
                    "A_sigma",
                    f"A_sigma >{HF_CUTOFF_HZ:g} Hz",
                    "f_ch [Hz]",
                    "f_dominant [Hz]",
                    "TV_u [V/s]",
                    "E_HF",
                    f"RMS u >{HF_CUTOFF_HZ:g} Hz [V]",
                    "ZCR [1/s]",
                    "RMS e_y [rad]",
                    "max abs(u) [V]",
                    "predicted",
                ],
                tab,
            ),
            "",
        ]
        by = {c["controller"]: c for c in rows}
        if by.get("sat", {}).get("metrics") and by.get("proposed", {}).get("metrics"):
            s, p = by["sat"]["metrics"], by["proposed"]["metrics"]
            summary.append(
                [
                    name,
                    by["sat"]["status"],
                    by["proposed"]["status"],
                    f"{100 * (p['tv_rate'] / s['tv_rate'] - 1):+.0f} %",
                    f"{100 * (p['rms_sigma'] / s['rms_sigma'] - 1):+.0f} %",
                    f"{100 * (p['tracking_rms']['x1'] / s['tracking_rms']['x1'] - 1):+.0f} %",
                    _verdict(s, p, tie),
                ]
            )
    return L, summary


def _comparison(d, summary, tuning: str) -> list[str]:
    counts = {k: sum(1 for r_ in summary if r_[-1].startswith(k)) for k in ("proposed lower", "sat lower", "tie")}
    return [
        f"## Proposed law against the sat law at the same eps (single tuning point: {tuning})",
        "",
        "Change of the proposed law's metric relative to sat (negative: the proposed law is lower). "
        f"Chatter verdict on TV_u (a tie is within {100 * d['report']['tv_tie']:g} %): proposed lower on "
        f"{counts['proposed lower']}, sat lower on {counts['sat lower']}, tie on {counts['tie']} of "
        f"{len(summary)} effects. Where neither law chatters (both `stable`) there is no chatter to reduce; the "
        "proposed law's lower RMS sigma and tracking error there are the UDE's estimation at work, not chatter "
        "reduction.",
        "",
        md_table(
            ["effect", "sat status", "proposed status", "TV_u", "RMS sigma", "RMS e_y", "chatter (TV_u)"], summary
        ),
        "",
    ]


def _feasibility(fea) -> list[str]:
    L = [
        "## Feasibility map (UDE loop)",
        "",
        f"Rule: {fea['rule']} (k = {fea['k']:g}). Engine: {fea['engine']}. "
        f"Rule and simulation agree (stable <=> rule holds) in {fea['rule_agreement']['agree']} of "
        f"{fea['rule_agreement']['total']} cells.",
        "",
        "![feasibility](chatter_feasibility.png)",
        "",
    ]
    off = [c for c in fea["cells"] if (c["status"] == "stable") != c["rule_holds"]]
    if off:
        L += ["Cells where rule and simulation disagree:", ""]
        for c in off:
            why = (
                "the rule holds but the run leaves the layer "
                f"({100 * c['fraction_outside_layer']:.0f} % of the samples outside): the slow UDE lets sigma "
                "reach the layer edge and the relay of eq. (32) switches there (layer-edge chatter, not a "
                "sampling effect)"
                if c["rule_holds"] and c["fraction_outside_layer"]
                else "the rule fails but the run is stable (the rule keeps a phase margin of pi/4: it is conservative)"
                if not c["rule_holds"]
                else "the rule holds but the run is not stable"
            )
            L.append(
                f"- {c['law']}, {c['rate_hz']:g} Hz, compute delay {c['compute_delay_samples']}, "
                f"tau = {c['tau'] * 1e3:g} ms: {c['status']}; {why}."
            )
        L.append("")
    tab = [
        [
            c["law"],
            c["rate_hz"],
            c["compute_delay_samples"],
            c["tau"] * 1e3,
            c["status"],
            "holds" if c["rule_holds"] else "violated",
            c["rule_margin"],
            _g(c["hf_ratio"]),
        ]
        for c in fea["cells"]
    ]
    L += [
        md_table(
            ["law", "rate [Hz]", "t_compute [samples]", "tau [ms]", "status", "rule", "(k+1/tau) 4 Delta/pi", "E_HF"],
            tab,
        ),
        "",
    ]
    return L


def _scaling(defn: Definition, sc) -> list[str]:
    tab = []
    for law, e in sc["laws"].items():
        tab.append(
            [
                law,
                " ".join(f"{h * 1e3:g}" for h in e["sample_times"]),
                " ".join(e["status"]),
                " ".join(_g(a) for a in e["amplitude"]),
                _g(e["slope_log_amplitude"]),
                f"{_g(e['slope_log_amplitude_finest_regime'])} ({e['finest_regime']})",
                " ".join(_g(a) for a in e["chatter_amplitude_hf"]),
                _g(e["slope_log_chatter_amplitude_hf"]),
            ]
        )
    s = defn.d["scaling"]
    return [
        "## Sample-time scaling",
        "",
        f"{sc['fit']}; {sc['expected']}. Engine: {s['engine']}; the base scenario with overrides "
        f"`{' '.join(s['set'])}`, t_final = {defn.scaling.run.t_final:g} s.",
        "",
        md_table(
            [
                "law",
                "h [ms]",
                "status",
                "A_sigma",
                "slope (all h)",
                "slope (finest regime)",
                f"A_sigma >{HF_CUTOFF_HZ:g} Hz",
                f"slope (>{HF_CUTOFF_HZ:g} Hz)",
            ],
            tab,
        ),
        "",
    ]


def _claim(fronts: dict | None) -> list[str]:
    if fronts is None:
        return [
            "## The paper's chatter claim",
            "",
            "Not judged in this run: the fronts did not run (`udesmc chatter` runs them with the study; "
            "`udesmc chatter --fronts` alone). The single-point tables below compare the laws at one tuning "
            "only.",
            "",
        ]
    return ["## The paper's chatter claim, from the trade-off fronts", "", *claim_lines(fronts)]


def markdown(defn: Definition, r: dict, elapsed: float, fronts: dict | None = None) -> str:
    """Return chatter.md of the result ``r`` of the definition ``defn`` (a run of ``elapsed`` seconds).

    The claim is judged from ``fronts`` (the fronts' result of the same run) when given.
    """
    d, quick = defn.d, defn.quick
    laws = len(d["controllers"]["laws"]) + len(defn.plugins)
    L = [
        f"# Chatter study: unmodelled dynamics, {laws} laws, prediction vs measurement",
        "",
        f"Command: `udesmc chatter{' --quick' if quick else ''}` (udesmc {__version__}; {elapsed:.1f} s). "
        "All numbers below come from this run.",
        "",
    ]
    if quick:
        L += ["**Quick mode**: shorter runs and a smaller map; numbers differ from the full run.", ""]
    L += _claim(fronts)
    L += _scenario(defn, r)
    effect_lines, summary = _per_effect(defn, r)
    L += effect_lines + _comparison(d, summary, _tuning(r))
    L += _linear_predictions(d, r) + _layer_widths(d, r) + _rig_predictions(defn, r)
    L += _feasibility(r["feasibility"]) + _scaling(defn, r["scaling"])
    return "\n".join(L) + "\n"
