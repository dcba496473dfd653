"""The fronts' report: ``fronts.md``, one figure per effect, and the claim paragraph of ``chatter.md``.

Every number in the prose is read from the result of
:func:`udesmc.chatter.fronts.fronts_result` (and the definition it carries).
"""

from __future__ import annotations

import math

from udesmc import __version__
from udesmc.chatter.fronts import PER_RUN_KNOBS
from udesmc.reports import figure, fmt, md_table

__all__ = ["CLAIM", "PAIRS", "STYLE", "claim_lines", "effect_figure", "figure_name", "markdown", "switching", "verdict"]

#: the paper's chatter claim (abstract and Sec. 7): the proposed law trades chatter against accuracy better than sat
CLAIM = (
    "the proposed law (relay outside the layer, UDE inside) gives a better trade-off between chatter and "
    'accuracy than the boundary-layer law with sat ("improvement to the tune of 20-40 %", Sec. 7)'
)
#: the laws the claim is about, and the comparisons the verdict table shows
PAIRS = (("proposed", "sat"), ("proposed", "ude1"))
STYLE = {
    "sign": "tab:gray",
    "sat": "tab:orange",
    "ude1": "tab:blue",
    "ude2": "tab:cyan",
    "proposed": "tab:red",
    "lqr": "tab:green",
    "super_twisting": "tab:purple",
    "implicit_smc": "tab:brown",
}


def figure_name(effect: str) -> str:
    """Return the file name of the fronts figure of ``effect``."""
    return f"fronts_{effect}.png"


def verdict(e: dict, a: str, b: str) -> str:
    """Return one phrase for the pair (a, b) of one effect.

    The phrase is dominance either way, tie, no common stable range, or crossing fronts.
    """
    if a not in e["laws"] or b not in e["laws"]:
        return "-"
    if [a, b] in e["dominance"]:
        return f"{a} dominates"
    if [b, a] in e["dominance"]:
        return f"{b} dominates"
    if [a, b] in e["ties"] or [b, a] in e["ties"]:
        return "tie"
    ra, rb = e["laws"][a]["stable_range_rms_e_y"], e["laws"][b]["stable_range_rms_e_y"]
    if ra is None or rb is None:
        missing = " and ".join(x for x, r in ((a, ra), (b, rb)) if r is None)
        return f"no verdict ({missing}: no stable point)"
    if [a, b] in e["no_common_stable_range"] or [b, a] in e["no_common_stable_range"]:
        better = a if ra[1] < rb[0] else b
        return f"no verdict (no common stable range; {better} more accurate)"
    return "fronts cross"


def switching(e: dict, law: str = "proposed") -> tuple[float, float, float]:
    """(smallest, largest, at its most accurate stable point) fraction_outside_layer of a law on one effect."""
    pts = [p for p in e["laws"].get(law, {}).get("points", []) if p["status"] != "diverges"]
    if not pts:
        return (math.nan,) * 3
    fr = [p["fraction_outside_layer"] for p in pts]
    stable = [p for p in pts if p["status"] == "stable"]
    best = min(stable, key=lambda p: p["rms_e_y"])["fraction_outside_layer"] if stable else math.nan
    return min(fr), max(fr), best


def _pct(x: float) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.3g} %"


def _floors(r: dict) -> str:
    f = [e.get("tie_floor_tv_u", 0.0) for e in r["effects"].values()]
    return f"{min(f):.3g}" if f and min(f) == max(f) else f"{min(f):.3g}-{max(f):.3g}" if f else "-"


def _switching_status(r: dict, law: str = "proposed", share: float = 0.01) -> dict[str, int]:
    """Statuses of the law's points (all effects) whose relay acts in more than ``share`` of the samples."""
    out = {"stable": 0, "chatters": 0, "diverges": 0}
    for e in r["effects"].values():
        for p in e["laws"].get(law, {}).get("points", []):
            if p["fraction_outside_layer"] is not None and p["fraction_outside_layer"] > share:
                out[p["status"]] += 1
    return out


