"""``udesmc identify``: calibrate the rig model of a base config to a measured record.

:func:`identify` reads and checks the record (:mod:`udesmc.identify.data`) or makes the demo's
(:mod:`udesmc.identify.demo`), cuts the training and validation spans into windows
(:mod:`udesmc.identify.windows`), replays the measured voltage through the base config's rig
(:mod:`udesmc.identify.replay`), fits the keys on the training windows and computes their
intervals (:mod:`udesmc.identify.fit`), and writes ``identify.json``, ``identify.md``, one
figure per span, ``identify.rrd`` and ``calibrated.toml`` (:mod:`udesmc.identify.report`),
all or nothing. :func:`baseline` is the replay without a fit (``udesmc validate-model --data``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from udesmc.errors import ConfigError
from udesmc.identify import data as datamod
from udesmc.identify import fit as fitmod
from udesmc.identify import keys as keymod
from udesmc.identify import windows as winmod
from udesmc.testbed import config as cfgmod

__all__ = [
    "CHANNELS",
    "WINDOW_S",
    "Identification",
    "Problem",
    "baseline",
    "data_baseline",
    "default_base",
    "identify",
    "load_base",
    "nrmse",
    "replay_for",
    "run",
    "setup",
]

#: the default window length, s
WINDOW_S = 1.0
CHANNELS = ("theta", "alpha")


def default_base() -> cfgmod.TestbedConfig:
    """Return the base config without ``--config``: the catalogue rig (paper set) with no uncertainty factors."""
    return cfgmod.apply_overrides(cfgmod.TestbedConfig(), ["plant.uncertainty={}"])


def load_base(config_file) -> cfgmod.TestbedConfig:
    """Return the base config of ``--config`` (or :func:`default_base`)."""
    return cfgmod.load_toml(config_file) if config_file is not None else default_base()


def nrmse(measured: np.ndarray, predicted: np.ndarray) -> dict:
    """RMS(measured - predicted) / std(measured) per channel over all residual samples of a span's windows."""
    err = (measured - predicted).reshape(-1, 2)
    ref = measured.reshape(-1, 2)
    std = ref.std(axis=0)
    return {c: float(np.sqrt(np.mean(err[:, i] ** 2)) / std[i]) for i, c in enumerate(CHANNELS)}


def replay_for(config, fit, record, smoothed, windows, weights, threads: int = 2, free_starts: bool = False):
    """Return the replay of ``windows`` on the base config's engine (``free_starts``: the fit's, see MujocoReplay)."""
    if config.plant.engine == "analytic":
        raise ConfigError(
            "plant.engine = 'analytic' is not allowed for udesmc identify (the replay runs the MuJoCo rig); "
            "allowed: plant.engine = 'mujoco'"
        )
    from udesmc.identify.replay import MujocoReplay

    return MujocoReplay(config, fit, record, smoothed, windows, weights, threads, free_starts)


def _weights(record: datamod.Record, windows: winmod.Windows) -> np.ndarray:
    rows = windows.samples().ravel()
    std = np.array([record.theta[rows].std(), record.alpha[rows].std()])
    for name, s in zip(CHANNELS, std, strict=False):
        if not s > 0:
            raise ConfigError(
                f"--train {windows.span[0]:g}:{windows.span[1]:g}: the measured {name} does not move in the span; "
                "allowed: a span in which both angles move"
            )
    return 1.0 / std


@dataclass
class Problem:
    """Everything one identification works on."""

    record: datamod.Record
    base: cfgmod.TestbedConfig
    config: cfgmod.TestbedConfig
    fit: list
    smoothed: winmod.Smoothed
    train: winmod.Windows
    validate: winmod.Windows
    window_s: float
    weights: np.ndarray


def setup(record, base, fit_specs, train, validate, window_s) -> Problem:
    """Check every argument against the record and the base config (before any simulation)."""
    fit = keymod.parse_fit(fit_specs, base)
    config = keymod.fit_config(base, fit)
    t0, t1 = float(record.t[0]), float(record.t[-1])
    mid = 0.5 * (t0 + t1)
    train_span = datamod.parse_span("--train", train, record, (t0, mid))
    validate_span = datamod.parse_span("--validate", validate, record, (mid, t1))
    winmod.cut(record, train_span, window_s, "--train")  # the arguments' checks, before any filtering
    winmod.cut(record, validate_span, window_s, "--validate")
    smoothed = winmod.smooth(record)
    score = winmod.quietness(record, smoothed)
    win_train = winmod.cut(record, train_span, window_s, "--train", score)
    win_validate = winmod.cut(record, validate_span, window_s, "--validate", score)
    return Problem(
        record, base, config, fit, smoothed, win_train, win_validate, float(window_s), _weights(record, win_train)
    )


def baseline(problem: Problem, threads: int = 2) -> dict:
    """NRMSE of the base config's rig (no fit) on the training and validation spans."""
    out = {}
    for span, windows in (("train", problem.train), ("validate", problem.validate)):
        rep = replay_for(
            problem.config, problem.fit, problem.record, problem.smoothed, windows, problem.weights, threads
        )
        x0 = np.array([k.initial for k in problem.fit]) / rep.scales
        out[span] = {"nrmse": nrmse(rep.measured(), rep.predict(x0))}
    return out


@dataclass
class Identification:
    """The result of :func:`run`: what the report needs."""

    problem: Problem
    fit: fitmod.FitResult
    intervals: dict
    values: np.ndarray
    calibrated: cfgmod.TestbedConfig
    predictions: dict  # span -> {"measured", "baseline", "calibrated"} (n, K, 2)
    nrmse: dict  # "baseline"/"calibrated" -> span -> {"nrmse": {...}}
    seconds: dict


