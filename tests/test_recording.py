"""Tests of the Rerun recorder on synthetic runs: files read back through rerun's own reader.

Every test writes into pytest's ``tmp_path`` and reads the file back with
:func:`udesmc.recording.read_recording_summary` / :func:`read_scalars`
(``rerun.chunk.RrdReader``). No viewer is ever spawned: ``rerun.RecordingStream.spawn``
is replaced by a function that fails.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import rerun as rr

from udesmc import recording
from udesmc.errors import ConfigError
from udesmc.recording import (
    SERIES,
    RigGeometry,
    RunRecording,
    entity_prefix,
    read_recording_summary,
    read_scalars,
    sample_stride,
    write_recording,
)
from udesmc.recording.blueprint import readable_range
from udesmc.recording.scene import spring_strips

#: the series of an SMC run (sigma_star differs from sigma below: a start off the surface)
KEYS = [k for k in SERIES if not k.startswith(("control/limit_", "identify/"))]
SCENE_KEYS = ["rig/chassis", "rig/link", "rig/springs"]
STATIC = ["rig", "rig/base", "rig/chassis/anchors", "rig/link/anchor", "about"]


def synthetic_run(name: str = "mujoco/proposed/tau=0.001", n: int = 501, dt: float = 1e-3, **kwargs) -> RunRecording:
    """A run of sinusoids with every catalog series and the 3D scene."""
    t = np.arange(n) * dt
    series = {key: np.sin(2 * np.pi * (k + 1) * t) for k, key in enumerate(KEYS)}
    series["control/branch"] = (t > t[n // 2]).astype(float)
    return RunRecording(name=name, time=t, series=series, theta=0.5 * np.sin(t), alpha=0.05 * np.sin(20 * t), **kwargs)


@pytest.fixture(autouse=True)
def no_viewer(monkeypatch):
    """Fail the test if anything tries to spawn a Rerun viewer."""

    def refuse(*args, **kwargs):
        raise AssertionError("a Rerun viewer was spawned")

    monkeypatch.setattr(rr.RecordingStream, "spawn", refuse)
    monkeypatch.setattr(rr, "spawn", refuse)


def test_single_run_entities_and_counts(tmp_path):
    """One run: series at the root, scene under rig/, every sample on sim_time; the branch as
    two state changes (0 at the start, 1 from the middle); the limit lines at t = 0 and t_end."""
    run = synthetic_run(n=501, voltage_limit=10.0)
    out = write_recording(tmp_path / "run.rrd", [run])
    assert out == tmp_path / "run.rrd" and out.is_file()
    summary = read_recording_summary(out)
    for key in KEYS + SCENE_KEYS:
        if key != "control/branch":
            assert summary.get(key) == 501, f"{key}: expected 501 samples, got {summary.get(key)}"
    assert summary["control/branch"] == 2
    assert summary["control/limit_upper"] == summary["control/limit_lower"] == 2
    assert summary["rig/base"] == 0 and summary["about"] == 0
    assert set(summary) == set(KEYS + SCENE_KEYS + STATIC + ["control/limit_upper", "control/limit_lower"])
    reader = rr.chunk.RrdReader(out)
    assert [s.application_id for s in reader.recordings()] == ["udesmc"]
    assert len(reader.blueprints()) == 1


def test_series_are_decimated_by_taking_samples(tmp_path):
    """series_stride = 10: the file holds exactly input[::10] at time[::10] (no filter, no offset);
    the scene keeps every 7th sample."""
    run = synthetic_run(n=1001, series_stride=10, scene_stride=7)
    out = write_recording(tmp_path / "run.rrd", [run])
    t, v = read_scalars(out, "sliding/sigma")
    np.testing.assert_array_equal(v, run.series["sliding/sigma"][::10])
    np.testing.assert_allclose(t, run.time[::10], rtol=0, atol=1e-9)
    assert read_recording_summary(out)["rig/link"] == math.ceil(1001 / 7)


def _component(path, entity: str, suffix: str) -> np.ndarray:
    """All rows of the component column ending in ``suffix`` of ``entity``, stacked."""
    rows = []
    for c in rr.chunk.RrdReader(path).stream().to_chunks():
        if c.entity_path == "/" + entity and not c.is_static:
            batch = c.to_record_batch()
            name = next(n for n in batch.schema.names if n.endswith(suffix))
            rows += batch.column(name).to_pylist()
    return np.asarray(rows, dtype=float)


def test_blocks_with_offsets_keep_the_same_samples_as_one_block(tmp_path):
    """Sending a run as blocks with sample offsets keeps the same samples as sending it whole
    (the strides count from sample 0, not from each block's start)."""
    whole = synthetic_run(n=103, series_stride=4, scene_stride=3)
    (checked,) = recording.check_runs([whole])
    rec = rr.RecordingStream("udesmc-test", make_default=False)
    rec.save(tmp_path / "blocks.rrd")
    lg = recording.RunLogger(rec, checked)
    lg.start("text")
    for k0, k1 in ((0, 37), (37, 50), (50, 103)):
        lg.send(
            k0,
            whole.time[k0:k1],
            {k: v[k0:k1] for k, v in whole.series.items()},
            whole.theta[k0:k1],
            whole.alpha[k0:k1],
        )
    rec.flush()
    rec.disconnect()
    t, v = read_scalars(tmp_path / "blocks.rrd", "sliding/sigma")
    np.testing.assert_array_equal(v, whole.series["sliding/sigma"][::4])
    assert read_recording_summary(tmp_path / "blocks.rrd")["rig/link"] == len(range(0, 103, 3))


def test_sigma_star_is_left_out_while_it_equals_sigma(tmp_path):
    """sigma* identical to sigma is not recorded (and the view is named after sigma alone);
    a sigma* that differs is."""
    run = synthetic_run(n=50)
    same = dict(run.series, **{"sliding/sigma_star": run.series["sliding/sigma"].copy()})
    summary = read_recording_summary(write_recording(tmp_path / "a.rrd", [dataclasses.replace(run, series=same)]))
    assert "sliding/sigma_star" not in summary and summary["sliding/sigma"] == 50
    checked = recording.check_runs([dataclasses.replace(run, series=same)])
    _, views = recording.build_blueprint(checked, {run.name: {"sliding/sigma_star"}})
    assert "sliding variable σ (rad/s³)" in [v.name for v in views]
    assert read_recording_summary(write_recording(tmp_path / "b.rrd", [run]))["sliding/sigma_star"] == 50


def test_multi_run_prefixes_and_identical_axes(tmp_path):
    """Two runs side by side: every entity under the escaped run-name prefix, each run in a tab
    with the same view names and, per view, the same y range."""
    runs = [synthetic_run("mujoco/proposed/tau=0.01", n=301), synthetic_run("mujoco/proposed/tau=0.001", n=401)]
    runs[1].series["tracking/error"] = 3.0 * runs[1].series["tracking/error"]
    summary = read_recording_summary(write_recording(tmp_path / "two.rrd", runs))
    for run, n in zip(runs, (301, 401), strict=True):
        prefix = entity_prefix(run.name)
        assert prefix == run.name.replace("=", "\\=")
        for key in KEYS + SCENE_KEYS:
            if key != "control/branch":
                assert summary.get(f"{prefix}/{key}") == n, f"{prefix}/{key}"
    assert not any(key.startswith(("tracking/", "rig/")) for key in summary), "no root-level entities with two runs"
    blueprint, views = recording.build_blueprint(recording.check_runs(runs))
    assert isinstance(blueprint.root_container, rr.blueprint.Tabs)
    by_run = {r.name: [v for v in views if v.run == r.name] for r in runs}
    a, b = by_run.values()
    assert [v.name for v in a] == [v.name for v in b]
    for va, vb in zip(a, b, strict=True):
        if va.kind == "series":
            ya, yb = va.view.properties["ScalarAxis"], vb.view.properties["ScalarAxis"]
            assert str(ya) == str(yb), va.name
    error = next(v for v in a if v.name.startswith("tracking error"))
    lo, hi = error.view.properties["ScalarAxis"].range.as_arrow_array().to_pylist()[0]
    assert hi >= 3.0 and lo <= -3.0, "the y range covers the larger run"


def test_entity_prefix_escapes():
    """Names map to paths with rerun's escaping; '.' is kept, '=' and spaces escaped."""
    assert entity_prefix("mujoco/proposed/tau=0.001") == "mujoco/proposed/tau\\=0.001"
    assert entity_prefix("analytic/sat baseline") == "analytic/sat\\ baseline"
    with pytest.raises(ConfigError, match="RunRecording.name"):
        entity_prefix("mujoco//proposed")


def test_scene_optional(tmp_path):
    """Without theta there is no rig/ and no 3D view."""
    no_scene = dataclasses.replace(synthetic_run("b", n=50), theta=None, alpha=None)
    summary = read_recording_summary(write_recording(tmp_path / "s.rrd", [no_scene]))
    assert not any(key.startswith("rig") for key in summary)
    _, views = recording.build_blueprint(recording.check_runs([no_scene]))
    assert "3d" not in {v.kind for v in views}


def test_sample_stride_keeps_at_least_the_rate_asked_for():
    """1 kHz of a 10 kHz loop: every 10th sample; 60 Hz: every 166th (60.24 Hz >= 60); 0: every sample."""
    assert sample_stride(1e-4, 1000.0) == 10
    assert sample_stride(1e-4, 60.0) == 166 and 1 / (1e-4 * 166) >= 60.0 > 1 / (1e-4 * 167)
    assert sample_stride(1e-4, 0) == 1
    assert sample_stride(1e-3, 5000.0) == 1
    with pytest.raises(ConfigError, match="rate"):
        sample_stride(1e-4, -1.0)


@pytest.mark.parametrize(
    "lo,hi",
    [
        (-6.93, 6.93),
        (-2.02, 2.02),
        (0.0, 0.48),
        (-0.0072, 0.0068),
        (-5.1e-4, 1.2e-4),
        (3.0, 3.0),
        (0.0, 1.2),
        (-7e5, -6.5e5),
    ],
)
def test_readable_range_holds_the_data_and_two_power_of_ten_ticks(lo, hi):
    """The y range contains the data, with at least two multiples of 10^floor(log10(span)) inside
    (the viewer labels those): sigma's +-6.9 becomes about +-10.6, +-2.02 stays about +-2.2."""
    a, b = readable_range(lo, hi)
    assert a < lo <= hi < b
    span = hi - lo if hi > lo else abs(hi)
    step = 10.0 ** math.floor(math.log10(span))
    assert math.floor(b / step) - math.ceil(a / step) + 1 >= 2
    assert (b - a) <= 3.2 * span + 2 * step


def test_spring_geometry_and_deflection_gain(tmp_path):
    """At theta = alpha = 0 the springs run from (d, +-r) to (R, 0) at pivot height; a quarter
    turn of the chassis turns everything; the drawn link angle is theta + gain * alpha."""
    g = RigGeometry()
    strips = spring_strips(np.array([0.0, np.pi / 2]), np.array([0.0, np.pi / 2]), g)
    d, r, big_r, z = g.hub_anchor_distance, g.fixed_offset, g.arm_anchor_distance, g.pivot_height
    np.testing.assert_allclose(strips[0, 0], [[d, r, z], [big_r, 0, z]], atol=1e-12)
    np.testing.assert_allclose(strips[0, 1], [[d, -r, z], [big_r, 0, z]], atol=1e-12)
    np.testing.assert_allclose(strips[1, 0], [[-r, d, z], [0, big_r, z]], atol=1e-12)
    length = np.linalg.norm(strips[0, 0, 1] - strips[0, 0, 0])
    assert length == pytest.approx(np.sqrt(r**2 + (big_r - d) ** 2), rel=1e-12)

    theta, alpha = 0.5 * np.sin(np.arange(5) * 0.1), 1e-3 * np.cos(np.arange(5))
    run = RunRecording(
        name="g",
        time=np.arange(5) * 0.1,
        series={"tracking/y": theta + alpha},
        theta=theta,
        alpha=alpha,
        deflection_gain=50.0,
    )
    out = write_recording(tmp_path / "g.rrd", [run])
    q = _component(out, "rig/link", "Transform3D:quaternion").reshape(-1, 4)
    np.testing.assert_allclose(2 * np.arctan2(q[:, 2], q[:, 3]), theta + 50.0 * alpha, atol=1e-7)
    q = _component(out, "rig/chassis", "Transform3D:quaternion").reshape(-1, 4)
    np.testing.assert_allclose(2 * np.arctan2(q[:, 2], q[:, 3]), theta, atol=1e-7)


def test_failure_leaves_no_file(tmp_path, monkeypatch):
    """An error while logging removes the temporary file and keeps an existing target."""

    def broken(*args, **kwargs):
        raise RuntimeError("injected failure")

    monkeypatch.setattr(recording.stream, "log_static_scene", broken)
    with pytest.raises(RuntimeError, match="injected failure"):
        write_recording(tmp_path / "run.rrd", [synthetic_run()])
    assert list(tmp_path.iterdir()) == [], "a failed write must leave nothing behind"

    previous = tmp_path / "old.rrd"
    previous.write_bytes(b"previous contents")
    with pytest.raises(RuntimeError, match="injected failure"):
        write_recording(previous, [synthetic_run()])
    assert previous.read_bytes() == b"previous contents"
    assert list(tmp_path.iterdir()) == [previous]


def bad_runs():
    good = synthetic_run(n=20)
    t = good.time.copy()
    t_nan = t.copy()
    t_nan[3] = np.nan
    short = dict(good.series, **{"tracking/y": np.zeros(19)})
    return {
        "series length differs from time": ([dataclasses.replace(good, series=short)], "tracking/y"),
        "theta length differs": ([dataclasses.replace(good, theta=np.zeros(5))], "theta"),
        "non-finite time": ([dataclasses.replace(good, time=t_nan)], "time"),
        "time not increasing": ([dataclasses.replace(good, time=t[::-1].copy())], "time"),
        "empty time": ([RunRecording(name="empty", time=np.array([]), series={"tracking/y": np.array([])})], "time"),
        "nothing to record": ([RunRecording(name="none", time=t)], "series"),
        "no runs": ([], "runs"),
        "duplicate names": ([good, synthetic_run(n=20)], "RunRecording.name"),
        "series under rig/": ([dataclasses.replace(good, series={"rig/x": t})], "series key"),
        "series at about": ([dataclasses.replace(good, series={"about": t})], "series key"),
        "bad stride": ([dataclasses.replace(good, scene_stride=0)], "scene_stride"),
        "bad series stride": ([dataclasses.replace(good, series_stride=1.5)], "series_stride"),
        "bad gain": ([dataclasses.replace(good, deflection_gain=0.0)], "deflection_gain"),
        "t_end before the last sample": ([dataclasses.replace(good, t_end=0.001)], "t_end"),
    }


@pytest.mark.parametrize("case", list(bad_runs()))
def test_bad_inputs_raise_config_error(tmp_path, case):
    """Each bad input raises ConfigError naming the field, on one line, and writes nothing."""
    runs, field_name = bad_runs()[case]
    with pytest.raises(ConfigError) as info:
        write_recording(tmp_path / "bad.rrd", runs)
    message = str(info.value)
    assert field_name in message and "allowed" in message and "\n" not in message, message
    assert list(tmp_path.iterdir()) == []


def test_bad_geometry():
    with pytest.raises(ConfigError, match="RigGeometry.link_length"):
        RigGeometry(link_length=-1.0)


def test_description_states_the_sampling_and_every_entity(tmp_path):
    """The text document says samples are taken, not filtered, at which rate, and lists every
    recorded entity with its unit."""
    run = synthetic_run(n=200, series_stride=10, voltage_limit=10.0, metrics={"tracking_rms": {"x1": 0.01}})
    out = write_recording(tmp_path / "run.rrd", [run])
    chunk = next(c for c in rr.chunk.RrdReader(out).stream().to_chunks() if c.entity_path == "/about")
    batch = chunk.to_record_batch()
    text = batch.column(next(n for n in batch.schema.names if n.endswith("TextDocument:text"))).to_pylist()[0][0]
    assert "taken, not filtered" in text and "every 10th sample (100 Hz)" in text
    assert "tracking_rms.x1" in text
    for key, path in recording.check_runs([run])[0].paths.items():
        assert f"`{path}`" in text, key
    assert "| `sliding/sigma` | rad/s^3 |" in text


def test_docs_table_lists_every_catalog_entity_with_its_unit():
    """docs/recording.md has a row `| `path` | unit |` for every series of the catalog, so the
    documented entity tree cannot drift from the recorded one."""
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "recording.md").read_text()
    for key, spec in SERIES.items():
        assert f"| `{key}` | {spec.unit} |" in text, key
    for entity in SCENE_KEYS + STATIC:
        assert f"| `{entity}` |" in text, entity


