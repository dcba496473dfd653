"""``udesmc run``: one closed-loop run of the rig, recorded for Rerun.

Writes ``DIR/run.rrd`` (Rerun recording) and ``DIR/summary.json`` (the full
configuration used, package versions, metrics: those of
:func:`~udesmc.testbed.scenario.run_metrics` plus the step response, RMS of
y - r, the dither amplitude and the status of
:func:`~udesmc.testbed.scenario.response_metrics`) and returns a short text
summary. The default DIR is a new timestamped folder under ``runs/``.
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from pathlib import Path

from udesmc.reports import ReportWriter, check_out_dir, package_versions
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import TAU_LAYER, resolved_eps, recording_series, response_metrics, run_scenarios


def default_out_dir() -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / stamp
    path, n = base, 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


class _Progress:
    """A one-line progress bar on stderr, shown only on a terminal and for runs
    expected to take more than a few seconds."""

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


def run(config_file=None, assignments=(), out=None, spawn: bool = False, progress: bool = True) -> tuple[list[Path], str]:
    """Simulate, record and summarise one run; returns (paths written, summary text)."""
    config = cfgmod.load_toml(config_file) if config_file else cfgmod.TestbedConfig()
    config = cfgmod.apply_overrides(config, list(assignments))
    out_dir = check_out_dir(out) if out else default_out_dir()
    t0 = time.perf_counter()
    result = run_scenarios([config], progress=_Progress(progress))
    t_sim = time.perf_counter() - t0
    traj = result.trajectory
    m = {**result.metrics[0], **response_metrics(traj, config)[0]}

    from udesmc.recording import RunRecording, write_recording  # the only rerun user

    rec = RunRecording(name=f"{config.plant.engine}/{_law_name(config.controller.law)}", time=traj.t,
                       series=recording_series(traj, 0), theta=traj.x[0, :, 0],
                       alpha=traj.x[0, :, 1], scene_stride=config.run.scene_stride)
    t1 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    rrd = out_dir / "run.rrd"
    summary = {
        "config": config.to_dict(),
        "derived": {"sliding_vector": result.design.s, "sb": result.design.sb,
                    "boundary_layer_width": resolved_eps(config, result.design.sb),
                    "boundary_layer_rule": f"eps = rho * {TAU_LAYER} * sb^2 when controller.eps = 0"},
        "versions": package_versions(),
        "metrics": m,
        "timing": {"simulation_s": t_sim},
        "files": {"recording": str(rrd)},
    }
    writer = ReportWriter(out_dir)
    try:
        write_recording(rrd, [rec], spawn=spawn)
    except BaseException:
        if not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise
    summary["timing"]["recording_s"] = time.perf_counter() - t1
    summary["timing"]["recording_fraction"] = summary["timing"]["recording_s"] / t_sim
    writer.json("summary.json", summary)
    written = [rrd] + writer.commit()
    tr = m["tracking_rms"]
    text = "\n".join([
        f"udesmc run: {config.controller.law} law on the {config.plant.engine} plant, "
        f"tau = {config.controller.tau:g} s, {config.run.t_final:g} s simulated in {t_sim:.1f} s",
        f"  tracking RMS  x1 {tr['x1']:.3g} rad   x2 {tr['x2']:.3g} rad/s   x3 {tr['x3']:.3g}   x4 {tr['x4']:.3g}",
        f"  max |u| {m['max_abs_control']:.3g} V, in saturation {100 * m['saturation_fraction']:.2f} % of the time,"
        f" chatter f {m['chatter']['f_ch_hz']:.3g} Hz, TV {m['chatter']['tv_rate']:.3g} V/s",
        f"  {_step_line(m['step'])}status {m['status']} (E_HF {m['chatter']['hf_ratio']:.3g}, "
        f"RMS of V above 20 Hz {m['hf_rms_volts']:.3g} V)",
        f"  wrote {rrd} and {out_dir / 'summary.json'}",
        f"  open the recording with:  rerun {rrd}",
    ])
    return written, text


def _step_line(step: dict | None) -> str:
    if step is None:
        return ""

    def sec(v):
        return "not within the run" if v is None else f"{v:.3g} s"

    return (f"step: rise {sec(step['rise_time_s'])}, 2 % settling {sec(step['settling_time_s'])}, "
            f"overshoot {100 * step['overshoot']:.3g} %, peak |alpha| {step['peak_abs_alpha']:.3g} rad; ")


def _law_name(law: str) -> str:
    """The controller's name in the recording: a built-in name, or a user's spec without its folders."""
    target, sep, cls = law.rpartition(":")
    return f"{Path(target).name}:{cls}" if sep else law
