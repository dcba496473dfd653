"""The files of ``udesmc identify``, written all or nothing through :class:`udesmc.reports.ReportWriter`.

``identify.json``, ``identify.md``, ``identify_train.png``, ``identify_validate.png``,
``identify.rrd`` and ``calibrated.toml``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from udesmc.identify import fit as fitmod
from udesmc.identify import rrd, toml_out
from udesmc.reports import ReportWriter, figure, package_versions

__all__ = ["FIGURES", "TORQUE_SCALE", "document", "markdown", "span_figure", "write"]

FIGURES = {"train": "identify_train.png", "validate": "identify_validate.png"}


def _name(key: str) -> str:
    return key.rsplit(".", 1)[1]


def document(result, *, base_name: str, units: str, columns, truth: dict | None) -> dict:
    """Return the content of ``identify.json``."""
    p, iv = result.problem, result.intervals
    names = [_name(k.key) for k in p.fit]
    parameters = {}
    for i, k in enumerate(p.fit):
        half = float(iv["half_width"][i])
        rel = float(iv["relative_half_width"][i])
        entry = {
            "key": k.key,
            "value": float(result.values[i]),
            "initial": k.initial,
            "low95": float(result.values[i] - half) if np.isfinite(half) else None,
            "high95": float(result.values[i] + half) if np.isfinite(half) else None,
            "identifiable": bool(np.isfinite(half) and rel <= fitmod.IDENTIFIABLE_HALF_WIDTH),
            "std": float(iv["std"][i]),
            "relative_half_width": rel if np.isfinite(rel) else None,
            "half_width_iid": float(iv["half_width_iid"][i]) if np.isfinite(iv["half_width_iid"][i]) else None,
            "bounds": [k.low, k.high],
            "at_bound": bool(np.isclose(result.values[i], k.low) or np.isclose(result.values[i], k.high)),
        }
        if truth is not None and k.key in truth:
            entry["truth"] = truth[k.key]
        parameters[_name(k.key)] = entry
    corr = iv["correlation"]
    strong = [
        [names[i], names[j], float(corr[i, j])]
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if abs(corr[i, j]) > fitmod.STRONG_CORRELATION
    ]
    weakest = iv["weakest_direction"]
    doc = {
        "record": {
            "source": p.record.source,
            "samples": int(p.record.t.size),
            "step_s": p.record.step,
            "duration_s": p.record.duration,
            "units": units,
            "columns": columns or {},
            "initial_velocities": p.smoothed.velocity_source,
            "smoothing_samples": p.smoothed.window_samples,
        },
        "base_config": base_name,
        "replay": _replay(result),
        "window_s": p.window_s,
        "spans": {
            "train": list(p.train.span),
            "validate": list(p.validate.span),
            "train_windows": p.train.count,
            "validate_windows": p.validate.count,
            "samples_per_window": p.train.length,
        },
        "fit": [k.key for k in p.fit],
        "baseline": result.nrmse["baseline"],
        "calibrated": result.nrmse["calibrated"],
        "parameters": parameters,
        "correlation": {"names": names, "matrix": corr},
        "identifiability": {
            "not_determined": [n for n, e in parameters.items() if not e["identifiable"]],
            "strongly_correlated": strong,
            "condition_number_scaled_jtj": iv["condition_number"],
            "weakest_direction": {n: float(v) for n, v in zip(names, weakest, strict=False)},
            "weakest_direction_relative": _relative(p.fit, result.values, weakest),
            "rule": f"identifiable: finite 95 % interval with half-width <= {fitmod.IDENTIFIABLE_HALF_WIDTH:g} of the "
            "parameter's scale (|initial|, or the half-range of its bounds at 0)",
        },
        "intervals": {
            "method": "sandwich covariance H^-1 M H^-1 (H = J^T J, M the Newey-West/Bartlett sum of J_k^T r_k "
            "products within each window), Student t quantile",
            "autocorrelation_time_samples": iv["autocorrelation_time"],
            "bandwidth_samples": iv["bandwidth"],
            "degrees_of_freedom": iv["dof"],
            "quantile": iv["quantile"],
            "iid_method": "mujoco.sysid.calculate_intervals (independent residuals), for comparison",
        },
        "optimizer": result.fit.summary,
        "timing": result.seconds,
        "versions": package_versions(),
    }
    if truth is not None:
        doc["truth"] = dict(truth)
    return doc


#: the keys that scale together along the torque-scale direction (docs/identification.md, "Identifiability")
TORQUE_SCALE = ("spring_stiffness", "servo_inertia", "link_inertia", "input_gain", "coulomb_friction")


def _relative(fit, values, direction) -> dict:
    """Return the weakest direction as relative changes d(value)/value, its median |change| scaled to 1."""
    scales = np.array([k.scale for k in fit])
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(np.asarray(values) != 0, np.asarray(direction) * scales / np.asarray(values), 0.0)
    size = np.abs(rel)
    typical = float(np.median(size[size > 1e-3 * size.max()])) if size.max() > 0 else 1.0
    return {_name(k.key): float(v / typical) for k, v in zip(fit, rel, strict=True)}


def _is_torque_scale(relative: dict) -> bool:
    """Return whether the direction moves every fitted key of :data:`TORQUE_SCALE` (three or more) by one factor."""
    changes = [relative[n] for n in TORQUE_SCALE if n in relative]
    return len(changes) >= 3 and all(abs(c - changes[0]) <= 0.1 * abs(changes[0]) for c in changes)


def _replay(result) -> dict:
    from udesmc.identify.replay import replay_timestep

    p = result.problem
    step, substeps = replay_timestep(p.config, p.record.step)
    plant = p.config.plant
    return {
        "engine": plant.engine,
        "timestep": step if plant.engine == "mujoco" else p.record.step,
        "substeps": substeps if plant.engine == "mujoco" else 1,
        "integrator": plant.integrator,
        "friction": plant.friction,
        "input": "the measured voltage held over each sample (zero-order hold)",
        "delay": "MuJoCo actuator delay, history buffer with cubic interpolation"
        if plant.engine == "mujoco"
        else "none (analytic engine)",
    }


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.5g}"


def markdown(doc: dict, files: list[str]) -> str:
    """Return the content of ``identify.md``."""
    b, c = doc["baseline"], doc["calibrated"]
    lines = [
        "# Identification of the rig model",
        "",
        f"Record: `{doc['record']['source']}`, {doc['record']['samples']} samples at "
        f"{1 / doc['record']['step_s']:.4g} Hz "
        f"({doc['record']['duration_s']:.4g} s). Base config: {doc['base_config']}. Replay: {doc['replay']['engine']} "
        f"engine, step {doc['replay']['timestep']:g} s, {doc['replay']['integrator']}, friction "
        f"{doc['replay']['friction']}. Windows of {doc['window_s']:g} s from the smoothed measured positions; "
        f"initial velocities: {doc['record']['initial_velocities']}.",
        "",
        "## Prediction error (NRMSE: RMS error / std of the measured angle, over 1 window-length predictions)",
        "",
        "| span | windows | theta before | theta after | alpha before | alpha after |",
        "|---|---|---|---|---|---|",
    ]
    for span in ("train", "validate"):
        a, z = b[span]["nrmse"], c[span]["nrmse"]
        s = doc["spans"][span]
        lines.append(
            f"| {span} {s[0]:g}:{s[1]:g} s | {doc['spans'][span + '_windows']} | {a['theta']:.4g} | {z['theta']:.4g} | "
            f"{a['alpha']:.4g} | {z['alpha']:.4g} |"
        )
    has_truth = "truth" in doc
    head = "| key | initial | fitted | 95 % interval | identifiable |" + (" truth |" if has_truth else "")
    lines += ["", "## Parameters", "", head, "|---|---|---|---|---|" + ("---|" if has_truth else "")]
    for e in doc["parameters"].values():
        interval = f"[{_fmt(e['low95'])}, {_fmt(e['high95'])}]" if e["low95"] is not None else "not determined"
        yes = "yes" if e["identifiable"] else "no"
        row = f"| `{e['key']}` | {e['initial']:.5g} | {e['value']:.5g} | {interval} | {yes} |"
        if has_truth:
            row += f" {_fmt(e.get('truth'))} |"
        lines.append(row)
    ident = doc["identifiability"]
    lines += ["", "## What the data determine", ""]
    if ident["not_determined"]:
        relative = ident["weakest_direction_relative"]
        direction = sorted(relative.items(), key=lambda kv: -abs(kv[1]))
        moving = ", ".join(f"{n} {v:+.3g}" for n, v in direction if abs(v) > 0.05)
        lines.append(
            f"Not determined by this record: {', '.join(ident['not_determined'])}. Along the weakest direction "
            f"of J^T J (condition number {ident['condition_number_scaled_jtj']:.3g}) the values change in the "
            f"ratios (relative changes, d value / value): {moving}."
        )
        if _is_torque_scale(relative):
            lines.append(
                "This is the torque scale: the inertias, the stiffness, the input gain and the Coulomb friction "
                "scaled by one factor (and the viscous damping so that the total damping with the back-EMF's is "
                "too) leave the motion unchanged, so a record of positions and voltage cannot fix it. Hold one "
                "of them at a known value: the default fit set holds the link inertia (from the link's mass and "
                "length, m l^2/3). See docs/identification.md, Identifiability."
            )
    else:
        lines.append(f"Every fitted key is determined ({ident['rule']}).")
    if ident["strongly_correlated"]:
        pairs = "; ".join(f"{a} and {b} ({r:+.3f})" for a, b, r in ident["strongly_correlated"])
        lines.append(f"Strongly correlated: {pairs}.")
    opt, ivs = doc["optimizer"], doc["intervals"]
    lines += [
        "",
        f"Intervals: {ivs['method']}; residual autocorrelation time {ivs['autocorrelation_time_samples']:.3g} samples, "
        f"bandwidth {ivs['bandwidth_samples']} samples, {ivs['degrees_of_freedom']:.4g} degrees of freedom.",
        f"Optimiser: {opt['method']}; {opt['iterations']} iterations, objective {_fmt(opt['objective_initial'])} -> "
        f"{opt['objective_final']:.5g}, {opt['seconds']:.1f} s.",
        "",
        "Files: " + ", ".join(f"`{f}`" for f in files) + ". `calibrated.toml` runs with `udesmc run --config`.",
        "",
    ]
    return "\n".join(lines)


def span_figure(result, span: str):
    """Measured, baseline and calibrated theta and alpha per window of one span."""
    p = result.problem
    windows = p.train if span == "train" else p.validate
    pred = result.predictions[span]
    fig, axes = figure(2, 1, figsize=(10, 6), sharex=True)
    t = p.record.t[windows.samples()]
    for c, ax in enumerate(axes):
        for w in range(windows.count):
            first = w == 0
            ax.plot(t[w], pred["measured"][w, :, c], "k.", ms=1.5, label="measured" if first else None)
            ax.plot(
                t[w], pred["baseline"][w, :, c], "--", color="tab:orange", lw=1, label="baseline" if first else None
            )
            ax.plot(t[w], pred["calibrated"][w, :, c], color="tab:blue", lw=1, label="calibrated" if first else None)
            ax.axvline(p.record.t[windows.starts[w]], color="0.8", lw=0.8)
        ax.set_ylabel(["theta (rad)", "alpha (rad)"][c])
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time (s); grey lines: window starts")
    b, z = result.nrmse["baseline"][span]["nrmse"], result.nrmse["calibrated"][span]["nrmse"]
    axes[0].set_title(
        f"{span} span: NRMSE theta {b['theta']:.3g} -> {z['theta']:.3g}, alpha {b['alpha']:.3g} -> {z['alpha']:.3g}"
    )
    fig.tight_layout()
    return fig


def write(out, result, *, base_name, units, columns, truth, started, config_file=None):
    """Write every file of the report into ``out`` (all or nothing); return their paths."""
    from udesmc import recording

    doc = document(result, base_name=base_name, units=units, columns=columns, truth=truth)
    files = ["identify.json", "identify.md", *FIGURES.values(), "identify.rrd", "calibrated.toml"]
    writer = ReportWriter(out)
    for span, name in FIGURES.items():
        writer.figure(name, span_figure(result, span))
    writer.bytes(
        "identify.rrd",
        recording.encode_recording(
            rrd.recordings(result, doc), application_id="udesmc-identify", name=str(Path(out) / "identify.rrd")
        ),
    )
    fitted = ", ".join(f"{k.key} = {v:.6g}" for k, v in zip(result.problem.fit, result.values, strict=False))
    header = (
        f"made by udesmc identify from {doc['record']['source']} on the base config {base_name}\n"
        f"fitted: {fitted}\n"
        "(record offsets are not part of a config)"
    )
    writer.text("calibrated.toml", toml_out.dumps(result.calibrated, header))
    doc["timing"]["command_s"] = time.perf_counter() - started
    doc["files"] = files
    writer.json("identify.json", doc)
    writer.text("identify.md", markdown(doc, files))
    return writer.commit()
