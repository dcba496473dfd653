"""Trade-off fronts: every law swept over its tuning knob on each effect, chatter against accuracy.

The ``[fronts]`` table of ``experiments/chatter.toml`` names the effects (catalogue entries or
``[fronts.extra_effects]``) and each law's knob and values (``[fronts.knobs]``). Per effect and
law the points run as one lockstep batch (:func:`udesmc.testbed.scenario.run_scenarios`): the
knob is a per-run value of the testbed (sign and implicit_smc: rho; sat: eps; ude1, ude2: tau;
proposed: eps x tau), or, for the two baselines whose knob is a controller option (lqr: R;
super_twisting: L; options must be equal within a batch), the batch runs the subclass of
:mod:`udesmc.chatter.sweeps` that reads one value per run from a list option (equal to the
built-in class at each value). A batch that diverges numerically is split in halves until the
diverging runs stand alone. A plugin (``--controller SPEC``) is swept over the option its class
declares as ``fronts_knob = {"option": name, "values": [...]}`` (the first five in quick mode),
one run per value, else it runs once at its defaults. A ``LAW+ESTIMATOR`` entry of the knobs
(``proposed+eso``, :func:`udesmc.estimation.split_law`) runs the law behind that estimator, swept over
the estimator's knob (``observer_bandwidth``, ``disturbance_rate_bound``: per-run values), on the
effects its ``effects`` list names (all when absent). An entry may name its law in ``law`` and add
overrides in ``set`` (a variant under its own name: ``ude1+eso/ramp_e``).

Per point: the knobs, the status (:func:`udesmc.metrics.status`), ``rms_e_y`` (RMS of the
tracking error over the metrics window: y - y_m for a law that follows the reference model,
y - r otherwise), ``tv_u``, ``e_hf``, ``max_abs_u`` (commanded, whole run) and
``fraction_outside_layer`` (share of the samples of the whole run on the switching branch;
``..._window`` over the metrics window). :mod:`udesmc.chatter.fronts_analysis` turns the
points into Pareto sets, dominance and summaries.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from udesmc import errors, metrics
from udesmc.chatter import fronts_analysis
from udesmc.chatter.plan import Definition, with_controller, with_t_final
from udesmc.chatter.sweeps import SWEEPS
from udesmc.control.registry import controller_class, plugin_laws
from udesmc.estimation import split_law
from udesmc.parallel import map_or_serial
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.testbed import config as cfgmod
from udesmc.testbed.config import TestbedConfig
from udesmc.testbed.scenario import CHATTER_WINDOW_START, HF_CUTOFF_HZ, design, resolved_eps, run_scenarios

__all__ = [
    "FrontJob",
    "batch_configs",
    "check_plugins",
    "front_effects",
    "front_jobs",
    "fronts_result",
    "point_config",
    "run_front_job",
]

#: points of a plugin's declared knob used in quick mode
PLUGIN_QUICK_POINTS = 5
#: knobs that are per-run values of the testbed (one lockstep batch per law and effect)
PER_RUN_KNOBS = ("rho", "tau", "eps", "observer_bandwidth", "disturbance_rate_bound")
#: what a point reports
POINT_KEYS = ("knobs", "status", "rms_e_y", "tv_u", "e_hf", "max_abs_u", "fraction_outside_layer")


@dataclass(frozen=True)
class FrontJob:
    """Points of one law on one effect advanced as one batch (or one point).

    base : the effect's config with the law (a built-in name or a plugin's spec).
    knobs : the knob values of each point (reported as they are; :func:`point_config` sets them).
    mode : "batch" (per-run knobs), "sweep" (an option swept by :data:`udesmc.chatter.sweeps.SWEEPS`)
        or "single" (one point).
    target : "y_m" (the law follows the reference model) or "r".
    """

    effect: str
    law: str
    base: TestbedConfig
    knobs: tuple[dict, ...]
    mode: str
    target: str
    rule: metrics.StatusRule


def point_config(base: TestbedConfig, knobs: dict) -> TestbedConfig:
    """Return the config of one point: a per-run knob (rho, tau, eps) set on the controller, any other as an option."""
    per_run = {k: float(v) for k, v in knobs.items() if k in PER_RUN_KNOBS}
    options = {k: v for k, v in knobs.items() if k not in per_run and k != "eps_factor"}
    cfg = with_controller(base, **per_run) if per_run else base
    return with_controller(cfg, options={**cfg.controller.options, **options}) if options else cfg


def batch_configs(job: FrontJob, idx) -> list[TestbedConfig]:
    """Return the configs that run the points ``idx`` of ``job`` as one batch."""
    if job.mode == "sweep":
        spec, key = SWEEPS[job.law]
        values = [float(job.knobs[i][key]) for i in idx]
        cfg = with_controller(job.base, law=spec, options={**job.base.controller.options, f"{key}_per_run": values})
        return [cfg] * len(idx)
    return [point_config(job.base, job.knobs[i]) for i in idx]


# ----------------------------------------------------------------------- plan
def check_plugins(specs) -> dict[str, str]:
    """Name as given -> the law it runs (a file path made absolute); each class loaded and checked."""
    return plugin_laws(specs, "the built-in laws are always in the study")


def front_effects(defn: Definition) -> dict[str, TestbedConfig]:
    """Name -> config of every effect of ``[fronts]`` ([base] + its set, the quick t_final)."""
    fr = defn.d["fronts"]
    extra = fr.get("extra_effects", {})
    out = {}
    for name in fr["effects"]:
        if name in defn.effects:
            out[name] = defn.effects[name]
        elif name in extra:
            cfg = cfgmod.apply_overrides(defn.base, extra[name]["set"])
            out[name] = with_t_final(cfg, defn.d["quick"]["t_final"]) if defn.quick else cfg
        else:
            raise errors.ConfigError(
                f"fronts.effects: {name!r} is neither in [effects] nor in "
                f"[fronts.extra_effects]; allowed: {sorted(set(defn.d['effects']) | set(extra))}"
            )
    return out


def effect_source(defn: Definition, name: str) -> dict:
    e = defn.d["effects"].get(name) or defn.d["fronts"]["extra_effects"][name]
    return {"set": e["set"], "source": e.get("source", "")}


def _pick(spec: dict, key: str, quick: bool):
    return spec[f"quick_{key}"] if quick and f"quick_{key}" in spec else spec[key]


def _knobs(cfg: TestbedConfig, law: str, spec: dict, quick: bool) -> list[dict]:
    """Return the knob values of every point of a built-in law (``[fronts.knobs]``)."""
    eps0 = resolved_eps(with_controller(cfg, eps=0.0), design(cfg).sb)
    knob = spec["knob"]
    if law == "proposed":
        return [
            {"eps": float(f * eps0), "eps_factor": float(f), "tau": float(tau)}
            for f in _pick(spec, "factors", quick)
            for tau in _pick(spec, "taus", quick)
        ]
    values = spec["quick"] if quick else spec.get("values", spec.get("factors"))
    if values is None:
        raise errors.ConfigError(
            f"fronts.knobs.{law} = {spec!r} has neither 'values' nor 'factors'; allowed: a list of numbers in either"
        )
    if knob == "eps":
        return [{"eps": float(f * eps0), "eps_factor": float(f)} for f in values]
    return [{knob: float(v)} for v in values]


def _plugin_knobs(cls: type, quick: bool) -> list[dict]:
    knob = getattr(cls, "fronts_knob", None)
    if not knob:
        return [{}]
    if not isinstance(knob, dict) or not isinstance(knob.get("option"), str) or not knob.get("values"):
        raise errors.ConfigError(
            f"{cls.__name__}.fronts_knob = {knob!r} is not allowed; allowed: {{'option': name, 'values': [numbers]}}"
        )
    values = list(knob["values"])[:PLUGIN_QUICK_POINTS] if quick else list(knob["values"])
    return [{knob["option"]: v} for v in values]


def front_jobs(defn: Definition, plugins: dict[str, str], rule: metrics.StatusRule) -> list[FrontJob]:
    """Every (effect, law) of ``[fronts]`` as one batch; a plugin's points one job each."""
    knobs = defn.d["fronts"]["knobs"]
    jobs = []
    for effect, base in front_effects(defn).items():
        for law, spec in knobs.items():
            if effect not in spec.get("effects", [effect]):
                continue
            base_law, est = split_law(spec.get("law", law))
            cfg = with_controller(base, law=base_law)
            if est != "measured":
                cfg = with_controller(cfg, estimator=est)
            if spec.get("set"):  # a variant of the law: its own overrides
                cfg = cfgmod.apply_overrides(cfg, spec["set"])
            target = "y_m" if getattr(controller_class(base_law), "follows_reference_model", False) else "r"
            mode = "sweep" if law in SWEEPS else "batch"
            if mode == "batch" and not (spec["knob"] in PER_RUN_KNOBS or law == "proposed"):
                raise errors.ConfigError(
                    f"fronts.knobs.{law}.knob = {spec['knob']!r} is not allowed; allowed: "
                    + ", ".join(PER_RUN_KNOBS)
                    + " (per-run values), or a law of udesmc.chatter.sweeps.SWEEPS"
                )
            jobs.append(FrontJob(effect, law, cfg, tuple(_knobs(cfg, law, spec, defn.quick)), mode, target, rule))
        for name, spec in plugins.items():
            cls = controller_class(spec)
            target = "y_m" if getattr(cls, "follows_reference_model", False) else "r"
            cfg = with_controller(base, law=spec)
            jobs += [FrontJob(effect, name, cfg, (k,), "single", target, rule) for k in _plugin_knobs(cls, defn.quick)]
    # the slowest physics (small steps) first, so the workers stay busy to the end
    return sorted(jobs, key=lambda j: j.base.plant.timestep)


