"""The chatter study: each unmodelled effect x each law, predicted and measured; the trade-off fronts.

``udesmc chatter [--out DIR] [--quick] [--fronts] [--controller SPEC ...]`` calls
:func:`run_chatter`, which reads ``experiments/chatter.toml`` and writes

* the study (``parts`` holds "study"): ``DIR/chatter.json``
  (``{"cases": [...], "feasibility": ..., "scaling": ..., "status_rule": ...}``),
  ``DIR/chatter.md`` and ``DIR/chatter_feasibility.png``;
* the fronts (``parts`` holds "fronts"): ``DIR/fronts.json``, ``DIR/fronts.md`` and
  ``DIR/fronts_<effect>.png`` (:mod:`udesmc.chatter.fronts`). With both, chatter.md states
  the paper's chatter claim from the fronts.

The work is split along its jobs: :mod:`udesmc.chatter.plan` turns the
definition into typed jobs and keys, :mod:`udesmc.chatter.running` runs them
(the testbed, :func:`udesmc.testbed.scenario.run_scenarios`, or the Sec. 5 loop
with lag and delay, :mod:`udesmc.chatter.lagged_loop`), :mod:`udesmc.chatter.rig_loop`
predicts the rig's limit cycles and :mod:`udesmc.chatter.report` writes the
Markdown and the figure. This module runs the plan (the study's jobs and the fronts' in
one pool), the second round of the layer-width scans, and assembles the results.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from udesmc import metrics
from udesmc.chatter import fronts, fronts_report, plan, prediction
from udesmc.chatter.report import feasibility_figure, markdown
from udesmc.chatter.running import case_metrics, classify, run_job, run_jobs
from udesmc.errors import ConfigError
from udesmc.parallel import map_or_serial
from udesmc.reports import ReportWriter, locked_output
from udesmc.testbed.scenario import HF_CUTOFF_HZ, design, resolved_eps

__all__ = ["PARTS", "RIG_SOURCE", "RULE", "bracket", "run_chatter"]

#: the sampling rule of the feasibility map (udesmc.chatter.prediction.stability_rule)
RULE = "k + 1/tau <= pi/(4 Delta), Delta = t_compute + h/2"
#: where the rig prediction variants come from
RIG_SOURCE = "rig sliding dynamics: exact parameters, reference step, no disturbance, no voltage limit"
#: what run_chatter can produce
PARTS = ("study", "fronts")


def _run_any(job):
    return fronts.run_front_job(job) if isinstance(job, fronts.FrontJob) else run_job(job)


@locked_output
def run_chatter(
    out="results", quick: bool = False, workers: int = 2, controllers=(), parts=PARTS, definition: dict | None = None
) -> list:
    """Run the study and/or the fronts (``parts``) and write their files into ``out``; returns the paths.

    ``controllers``: user classes ("module:Class" or "file.py:Class") added to the catalogue and the fronts;
    ``definition``: the parsed definition to run instead of ``experiments/chatter.toml``.
    """
    t_start = time.perf_counter()
    parts = tuple(parts)
    if not parts or any(p not in PARTS for p in parts):
        raise ConfigError(f"parts = {parts!r} is not allowed; allowed: a non-empty subset of {PARTS}")
    if not isinstance(workers, int) or workers < 1:
        raise ConfigError(f"workers = {workers!r} is not allowed; allowed: an integer >= 1")
    writer = ReportWriter(out)
    plugins = fronts.check_plugins(controllers)
    defn = plan.Definition.parse(definition or plan.load_chatter_definition(), quick, plugins)
    d = defn.d
    rules = metrics.StatusRule(**d["classify"])
    lin = None
    lin_tasks, tasks = [], []
    if "study" in parts:
        lin = plan.linear_plan(defn)
        lin_tasks = plan.linear_tasks(defn, lin)
        tasks = (
            lin_tasks
            + plan.catalogue_tasks(defn)
            + plan.feasibility_tasks(defn)
            + plan.scaling_tasks(defn)
            + plan.rig_prediction_tasks(defn)
        )
    front_jobs = fronts.front_jobs(defn, plugins, rules) if "fronts" in parts else []
    # the Sec. 5 loop (slowest) first, then the fronts (their small physics steps first), then the rest
    n_lin = len(lin_tasks)
    jobs = [t.job for t in tasks[:n_lin]] + front_jobs + [t.job for t in tasks[n_lin:]]
    rows = map_or_serial(_run_any, jobs, workers)
    front_rows = rows[n_lin : n_lin + len(front_jobs)]
    fronts_result = None
    if front_jobs:
        fronts_result = fronts.fronts_result(defn, plugins, front_jobs, front_rows, rules)
        fronts_result["elapsed_s"] = time.perf_counter() - t_start
        writer.json("fronts.json", fronts_result)
        for name, e in fronts_result["effects"].items():
            writer.figure(fronts_report.figure_name(name), fronts_report.effect_figure(name, e, fronts_result))
        writer.text("fronts.md", fronts_report.markdown(fronts_result, fronts_result["elapsed_s"]))
    if tasks:
        assert lin is not None, "the study's tasks exist only with the study part, which builds the linear plan"
        done = list(zip(tasks, rows[:n_lin] + rows[n_lin + len(front_jobs) :], strict=True))
        refined_tasks, refined_rows = _refined(d, lin, done, workers)
        done += list(zip(refined_tasks, refined_rows, strict=True))
        result = _study_result(defn, lin, done, rules)
        writer.json("chatter.json", result)
        writer.figure("chatter_feasibility.png", feasibility_figure(result["feasibility"]))
        writer.text("chatter.md", markdown(defn, result, time.perf_counter() - t_start, fronts_result))
    return writer.commit()


def _study_result(defn: plan.Definition, lin: plan.LinearPlan, done, rules: metrics.StatusRule) -> dict:
    d = defn.d
    cases = [
        _case(t.key.effect, d["effects"][t.key.effect], t.job.configs[0], t.key.law, rows[0], rules)
        for t, rows in done
        if isinstance(t.key, plan.CatalogueKey)
    ]
    cases += _rig_prediction_cases(done, rules)
    cases += _linear_cases(d, lin, done)
    return {
        "cases": cases,
        "feasibility": _feasibility(d, done, rules),
        "scaling": _scaling(done, rules),
        "status_rule": {**dataclasses.asdict(rules), "hf_cutoff_hz": HF_CUTOFF_HZ},
    }


# ------------------------------------------------------------- the layer-width scans
def bracket(values, sustained):
    """Return (largest width that still chatters, smallest width that does not) from a batched scan."""
    chat = [v for v, s in zip(values, sustained, strict=True) if s]
    calm = [v for v, s in zip(values, sustained, strict=True) if not s]
    lo = max(chat) if chat else None
    hi = min([v for v in calm if lo is None or v > lo], default=None)
    return lo, hi


def _linear_scan(lin: plan.LinearPlan, done) -> dict[int, list[tuple[float, bool]]]:
    """Per scanned Sec. 5 case: (phi, sustained) of every scanned width, over both rounds."""
    by_case: dict[int, list] = {}
    for task, rows in done:
        if isinstance(task.key, plan.LinearScanKey):
            for p, row in zip(task.key.points, rows, strict=True):
                by_case.setdefault(p.case, []).append((p.factor * lin.phi_star[p.case], row.sustained))
    return by_case


def _rig_scans(done) -> dict[str, tuple[float, list[tuple[float, bool]]]]:
    """Per rig variant: eps* and (eps, chatters or diverges) of every scanned width, over both rounds."""
    out: dict[str, tuple[float, list]] = {}
    for task, rows in done:
        if isinstance(task.key, plan.RigScanKey):
            k = task.key
            pairs = out.setdefault(k.variant, (k.eps_star, []))[1]
            pairs += [(f * k.eps_star, row.chatters_or_diverges) for f, row in zip(k.factors, rows, strict=True)]
    return out


def _refined(d: dict, lin: plan.LinearPlan, done, workers: int):
    """Second round of the scans: ``refine_points`` widths inside each bracket of the first, batched.

    Returns (tasks, rows); the report's bracket is then the narrowest over both rounds
    (resolution (hi - lo)/(refine_points + 1) of the first bracket).
    """
    points_per_bracket = d["prediction"]["refine_points"]
    tasks = []
    widths, points = [], []
    for i, pairs in _linear_scan(lin, done).items():
        for w in _refined_widths(pairs, points_per_bracket):
            widths.append(w)
            points.append(plan.ScanPoint(i, w / lin.phi_star[i]))
    if points:  # run at the widths w; counted, like the first round, as factor x phi*
        tasks.append(
            plan.Task(plan.LinearScanKey(tuple(points)), plan.linear_job(lin, "sat", [p.case for p in points], widths))
        )
    first = {t.key.variant: t for t, _ in done if isinstance(t.key, plan.RigScanKey)}
    for variant, (eps_star, pairs) in _rig_scans(done).items():
        widths = _refined_widths(pairs, points_per_bracket)
        if not widths:
            continue
        job = first[variant].job
        grid = tuple(plan.with_controller(job.configs[0], eps=float(w)) for w in widths)
        tasks.append(
            plan.Task(
                plan.RigScanKey(variant, eps_star, tuple(w / eps_star for w in widths)), plan.RigJob(grid, None, True)
            )
        )
    return tasks, run_jobs([t.job for t in tasks], workers)


def _refined_widths(pairs, points: int) -> list[float]:
    lo, hi = bracket([p for p, _ in pairs], [s for _, s in pairs])
    return [] if lo is None or hi is None else list(np.linspace(lo, hi, points + 2)[1:-1])


# ------------------------------------------------------------------ assembly
def _parameters(cfg) -> dict:
    des = design(cfg)
    c, p, s = cfg.controller, cfg.plant, cfg.sensors
    return {
        "sample_time": c.sample_time,
        "k": c.k,
        "tau": c.tau,
        "rho": c.rho,
        "eps": resolved_eps(cfg, des.sb),
        "computation_delay_samples": p.computation_delay_samples,
        "actuator_delay": p.actuator_delay,
        "inductance": p.inductance,
        "encoder_counts": s.encoder_counts,
        "noise_std_rad": s.noise_std_rad,
        "velocity": s.velocity,
        "voltage_limit": p.voltage_limit,
        "friction": p.friction,
        "coulomb_friction": p.coulomb_friction if p.friction == "coulomb" else None,
        "cogging": list(p.cogging),
        "spring": p.spring,
        "uncertainty": dict(p.uncertainty),
        "engine": p.engine,
        "timestep": p.timestep,
        "integrator": p.integrator,
        "t_final": cfg.run.t_final,
    }


def _case(name, effect, cfg, law, row, rules) -> dict:
    return {
        "dynamics": name,
        "parameters": {**_parameters(cfg), "overrides": effect.get("set", []), "source": effect.get("source", "")},
        "controller": law,
        "status": classify(row, rules),
        "metrics": case_metrics(row, rules),
        "prediction": row.prediction,
    }


def _rig_prediction_cases(done, rules) -> list:
    out = []
    for task, rows in done:
        if isinstance(task.key, plan.RigCaseKey):
            case = _case(
                f"rig_prediction/{task.key.variant}",
                {"source": RIG_SOURCE},
                task.job.configs[0],
                task.key.law,
                rows[0],
                rules,
            )
            case["sustained_cycle"] = rows[0].sustained
            out.append((task.key.variant, case))
    scans = _rig_scans(done)
    for variant, case in out:
        if case["controller"] == "sat" and variant in scans and case["prediction"] is not None:
            eps_star, pairs = scans[variant]
            lo, hi = bracket([p for p, _ in pairs], [s for _, s in pairs])
            case["prediction"]["boundary_layer_removing_cycle"] = {
                "predicted_eps": eps_star,
                "bisection_bracket_eps": [lo, hi],
                "bisection_width_eps": None if lo is None or hi is None else 0.5 * (lo + hi),
            }
    return [case for _, case in out]


def _linear_cases(d: dict, lin: plan.LinearPlan, done) -> list:
    st = lin.setup
    c = st.rho
    fraction = d["prediction"]["linear"]["sat_fraction"]
    rows_of = {t.key.law: rows for t, rows in done if isinstance(t.key, plan.LinearLawKey)}
    scan = _linear_scan(lin, done)
    out = []
    for law in ("sign", "sat"):
        for i, case in enumerate(lin.cases):
            W = lin.responses[i]
            if law == "sign":
                lp = prediction.lprs_relay(W, c)
                hb = prediction.harmonic_balance_relay(W, c)
                pred = {**lp.as_dict(), "alternatives": [hb.as_dict()]}
                phi = None
            else:
                phi = fraction * lin.phi_star[i]
                pred = prediction.harmonic_balance_sat(W, c, phi).as_dict()
            pred["critical_boundary_layer_phi"] = lin.phi_star[i]
            row = rows_of[law][i]
            if law == "sat" and i in scan:
                lo, hi = bracket([p for p, _ in scan[i]], [s for _, s in scan[i]])
                pred["boundary_layer_removing_cycle"] = {
                    "predicted_phi": lin.phi_star[i],
                    "bisection_bracket_phi": [lo, hi],
                    "bisection_width_phi": None if lo is None or hi is None else 0.5 * (lo + hi),
                }
            out.append(
                {
                    "dynamics": case.name,
                    "parameters": {
                        "plant": "Sec. 5 true plant (A + dA, b + db), no disturbance",
                        "x0": list(st.x0),
                        "actuator_lag": case.lag,
                        "transport_delay": case.delay,
                        "sample_time": st.sample_time,
                        "k": st.k,
                        "rho": c,
                        "phi": phi,
                        "surface": "conventional",
                        "loop_delay_model": "delay + h/2 (ZOH)",
                        "t_final": st.t_final,
                        "window_start": st.window_start,
                    },
                    "controller": law,
                    "status": "chatters" if row.sustained else "stable",
                    "metrics": row.metrics,
                    "prediction": pred,
                }
            )
    return out


def _feasibility(d: dict, done, rules) -> dict:
    cells = []
    k_runs = None
    for task, rows in done:
        if not isinstance(task.key, plan.FeasibilityKey):
            continue
        key = task.key
        for tau, cfg, row in zip(key.taus, task.job.configs, rows, strict=True):
            k = cfg.controller.k  # the rule depends on the runs' k (one for the whole map)
            k_runs = k if k_runs is None else k_runs
            h = 1.0 / key.rate_hz
            nd = key.compute_delay_samples
            delta = nd * h + 0.5 * h
            m = row.metrics
            cells.append(
                {
                    "law": key.law,
                    "rate_hz": key.rate_hz,
                    "sample_time": h,
                    "compute_delay_samples": nd,
                    "tau": tau,
                    "status": classify(row, rules),
                    "rule_holds": bool(prediction.stability_rule(k, tau, h, nd * h)),
                    "rule_margin": (k + 1 / tau) * 4 * delta / math.pi,
                    "hf_ratio": None if m is None else m["hf_ratio"],
                    "tracking_rms_x1": None if m is None else m["tracking_rms"]["x1"],
                    "fraction_outside_layer": None if m is None else m["fraction_outside_layer"],
                }
            )
    agree = [c for c in cells if (c["status"] == "stable") == c["rule_holds"]]
    return {
        "rule": RULE,
        "k": k_runs,
        "classification": {
            "diverges": "SimulationDiverged, max |theta| > watchdog "
            f"({rules.watchdog_rad:.4g} rad) or max |u| > "
            f"{rules.control_diverges_volts:g} V",
            "chatters": f"E_HF(u, > {HF_CUTOFF_HZ:g} Hz) > {rules.hf_ratio_chatters:g} and "
            f"RMS(u, > {HF_CUTOFF_HZ:g} Hz) > {rules.hf_rms_floor_volts:g} V",
            "stable": "otherwise",
        },
        "engine": d["feasibility"]["engine"],
        "cells": cells,
        "rule_agreement": {"agree": len(agree), "total": len(cells)},
    }


def _slope(hs, amps):
    hs, amps = np.asarray(hs, float), np.asarray(amps, float)
    ok = np.isfinite(amps) & (amps > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(hs[ok]), np.log(amps[ok]), 1)[0])


def _scaling(done, rules) -> dict:
    by_law: dict[str, dict] = {}
    for task, rows in done:
        if not isinstance(task.key, plan.ScalingKey):
            continue
        m = rows[0].metrics
        e = by_law.setdefault(
            task.key.law, {"sample_times": [], "status": [], "amplitude": [], "chatter_amplitude_hf": [], "tv_rate": []}
        )
        e["sample_times"].append(task.key.sample_time)
        e["status"].append(classify(rows[0], rules))
        for key in ("amplitude", "chatter_amplitude_hf", "tv_rate"):
            e[key].append(None if m is None else m[key])
    for e in by_law.values():
        nan = [np.nan if a is None else a for a in e["amplitude"]]
        e["slope_log_amplitude"] = _slope(e["sample_times"], nan)
        e["slope_log_chatter_amplitude_hf"] = _slope(
            e["sample_times"], [np.nan if a is None else a for a in e["chatter_amplitude_hf"]]
        )
        same = [i for i, st in enumerate(e["status"]) if st == e["status"][-1]]  # the regime of the finest h
        e["slope_log_amplitude_finest_regime"] = _slope([e["sample_times"][i] for i in same], [nan[i] for i in same])
        e["finest_regime"] = e["status"][-1]
    return {
        "fit": "least squares of log amplitude on log h (all h, and only the h with the same status as the finest h)",
        "expected": "first-order sliding: slope 1 (Levant 1993)",
        "laws": by_law,
    }
