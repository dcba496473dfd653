"""The prediction sections of ``chatter.md`` and the number formats the whole report shares.

:mod:`udesmc.chatter.report` assembles ``chatter.md``; the three sections here compare the
measured limit cycles with their predictions: the Sec. 5 plant with a lag and a delay (describing
function, LPRS, the exact sampled loop), the sat law's layer-width scans, and the rig's sliding
dynamics with a delay. Every number is read from the study's result or its definition.
"""

from __future__ import annotations

from udesmc.chatter.lagged_loop import SUSTAINED_RATIO
from udesmc.chatter.plan import Definition
from udesmc.reports import fmt, md_table
from udesmc.testbed.scenario import HF_CUTOFF_HZ

__all__: list[str] = []


# ----------------------------------------------------------------- helpers
def _g(x, spec=".3g"):
    return "-" if x is None else fmt(x) if not isinstance(x, float) else format(x, spec)


def _pct(pred, meas):
    if pred is None or meas is None or not meas:
        return "-"
    return f"{100 * (pred / meas - 1):+.1f} %"


def _range(values) -> str:
    return f"{min(values):g}-{max(values):g}"


def _signal_text(kind: str, amplitude: float, frequency: float, unit: str) -> str:
    if kind == "sinusoidal":
        return f"{amplitude:g} sin({frequency:g} t) {unit}"
    return f"{kind} {amplitude:g} {unit}"


def _linear_predictions(d, r) -> list[str]:
    rows = [c for c in r["cases"] if c["dynamics"].startswith("sec5_linear")]
    hs = sorted({c["parameters"]["sample_time"] for c in rows})
    L = [
        "## Prediction against measurement",
        "",
        "Sec. 5 plant with an added actuator lag and transport delay (linear loop, "
        f"`udesmc.chatter.lagged_loop`, h = {', '.join(f'{h * 1e6:g}' for h in hs)} us); frequency measured as the "
        "Welch peak of u_n, amplitude as half the peak-to-peak of sigma in the last quarter of the window.",
        "",
    ]
    tab = []
    for c in rows:
        m, p = c["metrics"], c["prediction"]
        alt = (p.get("alternatives") or [{}])[0]
        tab.append(
            [
                c["dynamics"],
                c["controller"],
                c["status"],
                m["cycle_f_hz"],
                _g(p["f_ch_hz"]),
                _pct(p["f_ch_hz"], m["cycle_f_hz"]),
                _g(alt.get("f_ch_hz")),
                _pct(alt.get("f_ch_hz"), m["cycle_f_hz"]),
                m["cycle_amplitude"],
                _g(p["amplitude"]),
                _g(alt.get("amplitude")),
            ]
        )
    L += [
        md_table(
            [
                "loop",
                "law",
                "status",
                "f meas [Hz]",
                "f pred [Hz]",
                "err",
                "f HB [Hz]",
                "HB err",
                "A meas",
                "A pred",
                "A HB",
            ],
            tab,
        ),
        "",
        "For the sign law `f pred` is the LPRS (exact for relay feedback) and `HB` the describing function; for "
        f"the sat law (phi = {d['prediction']['linear']['sat_fraction']:g} phi*) `f pred` is the saturation "
        "describing function.",
        "",
    ]
    return L


