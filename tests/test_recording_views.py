"""The recording of real runs: the designed views, live streaming to a local gRPC server, and
``rerun rrd verify``.

Runs are short (0.05-0.3 s of the default scenario) so the whole file stays within a few
seconds. The streaming test starts ``rerun --save FILE --bind 127.0.0.1 --port P`` (a
headless gRPC server that writes what it receives) on a free port and stops it with
SIGINT; it is skipped if the ``rerun`` executable is not installed.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from udesmc import recording
from udesmc.recording import read_recording_summary, read_scalars
from udesmc.testbed import config as cfgmod
from udesmc.testbed.run import run, run_recording
from udesmc.testbed.scenario import run_scenarios

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
HAVE_RERUN = Path(RERUN).is_file()

DEFAULT_VIEWS = [
    "rig (deflection α drawn ×100, true α in the α view)",
    "link angle y, model y_m, reference r (rad)",
    "tracking error y − y_m (rad)",
    "servo angle θ (rad)",
    "link deflection α (rad)",
    "applied voltage, ±10 V limits (V)",
    "u_eq and u_n (V)",
    "branch of eq. 32",
    "disturbance d (V)",
    "sliding variable σ (rad/s³)",
    "lumped uncertainty e, estimate ê (V)",
    "estimation error ê − e (V)",
    "about this run (how to read, metrics, configuration)",
]

PLUGIN = '''
import numpy as np


class P:
    """A proportional law on the link angle with two signals of its own."""

    def __init__(self, ctx):
        self.sample_time = ctx.sample_time
        self.reference = ctx.reference
        self.signals = {}

    def reset(self):
        pass

    def step(self, t, y):
        error = self.reference(t) - (y[:, 0] + y[:, 1])
        self.signals = {"error": error, "effort": 5.0 * error}
        return 5.0 * error
'''


def _designed(config, tmp_path):
    """(views, logged entities) of ``config``'s run, the blueprint built as ``udesmc run`` does."""
    result = run_scenarios([config])
    rec = run_recording(config, result.trajectory, metrics=result.metrics[0])
    (checked,) = recording.check_runs([rec])
    logger = recording.RunLogger(None, checked)
    hidden = logger.decide_hidden(checked.series)
    _, views = recording.build_blueprint([checked], {rec.name: hidden}, {rec.name: logger.extra_series()})
    out = recording.write_recording(tmp_path / "run.rrd", [rec])
    return views, set(read_recording_summary(out))


def _shown_by(entity: str, view) -> bool:
    for pattern in view.contents:
        p = pattern.lstrip("/")
        if p == entity or (p.endswith("/**") and (entity == p[:-3] or entity.startswith(p[:-2]))):
            return True
    return False


def _check_every_entity_in_exactly_one_view(views, logged):
    for entity in logged:
        holders = [v.name for v in views if _shown_by(entity, v)]
        assert len(holders) == 1, f"{entity} is shown by {holders or 'no view'}"


def test_default_run_blueprint_names_every_view_and_shows_every_entity_once(tmp_path):
    """The default scenario (0.05 s): exactly the designed views, in layout order, each with its
    unit; every entity in the file shown by exactly one of them; the rig view has a fixed eye
    (position and look target) and the time axes span the run."""
    config = cfgmod.apply_overrides(cfgmod.TestbedConfig(), ["run.t_final=0.05"])
    views, logged = _designed(config, tmp_path)
    assert [v.name for v in views] == DEFAULT_VIEWS
    _check_every_entity_in_exactly_one_view(views, logged)
    rig = next(v for v in views if v.kind == "3d")
    eye = rig.view.properties["EyeControls3D"]
    assert eye.position is not None and eye.look_target is not None and eye.eye_up is not None
    position = np.asarray(eye.position.as_arrow_array().to_pylist()[0])
    target = np.asarray(eye.look_target.as_arrow_array().to_pylist()[0])
    reach = recording.RigGeometry().reach
    assert np.linalg.norm(position - target) > 2 * reach, "the eye stands back far enough for the whole rig"
    for v in views:
        if v.kind == "series":
            rng = v.view.properties["TimeAxis"].view_range.as_arrow_array().to_pylist()[0]
            assert rng["start"] <= 0 and rng["end"] >= 0.05e9, v.name  # ns


def test_plugin_controller_gets_a_view_per_signal_and_no_smc_views(tmp_path):
    """A protocol controller from a file (controller.law = "file.py:P") with signals error and
    effort: one view per signal under controller/<name>; no u_eq/u_n, branch, sigma or
    estimation-error views; the true lumped uncertainty alone; every entity in one view."""
    path = tmp_path / "plugin.py"
    path.write_text(PLUGIN)
    config = cfgmod.apply_overrides(cfgmod.TestbedConfig(), ["run.t_final=0.05", f'controller.law="{path}:P"'])
    views, logged = _designed(config, tmp_path)
    names = [v.name for v in views]
    assert "controller signal error (unit of the controller)" in names
    assert "controller signal effort (unit of the controller)" in names
    assert {"controller/error", "controller/effort"} <= logged
    assert "true lumped uncertainty e (V)" in names
    for gone in ("u_eq and u_n (V)", "branch of eq. 32", "estimation error ê − e (V)"):
        assert gone not in names
    assert not any(n.startswith("sliding variable") for n in names)
    assert not any(e.startswith(("sliding/", "control/u_", "control/branch")) for e in logged)
    _check_every_entity_in_exactly_one_view(views, logged)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_port(port: int, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.5):
                return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"no gRPC server on 127.0.0.1:{port} after {timeout} s")