# ------------------------------------------------------------------------ run
def run_front_job(job: FrontJob) -> list[dict]:
    """Run the points of one job and return them in order.

    A batch that diverges is split in halves until each diverging run stands alone (its point then
    has status "diverges" and no metrics).
    """
    return _run_points(job, list(range(len(job.knobs))))


def _run_points(job: FrontJob, idx: list[int]) -> list[dict]:
    try:
        res = run_scenarios(batch_configs(job, idx))
    except errors.SimulationDiverged as exc:
        if len(idx) == 1:
            return [
                {
                    "knobs": job.knobs[idx[0]],
                    "status": metrics.status(job.rule, diverged=True),
                    "rms_e_y": None,
                    "tv_u": None,
                    "e_hf": None,
                    "max_abs_u": None,
                    "fraction_outside_layer": None,
                    "fraction_outside_layer_window": None,
                    "hf_rms_volts": None,
                    "diverged_at_s": exc.time,
                }
            ]
        half = len(idx) // 2
        return _run_points(job, idx[:half]) + _run_points(job, idx[half:])
    tr = res.trajectory
    dt = float(tr.t[1] - tr.t[0])
    w = tr.window(min(CHATTER_WINDOW_START, tr.t[-1] / 2))
    y = tr.x[:, :, 0] + tr.x[:, :, 1]
    target = tr.extra["z_m"][:, :, 0] if job.target == "y_m" else tr.extra["reference"]
    rms_e = np.sqrt(np.mean((y[:, w] - target[:, w]) ** 2, axis=1))
    volts = tr.extra["voltage"][:, w]
    hf_rms = metrics.high_frequency_rms(volts, dt, HF_CUTOFF_HZ)
    branch = tr.signals.get("branch")
    out = []
    for i, m in enumerate(res.metrics):
        ch = m["chatter"]
        theta = float(np.max(np.abs(tr.x[i, :, 0])))
        st = metrics.status(
            job.rule,
            diverged=False,
            hf_ratio=ch["hf_ratio"],
            hf_rms=float(hf_rms[i]),
            max_abs_theta=theta,
            max_abs_control=m["max_abs_control"],
        )
        out.append(
            {
                "knobs": job.knobs[idx[i]],
                "status": st,
                "rms_e_y": float(rms_e[i]),
                "tv_u": ch["tv_rate"],
                "e_hf": ch["hf_ratio"],
                "max_abs_u": m["max_abs_control"],
                "fraction_outside_layer": m["fraction_outside_layer"],
                "fraction_outside_layer_window": float(np.mean(branch[i, w])) if branch is not None else 0.0,
                "hf_rms_volts": float(hf_rms[i]),
                "diverged_at_s": None,
            }
        )
    return out


