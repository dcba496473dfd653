"""Monte Carlo robustness over the uncertainty set (``udesmc montecarlo``).

Plants are sampled from the 40 % uncertainty set of Sec. 6: each factor in
``FACTORS`` (a scale on the true plant's parameter against the nominal
design model) is drawn independently and uniformly in [1 - 0.4, 1 + 0.4], by
a seeded Latin hypercube (``scipy.stats.qmc.LatinHypercube``, default) or
plain uniform sampling. Every chosen controller (a built-in name or a user's
class, as ``controller.law`` takes it) runs on the same plants
(common random numbers), so differences between controllers are not
sampling noise.

Runs are made in lockstep batches (:class:`udesmc.plants.rig.MujocoRig`)
of at most ``batch_size`` plants, sized so that every core gets work
(``n / workers`` plants per batch, ``workers`` = the core count) and run in
that many worker processes (:func:`udesmc.parallel.map_or_serial`). With
numba installed a batch runs on the compiled loop, its plants stepped one
after the other by MuJoCo's ``mj_step`` (``stepping="loop"``); without it on
``mujoco.batch`` (docs/assumptions.md [perf] has the measurements). A batch computes its metrics online
(:class:`udesmc.scale.online.OnlineMetrics`) and keeps no trajectory, so
memory does not cap its size; with ``keep_trajectories`` it keeps the full
trajectory (capped so that one batch stays under ``MEMORY_BUDGET_BYTES``)
and returns decimated traces. A batch that diverges is split until the
diverging plant is alone; it is recorded as diverged (it fails the
specification).

Writes ``montecarlo.json`` (specification, sampling, per-controller
distribution summaries, the worst plant, the fraction meeting the
specification, and every plant's factors and metrics), ``montecarlo.md`` and
histogram PNGs ``hist_<metric>.png``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from udesmc import errors, jit
from udesmc.control.registry import BUILTIN, controller_class, resolve_path
from udesmc.estimation import ESTIMATORS, split_law
from udesmc.parallel import map_or_serial
from udesmc.plants.rig import loop_compiles
from udesmc.reports import locked_output
from udesmc.scale import online
from udesmc.scale.sampling import MAX_PLANTS, SAMPLINGS, check_sampling
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios

__all__ = [
    "BATCH_SIZE",
    "BYTES_PER_PLANT_SAMPLE",
    "CONTROLLERS",
    "DEFAULT_CONTROLLERS",
    "FACTORS",
    "HISTOGRAMS",
    "MAX_PLANTS",
    "MEMORY_BUDGET_BYTES",
    "METRICS",
    "SAMPLINGS",
    "TRACE_STRIDE",
    "UNCERTAINTY",
    "Specification",
    "batch_size_for",
    "check_controllers",
    "metric_value",
    "montecarlo",
    "run_montecarlo",
    "sample_factors",
    "stepping",
    "warm_up",
    "workers_for",
]

#: the parameters scaled by the uncertainty set, and its bound (defined with the plant config)
FACTORS = cfgmod.UNCERTAINTY_FACTORS
UNCERTAINTY = cfgmod.UNCERTAINTY_BOUND
#: the built-in names --controller takes; a user class is "package.module:Class" or "path/to/file.py:Class"
CONTROLLERS = tuple(BUILTIN)
DEFAULT_CONTROLLERS = ("proposed", "sat")
#: most plants per lockstep batch (docs/assumptions.md, [perf])
BATCH_SIZE = 64
#: cap on one batch's memory; the batch shrinks for long runs
MEMORY_BUDGET_BYTES = 1 << 30
#: full trajectory + metric temporaries per plant and sample (keep_trajectories): 22 float64 signals and
#: 2 bool make 178; the measured peak is about 300 (1.31 GB RSS for 41 plants x 100001 samples), plus headroom
BYTES_PER_PLANT_SAMPLE = 384
#: keep every TRACE_STRIDE-th sample of the traces when trajectories are kept
TRACE_STRIDE = 10

#: metric name -> (path in the run_metrics dict, label with unit) for the report
METRICS = {
    "tracking_rms_x1": (("tracking_rms", "x1"), "RMS(y - y_m), rad"),
    "max_abs_voltage": (("max_abs_voltage",), "max |V| applied, V"),
    "max_abs_control": (("max_abs_control",), "max |u| commanded, V"),
    "saturation_fraction": (("saturation_fraction",), "fraction of samples in saturation"),
    "chatter_tv_rate": (("chatter", "tv_rate"), "total variation rate of V, V/s"),
    "chatter_hf_ratio": (("chatter", "hf_ratio"), "high-frequency energy ratio of V"),
    "chatter_f_ch_hz": (("chatter", "f_ch_hz"), "chatter frequency of V (only where the status rule sees a cycle), Hz"),
    "chatter_f_dominant_hz": (("chatter", "f_dominant_hz"), "dominant frequency of V (Welch peak), Hz"),
    "chatter_amplitude": (("chatter", "amplitude"), "chatter amplitude of sigma"),
}
HISTOGRAMS = ("tracking_rms_x1", "max_abs_voltage", "chatter_tv_rate", "chatter_hf_ratio")


@dataclass(frozen=True)
class Specification:
    """What a plant must achieve to count as meeting the specification.

    tracking_rms_max_rad : RMS(y - y_m) over the whole run, rad (default
        0.025 rad = 5 % of the default 0.5 rad reference step, the "follows"
        level of the Sec. 6 claims).
    saturation_fraction_max : largest fraction of samples with the command
        beyond the amplifier limit (default 0.05).
    A diverged run fails.
    """

    tracking_rms_max_rad: float = 0.025
    saturation_fraction_max: float = 0.05

    def __post_init__(self):
        errors.positive("tracking_rms_max_rad", self.tracking_rms_max_rad)
        errors.positive("saturation_fraction_max", self.saturation_fraction_max, allow_zero=True)

    def met(self, metrics: dict | None) -> bool:
        """Return whether one run's metrics meet the specification (a diverged run, None, does not)."""
        if metrics is None:
            return False
        return (
            metrics["tracking_rms"]["x1"] <= self.tracking_rms_max_rad
            and metrics["saturation_fraction"] <= self.saturation_fraction_max
        )