@pytest.mark.parametrize("interval", [0.0, 1e3])
def test_live_stream_of_blocks_holds_what_the_file_holds(tmp_path, interval):
    """A run handed to LiveStream block by block (sent one by one, or all together at close)
    gives the entities, row counts and values of the file written from the whole run; a sigma*
    that equals sigma in the first block and differs later comes in with its history."""
    run = synthetic_run(n=300, series_stride=3, scene_stride=7, voltage_limit=10.0, t_end=0.299)
    sigma = run.series["sliding/sigma"]
    star = sigma.copy()
    star[200:] += 1.0
    run.series["sliding/sigma_star"] = star
    rec = rr.RecordingStream("udesmc", make_default=False)
    rec.save(tmp_path / "live.rrd")
    live = recording.LiveStream(rec, "file", interval_s=interval)
    for k0, k1 in ((0, 100), (100, 160), (160, 300)):
        live.send(
            dataclasses.replace(
                run,
                time=run.time[k0:k1],
                series={k: v[k0:k1] for k, v in run.series.items()},
                theta=run.theta[k0:k1],
                alpha=run.alpha[k0:k1],
                sample_offset=k0,
            )
        )
    assert live.close() is None
    file = write_recording(tmp_path / "file.rrd", [run])
    assert read_recording_summary(tmp_path / "live.rrd") == read_recording_summary(file)
    for key in ("sliding/sigma", "sliding/sigma_star", "tracking/y"):
        np.testing.assert_array_equal(read_scalars(tmp_path / "live.rrd", key)[1], read_scalars(file, key)[1])
