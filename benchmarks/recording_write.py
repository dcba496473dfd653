"""The write of the default run's recording against its simulation: ``rerun_overhead_fraction`` alone.

Usage: ``python benchmarks/recording_write.py --pairs 15 --out bench_recording_write.json``.

The same measurement as ``bench_rerun`` of ``benchmarks/run.py`` (the default ``udesmc run``
loop, then :func:`udesmc.recording.write_recording` of its recording into a new folder, in
back-to-back pairs, after one warm-up write), without the other benchmarks, with more pairs
and with the process's CPU time of each write (all threads, Rerun's encoder included), which
the other processes of a shared machine inflate less than the wall time. Figures (keys of the
JSON):

rerun_overhead_fraction
    Median over the pairs of write wall time / simulation wall time (``_pairs``: each pair).
rerun_write_s, rerun_simulation_s, rerun_write_cpu_s
    Medians of the write's wall time, the simulation's wall time and the write's CPU time.
rerun_write_cpu_fraction
    Median over the pairs of write CPU time / simulation wall time.
rerun_write_back_to_back_s
    Median wall time of ``--pairs`` writes one after the other (no simulation in between).
rerun_first_write_s
    Wall time of the first write in a new interpreter (``import rerun`` done before the
    timing), which one ``udesmc run`` pays: everything a per-process cache would save is in
    it.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from udesmc import runtime

runtime.set_process_environment()  # as the `udesmc` commands, before numpy is loaded (benchmarks/run.py)

_FIRST_WRITE = """
import pickle, sys, time
from udesmc import runtime
runtime.set_process_environment()
import rerun
from udesmc.recording import write_recording
rec = pickle.loads(sys.stdin.buffer.read())
t = time.perf_counter()
write_recording(sys.argv[1], [rec])
print(time.perf_counter() - t)
"""


def _default_loop():
    """(config, loop) of the default ``udesmc run`` as ``bench_single`` of benchmarks/run.py times it."""
    from udesmc import jit
    from udesmc.simulation.rig import simulate_parts
    from udesmc.testbed.config import TestbedConfig
    from udesmc.testbed.scenario import build

    os.environ[jit.ENV_WAIT] = "1"  # time the compiled path, even while another process compiles it
    cfg = TestbedConfig()
    parts = build([cfg], stepping="loop")

    def loop():
        return simulate_parts(parts, cfg.run.t_final)

    loop()  # compiles or loads the compiled loop, outside the timings
    return cfg, loop


def _cpu() -> float:
    return time.process_time()


def _first_write(rec, folder: Path, repeats: int) -> float:
    """Median wall time of the first write of ``rec`` in a new interpreter, over ``repeats`` interpreters."""
    import pickle

    data = pickle.dumps(rec)
    times = []
    for i in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", _FIRST_WRITE, str(folder / f"first{i}" / "run.rrd")],
            input=data,
            capture_output=True,
            check=True,
        )
        times.append(float(out.stdout))
    return statistics.median(times)


def main(argv=None) -> int:
    """Measure the figures above and write them as JSON to ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_recording_write.json")
    parser.add_argument("--pairs", type=int, default=15)
    parser.add_argument("--first", type=int, default=3, help="new interpreters timing a first write (0: none)")
    args = parser.parse_args(argv)
    from udesmc.recording import write_recording
    from udesmc.testbed.run import run_recording

    cfg, loop = _default_loop()
    rec = run_recording(cfg, loop())  # what `udesmc run` records (run.record_rate_hz, run.scene_rate_hz)
    ratios, cpu_ratios, writes, cpus, sims, back = [], [], [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_recording(tmp / "warm" / "run.rrd", [rec])
        for i in range(args.pairs):
            t0 = time.perf_counter()
            loop()
            t_sim = time.perf_counter() - t0
            c0, t0 = _cpu(), time.perf_counter()
            write_recording(tmp / f"run{i}" / "run.rrd", [rec])
            t_write, c_write = time.perf_counter() - t0, _cpu() - c0
            ratios.append(t_write / t_sim)
            cpu_ratios.append(c_write / t_sim)
            writes.append(t_write)
            cpus.append(c_write)
            sims.append(t_sim)
        size = (tmp / "run0" / "run.rrd").stat().st_size
        for i in range(args.pairs):
            t0 = time.perf_counter()
            write_recording(tmp / f"again{i}" / "run.rrd", [rec])
            back.append(time.perf_counter() - t0)
        first = _first_write(rec, tmp, args.first) if args.first else None
    info = {
        "rerun_overhead_fraction": statistics.median(ratios),
        "rerun_overhead_fraction_pairs": ratios,
        "rerun_write_cpu_fraction": statistics.median(cpu_ratios),
        "rerun_write_s": statistics.median(writes),
        "rerun_write_cpu_s": statistics.median(cpus),
        "rerun_simulation_s": statistics.median(sims),
        "rerun_write_back_to_back_s": statistics.median(back),
        "rerun_first_write_s": first,
        "rrd_bytes_default_run": size,
        "pairs": args.pairs,
        "load_average_1min": os.getloadavg()[0],
    }
    Path(args.out).write_text(json.dumps(info, indent=2) + "\n")
    for key, value in info.items():
        if not key.endswith("_pairs"):
            print(f"{key:30s} {value:.4g}" if isinstance(value, float) else f"{key:30s} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
