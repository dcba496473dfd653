"""``udesmc compare``: every controller on every scenario of ``experiments/compare.toml``.

Each (controller, scenario) pair is one run of the testbed scenario
(:func:`udesmc.testbed.scenario.run_scenarios`), made in worker processes
(:func:`udesmc.parallel.map_or_serial`). Per pair the report keeps the status
(:func:`udesmc.metrics.status`, the definition's ``[status]`` thresholds), the
model-following RMS(y - y_m) over the run for a controller that follows the
reference model (``follows_reference_model``; None otherwise), RMS(y - r) after
2 s, the step metrics of y = theta + alpha, TV_u, E_HF, the RMS of u above
20 Hz (the dither amplitude of a run that does not chatter), the dominant
frequency, max |u| and the saturation fraction. Next to them: the implicit and
the explicit sign law under sampling alone, the proposed law with one part of
the rig's sensor chain changed at a time, and the linear loop check
(:mod:`udesmc.compare.linear`). The ``LAW+ESTIMATOR`` rows (:mod:`udesmc.compare.estimators`) run the
laws behind an estimator, each with the linear check's prediction of its status
(:mod:`udesmc.compare.estimator_check`).

Writes ``compare.json``, ``compare.md`` and ``compare_steps.png`` through
:class:`udesmc.reports.ReportWriter` (nothing is written if a run fails).
"""

from __future__ import annotations

import dataclasses
import os
import time

from udesmc import __version__, errors, metrics
from udesmc.compare.estimator_check import agrees, predict_row
from udesmc.compare.estimators import RunItem, estimator_items, estimator_results, estimator_rows
from udesmc.compare.linear import linear_check
from udesmc.control.registry import BUILTIN, controller_class, plugin_laws
from udesmc.parallel import map_or_serial
from udesmc.reports import load_definition, locked_output, package_versions
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import (
    CHATTER_WINDOW_START,
    HF_CUTOFF_HZ,
    nominal_parameters,
    response_metrics,
    run_scenarios,
    true_parameters,
)

__all__ = ["compare", "run_compare", "scenario_config"]

#: samples kept per trace for the figure
TRACE_POINTS = 2000
#: the window (s) in which the figure shows the applied voltage at full rate (after the transient window)
ZOOM_S = (2.0, 2.25)


def scenario_config(d: dict, scenario: str, law: str, quick: bool, extra=(), base=None) -> cfgmod.TestbedConfig:
    """Return the config of ``law`` on ``scenario`` of definition ``d`` over ``base`` (quick overrides first)."""
    sets = [*(d["quick"]["set"] if quick else []), *d["scenarios"][scenario]["set"], *extra]
    config = cfgmod.apply_overrides(base or cfgmod.TestbedConfig(), sets)
    return dataclasses.replace(config, controller=dataclasses.replace(config.controller, law=law))


def _check_plugins(controllers) -> dict[str, str]:
    """Name as given -> the law it runs (file paths made absolute); each class loaded and checked."""
    return plugin_laws(controllers, "the built-in controllers always run; LAW+ESTIMATOR adds a row behind an estimator")


