"""The files of ``udesmc compare``: compare.json, compare.md and the step-response figure."""

from __future__ import annotations

from pathlib import Path

from udesmc.compare.report_estimators import estimator_sections
from udesmc.reports import ReportWriter, figure, fmt, md_table

__all__ = ["write_report", "markdown", "FIGURE"]

FIGURE = "compare_steps.png"
ESTIMATOR_FIGURE = "compare_estimators.png"
SCENARIO_ORDER = ("paper", "rig_1khz", "rig_500hz")


def _s(v) -> str:
    return "-" if v is None else fmt(v, 3)


def _step(entry, key) -> str:
    step = entry.get("step") if entry else None
    return "-" if not step or step.get(key) is None else fmt(step[key], 3)


def _row(name, e) -> list:
    if e["status"] == "diverges" and e.get("diverged_at_s") is not None:
        return [name, f"**diverges** at {e['diverged_at_s']:.3g} s"] + ["-"] * 12
    status = e["status"] if e["status"] == "stable" else f"**{e['status']}**"
    return [
        name,
        status,
        _s(e["model_following_rms"]),
        _s(e["rms_y_minus_r"]),
        _step(e, "rise_time_s"),
        _step(e, "settling_time_s"),
        _step(e, "overshoot"),
        _step(e, "peak_abs_alpha"),
        _s(e["tv_u"]),
        _s(e["e_hf"]),
        _s(e["hf_rms_volts"]),
        _s(e["f_ch_hz"]),
        _s(e["max_abs_u"]),
        _s(e["saturation_fraction"]),
    ]


HEADER = [
    "controller",
    "status",
    "RMS(y-y_m) [rad]",
    "RMS(y-r) after 2 s [rad]",
    "rise [s]",
    "2 % settling [s]",
    "overshoot",
    "peak abs(alpha) [rad]",
    "TV_u [V/s]",
    "E_HF",
    "RMS u > 20 Hz [V]",
    "f_ch [Hz]",
    "max abs(u) [V]",
    "saturated",
]


def _linear_rows(lc: dict) -> list:
    rows = []
    for r in lc["rows"]:
        rows.append(
            [
                r["law"],
                r["plant"],
                f"{r['rate_hz']:g}",
                "true" if r["cutoff_hz"] is None else f"{r['cutoff_hz']:g} Hz",
                f"{r['max_abs_eigenvalue']:.4f}",
                f"{r['at_hz']:.3g}",
                "yes" if r["stable"] else "**no**",
            ]
        )
    return rows


def _rig_check(res: dict) -> list[str]:
    lines = ["## Real-rig check", ""]
    check = res["real_rig_check"]
    if check:
        verdict = all(v == "stable" for v in check.values())
        lines += [
            "Quanser's LQR on the rig's sensor chain: "
            + ", ".join(f"{k} **{v}**" for k, v in check.items())
            + (
                " -- it stabilises the link without chatter, as it does on the real rig."
                if verdict
                else " -- **not** stable as on the real rig: see the linear check below."
            ),
            "",
        ]
    fam = [
        n
        for n in ("sign", "sat", "ude1", "ude2", "proposed", "super_twisting", "implicit_smc")
        if n in res["controllers"]
    ]
    rows = [
        [n]
        + [res["controllers"][n].get(s, {}).get("status", "-") for s in ("rig_1khz", "rig_500hz")]
        + [_s(res["controllers"][n].get("rig_1khz", {}).get("f_ch_hz"))]
        for n in ["lqr", *fam]
        if n in res["controllers"]
    ]
    lines += [
        "The sliding-mode family on the same chain:",
        "",
        md_table(["controller", "rig_1khz", "rig_500hz", "f_ch at 1 kHz [Hz]"], rows),
        "",
    ]
    fp = res["filter_probe"]
    lines += [
        f"Where the oscillation comes from: the `{fp['law']}` law on `{fp['scenario']}` with one part of the "
        "chain changed at a time.",
        "",
        md_table(
            ["variant", "change", "status", "f_ch [Hz]", "RMS u > 20 Hz [V]", "TV_u [V/s]"],
            [
                [
                    k,
                    "`" + ", ".join(v["set"]) + "`" if v["set"] else "(the chain)",
                    v["status"],
                    _s(v.get("f_ch_hz")),
                    _s(v.get("hf_rms_volts")),
                    _s(v.get("tv_u")),
                ]
                for k, v in fp["variants"].items()
            ],
        ),
        "",
    ]
    lc = res["linear_check"]
    g = lc["gains"]
    lines += [
        "Linear check (`udesmc.compare.linear`: the sampled loop of the state feedback with the filtered "
        "velocities, no quantisation; largest eigenvalue magnitude and its frequency):",
        "",
        f"- gains on [theta, alpha, theta', alpha'] (V per rad, V per rad/s): LQR "
        f"{[round(x, 3) for x in g['lqr']]}, the SMC family's linear part (u_eq plus the 1/tau sigma/(s b) "
        f"term at tau = 1 ms) {[round(x, 3) for x in g['smc_linear_part']]}.",
        "",
        md_table(["law", "plant", "rate [Hz]", "velocities", "max abs(eig)", "at [Hz]", "stable"], _linear_rows(lc)),
        "",
    ]
    return lines


