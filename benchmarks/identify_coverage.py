"""Coverage of ``udesmc identify``'s 95 % intervals over synthetic records with known truth.

``python benchmarks/identify_coverage.py --seeds 10 --out identify_coverage.json``.

Two kinds of record, ``--seeds`` of each (seed 0, 1, ...):

demo
    The record of ``udesmc identify --demo`` (the demo's true rig under Quanser's LQR on the
    +-0.5 rad square wave, 10 s at 500 Hz, through the sensor chain: 4096-count encoders, 0.2 mrad
    noise) with ``sensors.seed`` = the seed, identified from the nominal session with the default
    fit set (``udesmc.identify.keys.DEFAULT_FIT``), trained on 0:5 s.
messy
    A short QUARC-style record: 6 s of the demo's true state (seed varies the loop's sensor noise,
    hence the voltage), written as counts of a 4096-count encoder of the true angles plus 0.2 mrad
    noise, a theta drift of 2 mrad/s and an alpha offset of 0.01 rad; identified with the default
    set plus ``record.alpha_offset`` and ``record.theta_drift``, trained on 0:3 s, validated on
    3:6 s. ``tests/test_identify.py::test_a_messy_quarc_record_in_degrees_is_identified_with_its_offset``
    checks one record of this kind (the demo's sensor seed, noise from rng 3) through the CSV reader
    in degrees.

For each fitted key the JSON holds the estimates, half-widths and truth per seed, the share of
intervals that hold the truth (``coverage``), and the errors in units of half-widths
(``z``: |z| <= 1 inside; a 95 % interval of a correct model has RMS z = 0.51). ``all_coverage``
pools every interval of a kind. A statistical check, not a test: it takes some minutes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from udesmc import runtime

runtime.set_process_environment()  # before numpy is loaded: OpenBLAS reads OPENBLAS_NUM_THREADS only then

import numpy as np  # noqa: E402

DRIFT_RAD_S = 0.002
ALPHA_OFFSET_RAD = 0.01
NOISE_RAD = 2e-4


def _demo(seed: int):
    from udesmc.identify import demo
    from udesmc.identify.data import check_record
    from udesmc.sensors import Sensors
    from udesmc.testbed import config as cfgmod
    from udesmc.testbed.scenario import run_scenarios

    config = cfgmod.apply_overrides(demo.true_config(), [f"sensors.seed={seed}"])
    traj = run_scenarios([config], progress=None).trajectory
    sensors = Sensors(config.sensors, config.controller.sample_time, 1)
    angles = np.empty((traj.t.size, 2))
    for k in range(traj.t.size):
        angles[k] = sensors.measure(traj.x[:, k])[0, :2]
    record = check_record(traj.t, traj.extra["voltage"][0], angles[:, 0], angles[:, 1], where=f"demo seed {seed}")
    return record, demo.base_config(), (), None, None, config, {}


def _messy(seed: int):
    from udesmc.identify import demo
    from udesmc.identify import keys as keymod
    from udesmc.identify.data import check_record
    from udesmc.testbed import config as cfgmod
    from udesmc.testbed.scenario import run_scenarios

    seconds = 6.0
    config = cfgmod.apply_overrides(demo.true_config(seconds), [f"sensors.seed={seed}"])
    traj = run_scenarios([config], progress=None).trajectory
    t, x = traj.t, traj.x[0]
    rng = np.random.default_rng(100 + seed)
    count = 2 * np.pi / 4096
    theta = np.round((x[:, 0] + DRIFT_RAD_S * t + rng.normal(0, NOISE_RAD, t.size)) / count) * count
    alpha = np.round((x[:, 1] + ALPHA_OFFSET_RAD + rng.normal(0, NOISE_RAD, t.size)) / count) * count
    record = check_record(t, traj.extra["voltage"][0], theta, alpha, where=f"messy seed {seed}")
    fit = (*keymod.DEFAULT_FIT, "record.alpha_offset", "record.theta_drift")
    extra = {"record.alpha_offset": ALPHA_OFFSET_RAD, "record.theta_drift": DRIFT_RAD_S}
    return record, demo.base_config(seconds), fit, "0:3", "3:6", config, extra


def run_kind(kind: str, seeds: int) -> dict:
    """Identify ``seeds`` records of ``kind`` and return the estimates, intervals and coverage."""
    from udesmc.identify import keys as keymod
    from udesmc.identify import runner

    make = {"demo": _demo, "messy": _messy}[kind]
    rows = []
    for seed in range(seeds):
        record, base, fit, train, validate, true, extra = make(seed)
        t0 = time.perf_counter()
        problem = runner.setup(record, base, fit, train, validate, runner.WINDOW_S)
        result = runner.run(problem)
        row = {"seed": seed, "seconds": time.perf_counter() - t0, "iterations": result.fit.summary["iterations"]}
        for i, k in enumerate(problem.fit):
            truth = extra[k.key] if k.key in extra else keymod.initial_value(true, k.key)
            half = float(result.intervals["half_width"][i])
            row[k.name] = {"value": float(result.values[i]), "half_width": half, "truth": float(truth)}
        rows.append(row)
        print(kind, seed, f"{row['seconds']:.1f} s", flush=True)
    names = [n for n in rows[0] if isinstance(rows[0][n], dict)]
    z = {n: [(r[n]["value"] - r[n]["truth"]) / r[n]["half_width"] for r in rows] for n in names}
    inside = {n: [abs(v) <= 1.0 for v in z[n]] for n in names}
    return {
        "records": rows,
        "coverage": {n: float(np.mean(inside[n])) for n in names},
        "z": z,
        "rms_z": {n: float(np.sqrt(np.mean(np.square(z[n])))) for n in names},
        "all_coverage": float(np.mean([v for n in names for v in inside[n]])),
        "intervals": sum(len(v) for v in inside.values()),
    }


def main() -> None:
    """Parse the arguments, run both kinds, write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10, help="records of each kind (default 10)")
    parser.add_argument("--kinds", default="demo,messy", help="comma-separated: demo, messy")
    parser.add_argument("--out", type=Path, default=Path("identify_coverage.json"))
    args = parser.parse_args()
    out = {kind: run_kind(kind, args.seeds) for kind in args.kinds.split(",")}
    args.out.write_text(json.dumps(out, indent=1))
    for kind, res in out.items():
        print(kind, f"coverage {res['all_coverage']:.3f} of {res['intervals']} intervals", res["coverage"])


if __name__ == "__main__":
    main()