def run_front_jobs(jobs: list[FrontJob], workers: int) -> list[list[dict]]:
    return map_or_serial(run_front_job, jobs, workers)


# ------------------------------------------------------------------- assembly
def fronts_result(
    defn: Definition, plugins: dict[str, str], jobs: list[FrontJob], rows: list[list[dict]], rule: metrics.StatusRule
) -> dict:
    """fronts.json: ``effects[name].laws[law].points / pareto / summary``, ``effects[name].dominance``."""
    fr = defn.d["fronts"]
    tol = float(defn.d["report"]["tv_tie"])
    x_ref, y_ref = (float(v) for v in fr["summary_reference"])
    laws = list(fr["knobs"]) + list(plugins)
    configs = front_effects(defn)
    effects = {}
    for name in fr["effects"]:
        target = {}
        per_law: dict[str, list[dict]] = {
            law: [] for law in laws if any(j.effect == name and j.law == law for j in jobs)
        }
        for job, pts in zip(jobs, rows, strict=True):
            if job.effect == name:
                per_law[job.law] += pts
                target[job.law] = job.target
        fp = {
            law: [fronts_analysis.FrontPoint(p["rms_e_y"], p["tv_u"], p["status"]) for p in pts]
            for law, pts in per_law.items()
        }
        floor = disturbance_tv(configs[name])
        an = fronts_analysis.analyse_effect(fp, tol, x_ref, y_ref, floor)
        effects[name] = {
            **effect_source(defn, name),
            "laws": {
                law: {
                    "points": per_law[law],
                    "pareto": an["laws"][law]["pareto"],
                    "summary": an["laws"][law]["summary"],
                    "stable_range_rms_e_y": an["laws"][law]["stable_range"],
                    "e_y_target": target.get(law),
                }
                for law in per_law
            },
            "dominance": an["dominance"],
            "ties": an["ties"],
            "no_common_stable_range": an["no_common_stable_range"],
            "tie_floor_tv_u": floor,
        }
    first = next(iter(configs.values()))
    return {
        "title": "Trade-off fronts: chatter (TV_u) against accuracy (RMS e_y) per law and effect",
        "quick": defn.quick,
        "laws": laws,
        "plugins": plugins,
        "chatter_metric": "tv_u",
        "accuracy_metric": "rms_e_y",
        "tie_band": tol,
        "summary_reference": {"rms_e_y": x_ref, "tv_u": y_ref},
        "status_rule": {**dataclasses.asdict(rule), "hf_cutoff_hz": HF_CUTOFF_HZ},
        "window_s": [min(CHATTER_WINDOW_START, first.run.t_final / 2), first.run.t_final],
        "knobs": fr["knobs"],
        "effects": effects,
    }


def disturbance_tv(cfg: TestbedConfig) -> float:
    """Return the TV of the disturbance d(t) over the metrics window, V/s.

    It is the TV_u a law needs to reject d alone (the fronts' absolute tie band; 1.2-1.3 V/s for
    d = 2 sin t).
    """
    t1 = cfg.run.t_final
    t0 = min(CHATTER_WINDOW_START, t1 / 2)
    dc = cfg.disturbance
    t = np.linspace(t0, t1, 20001)
    d = DisturbanceBank([Disturbance(dc.kind, dc.amplitude, dc.frequency_rad_s)])(t)[0]
    return float(np.abs(np.diff(d)).sum() / (t1 - t0))


def switching_share(result: dict, law: str = "proposed") -> dict[str, tuple[float, float]]:
    """Per effect: (smallest, largest) fraction_outside_layer of ``law``'s non-diverging points."""
    out = {}
    for name, e in result["effects"].items():
        fr = [
            p["fraction_outside_layer"]
            for p in e["laws"].get(law, {}).get("points", [])
            if p["fraction_outside_layer"] is not None and p["status"] != "diverges"
        ]
        out[name] = (min(fr), max(fr)) if fr else (math.nan, math.nan)
    return out