def _sampling_alone(res: dict) -> list[str]:
    sa = res["sampling_alone"]
    rows = [_row(n, e) for n, e in sa["runs"].items()]
    return [
        "## Sampling alone",
        "",
        "The design model's world at 1 kHz (`" + ", ".join(sa["set"]) + "`): no sensor effect, no parameter "
        "error, no amplifier limit. The implicit sign law (Acary and Brogliato 2010) at the same rho as the "
        "explicit one:",
        "",
        md_table(HEADER, rows),
        "",
    ]


def markdown(res: dict) -> str:
    """Return compare.md of the comparison's results ``res`` (:func:`udesmc.compare.runner.run_compare`)."""
    lines = [
        f"# {res['title']}",
        "",
        f"Command: `udesmc compare{' --quick' if res['quick'] else ''}"
        + "".join(f" --controller {p}" for p in res["plugins"])
        + f"` (udesmc {res['udesmc_version']}; "
        f"{res['elapsed_s']:.1f} s). All numbers below come from this run.",
        "",
    ]
    if res["quick"]:
        lines += ["**Quick mode**: shorter runs; numbers differ from the full run.", ""]
    rule = res["status_rule"]
    lines += [
        "## Scenarios",
        "",
        md_table(
            ["scenario", "overrides of the Sec. 6 defaults", "what it is"],
            [
                [k, "`" + ", ".join(v["set"]) + "`" if v["set"] else "(none)", v["source"]]
                for k, v in res["scenarios"].items()
            ],
        ),
        "",
        f"Status: **diverges** on a SimulationDiverged, |theta| > {rule['watchdog_rad']:.4g} rad or commanded "
        f"|u| > {rule['control_diverges_volts']:g} V; **chatters** when E_HF (energy of the applied voltage "
        f"above {rule['hf_cutoff_hz']:g} Hz over its total, after {rule['window_start_s']:g} s) > "
        f"{rule['hf_ratio_chatters']:g} AND the RMS of the voltage above {rule['hf_cutoff_hz']:g} Hz > "
        f"{rule['hf_rms_floor_volts']:g} V (docs/status-rule.md); **stable** otherwise. The RMS above 20 Hz of "
        "a run that does not chatter is its dither amplitude. RMS(y - y_m) is given for controllers that "
        "follow the reference model; `lqr` and a plugin without `follows_reference_model` track r directly.",
        "",
    ]
    for scenario in [s for s in SCENARIO_ORDER if s in res["scenarios"]] + [
        s for s in res["scenarios"] if s not in SCENARIO_ORDER
    ]:
        rows = [_row(n, per[scenario]) for n, per in res["controllers"].items() if scenario in per]
        ref = res["reference_model"].get(scenario)
        lines += [f"## {scenario}", "", md_table(HEADER, rows), ""]
        if ref:
            lines += [
                f"The reference model's own step (what the model-following laws aim at): rise "
                f"{_s(ref['rise_time_s'])} s, 2 % settling {_s(ref['settling_time_s'])} s "
                "(- : not within the run).",
                "",
            ]
    lines += _rig_check(res) + estimator_sections(res) + _sampling_alone(res)
    lines += ["## Figure", "", f"![step responses]({FIGURE})", ""]
    if res.get("estimators", {}).get("rows"):
        lines += [f"![step responses behind an estimator]({ESTIMATOR_FIGURE})", ""]
    return "\n".join(lines)


def _figure(writer: ReportWriter, res: dict, estimators: bool = False) -> None:
    if estimators:
        est = res["estimators"]
        scenarios, names, file_name = list(est["scenarios"]), list(est["rows"]), ESTIMATOR_FIGURE
    else:
        scenarios = [s for s in SCENARIO_ORDER if s in res["scenarios"]]
        names, file_name = list(res["controllers"]), FIGURE
    fig, ax = figure(2, len(scenarios), figsize=(5 * len(scenarios), 7), squeeze=False)
    colours = {n: f"C{i % 10}" for i, n in enumerate(names)}
    for j, scenario in enumerate(scenarios):
        first = None
        for name in names:
            tr = res["traces"].get((name, scenario))
            if tr is None:
                continue
            first = first or tr
            ax[0, j].plot(tr["t"], tr["y"], lw=1, color=colours[name], label=name)
            ax[1, j].plot(tr["t_zoom"], tr["voltage_zoom"], lw=0.8, color=colours[name], label=name)
        if first is not None:
            ax[0, j].plot(first["t"], first["r"], "k:", lw=1, label="r")
            ax[0, j].plot(first["t"], first["y_m"], "k--", lw=1, label="y_m")
            amp = float(abs(first["r"][-1])) or 1.0
            ax[0, j].set_ylim(-0.5 * amp, 2.0 * amp)  # a diverging run leaves the axes
        ax[0, j].set_title(scenario)
        ax[0, j].set_ylabel("y = theta + alpha [rad]")
        ax[0, j].set_xlabel("t [s]")
        ax[1, j].set_ylabel("applied V [V], full rate")
        ax[1, j].set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7, ncol=2)
    writer.figure(file_name, fig)


def write_report(res: dict, out) -> list[Path]:
    """compare.json (without the traces), compare.md and the figures."""
    writer = ReportWriter(out)
    body = {k: v for k, v in res.items() if k != "traces"}
    writer.json("compare.json", body)
    writer.text("compare.md", markdown(body | {"traces": res["traces"]}))
    _figure(writer, res)
    if res.get("estimators", {}).get("rows"):
        _figure(writer, res, estimators=True)
    return writer.commit()