def _run_one(item):
    """One run: (key, entry, trace). A diverging run is a result (status ``diverges``)."""
    key, config, rule, follows = item
    t0 = time.perf_counter()
    try:
        res = run_scenarios([config], rule=rule)
    except errors.SimulationDiverged as exc:
        entry = {
            "status": metrics.status(rule, diverged=True),
            "diverged_at_s": exc.time,
            "error": str(exc),
            "seconds": time.perf_counter() - t0,
        }
        return key, _with_prediction(entry, config, rule), None
    tr, m = res.trajectory, res.metrics[0]
    r = response_metrics(tr, config, rule)[0]
    ch = m.chatter  # f_ch_hz by this comparison's status rule (run_scenarios' rule)
    entry = {
        "status": r.status,
        "model_following_rms": m.tracking_rms.x1 if follows else None,
        "rms_y_minus_r": r.rms_y_minus_r,
        "step": r.step,
        "tv_u": ch.tv_rate,
        "e_hf": ch.hf_ratio,
        "hf_rms_volts": r.hf_rms_volts,
        "f_ch_hz": ch.f_ch_hz,
        "f_dominant_hz": ch.f_dominant_hz,
        "max_abs_u": m.max_abs_control,
        "saturation_fraction": m.saturation_fraction,
        "diverged_at_s": None,
        "seconds": time.perf_counter() - t0,
    }
    entry = _with_prediction(entry, config, rule)
    stride = max(1, tr.t.size // TRACE_POINTS)
    zoom = tr.window(*ZOOM_S)
    trace = {
        "t": tr.t[::stride],
        "y": (tr.x[0, :, 0] + tr.x[0, :, 1])[::stride],
        "y_m": tr.extra["z_m"][0, ::stride, 0],
        "r": tr.extra["reference"][0, ::stride],
        "t_zoom": tr.t[zoom],
        "voltage_zoom": tr.extra["voltage"][0, zoom],
        "model_step": metrics.step_metrics(tr.t, tr.extra["z_m"][0, :, 0], config.reference.amplitude),
    }
    return key, entry, trace


def _with_prediction(entry: dict, config, rule) -> dict:
    """Return the entry of a run behind an estimator with the linear check's prediction and whether it agrees."""
    if config.controller.estimator == "measured":
        return entry
    pred = predict_row(config, rule)
    return {
        **entry,
        "prediction": pred,
        "agrees": agrees(pred["status"], entry["status"]) if pred.get("status") else None,
    }


def run_compare(
    controllers=(), quick: bool = False, workers: int = 2, definition: dict | None = None, base=None
) -> dict:
    """Run the comparison and return its results dict (``traces`` holds the step responses for the figure).

    ``base``: the config every scenario's settings apply to (``--config``; default the Sec. 6 defaults).
    """
    t_start = time.perf_counter()
    d = definition or load_definition("compare")
    rule = metrics.StatusRule(**d["status"])
    est_rows, plain = estimator_rows(d, controllers)
    plugins = _check_plugins(plain)
    laws = {name: name for name in d["controllers"]["laws"]}
    for name in laws:
        errors.choice("controllers.laws", name, BUILTIN)
    clash = set(plugins) & set(laws)
    if clash:
        raise errors.ConfigError(f"--controller = {sorted(clash)[0]!r} is a built-in name; allowed: a user's class")
    laws.update(plugins)
    follows = {
        name: bool(getattr(controller_class(law), "follows_reference_model", False)) for name, law in laws.items()
    }
    items: list[RunItem] = []
    for scenario in d["scenarios"]:  # the paper scenario (10 kHz) first: the slowest runs start first
        for name, law in laws.items():
            items.append(
                (
                    ("controllers", name, scenario),
                    scenario_config(d, scenario, law, quick, base=base),
                    rule,
                    follows[name],
                )
            )
    sa = d["sampling_alone"]
    for name in sa["laws"]:
        cfg = cfgmod.apply_overrides(
            base or cfgmod.TestbedConfig(),
            [*(d["quick"]["set"] if quick else []), *sa["set"], f"controller.law={name}"],
        )
        items.append((("sampling_alone", name), cfg, rule, follows.get(name, True)))
    fp = d["filter_probe"]
    for variant, sets in fp["variants"].items():
        items.append(
            (("filter_probe", variant), scenario_config(d, fp["scenario"], fp["law"], quick, sets, base), rule, True)
        )
    items += estimator_items(d, est_rows, quick, rule, base)
    done = map_or_serial(_run_one, items, workers)

    out = {
        "title": d["meta"]["title"],
        "quick": quick,
        "udesmc_version": __version__,
        "scenarios": {k: {"set": v["set"], "source": v["source"]} for k, v in d["scenarios"].items()},
        "status_rule": {
            **dataclasses.asdict(rule),
            "hf_cutoff_hz": HF_CUTOFF_HZ,
            "window_start_s": CHATTER_WINDOW_START,
        },
        "controllers": {name: {} for name in laws},
        "plugins": plugins,
        "follows_reference_model": follows,
        "reference_model": {},
        "sampling_alone": {"set": sa["set"], "runs": {}},
        "filter_probe": {"law": fp["law"], "scenario": fp["scenario"], "variants": {}},
    }
    traces = {}
    for key, entry, trace in done:
        if key[0] == "controllers":
            _, name, scenario = key
            out["controllers"][name][scenario] = entry
            traces[(name, scenario)] = trace
            if trace is not None and scenario not in out["reference_model"]:
                out["reference_model"][scenario] = trace["model_step"]
        elif key[0] == "sampling_alone":
            out["sampling_alone"]["runs"][key[1]] = entry
        elif key[0] == "filter_probe":
            out["filter_probe"]["variants"][key[1]] = {"set": fp["variants"][key[1]], **entry}
        elif key[0] == "estimators":
            traces[(key[1], key[2])] = trace
    lc = d["linear_check"]
    out["base_config"] = "the Sec. 6 defaults" if base is None else base.to_dict()
    base = scenario_config(d, "paper", "lqr", quick, base=base)
    out["linear_check"] = linear_check(
        nominal_parameters(base), true_parameters(base), lc["rates_hz"], lc["cutoffs_hz"], lc["damping"]
    )
    out["estimators"] = estimator_results(d, est_rows, done)
    lqr = out["controllers"].get("lqr", {})
    out["real_rig_check"] = {s: lqr[s]["status"] for s in ("rig_1khz", "rig_500hz") if s in lqr}
    out["elapsed_s"] = time.perf_counter() - t_start
    out["versions"] = package_versions()
    out["traces"] = traces
    return out


@locked_output
def compare(controllers=(), quick: bool = False, out="results/compare", workers: int = 2, config_file=None) -> list:
    """Entry point of ``udesmc compare``; returns the paths written (``config_file``: the base config, ``--config``)."""
    from udesmc.compare.report import write_report

    errors.integer("--workers", workers, 1, 4 * (os.cpu_count() or 1))  # as udesmc sweep: 4 x the CPU count
    base = cfgmod.load_toml(config_file) if config_file is not None else None
    return write_report(run_compare(controllers, quick, workers, base=base), out)