def claim_lines(r: dict) -> list[str]:
    """Judge the paper's claim from the fronts: per effect, the verdicts and the proposed law's switching."""
    rows = []
    count = {"proposed dominates": 0, "sat dominates": 0, "tie": 0, "no verdict": 0, "fronts cross": 0}
    better_summary = ude_tie = 0
    best_share = []
    for name, e in r["effects"].items():
        v = [verdict(e, a, b) for a, b in PAIRS]
        key = next((k for k in count if v[0].startswith(k)), "no verdict")
        count[key] += 1
        ude_tie += v[1] == "tie"
        summaries = {law: L["summary"] for law, L in e["laws"].items() if L["summary"] is not None}
        best_law = max(summaries, key=summaries.__getitem__) if summaries else "-"
        lo, hi, best = switching(e)
        if math.isfinite(best):
            best_share.append(best)
        s = {law: e["laws"][law]["summary"] for law in ("proposed", "sat") if law in e["laws"]}
        better_summary += (s.get("proposed") or -math.inf) > (s.get("sat") or -math.inf)
        rows.append(
            [
                name,
                *v,
                fmt(s.get("proposed")),
                fmt(s.get("sat")),
                best_law,
                _pct(lo) if lo == hi else f"{_pct(lo)}-{_pct(hi)}",
                _pct(best),
            ]
        )
    n = len(rows)
    sw = _switching_status(r)
    share = (
        "-"
        if not best_share
        else (
            _pct(min(best_share))
            if min(best_share) == max(best_share)
            else f"{_pct(min(best_share))}-{_pct(max(best_share))}"
        )
    )
    return [
        f"The paper's claim: {CLAIM}. Judged on the trade-off fronts (TV_u against RMS e_y over each law's "
        f"tuning sweep; `fronts.md`) on {n} effects: the proposed law's front dominates sat's on "
        f"{count['proposed dominates']}, sat's dominates on {count['sat dominates']}, they tie on {count['tie']}, "
        f"cross on {count['fronts cross']}, and on {count['no verdict']} there is no verdict (no common range of "
        f"stable accuracies, or no stable point). The proposed law's summary is the larger on {better_summary} of "
        f"{n}. Its front ties the first-order UDE's on {ude_tie} of {n}: at its most accurate stable tuning its "
        f"relay acts in {share} of the samples, so its accuracy is the UDE's, not the boundary layer's. Where its "
        f"relay acts in more than 1 % of the samples (all effects) the run is stable {sw['stable']}, chatters "
        f"{sw['chatters']} and diverges {sw['diverges']} times.",
        "",
        "Dominance is read over the accuracy range where both laws have stable points, with a tie band of "
        f"{100 * r['tie_band']:g} % plus the TV_u that rejecting the disturbance alone needs (`tie_floor_tv_u`, "
        f"{_floors(r)} V/s here: not chatter); the summaries (hypervolume in log-log axes against the reference point "
        f"({r['summary_reference']['rms_e_y']:g} rad, {r['summary_reference']['tv_u']:g} V/s); larger is better) "
        "compare fronts that do not overlap as well. The last two columns give the share of the samples (whole "
        "run) in which the proposed law's relay acts: the range over its tunings, and at its most accurate "
        "stable tuning.",
        "",
        md_table(
            [
                "effect",
                "proposed vs sat",
                "proposed vs ude1",
                "summary proposed",
                "summary sat",
                "largest summary",
                "proposed switches",
                "at its best stable point",
            ],
            rows,
        ),
        "",
    ]


def effect_figure(name: str, e: dict, r: dict):
    """Plot TV_u against RMS e_y of every law on one effect.

    All non-diverging points are drawn (filled: stable; open: chatters), and the front as a step line
    through its Pareto points.
    """
    fig, axes = figure(1, 1, figsize=(8, 5.5))
    ax = axes
    for i, (law, L) in enumerate(e["laws"].items()):
        col = STYLE.get(law, f"C{i % 10}")
        pts = [p for p in L["points"] if p["status"] != "diverges" and p["rms_e_y"] is not None]
        for status, face in (("stable", col), ("chatters", "none")):
            sel = [p for p in pts if p["status"] == status]
            ax.scatter([p["rms_e_y"] for p in sel], [p["tv_u"] for p in sel], s=28, facecolors=face, edgecolors=col)
        front = sorted((L["points"][j] for j in L["pareto"]), key=lambda p: p["rms_e_y"])
        if front:
            xs = [p["rms_e_y"] for p in front] + [r["summary_reference"]["rms_e_y"]]
            ys = [p["tv_u"] for p in front] + [front[-1]["tv_u"]]
            ax.step(xs, ys, where="post", color=col, lw=1.8, label=f"{law} (S = {fmt(L['summary'], 3)})")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("RMS tracking error e_y over the metrics window [rad]")
    ax.set_ylabel("TV_u [V/s]")
    ax.set_title(f"{name}: fronts (lines), stable (filled) and chattering (open) points")
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    return fig


def _knob_text(k: dict) -> str:
    return ", ".join(f"{key}={fmt(v)}" for key, v in k.items()) or "defaults"


def _knob_table(r: dict) -> list[str]:
    rows = []
    for law, spec in r["knobs"].items():
        if law == "proposed":
            vals = (
                f"eps factors {spec['factors']} x tau {spec['taus']} (quick {spec['quick_factors']} x "
                f"{spec['quick_taus']})"
            )
        else:
            vals = f"{spec.get('values', spec.get('factors'))} (quick {spec['quick']})"
        batched = "one batch" if spec["knob"] in PER_RUN_KNOBS or law == "proposed" else "one run per point"
        rows.append([law, str(spec["knob"]), vals, batched])
    for name in r["plugins"]:
        rows.append(
            [
                name,
                "its class's fronts_knob option, or none",
                "declared values (quick: first 5), or one point",
                "one run per point",
            ]
        )
    return md_table(["law", "knob", "values", "lockstep"], rows).splitlines()


