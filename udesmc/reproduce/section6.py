"""Reproduction of Sec. 6: model-following control of the flexible joint (Figs. 7-8).

``udesmc reproduce section6 [--out DIR] [--quick]`` calls :func:`reproduce`. Every run is
done twice, on the MuJoCo rig and on the paper's analytic plant, side by side.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from udesmc import __version__
from udesmc.parallel import map_or_serial
from udesmc.reports import ReportWriter, figure, load_definition, locked_output, md_table, package_versions, short_json
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import (
    CHATTER_WINDOW_START,
    HF_CUTOFF_HZ,
    TAU_LAYER,
    recording_series,
    resolved_eps,
    run_scenarios,
    true_parameters,
)

__all__ = ["reproduce"]


def _configs(d: dict, quick: bool) -> dict[str, list]:
    """Batches: name -> list of (run name, TestbedConfig)."""
    base = cfgmod.from_dict(d.get("config", {}))
    if quick:
        q = d["quick"]
        base = cfgmod.apply_overrides(
            base,
            [
                f"run.t_final={q['t_final']}",
                f"controller.sample_time={q['sample_time']}",
                f"plant.timestep={q['timestep']}",
            ],
        )
    batches = {}
    for plant_name, plant_over in d["plants"].items():
        pc = cfgmod.from_dict({"plant": plant_over}, base)
        prop = cfgmod.from_dict({"controller": d["runs"]["proposed"]}, pc)
        batches[f"{plant_name}/proposed"] = [
            (f"{plant_name}/proposed/tau={tau:g}", cfgmod.apply_overrides(prop, [f"controller.tau={tau}"]))
            for tau in d["runs"]["taus"]
        ]
        sat = cfgmod.from_dict({"controller": d["runs"]["baseline"]}, pc)
        batches[f"{plant_name}/sat"] = [(f"{plant_name}/sat", sat)]
    return batches


def _run_batch(item):
    names, configs = item
    t0 = time.perf_counter()
    res = run_scenarios(configs)
    return names, res, time.perf_counter() - t0


@locked_output
def reproduce(out="results", quick: bool = False, workers: int = 2) -> list:
    """Run the Sec. 6 study and write ``section6.json``, ``section6.md``, figures and ``section6.rrd``."""
    t_start = time.perf_counter()
    d = load_definition("section6")
    batches = _configs(d, quick)
    items = [([n for n, _ in runs], [c for _, c in runs]) for runs in batches.values()]
    done = map_or_serial(_run_batch, items, workers)
    runs, results, timing = {}, {}, {}
    for names, res, secs in done:
        for i, name in enumerate(names):
            cfg = res.configs[i]
            runs[name] = {
                "plant": cfg.plant.engine,
                "controller": cfg.controller.law,
                "tau": cfg.controller.tau if cfg.controller.law != "sat" else None,
                **res.metrics[i].to_dict(),
            }
            results[name] = (res, i)
        timing[names[0].rsplit("/", 1)[0] if len(names) > 1 else names[0]] = secs

    base_cfg = next(iter(batches.values()))[0][1]
    res0 = results[next(iter(results))][0]
    des = res0.design
    claims = _claims(d, runs, base_cfg)
    assumptions = {
        "config": base_cfg.to_dict(),
        "true_parameters": dataclasses.asdict(true_parameters(base_cfg)),
        "uncertainty_interpretation": "true plant = nominal scaled by plant.uncertainty "
        "(spring stiffness and link inertia +40 %, torque and back-EMF constants -40 %)",
        "reference_model": base_cfg.reference.model,
        "reference_input": dataclasses.asdict(base_cfg.reference),
        "sliding_vector": des.s,
        "sliding_poles": list(base_cfg.controller.sliding_poles),
        "sb": des.sb,
        "boundary_layer_width": resolved_eps(base_cfg, des.sb),
        "boundary_layer_rule": f"eps = rho * {TAU_LAYER} s * sb^2 (controller.eps = 0)",
        "design_model": base_cfg.controller.design_model
        + " (input gain 17622; eq. 47 prints 10007, paper-errata item 2)",
        "analytic_plant": "eq. (41) with the true parameters, exact ZOH, no voltage limit (the paper's idealisation)",
        "mujoco_plant": (
            f"models/rotflex, {base_cfg.plant.spring} spring, {base_cfg.plant.integrator}, "
            f"+-{base_cfg.plant.voltage_limit:g} V ctrlrange"
        ),
        "tracking_rms": "RMS over the whole run of z - z_m, z = T x from the true state",
        "chatter_window_start_s": min(CHATTER_WINDOW_START, base_cfg.run.t_final / 2),
        "hf_cutoff_hz": HF_CUTOFF_HZ,
        "quick": quick,
        "versions": package_versions(),
    }
    result = {"assumptions": assumptions, "runs": runs, "claims": claims}
    writer = ReportWriter(out)
    writer.json("section6.json", result)
    _figures(writer, d, results)
    writer.text("section6.md", _markdown(d, result, timing, time.perf_counter() - t_start, quick))
    writer.bytes("section6.rrd", _recording(results, Path(out) / "section6.rrd"))
    return writer.commit()


def _claims(d, runs, cfg) -> dict:
    amp = abs(cfg.reference.amplitude)
    frac = d["claims"]["follows_fraction"]
    out = {}
    for plant in d["plants"]:
        taus = d["runs"]["taus"]
        rms = {tau: runs[f"{plant}/proposed/tau={tau:g}"]["tracking_rms"] for tau in taus}
        fine, coarse = min(taus), max(taus)
        sat = runs[f"{plant}/sat"]["tracking_rms"]
        out[plant] = {
            "follows_model": {f"{t:g}": bool(rms[t]["x1"] <= frac * amp) for t in taus},
            "follows_criterion": f"RMS(y - y_m) <= {frac} x |r| = {frac * amp:g} rad",
            "improves_with_smaller_tau": all(rms[fine][k] < rms[coarse][k] for k in ("x1", "x2", "x3", "x4")),
            "improvement_over_sat_x1": 1.0 - rms[fine]["x1"] / sat["x1"],
            "improvement_over_sat_x1_tau_coarse": 1.0 - rms[coarse]["x1"] / sat["x1"],
        }
    return out


def _figure_name(fig_no: int, tau: float) -> str:
    return f"section6_fig{fig_no}_tau{tau * 1e3:g}ms.png"


def _figures(writer, d, results):
    taus = d["runs"]["taus"]
    # the paper's Figs. 7 and 8 show the first two taus; a definition may list fewer or more
    for fig_no, tau in zip((7, 8), taus, strict=False):
        fig, ax = figure(6, 1, figsize=(8, 12), sharex=True)
        for plant, style in (("mujoco", "-"), ("analytic", ":")):
            res, i = results[f"{plant}/proposed/tau={tau:g}"]
            tr = res.trajectory
            for j in range(4):
                ax[j].plot(tr.t, tr.extra["z"][i, :, j], style, label=f"plant ({plant})")
                if plant == "mujoco":
                    ax[j].plot(tr.t, tr.extra["z_m"][i, :, j], "--", label="model")
                ax[j].set_ylabel(f"x{j + 1}")
            ax[4].plot(tr.t, tr.extra["voltage"][i], style, label=plant)
            ax[5].plot(tr.t, tr.signals["sigma"][i], style, label=plant)
        ax[0].legend(fontsize=7)
        ax[4].set_ylabel("V [V]")
        ax[4].legend(fontsize=7)
        ax[5].set_ylabel("sigma")
        ax[5].set_xlabel("t [s]")
        ax[0].set_title(f"Fig. {fig_no}: proposed law, tau = {tau * 1e3:g} ms")
        writer.figure(_figure_name(fig_no, tau), fig)


def _recording(results, path) -> bytes:
    """Encode section6.rrd (``path``, named in an error) into bytes.

    The MuJoCo runs side by side, one tab each with the layout and axes of ``udesmc run``
    (docs/recording.md), at each run's run.record_rate_hz / scene_rate_hz.
    """
    from udesmc import recording

    recs = []
    for name, (res, i) in results.items():
        if not name.startswith("mujoco/"):
            continue
        tr, cfg = res.trajectory, res.configs[i]
        h = cfg.controller.sample_time
        recs.append(
            recording.RunRecording(
                name=name,
                time=tr.t,
                series=recording_series(tr, i),
                theta=tr.x[i, :, 0],
                alpha=tr.x[i, :, 1],
                series_stride=recording.sample_stride(h, cfg.run.record_rate_hz),
                scene_stride=recording.sample_stride(h, cfg.run.scene_rate_hz),
                deflection_gain=cfg.run.deflection_gain,
                voltage_limit=cfg.plant.voltage_limit or None,
                config=cfg.to_dict(),
                metrics=res.metrics[i].to_dict(),
            )
        )
    return recording.encode_recording(recs, name=str(path))


def _markdown(d, r, timing, elapsed, quick) -> str:
    a, runs, claims = r["assumptions"], r["runs"], r["claims"]
    cfg = a["config"]
    lines = [
        "# Section 6 reproduction: model-following control of the flexible joint",
        "",
        f"Command: `udesmc reproduce section6{' --quick' if quick else ''}` (udesmc {__version__}; "
        f"{elapsed:.1f} s). All numbers below come from this run.",
        "",
    ]
    if quick:
        lines += [
            f"**Quick mode**: {cfg['run']['t_final']:g} s runs at a {cfg['controller']['sample_time']:g} s "
            "sample time; numbers differ from the full run.",
            "",
        ]
    lines += [
        "## Scenario",
        "",
        f"- Plant: paper parameter set, true plant scaled by {cfg['plant']['uncertainty']} (the 40 % of Sec. 6, "
        "see docs/assumptions.md); d(t) = "
        f"{cfg['disturbance']['amplitude']:g} sin({cfg['disturbance']['frequency_rad_s']:g} t) V at the motor.",
        f"- Reference model (48), reading `{a['reference_model']}` (paper-errata item 5); r(t) = "
        f"{cfg['reference']['kind']} of {cfg['reference']['amplitude']:g} rad.",
        f"- Sliding vector s = {np.round(a['sliding_vector'], 4).tolist()} (poles {a['sliding_poles']}), "
        f"s b = {a['sb']:.6g}; k = {cfg['controller']['k']:g}, rho = {cfg['controller']['rho']:g} V, "
        f"alpha = {cfg['controller']['alpha']:g} 1/s, eps = {a['boundary_layer_width']:.4g} "
        f"({a['boundary_layer_rule']}).",
        f"- Controller sample time {cfg['controller']['sample_time']:g} s (ZOH); MuJoCo timestep "
        f"{cfg['plant']['timestep']:g} s, {a['mujoco_plant']}; analytic plant: {a['analytic_plant']}.",
        "",
    ]
    rows = []
    for name, v in runs.items():
        t = v["tracking_rms"]
        rows.append(
            [
                name,
                t["x1"],
                t["x2"],
                t["x3"],
                t["x4"],
                v["max_abs_control"],
                v["saturation_fraction"],
                v["chatter"]["f_ch_hz"],
                v["chatter"]["tv_rate"],
                v["chatter"]["hf_ratio"],
            ]
        )
    lines += [
        "## Runs (MuJoCo and analytic plant side by side)",
        "",
        md_table(
            [
                "run",
                "RMS e x1 [rad]",
                "x2 [rad/s]",
                "x3",
                "x4",
                "max abs(u) [V]",
                "saturated",
                "f_ch [Hz]",
                "TV [V/s]",
                "E_HF",
            ],
            rows,
        ),
        "",
    ]
    lines += ["## Claims", ""]
    for plant, c in claims.items():
        lo, hi = d["claims"]["paper_improvement"]
        imp = c["improvement_over_sat_x1"]
        follows = ", ".join(f"tau = {t} s: {'holds' if ok else '**fails**'}" for t, ok in c["follows_model"].items())
        lines += [
            f"- **{plant}**: the plant follows the model ({c['follows_criterion']}): "
            f"{follows}; tracking improves from tau = 10 ms to 1 ms in "
            f"every state: {'holds' if c['improves_with_smaller_tau'] else '**fails**'}; improvement over the "
            f"sat baseline in RMS(y - y_m): {100 * imp:.0f} % at tau = 1 ms and "
            f"{100 * c['improvement_over_sat_x1_tau_coarse']:.0f} % at 10 ms (paper: {100 * lo:.0f}-{100 * hi:.0f} %"
            f"{', within' if lo <= imp <= hi else ', outside'} that range at 1 ms)."
        ]
    fine = min(d["runs"]["taus"])
    mj, an = runs[f"mujoco/proposed/tau={fine:g}"], runs[f"analytic/proposed/tau={fine:g}"]
    gap = abs(mj["tracking_rms"]["x1"] - an["tracking_rms"]["x1"]) / an["tracking_rms"]["x1"]
    lines += (
        [
            "",
            "## Physics gap",
            "",
            f"With the linear spring and ideal sensors the only difference between the two plants is the +-10 V "
            "amplifier limit (the analytic plant has none) and the physics integrator. "
            f"At tau = {fine * 1e3:g} ms the RMS of y - y_m differs by {100 * gap:.3g} %, and the MuJoCo run spends "
            f"{100 * mj['saturation_fraction']:.2f} % of the time in voltage saturation. The unmodelled-dynamics "
            "effects (sampling, delay, quantization, inductance, friction, nonlinear springs) are studied by "
            "`udesmc chatter`.",
            "",
            "## Not reproduced / not comparable",
            "",
            "- The paper prints no numbers for Sec. 6, only Figs. 7-8 (not in our copy), so there is nothing to take a "
            "ratio against: the claims above are checked qualitatively.",
            '- r(t), the sliding vector, rho, eps, alpha and the meaning of "40 % uncertainty" are not given; '
            "our choices are listed below and in docs/assumptions.md.",
            "- Eq. (47)'s input gain 10007 is a misprint (17622 from the parameters, paper-errata item 2); "
            "the design model uses 17622.",
            "",
            "## Figures",
            "",
        ]
        + [f"![Fig. {n}]({_figure_name(n, tau)})\n" for n, tau in zip((7, 8), d["runs"]["taus"], strict=False)]
        + [
            "The MuJoCo runs are also in `section6.rrd` side by side (`rerun section6.rrd`).",
            "",
            "## Assumptions (values used)",
            "",
            md_table(["parameter", "value"], [[k, f"`{short_json(v, 200)}`"] for k, v in a.items() if k != "versions"]),
            "",
            "## Batch timings",
            "",
            md_table(["batch", "seconds"], [[k, v] for k, v in timing.items()]),
            "",
        ]
    )
    return "\n".join(lines)
