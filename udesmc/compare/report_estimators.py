"""The ``LAW+ESTIMATOR`` sections of compare.md: the rows behind an estimator, the ablation and the linear check."""

from __future__ import annotations

import math

from udesmc.reports import fmt, md_table

__all__ = ["estimator_sections", "estimator_knob"]

HEADER = [
    "row",
    "status",
    "predicted",
    "agrees",
    "RMS(y-y_m) [rad]",
    "predicted RMS(y-y_m)",
    "saturated",
    "RMS u > 20 Hz [V]",
    "predicted noise > 20 Hz [V]",
    "max abs(eig), true plant",
    "estimator",
]


def _s(v, digits=3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return fmt(v, digits)


#: the estimator's disturbance model by its ``order`` (any other value, None included, names none)
_MODEL_NAMES: dict[object, str] = {1: "e constant", 2: "e ramp"}


def estimator_knob(info: dict | None) -> str:
    """Return the estimator's numbers in one cell: w_o, L or the rate bound, the combination and the model."""
    if not info:
        return "-"
    name = info.get("name")
    if name == "eso":
        knob = "w_o " + ", ".join(f"{w:.4g}" for w in dict.fromkeys(info["bandwidths"])) + " rad/s"
    elif name == "levant":
        knob = "L " + ", ".join(f"{v:.3g}" for v in dict.fromkeys(info["lipschitz"])) + " rad/s^4"
    else:
        unit = "V/s^2" if info.get("order") == 2 else "V/s"
        knob = "rate bound " + ", ".join(f"{v:g}" for v in dict.fromkeys(info["rate_bounds"])) + f" {unit}"
    order = _MODEL_NAMES.get(info.get("order"), "")
    return f"{name}: {knob}, {info.get('combine')}" + (f", {order}" if name != "levant" else "")


def _row(name: str, e: dict) -> list:
    p = e.get("prediction") or {}
    status = e["status"] if e["status"] == "stable" else f"**{e['status']}**"
    if e.get("diverged_at_s") is not None:
        status = f"**diverges** at {e['diverged_at_s']:.3g} s"
    agree = {True: "yes", False: "**no**", None: "-"}[e.get("agrees")]
    return [
        name,
        status,
        p.get("status") or "-",
        agree,
        _s(e.get("model_following_rms")),
        _s(p.get("rms_y_minus_ym")),
        _s(e.get("saturation_fraction")),
        _s(e.get("hf_rms_volts")),
        _s(p.get("noise_hf_rms_volts")),
        _s(p.get("max_abs_eigenvalue"), 5),
        estimator_knob(p.get("estimator")),
    ]


def estimator_sections(res: dict) -> list[str]:
    """Return the markdown lines of the estimator sections (empty when the run has no such rows)."""
    est = res.get("estimators")
    if not est or not est["rows"]:
        return []
    lines = [
        "## Laws behind an estimator (LAW+ESTIMATOR)",
        "",
        "The law receives x_hat from the estimator (docs/estimation.md) instead of the sensors' output: `eso` "
        "(extended state observer on y = theta + alpha, all poles at -w_o, w_o from the design rule), `kalman` "
        "(steady-state Kalman filter on both encoders, the matched disturbance and its rate augmented), `levant` "
        "(Levant's differentiator of y). Every estimator runs at its defaults on every scenario. *predicted* is the "
        "linear check's status (`udesmc.compare.estimator_check`: the sampled loop's eigenvalues on the true plant, "
        "the quantisation noise in u, the relay's layer under the forced response; Levant's differentiator by its "
        "homogeneity bound); `unstable` agrees with `chatters` and `diverges`.",
        "",
    ]
    for scenario, sc in est["scenarios"].items():
        rows = [_row(name, per[scenario]) for name, per in est["runs"].items() if scenario in per]
        change = "`" + ", ".join(sc["set"]) + "`" if sc["set"] else "(none)"
        lines += [f"### {scenario}", "", f"Overrides: {change}.", "", md_table(HEADER, rows), ""]
    ab = est["ablation"]
    if ab["runs"]:
        lines += [
            "### Ablation: how e_hat and the UDE combine, and the disturbance model",
            "",
            "Each variant on top of the row's defaults: "
            + "; ".join(f"`{k}` = `{', '.join(v)}`" for k, v in ab["variants"].items())
            + ". `replace`: u = u_eq(x_hat) - e_hat (no UDE); `feed`: the law with its UDE on x_hat; `both`: the "
            "UDE on x_hat and e_hat subtracted; `constant_e`/`ramp_e`: the estimator's model of the lumped "
            "uncertainty (e' = 0 or e'' = 0).",
            "",
        ]
        for name, per_variant in ab["runs"].items():
            rows = []
            for variant, per_scenario in per_variant.items():
                for scenario, e in per_scenario.items():
                    rows.append(_row(f"{variant}, {scenario}", e))
            lines += [f"`{name}`:", "", md_table(["variant, scenario", *HEADER[1:]], rows), ""]
    agreement = est["linear_check_agreement"]
    lines += [
        f"Linear check against the simulated status: {agreement['agree']} of {agreement['runs']} runs behind an "
        "estimator agree.",
        "",
    ]
    wrong = [
        (name, scenario, e)
        for name, per in est["runs"].items()
        for scenario, e in per.items()
        if e.get("agrees") is False
    ]
    for name, scenario, e in wrong:
        lines.append(
            f"- `{name}` on `{scenario}`: predicted {e['prediction']['status']} ({e['prediction'].get('reason')}), "
            f"simulated {e['status']}."
        )
    if wrong:
        lines.append("")
    return lines