def _layer_widths(d, r) -> list[str]:
    tab = []
    for c in r["cases"]:
        b = (c.get("prediction") or {}).get("boundary_layer_removing_cycle")
        if not b:
            continue
        if "predicted_phi" in b:
            tab.append(
                [
                    c["dynamics"],
                    b["predicted_phi"],
                    _g(b["bisection_bracket_phi"][0]),
                    _g(b["bisection_bracket_phi"][1]),
                    _pct(b["predicted_phi"], b["bisection_width_phi"]),
                ]
            )
        else:
            tab.append(
                [
                    c["dynamics"] + " (eps)",
                    b["predicted_eps"],
                    _g(b["bisection_bracket_eps"][0]),
                    _g(b["bisection_bracket_eps"][1]),
                    _pct(b["predicted_eps"], b["bisection_width_eps"]),
                ]
            )
    lin, rig = d["prediction"]["linear"]["bisection_factors"], d["prediction"]["rig"]["bisection_factors"]
    factors = _range(lin) if lin == rig else f"{_range(lin)} (Sec. 5 loop), {_range(rig)} (rig)"
    return [
        "### Boundary-layer width that removes the limit cycle",
        "",
        "Predicted phi* = c |W(j Omega_pi)| (rig: eps* = s b c |W_d| of the sampled loop); measured: a batched "
        f"bisection in two rounds ({len(lin)} widths at factors {factors} of the prediction, then "
        f"{d['prediction']['refine_points']} widths inside the first bracket), bracket = (widest that still "
        "chatters, narrowest that does not); a width chatters when sigma (rig: its part above "
        f"{HF_CUTOFF_HZ:g} Hz) keeps >= {100 * SUSTAINED_RATIO:g} % of its peak-to-peak from one quarter of the "
        "window to the next.",
        "",
        md_table(["loop", "predicted", "still chatters at", "calm at", "pred vs bracket mid"], tab),
        "",
    ]


def _rig_predictions(defn: Definition, r) -> list[str]:
    d, effects = defn.d, defn.effects
    tab = []
    for c in r["cases"]:
        if not (c["dynamics"].startswith("rig_prediction") or (c["prediction"] and c["dynamics"] in effects)):
            continue
        m, p = c["metrics"], c["prediction"]
        if m is None or p is None:
            continue
        alt = (p.get("alternatives") or [{}])[0]
        tab.append(
            [
                c["dynamics"],
                c["controller"],
                c["status"],
                m["f_ch_hz"],
                m["zero_crossing_rate"] / 2,
                _g(p["f_ch_hz"]),
                _pct(p["f_ch_hz"], m["f_ch_hz"]),
                _g(alt.get("f_ch_hz")),
                _pct(alt.get("f_ch_hz"), m["f_ch_hz"]),
                m["chatter_amplitude_hf"],
                _g(p["amplitude"]),
                _g(alt.get("amplitude")),
                p["method"],
            ]
        )
    pr = d["prediction"]["rig"]
    dist = defn.base.disturbance
    source = next((c["parameters"]["source"] for c in r["cases"] if c["dynamics"].startswith("rig_prediction/")), "")
    return [
        "### The rig's sliding dynamics",
        "",
        "W from u_n to sigma: the true rig model in the nominal phase variables with u_eq fed back through the "
        f"delay; limit cycles searched above {pr['f_min_hz']:g} Hz. `rig_prediction/*` rows: {source} (overrides "
        f"`{' '.join(pr['set'])}`, t_final = {defn.rig.run.t_final:g} s; sat law at eps = "
        f"{pr['sat_fraction']:g} eps*). Measured amplitude: the "
        f">{HF_CUTOFF_HZ:g} Hz part of sigma.",
        "",
        md_table(
            [
                "case",
                "law",
                "status",
                "f meas [Hz]",
                "ZCR/2 [Hz]",
                "f sampled [Hz]",
                "err",
                "f continuous [Hz]",
                "err",
                f"A meas (>{HF_CUTOFF_HZ:g} Hz)",
                "A sampled",
                "A continuous",
                "method",
            ],
            tab,
        ),
        "",
        "`f sampled`: the exact sampled loop (sign: the symmetric cycle of period 2m h nearest the continuous "
        "LPRS; sat: the in-layer loop's -180 deg crossing); `f continuous`: the LPRS (sign) or the saturation DF "
        "(sat) with the ZOH as a delay h/2. Catalogue rows carry the disturbance d = "
        f"{_signal_text(dist.kind, dist.amplitude, dist.frequency_rad_s, 'V')}, which biases the relay "
        "(asymmetric switching) and lowers the frequency below the symmetric-cycle prediction.",
        "",
    ]