def _wait_until_saved(saved: Path, expected: dict, timeout: float = 30.0) -> None:
    """Poll the server's file until it holds the expected rows (a file still being written may not parse)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if saved.is_file() and read_recording_summary(saved) == expected:
                return
        except Exception:  # noqa: BLE001 - a chunk half written: read again
            pass
        time.sleep(0.1)
    raise AssertionError(f"{saved} did not hold the streamed rows after {timeout} s")


@pytest.mark.skipif(not HAVE_RERUN, reason="the rerun executable is not installed")
@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # a saved stream has none
def test_streamed_run_reads_back_the_same_entities_as_the_file(tmp_path):
    """`run(connect=PORT)` streams every block to a local `rerun --save` gRPC server on
    127.0.0.1: what the server saved has the same entities with the same row counts as
    run.rrd, and the same values of tracking/y."""
    port = _free_port()
    saved = tmp_path / "streamed.rrd"
    server = subprocess.Popen(
        [RERUN, "--save", str(saved), "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env=dict(os.environ, RERUN_APP_ONLY="true"),
    )
    try:
        _wait_port(port)
        warnings = []
        run(
            assignments=["run.t_final=0.3"],
            out=tmp_path / "out",
            progress=False,
            connect=str(port),
            warn=warnings.append,
        )
        assert warnings == []
        written = read_recording_summary(tmp_path / "out" / "run.rrd")
        _wait_until_saved(saved, written)  # the server has written every row it received
    finally:
        # the server's file already holds every row (or the test has failed): nothing is left to flush, and a
        # SIGINT sometimes leaves it running until a timeout (20 s of an idle test worker in 2 of 3 suite runs)
        os.killpg(server.pid, signal.SIGKILL)
        server.wait()
    file = tmp_path / "out" / "run.rrd"
    streamed, written = read_recording_summary(saved), read_recording_summary(file)
    assert streamed == written
    assert written["tracking/y"] == 301 and written["rig/link"] == len(range(0, 3001, 166))
    t_s, y_s = read_scalars(saved, "tracking/y")
    t_f, y_f = read_scalars(file, "tracking/y")
    np.testing.assert_array_equal(t_s, t_f)
    np.testing.assert_allclose(y_s, y_f, rtol=0, atol=1e-12)


def test_unreachable_viewer_costs_one_warning_line_and_the_run_goes_on(tmp_path):
    """Nothing listens on the port: one warning line naming the address, and run.rrd is written."""
    port = _free_port()
    warnings = []
    paths, _ = run(
        assignments=["run.t_final=0.05"], out=tmp_path / "out", progress=False, connect=str(port), warn=warnings.append
    )
    assert len(warnings) == 1 and "\n" not in warnings[0] and f"127.0.0.1:{port}" in warnings[0], warnings
    assert (tmp_path / "out" / "run.rrd").is_file() and tmp_path / "out" / "run.rrd" in paths


@pytest.mark.skipif(not HAVE_RERUN, reason="the rerun executable is not installed")
def test_rerun_rrd_verify_accepts_the_run_recording(tmp_path):
    """`rerun rrd verify run.rrd` exits 0 on the recording of a short default run."""
    run(assignments=["run.t_final=0.05"], out=tmp_path / "out", progress=False)
    proc = subprocess.run(
        [RERUN, "rrd", "verify", str(tmp_path / "out" / "run.rrd")], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr


def test_hint_when_the_chatter_is_faster_than_half_the_record_rate(tmp_path):
    """The sign law chatters at kHz: recorded at 100 Hz, `udesmc run` prints the hint naming
    run.record_rate_hz=0; recording every sample prints none."""
    sets = ["run.t_final=0.1", "controller.law=sign"]
    _, text = run(assignments=[*sets, "run.record_rate_hz=100"], out=tmp_path / "a", progress=False)
    assert "hint: the chatter frequency" in text and "run.record_rate_hz=0" in text
    _, text = run(assignments=[*sets, "run.record_rate_hz=0"], out=tmp_path / "b", progress=False)
    assert "  hint:" not in text


def test_old_scene_stride_key_names_the_new_key():
    """A config with run.scene_stride fails with one line naming run.scene_rate_hz."""
    with pytest.raises(cfgmod.errors.ConfigError, match="run.scene_rate_hz"):
        cfgmod.apply_overrides(cfgmod.TestbedConfig(), ["run.scene_stride=10"])


def test_connect_addresses_expand_like_the_rerun_cli():
    from udesmc.testbed.run import viewer_url

    assert viewer_url("9877") == "rerun+http://127.0.0.1:9877/proxy"
    assert viewer_url("host.lan:9000") == "rerun+http://host.lan:9000/proxy"
    assert viewer_url("rerun+http://1.2.3.4:1/proxy") == "rerun+http://1.2.3.4:1/proxy"
    assert viewer_url("") is None
    with pytest.raises(cfgmod.errors.ConfigError, match="--connect"):
        viewer_url("not an address")


def test_a_viewer_that_cannot_start_is_one_line(tmp_path, monkeypatch):
    """start_viewer with a viewer that exits at once (as without a display) raises
    ViewerUnavailable with one line that says so, instead of the SDK's retries."""
    fake = tmp_path / "rerun"
    fake.write_text("#!/bin/sh\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setattr(recording.viewer.shutil, "which", lambda name: str(fake))
    with pytest.raises(recording.ViewerUnavailable) as info:
        recording.viewer.start_viewer(_free_port(), timeout=10)
    assert "exited with code 1" in str(info.value) and "\n" not in str(info.value)