def markdown(r: dict, elapsed: float) -> str:
    """fronts.md of the result ``r`` (a run of ``elapsed`` seconds)."""
    t0, t1 = r["window_s"]
    rule = r["status_rule"]
    L = [
        "# Trade-off fronts: chatter against accuracy",
        "",
        f"Command: `udesmc chatter --fronts{' --quick' if r['quick'] else ''}` (udesmc {__version__}; "
        f"{elapsed:.1f} s). All numbers below come from this run.",
        "",
    ]
    if r["quick"]:
        L += ["**Quick mode**: fewer knob values and shorter runs; numbers differ from the full run.", ""]
    L += [
        "## Definitions",
        "",
        f"- Point: one tuning of one law on one effect. Chatter: TV_u of the applied voltage; accuracy: RMS of the "
        f"tracking error e_y over the metrics window t in [{t0:g}, {t1:g}] s, e_y = y - y_m for a law that "
        "follows the reference model (the sliding-mode family) and y - r otherwise (the LQR, a plugin that does "
        "not declare `follows_reference_model`).",
        f"- Status: the project's rule (docs/status-rule.md): chatters when E_HF > {rule['hf_ratio_chatters']:g} "
        f"and the RMS of u above {rule['hf_cutoff_hz']:g} Hz > {rule['hf_rms_floor_volts']:g} V; diverges on a "
        f"numerical divergence, |theta| > {rule['watchdog_rad']:.4g} rad or |u| > "
        f"{rule['control_diverges_volts']:g} V.",
        "- `pareto`: the non-diverging points no other point of the same law beats in both coordinates. The front "
        "F(x) is the least TV_u among the law's non-diverging points with RMS e_y <= x.",
        f'- Dominance "A dominates B": over the accuracy range where both laws have stable points, F_A <= '
        f"(1 + {r['tie_band']:g}) F_B + f0 everywhere and F_A < (1 - {r['tie_band']:g}) F_B - f0 somewhere, f0 "
        f"the TV of the disturbance over the window ({_floors(r)} V/s: the TV_u that rejecting d alone needs, "
        "not chatter); fronts within those bands everywhere are a tie.",
        f"- `summary`: the hypervolume of the front in log10 axes against the reference point "
        f"({r['summary_reference']['rms_e_y']:g} rad, {r['summary_reference']['tv_u']:g} V/s), in decades "
        "squared: the area between the front and the reference chatter level over the accuracy range from the "
        "best accuracy any law reaches to the reference. Larger is better.",
        "- `fraction_outside_layer`: the share of the whole run's samples on the switching branch "
        "(`fraction_outside_layer_window`: of the metrics window).",
        "",
        "## Knobs",
        "",
        *_knob_table(r),
        "",
        "## The paper's claim",
        "",
        *claim_lines(r),
    ]
    for name, e in r["effects"].items():
        L += [
            f"## {name}",
            "",
            f"{e['source']}; overrides `{' '.join(e['set']) or '-'}`.",
            "",
            f"![{name}]({figure_name(name)})",
            "",
        ]
        tab = []
        for law, Lw in e["laws"].items():
            pts = Lw["points"]
            counts = {s: sum(p["status"] == s for p in pts) for s in ("stable", "chatters", "diverges")}
            stable = [p for p in pts if p["status"] == "stable"]
            best = min(stable, key=lambda p: p["rms_e_y"]) if stable else None
            tab.append(
                [
                    law,
                    len(pts),
                    counts["stable"],
                    counts["chatters"],
                    counts["diverges"],
                    " ".join(str(i) for i in Lw["pareto"]) or "-",
                    fmt(Lw["summary"], 3),
                    "-" if best is None else fmt(best["rms_e_y"], 3),
                    "-" if best is None else fmt(best["tv_u"], 3),
                    Lw["e_y_target"] or "-",
                ]
            )
        L += [
            md_table(
                [
                    "law",
                    "points",
                    "stable",
                    "chatters",
                    "diverges",
                    "pareto",
                    "summary",
                    "best stable e_y [rad]",
                    "its TV_u [V/s]",
                    "e_y target",
                ],
                tab,
            ),
            "",
        ]
        dom = ", ".join(f"{a} > {b}" for a, b in e["dominance"]) or "none"
        ties = ", ".join(f"{a} = {b}" for a, b in e["ties"]) or "none"
        L += [
            f"Dominance: {dom}. Ties: {ties}. Pairs without a common stable range: {len(e['no_common_stable_range'])}.",
            "",
        ]
        rows = []
        for law, Lw in e["laws"].items():
            for i, p in enumerate(Lw["points"]):
                rows.append(
                    [
                        law,
                        i,
                        _knob_text(p["knobs"]),
                        p["status"],
                        p["rms_e_y"],
                        p["tv_u"],
                        p["e_hf"],
                        p["max_abs_u"],
                        p["fraction_outside_layer"],
                        p["fraction_outside_layer_window"],
                    ]
                )
        L += [
            "<details><summary>every point</summary>",
            "",
            md_table(
                [
                    "law",
                    "#",
                    "knobs",
                    "status",
                    "RMS e_y [rad]",
                    "TV_u [V/s]",
                    "E_HF",
                    "max abs(u) [V]",
                    "outside layer (run)",
                    "(window)",
                ],
                rows,
            ),
            "",
            "</details>",
            "",
        ]
    return "\n".join(L) + "\n"
