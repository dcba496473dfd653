"""``udesmc run``: one closed-loop run of the rig, recorded for Rerun.

Writes ``DIR/run.rrd`` (Rerun recording, ``docs/recording.md``) and ``DIR/summary.json``
(the full configuration used, package versions, metrics: those of
:func:`~udesmc.testbed.scenario.run_metrics` plus the step response, RMS of
y - r, the dither amplitude and the status of
:func:`~udesmc.testbed.scenario.response_metrics`) and returns a short text
summary. The default DIR is a new timestamped folder under ``runs/``.

The folder is checked, created and locked before the simulation
(:class:`~udesmc.reports.OutputFolder`); both files are written to hidden partial
files and renamed into place together at the end, so a failure or an interruption
leaves the folder as it was (earlier files in it included), and a folder the run
created is removed again if it stayed empty.

With ``connect`` (a viewer's address) or ``spawn``, every block of samples is also
streamed to a Rerun viewer as soon as it is simulated (``LiveStream``), so the run
unfolds in the viewer; the file is written the same way as without a viewer. A viewer
that cannot be reached costs one warning line on stderr, and the run goes on.
"""

from __future__ import annotations

import datetime as _dt
import re
import sys
import time
from pathlib import Path

from udesmc import errors
from udesmc.reports import OutputFolder, ReportWriter, package_versions
from udesmc.testbed import config as cfgmod

__all__ = ["default_out_dir", "run", "run_recording", "viewer_url"]