def run(problem: Problem, threads: int = 2) -> Identification:
    """Fit the problem's keys on its training windows and evaluate both spans before and after."""
    t0 = time.perf_counter()
    args = (problem.config, problem.fit, problem.record, problem.smoothed)
    reps = {
        span: replay_for(*args, w, problem.weights, threads)
        for span, w in (("train", problem.train), ("validate", problem.validate))
    }
    scales = reps["train"].scales
    x0 = np.array([k.initial for k in problem.fit]) / scales
    # first the keys alone, every window from its measured start (robust from far away); then the keys
    # and every window's start together, from there (multiple shooting proper: the intervals' fit)
    first = fitmod.run_fit(reps["train"])
    fitting = replay_for(*args, problem.train, problem.weights, threads, free_starts=True)
    result = fitmod.run_fit(fitting, start=fitting.full(first.x))
    result.summary["stages"] = [
        {"fitted": "the keys, each window from its measured start", **_stage(first.summary)},
        {"fitted": "the keys and every window's start (4 values each)", **_stage(result.summary)},
    ]
    result.summary["iterations"] = first.summary["iterations"] + result.summary["iterations"]
    result.summary["objective_initial"] = first.summary["objective_initial"]
    result.summary["seconds"] = first.summary["seconds"] + result.summary["seconds"]
    t1 = time.perf_counter()
    shape = (problem.train.count, problem.train.length, 2)
    iv = fitmod.intervals(result, shape, scales, fitting.toolbox)
    keys = result.x[: len(problem.fit)]
    values = keys * scales
    predictions: dict[str, dict] = {}
    scores: dict[str, dict] = {"baseline": {}, "calibrated": {}}
    for span, rep in reps.items():
        measured = rep.measured()
        before, after = rep.predict(x0), rep.predict(keys)
        predictions[span] = {"measured": measured, "baseline": before, "calibrated": after}
        scores["baseline"][span] = {"nrmse": nrmse(measured, before)}
        scores["calibrated"][span] = {"nrmse": nrmse(measured, after)}
    calibrated = keymod.with_values(problem.config, problem.fit, values)
    seconds = {"fit_s": t1 - t0, "total_s": time.perf_counter() - t0}
    return Identification(problem, result, iv, values, calibrated, predictions, scores, seconds)


def _stage(summary: dict) -> dict:
    return {k: summary[k] for k in ("iterations", "objective_initial", "objective_final", "termination", "seconds")}


def _truth(problem: Problem) -> dict:
    """Return the demo's true value of every fitted key (the base value where the truth keeps it)."""
    from udesmc.identify import demo as demomod

    true = demomod.true_config(problem.record.duration)
    return {k.key: keymod.initial_value(true, k.key) for k in problem.fit}


def identify(
    data=None,
    *,
    config_file=None,
    fit=(),
    train=None,
    validate=None,
    window=WINDOW_S,
    out="results/identify",
    units="rad",
    columns=None,
    demo: bool = False,
    threads: int = 2,
) -> list[Path]:
    """Run ``udesmc identify`` and write its files into ``out``; return their paths (see the module docstring)."""
    from udesmc.identify import report
    from udesmc.reports import OutputFolder

    t0 = time.perf_counter()
    with OutputFolder(out):
        if demo:
            if data is not None or config_file is not None:
                raise ConfigError("--demo is not allowed with DATA.csv or --config; allowed: --demo [--out DIR]")
            from udesmc.identify import demo as demomod

            base = demomod.base_config()
            base_name = "the demo's nominal session (udesmc.identify.demo.base_config)"
            record = None
        else:
            if data is None:
                raise ConfigError("DATA.csv is missing; allowed: udesmc identify DATA.csv [options], or --demo")
            record = datamod.read_csv(data, units=units, columns=columns)
            base = load_base(config_file)
            base_name = str(config_file) if config_file is not None else "the catalogue rig (paper set, no uncertainty)"
        if demo:  # the arguments are checked on a stand-in of the record's length before the simulation
            record = demomod.record()
        problem = setup(record, base, fit, train, validate, window)
        result = run(problem, threads)
        truth = _truth(problem) if demo else None
        return report.write(
            out,
            result,
            base_name=base_name,
            units=units,
            columns=columns,
            truth=truth,
            started=t0,
            config_file=config_file,
        )


def data_baseline(data, config_file=None, units: str = "rad", columns=None) -> str:
    """Return the lines ``udesmc validate-model --data`` prints: the baseline NRMSE of the config's rig on a record."""
    record = datamod.read_csv(data, units=units, columns=columns)
    base = load_base(config_file)
    problem = setup(record, base, (), None, None, WINDOW_S)
    scores = baseline(problem)
    lines = [
        f"udesmc validate-model: {record.source} against the rig of "
        f"{config_file or 'the catalogue rig (paper set, no uncertainty)'}, windows of {problem.window_s:g} s"
    ]
    for span, windows in (("train", problem.train), ("validate", problem.validate)):
        n = scores[span]["nrmse"]
        lines.append(
            f"  baseline.{span}.nrmse  theta {n['theta']:.4g}  alpha {n['alpha']:.4g}  "
            f"({span} span {windows.span[0]:g}:{windows.span[1]:g} s, {windows.count} windows)"
        )
    return "\n".join(lines)
