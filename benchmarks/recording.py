"""Size, load time and live-streaming overhead of the default run's recording.

Usage: ``python benchmarks/recording.py --out bench_recording.json``.

Figures (keys of the JSON):

rrd_bytes_default_run
    Size of ``run.rrd`` of the default ``udesmc run`` (10 s, 10 kHz loop, time series at
    run.record_rate_hz = 1 kHz, scene at 60 Hz). ``rrd_bytes_every_sample``: the same run
    with run.record_rate_hz = 0.
read_s, verify_s
    Loading that file: Rerun's reader (``RrdReader(...).stream().to_chunks()``) and
    ``rerun rrd verify`` (loads every chunk into a store, as the viewer does), median of
    ``--repeats``.
live_overhead_fraction, live_cpu_overhead_fraction, live_callback_fraction
    The default run's simulation as ``udesmc run --connect`` does it (the loop with the
    per-block callback that sends each block through ``LiveStream`` to a local
    ``rerun --serve-grpc`` proxy on 127.0.0.1) against the same simulation without a
    viewer. Runs alternate (plain, live, plain, live, ...) so both see the same machine
    load. ``live_overhead_fraction``: median of the pairs' wall-time ratios, minus 1.
    ``live_cpu_overhead_fraction``: the same with the process's CPU time (user + system, all
    threads, the Rerun SDK's included), which other processes on a shared machine do not
    inflate. ``live_callback_fraction``: the wall time spent inside the callback over the
    rest of the live simulation's time (median). ``--interval`` sets the stream's
    ``interval_s`` (default 0.2 s; 0 sends every block on its own).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from udesmc import runtime

runtime.set_process_environment()  # as the `udesmc` commands, before numpy is loaded (benchmarks/run.py)

from udesmc import recording  # noqa: E402
from udesmc.testbed.config import TestbedConfig  # noqa: E402
from udesmc.testbed.run import run, run_recording  # noqa: E402
from udesmc.testbed.scenario import run_scenarios  # noqa: E402


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _simulate(url: str | None, interval_s: float = recording.stream.DEFAULT_INTERVAL_S) -> tuple[float, float, float]:
    """(wall s, CPU s, s inside the callback) of the default run's simulation, streamed to ``url``."""
    cfg = TestbedConfig()
    live = recording.LiveStream.connect(url, interval_s=interval_s) if url else None
    spent = [0.0]

    def on_block(block, c0, c1):
        t0 = time.perf_counter()
        live.send(run_recording(cfg, block, c0))
        spent[0] += time.perf_counter() - t0

    c0, t0 = _cpu(), time.perf_counter()
    result = run_scenarios([cfg], on_block=on_block if live else None)
    wall, cpu = time.perf_counter() - t0, _cpu() - c0
    if live:
        live.close(result.metrics[0])
    return wall, cpu, spent[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while True:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.2)


def _timed(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    """Measure the figures above and write them as JSON to ``--out``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench_recording.json")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--interval",
        type=float,
        default=recording.stream.DEFAULT_INTERVAL_S,
        help="LiveStream.interval_s: send what is queued every this many seconds (0: every block)",
    )
    args = parser.parse_args()
    rerun_exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    info = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run(out=tmp / "default", progress=False)
        rrd = tmp / "default" / "run.rrd"
        info["rrd_bytes_default_run"] = rrd.stat().st_size
        from rerun.chunk import RrdReader

        info["read_s"] = _timed(lambda: RrdReader(rrd).stream().to_chunks(), args.repeats)
        info["verify_s"] = _timed(
            lambda: subprocess.run([rerun_exe, "rrd", "verify", str(rrd)], check=True, capture_output=True),
            args.repeats,
        )
        run(assignments=["run.record_rate_hz=0"], out=tmp / "every", progress=False)
        info["rrd_bytes_every_sample"] = (tmp / "every" / "run.rrd").stat().st_size

        port = _free_port()
        server = subprocess.Popen(
            [rerun_exe, "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
            env=dict(os.environ, RERUN_APP_ONLY="true"),
        )
        plain, live = [], []
        try:
            _wait_port(port)
            _simulate(None)  # warm-up: imports, model compilation
            for _ in range(args.repeats):
                plain.append(_simulate(None))
                live.append(_simulate(f"rerun+http://127.0.0.1:{port}/proxy", args.interval))
        finally:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait(timeout=20)
    wall_ratios = [b[0] / a[0] for a, b in zip(plain, live, strict=True)]
    cpu_ratios = [b[1] / a[1] for a, b in zip(plain, live, strict=True)]
    info.update(
        {
            "live_overhead_fraction": statistics.median(wall_ratios) - 1.0,
            "live_cpu_overhead_fraction": statistics.median(cpu_ratios) - 1.0,
            "live_callback_fraction": statistics.median(b[2] / (b[0] - b[2]) for b in live),
            "live_pairs_wall_ratio": wall_ratios,
            "live_pairs_cpu_ratio": cpu_ratios,
            "simulation_wall_s_plain": [a[0] for a in plain],
            "simulation_wall_s_live": [b[0] for b in live],
            "simulation_cpu_s_plain": [a[1] for a in plain],
            "simulation_cpu_s_live": [b[1] for b in live],
            "callback_s_live": [b[2] for b in live],
            "interval_s": args.interval,
            "repeats": args.repeats,
            "cpu_count": os.cpu_count(),
        }
    )
    Path(args.out).write_text(json.dumps(info, indent=2) + "\n")
    print(json.dumps(info, indent=2))


if __name__ == "__main__":
    main()