def default_out_dir() -> Path:
    """Return a fresh output path ``runs/YYYYmmdd-HHMMSS`` (``-2``, ``-3``, ... appended while one exists)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / stamp
    path, n = base, 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


class _Progress:
    """A one-line progress bar on stderr.

    It is shown only on a terminal and for runs expected to take more than a few seconds.
    """

    def __init__(self, enabled: bool):
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.t0
        if not self.shown and (elapsed < 1.0 or elapsed / max(fraction, 1e-9) < 3.0):
            return
        self.shown = True
        bar = "#" * int(30 * fraction)
        sys.stderr.write(f"\r  simulating [{bar:<30}] {100 * fraction:5.1f} %")
        if fraction >= 1.0:
            sys.stderr.write("\n")
        sys.stderr.flush()


def viewer_url(address: str | None) -> str | None:
    """Return the gRPC URL of ``--connect ADDR``.

    A URL as is, a port or HOST:PORT expanded to ``rerun+http://HOST:PORT/proxy`` (host
    127.0.0.1); None or "" -> None (the local viewer's).
    """
    if not address:
        return None
    if "://" in address:
        return address
    if re.fullmatch(r"\d+", address):
        return f"rerun+http://127.0.0.1:{address}/proxy"
    if re.fullmatch(r"[\w.\-]+:\d+", address):
        return f"rerun+http://{address}/proxy"
    from udesmc.errors import ConfigError

    raise ConfigError(
        f"--connect {address!r} is not allowed; allowed: PORT, HOST:PORT or a URL rerun+http://HOST:PORT/proxy"
    )


def run_recording(config: cfgmod.TestbedConfig, traj, offset: int = 0, metrics=None):
    """Return the :class:`~udesmc.recording.RunRecording` of run 0 of ``traj``.

    ``traj`` is a whole run, or the block starting at sample ``offset`` of a live stream; the
    recording has the rates, gain, limit and configuration of ``config``.
    """
    from udesmc import recording
    from udesmc.testbed.scenario import recording_series

    h = config.controller.sample_time
    t_end = round(config.run.t_final / h) * h
    law = config.controller.law.replace("\\", "/").rsplit("/", 1)[-1]  # a file.py:Class law: its file's name
    return recording.RunRecording(
        name=f"{config.plant.engine}/{law}",
        time=traj.t,
        series=recording_series(traj, 0),
        theta=traj.x[0, :, 0],
        alpha=traj.x[0, :, 1],
        series_stride=recording.sample_stride(h, config.run.record_rate_hz),
        scene_stride=recording.sample_stride(h, config.run.scene_rate_hz),
        deflection_gain=config.run.deflection_gain,
        voltage_limit=config.plant.voltage_limit or None,
        t_end=max(t_end, float(traj.t[-1])),
        sample_offset=offset,
        metrics=metrics,
        config=config.to_dict() if offset == 0 else None,
    )  # later blocks of a live stream need no text


def _warn(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(
    config_file=None,
    assignments=(),
    out=None,
    spawn: bool = False,
    progress: bool = True,
    connect: str | bool | None = None,
    warn=_warn,
) -> tuple[list[Path], str]:
    """Simulate, record and summarise one run; returns (paths written, summary text).

    ``connect``: stream live to the viewer at this address (True or "" for the local
    viewer, see :func:`viewer_url`); ``spawn``: start (or join) a local viewer and stream
    to it. ``warn`` receives the one-line warning when no viewer can be reached.
    """
    config = cfgmod.load_toml(config_file) if config_file is not None else cfgmod.TestbedConfig()
    config = cfgmod.apply_overrides(config, list(assignments))
    out_dir = Path(errors.out_folder(out)) if out is not None else default_out_dir()
    url = viewer_url(connect) if isinstance(connect, str) else None
    with OutputFolder(out_dir):
        return _run(config, out_dir, url, spawn, progress, connect, warn)


def _run(config, out_dir: Path, url, spawn, progress, connect, warn):
    # here, not at the top: a command that stops at a bad setting should not pay for importing the
    # simulation (scipy.signal alone takes 0.5 s)
    from udesmc import recording  # the only rerun user
    from udesmc.testbed.scenario import TAU_LAYER, resolved_eps, response_metrics, run_scenarios

    rrd = out_dir / "run.rrd"
    h = config.controller.sample_time
    series_stride = recording.sample_stride(h, config.run.record_rate_hz)
    scene_stride = recording.sample_stride(h, config.run.scene_rate_hz)

    def recorded(traj, offset: int = 0, metrics=None):
        return run_recording(config, traj, offset, metrics)

    live = None
    if spawn or connect is not None and connect is not False:
        try:
            live = recording.LiveStream.spawn() if spawn else recording.LiveStream.connect(url)
        except recording.ViewerUnavailable as exc:
            warn(f"udesmc run: warning: {exc}; the run goes on and writes {rrd} only")
    on_block = (lambda block, c0, c1: live.send(recorded(block, c0))) if live is not None else None

    bar, done = _Progress(progress), [0.0]

    def tracked(fraction: float) -> None:
        done[0] = fraction
        bar(fraction)

    t0 = time.perf_counter()
    try:
        result = run_scenarios([config], progress=tracked, on_block=on_block)
    except BaseException as exc:
        if live is not None:
            live.close()
        if isinstance(exc, errors.Interrupted) and exc.detail is None:
            exc.detail = f"at t = {done[0] * config.run.t_final:.4g} s of {config.run.t_final:g} s; nothing written"
        raise
    t_sim = time.perf_counter() - t0
    traj = result.trajectory
    m = {**result.metrics[0].to_dict(), **response_metrics(traj, config)[0].to_dict()}
    errors.check_finite_metrics(m, "metric")
    if live is not None:
        note = live.close(m)
        if note:
            warn(f"udesmc run: warning: {note}")

    t1 = time.perf_counter()
    kept_hz = 1.0 / (h * series_stride)
    summary = {
        "config": config.to_dict(),
        "derived": {
            "sliding_vector": result.design.s,
            "sb": result.design.sb,
            "boundary_layer_width": resolved_eps(config, result.design.sb),
            "boundary_layer_rule": f"eps = rho * {TAU_LAYER} * sb^2 when controller.eps = 0",
        },
        "versions": package_versions(),
        "metrics": m,
        "timing": {"simulation_s": t_sim, "live_stream": live is not None},
        "recording": {
            "series_stride": series_stride,
            "series_rate_hz": kept_hz,
            "scene_stride": scene_stride,
            "scene_rate_hz": 1.0 / (h * scene_stride),
        },
        "files": {"recording": str(rrd)},
    }
    writer = ReportWriter(out_dir)
    try:
        rrd_bytes = recording.encode_recording([recorded(traj, metrics=m)], name=str(rrd))
        writer.bytes("run.rrd", rrd_bytes)
        summary["timing"]["recording_s"] = time.perf_counter() - t1  # the encoding; the write follows
        summary["timing"]["recording_fraction"] = summary["timing"]["recording_s"] / t_sim
        summary["recording"]["bytes"] = len(rrd_bytes)
        writer.json("summary.json", summary)
        written = writer.commit()
    except errors.Interrupted as exc:
        exc.detail = (
            exc.detail or f"while writing the recording (t = {config.run.t_final:g} s simulated); nothing written"
        )
        raise
    tr = m["tracking_rms"]
    f_ch = m["chatter"]["f_ch_hz"]
    lines = [
        f"udesmc run: {config.controller.law} law on the {config.plant.engine} plant, "
        f"tau = {config.controller.tau:g} s, {config.run.t_final:g} s simulated in {t_sim:.1f} s",
        f"  tracking RMS  x1 {tr['x1']:.3g} rad   x2 {tr['x2']:.3g} rad/s   x3 {tr['x3']:.3g}   x4 {tr['x4']:.3g}",
        f"  max |u| {m['max_abs_control']:.3g} V, in saturation {100 * m['saturation_fraction']:.2f} % of the time,"
        f" chatter f {'not defined' if f_ch is None else f'{f_ch:.3g} Hz'}, TV {m['chatter']['tv_rate']:.3g} V/s",
        f"  {_step_line(m['step'])}status {m['status']} (E_HF {m['chatter']['hf_ratio']:.3g}, "
        f"RMS of V above 20 Hz {m['hf_rms_volts']:.3g} V)",
        f"  wrote {rrd} ({len(rrd_bytes) / 1e6:.1f} MB, time series at {kept_hz:g} Hz) and {out_dir / 'summary.json'}",
    ]
    if series_stride > 1 and f_ch is not None and f_ch > kept_hz / 2:
        lines.append(
            f"  hint: the chatter frequency {f_ch:.3g} Hz is above half the record rate ({kept_hz:g} Hz): "
            "the recording aliases it; record every sample with --set run.record_rate_hz=0"
        )
    lines.append(f"  open the recording with:  rerun {rrd}")
    return written, "\n".join(lines)


def _step_line(step: dict | None) -> str:
    if step is None:
        return ""

    def sec(v):
        return "not within the run" if v is None else f"{v:.3g} s"

    return (
        f"step: rise {sec(step['rise_time_s'])}, 2 % settling {sec(step['settling_time_s'])}, "
        f"overshoot {100 * step['overshoot']:.3g} %, peak |alpha| {step['peak_abs_alpha']:.3g} rad; "
    )