def sample_factors(
    n: int, seed: int, sampling: str = "lhs", factors=FACTORS, uncertainty: float = UNCERTAINTY
) -> np.ndarray:
    """(n, len(factors)) scale factors, uniform in [1 - u, 1 + u] per factor, seeded."""
    check_sampling(n, seed, sampling)
    if not 0 < uncertainty < 1:
        raise errors.ConfigError(f"uncertainty = {uncertainty!r} is not allowed; allowed: 0 < u < 1")
    d = len(factors)
    if sampling == "lhs":
        unit = qmc.LatinHypercube(d=d, seed=np.random.default_rng(seed)).random(n)
    else:
        unit = np.random.default_rng(seed).random((n, d))
    return qmc.scale(unit, [1 - uncertainty] * d, [1 + uncertainty] * d)


def batch_size_for(
    config: cfgmod.TestbedConfig,
    requested: int = BATCH_SIZE,
    n: int | None = None,
    workers: int = 1,
    keep_trajectories: bool = True,
) -> int:
    """Return the plants per batch: ``requested``, at most ``ceil(n / workers)``, and capped by memory.

    ``ceil(n / workers)`` gives every worker a batch; the cap is ``MEMORY_BUDGET_BYTES`` for this run
    length (online metrics keep :data:`~udesmc.scale.online.BYTES_PER_PLANT_SAMPLE`, a full trajectory
    ``BYTES_PER_PLANT_SAMPLE``).
    """
    if not isinstance(requested, (int, np.integer)) or requested < 1:
        raise errors.ConfigError(f"batch_size = {requested!r} is not allowed; allowed: an integer >= 1")
    samples = int(round(config.run.t_final / config.controller.sample_time)) + 1
    per_sample = BYTES_PER_PLANT_SAMPLE if keep_trajectories else online.BYTES_PER_PLANT_SAMPLE
    cap = max(1, MEMORY_BUDGET_BYTES // (per_sample * samples))
    share = requested if n is None else max(1, math.ceil(n / max(1, workers)))
    return int(min(requested, cap, share))


def workers_for(workers: int | None = None) -> int:
    """Worker processes: ``workers``, or the core count."""
    if workers is None:
        return os.cpu_count() or 1
    if not isinstance(workers, (int, np.integer)) or workers < 1:
        raise errors.ConfigError(f"workers = {workers!r} is not allowed; allowed: an integer >= 1")
    return int(workers)


def stepping() -> str:
    """How a batch steps its MuJoCo plants: the compiled loop when it compiles, else "auto" (mujoco.batch)."""
    return "loop" if loop_compiles() else "auto"


def check_controllers(controllers) -> dict[str, tuple[str, str | None]]:
    """Map the ``--controller`` values to (the ``controller.law`` each runs, its estimator).

    Every class is loaded and checked before any run.
    A file path is made absolute against the working directory; ``LAW+ESTIMATOR`` (``proposed+eso``) runs the
    law behind that estimator, a plain name with the base config's ``controller.estimator`` (None).
    """
    controllers = tuple(controllers)
    if not controllers:
        raise errors.ConfigError(
            "--controller: none given; allowed: "
            + ", ".join(CONTROLLERS)
            + ", 'package.module:Class' or 'path/to/file.py:Class'"
        )
    if len(set(controllers)) != len(controllers):
        raise errors.ConfigError(f"--controller = {list(controllers)!r} repeats a name; allowed: distinct names")
    laws = {}
    for c in controllers:
        law, est = split_law(c) if isinstance(c, str) else (c, "measured")
        if not (isinstance(law, str) and ":" in law):
            allowed = (*CONTROLLERS, *(f"LAW+{e}" for e in ESTIMATORS[1:]))
            errors.choice("--controller", law if law in CONTROLLERS else c, allowed)
        laws[c] = (resolve_path(law), None if est == "measured" else est)
        controller_class(laws[c][0])
    return laws


def _plant_config(base: cfgmod.TestbedConfig, law, factors: np.ndarray, names) -> cfgmod.TestbedConfig:
    law, est = law if isinstance(law, tuple) else (law, None)
    unc = dict(base.plant.uncertainty)
    unc.update({k: float(v) for k, v in zip(names, factors, strict=True)})
    ctl = dataclasses.replace(base.controller, law=law)
    return dataclasses.replace(
        base,
        plant=dataclasses.replace(base.plant, uncertainty=unc),
        controller=ctl if est is None else dataclasses.replace(ctl, estimator=est),
    )


def _run_batch(configs, keep: bool):
    """Run one batch and return its metrics (None where diverged) and decimated traces.

    A diverging batch is split until the diverging plant is alone.
    """
    try:
        if keep:
            res = run_scenarios(configs, stepping=stepping())
            metrics = res.metrics_dicts()
        else:
            metrics = [m.to_dict() for m in online.run_online(configs, stepping=stepping())]
        for m in metrics:
            errors.check_finite_metrics(m)
        if not keep:
            return metrics, [None] * len(configs)
    except (errors.SimulationDiverged, errors.NonFiniteResult):
        if len(configs) == 1:
            return [None], [None]
        half = len(configs) // 2
        m1, t1 = _run_batch(configs[:half], keep)
        m2, t2 = _run_batch(configs[half:], keep)
        return m1 + m2, t1 + t2
    tr = res.trajectory
    traces = [
        {
            "t": tr.t[::TRACE_STRIDE],
            "y": tr.extra["z"][i, ::TRACE_STRIDE, 0],
            "y_m": tr.extra["z_m"][i, ::TRACE_STRIDE, 0],
            "voltage": tr.extra["voltage"][i, ::TRACE_STRIDE],
            **({"sigma": tr.signals["sigma"][i, ::TRACE_STRIDE]} if "sigma" in tr.signals else {}),
        }
        for i in range(len(configs))
    ]
    return metrics, traces


def warm_up(config: cfgmod.TestbedConfig) -> None:
    """Load the compiled loop in this process (a 32-sample run of ``config``).

    Forked workers then start with it instead of each loading it from the disk cache.
    """
    if jit.available():
        h = config.controller.sample_time
        short = dataclasses.replace(config, run=dataclasses.replace(config.run, t_final=31 * h))
        try:
            online.run_online([short], stepping=stepping())
        except errors.SimulationDiverged:
            pass


def _batch_task(item):
    """One worker task: (controller index, batch start, configs, keep) -> (index, start, metrics, traces)."""
    index, start, configs, keep = item
    metrics, traces = _run_batch(configs, keep)
    return index, start, metrics, traces


def metric_value(m: dict | None, key: str) -> float:
    """Return the metric ``key`` (a name of ``METRICS``) of one run's metrics dict ``m``.

    NaN for a diverged run (None) and for a metric the run does not define (``chatter_f_ch_hz``
    without a cycle).
    """
    if m is None:
        return math.nan
    v: Any = m  # a nested dict, then the metric's value
    for part in METRICS[key][0]:
        v = v[part]
    return math.nan if v is None else float(v)


def _summary(values: np.ndarray) -> dict:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {k: None for k in ("min", "p05", "median", "mean", "p95", "max")}
    return {
        "min": v.min(),
        "p05": np.percentile(v, 5),
        "median": np.median(v),
        "mean": v.mean(),
        "p95": np.percentile(v, 95),
        "max": v.max(),
    }


def run_montecarlo(
    n: int = 64,
    seed: int = 0,
    controllers=DEFAULT_CONTROLLERS,
    base: cfgmod.TestbedConfig | None = None,
    sampling: str = "lhs",
    spec: Specification | None = None,
    batch_size: int = BATCH_SIZE,
    keep_trajectories: bool = False,
    progress=None,
    workers: int | None = None,
) -> dict:
    """Sample ``n`` plants and run each controller on all of them; returns the results dict.

    With ``keep_trajectories`` the dict also holds ``"traces"``: controller ->
    list of decimated traces (t, y, y_m, voltage, sigma) per plant. ``workers``:
    processes (default: the core count; 1 runs every batch in this process).
    """
    base = base or cfgmod.TestbedConfig()
    spec = spec or Specification()
    laws = check_controllers(controllers)
    controllers = tuple(laws)
    factors = sample_factors(n, seed, sampling)
    workers = workers_for(workers)
    size = batch_size_for(base, batch_size, n, workers, keep_trajectories)
    t0 = time.perf_counter()
    tasks = [
        (
            i,
            start,
            [_plant_config(base, laws[law], f, FACTORS) for f in factors[start : start + size]],
            keep_trajectories,
        )
        for i, law in enumerate(controllers)
        for start in range(0, n, size)
    ]
    if workers > 1 and len(tasks) > 1:
        warm_up(tasks[0][2][0])
    results = map_or_serial(_batch_task, tasks, workers, progress=progress)
    runs = {law: [None] * n for law in controllers}
    traces = {law: [None] * n for law in controllers}
    for i, start, m, tr in results:
        law = controllers[i]
        runs[law][start : start + len(m)] = m
        traces[law][start : start + len(tr)] = tr
    out: dict[str, Any] = {
        "n": n,
        "seed": seed,
        "sampling": sampling,
        "uncertainty_set": {
            "factors": list(FACTORS),
            "low": 1 - UNCERTAINTY,
            "high": 1 + UNCERTAINTY,
            "distribution": "independent uniform per factor",
        },
        "specification": dataclasses.asdict(spec),
        "batch_size": size,
        "workers": min(workers, len(tasks)),
        "base_config": base.to_dict(),
        "plants": [dict(zip(FACTORS, map(float, f), strict=True)) for f in factors],
        "controllers": {},
        "elapsed_s": time.perf_counter() - t0,
    }
    for law in controllers:
        ms = runs[law]
        values = {k: np.array([metric_value(m, k) for m in ms]) for k in METRICS}
        met = np.array([spec.met(m) for m in ms])
        rms = values["tracking_rms_x1"]
        worst = int(np.argmax(np.where(np.isfinite(rms), rms, np.inf)))
        out["controllers"][law] = {
            "fraction_meeting_spec": float(met.mean()),
            "diverged": int(sum(m is None for m in ms)),
            "summary": {k: _summary(v) for k, v in values.items()},
            "worst_plant": {
                "index": worst,
                "factors": out["plants"][worst],
                "metrics": ms[worst],
                "meets_spec": bool(met[worst]),
            },
            "runs": [{"meets_spec": bool(ok), "metrics": m} for ok, m in zip(met, ms, strict=True)],
        }
    if keep_trajectories:
        out["traces"] = traces
    return out


@locked_output
def montecarlo(
    n: int = 64,
    seed: int = 0,
    controllers=DEFAULT_CONTROLLERS,
    out="results/montecarlo",
    config_file=None,
    assignments=(),
    sampling: str = "lhs",
    batch_size: int = BATCH_SIZE,
    keep_trajectories: bool = False,
    tracking_rms_max_rad: float = 0.025,
    saturation_fraction_max: float = 0.05,
) -> list[Path]:
    """Entry point of ``udesmc montecarlo``; returns the paths written."""
    base = cfgmod.load_toml(config_file) if config_file else cfgmod.TestbedConfig()
    base = cfgmod.apply_overrides(base, list(assignments))
    spec = Specification(tracking_rms_max_rad, saturation_fraction_max)
    sample_factors(n, seed, sampling)  # --n, --seed and --sampling checked before any run
    from udesmc.scale.montecarlo_report import write_report

    res = run_montecarlo(n, seed, controllers, base, sampling, spec, batch_size, keep_trajectories)
    return write_report(res, out)
