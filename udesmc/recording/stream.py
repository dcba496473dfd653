"""Logging runs into Rerun: to an ``.rrd`` file at the end of a run, or live to a viewer.

:class:`RunLogger` is the one place that turns a run's arrays into Rerun calls: once the
static parts (series styles, the branch's state labels, the rig's geometry, the limit
lines, the description), then any number of blocks of samples, each series in one
column on the ``sim_time`` timeline (:class:`rerun.Scalars`), all of a block in one
Arrow record batch (:mod:`udesmc.recording.columns`), the branch as
:class:`rerun.StateChange` at its transitions, the scene as rotations
(:class:`rerun.Transform3D`) and spring strips in a second batch. Samples are taken every
``series_stride``-th / ``scene_stride``-th sample counted from sample 0, not filtered.

:mod:`udesmc.recording.rrd` logs whole runs through its own :class:`rerun.RecordingStream`
(never the global one, :func:`new_stream`) into memory with :class:`RunLogger`.
:class:`LiveStream` sends blocks of one run to a viewer as they are simulated.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from time import perf_counter as _now

import numpy as np
import pyarrow as pa

from udesmc.errors import ConfigError
from udesmc.recording import columns
from udesmc.recording.blueprint import TIMELINE, build_blueprint
from udesmc.recording.catalog import SERIES, STATES, series_label
from udesmc.recording.describe import describe_run
from udesmc.recording.runs import CheckedRun, RunRecording, check_block, check_runs, kept_rows
from udesmc.recording.scene import log_static_scene, send_scene
from udesmc.recording.viewer import DEFAULT_VIEWER_URL, ViewerUnavailable, reachable, start_viewer

__all__ = ["RunLogger", "new_stream", "LiveStream", "ViewerUnavailable", "DEFAULT_VIEWER_URL"]

_FLUSH_TIMEOUT_S = 10.0
#: a live stream sends what the loop has simulated at most this often (wall time), s
DEFAULT_INTERVAL_S = 0.2

LIMIT_KEYS = ("control/limit_upper", "control/limit_lower")


class RunLogger:
    """Logs one checked run into a recording stream: :meth:`start`, :meth:`send`, :meth:`describe`.

    Series whose catalog entry has ``hidden_if_equal_to`` are left out while they equal
    that series; the first block decides, and a later block that differs brings the
    series in with its history (equal to the other series' values sent so far).
    """

    def __init__(self, rec, run: CheckedRun, *, live: bool = False):
        self.rec, self.run, self.live = rec, run, live
        r = run.run
        self.keys = list(run.series)
        self.limit = r.voltage_limit if (r.voltage_limit and "control/voltage" in run.series) else None
        self.hidden: set[str] = set()
        self._history: dict[str, list] = {}  # reference key -> [(time, values)] sent while a twin is hidden
        self._state: dict[str, str | None] = {}
        self.unhidden = False  # a hidden series came in after the start (the blueprint changed)

    # ------------------------------------------------------------------ static
    def extra_series(self) -> dict[str, np.ndarray]:
        """Return the limit lines the logger adds: key -> the two values at t = 0 and t_end."""
        if self.limit is None:
            return {}
        return {LIMIT_KEYS[0]: np.full(2, self.limit), LIMIT_KEYS[1]: np.full(2, -self.limit)}

    def decide_hidden(self, series: Mapping[str, np.ndarray]) -> set[str]:
        """Keys to leave out, judged on ``series`` (the whole run, or the first block)."""
        self.hidden = {
            k
            for k in self.keys
            if k in SERIES
            and (twin := SERIES[k].hidden_if_equal_to) is not None
            and twin in series
            and np.array_equal(series[k], series[twin])
        }
        return self.hidden

    def _style(self, key: str) -> None:
        if key in STATES:
            self.rec.log(self.run.path(key), _state_style(key), static=True)
            return
        spec = SERIES.get(key)
        self.rec.log(
            self.run.path(key),
            _series_style(
                spec.color if spec else (23, 190, 207),
                series_label(key, self.run.run.units),
                spec.width if spec else 1.5,
                spec.step if spec else False,
            ),
            static=True,
        )

    def start(self, text: str) -> None:
        """Log the static parts: styles, the limit lines, the scene's geometry, the description."""
        for key in self.keys:
            if key not in self.hidden:
                self._style(key)
        extra = self.extra_series()
        for key in extra:
            self._style(key)
        if extra:  # the limit lines, both in one batch
            self.rec.send_record_batch(
                columns.batch(
                    [columns.time_field(TIMELINE)] + [columns.scalar_field(self.run.path(k)) for k in extra],
                    [columns.time_array(np.array([0.0, self.run.t_end]))] + [pa.array(v) for v in extra.values()],
                )
            )
        if self.run.theta is not None:
            log_static_scene(self.rec, self.run.path("rig"), self.run.run.geometry)
        self.describe(text)

    def describe(self, text: str) -> None:
        """(Re)log the run's description (static: the latest text wins)."""
        import rerun as rr

        self.rec.log(self.run.path("about"), rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)

    # ------------------------------------------------------------------ blocks
    def send(self, offset: int, time: np.ndarray, series: Mapping[str, np.ndarray], theta, alpha) -> None:
        """Send one block of samples (sample indices offset .. offset + len(time) - 1)."""
        r = self.run.run
        n = time.size
        rows = kept_rows(offset, n, r.series_stride)
        t = time[rows]
        if t.size:
            fields, arrays = [columns.time_field(TIMELINE)], [columns.time_array(t)]
            for key in self.keys:
                values = series[key][rows]
                if key in self.hidden:
                    twin = _twin(key)
                    if np.array_equal(values, series[twin][rows]):
                        continue
                    self._unhide(key, twin)
                if key in STATES:
                    self._send_states(key, t, values)
                    continue
                fields.append(columns.scalar_field(self.run.path(key)))
                arrays.append(pa.array(values))
            if len(fields) > 1:  # every scalar series of the block in one call
                self.rec.send_record_batch(columns.batch(fields, arrays))
            for key, past in self._history.items():  # after the block: a twin unhidden in it sent its own rows
                past.append((t, series[key][rows]))
        if theta is not None and self.run.theta is not None:
            scene = kept_rows(offset, n, r.scene_stride)
            send_scene(
                self.rec,
                self.run.path("rig"),
                time[scene],
                theta[scene],
                alpha[scene],
                r.geometry,
                r.deflection_gain,
                TIMELINE,
            )

    def watch_history(self) -> None:
        """Keep what is sent of the series a hidden one may turn out to differ from (live streams)."""
        for key in self.hidden:
            self._history.setdefault(_twin(key), [])

    def _unhide(self, key: str, twin: str) -> None:
        import rerun as rr

        self.hidden.discard(key)
        self.unhidden = True
        self._style(key)
        past = (
            self._history.pop(twin, [])
            if not any(SERIES[k].hidden_if_equal_to == twin for k in self.hidden)
            else self._history.get(twin, [])
        )
        if past:
            t = np.concatenate([p[0] for p in past])
            v = np.concatenate([p[1] for p in past])
            self.rec.send_columns(
                self.run.path(key), indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Scalars.columns(scalars=v)
            )

    def _send_states(self, key: str, t: np.ndarray, values: np.ndarray) -> None:
        import rerun as rr

        codes = np.where(np.isfinite(values), np.rint(values), -1).astype(int)
        prev = self._state.get(key)
        change = np.ones(codes.size, dtype=bool)
        change[1:] = codes[1:] != codes[:-1]
        if prev is not None:
            change[0] = str(codes[0]) != prev
        if change.any():
            states = [str(c) if c >= 0 else "" for c in codes[change]]  # "" leaves a gap (NaN)
            self.rec.send_columns(
                self.run.path(key),
                indexes=[rr.TimeColumn(TIMELINE, duration=t[change])],
                columns=rr.StateChange.columns(state=states),
            )
        self._state[key] = str(codes[-1])

    def entities(self) -> list[tuple[str, str]]:
        """(key, entity path) of every series this logger records (hidden ones left out)."""
        keys = [k for k in self.keys if k not in self.hidden] + list(self.extra_series())
        return [(k, self.run.path(k)) for k in keys]

    def text(self, metrics: Mapping | None = None) -> str:
        """Return the run's description (:func:`describe_run`)."""
        r = self.run.run
        h = float(np.median(np.diff(self.run.time))) if self.run.time.size > 1 else 1.0
        return describe_run(
            r.name,
            sample_time=h,
            series_stride=r.series_stride,
            scene_stride=r.scene_stride if self.run.theta is not None else None,
            deflection_gain=r.deflection_gain,
            entities=self.entities(),
            config=r.config,
            metrics=metrics if metrics is not None else r.metrics,
            units=r.units,
            guide=r.guide,
            live=self.live and metrics is None,
        )


@lru_cache(maxsize=16)
def _state_style(key: str):
    """Return the :class:`rerun.StateConfiguration` of the state series ``key`` (its labelled values in STATES)."""
    import rerun as rr

    labels = STATES[key]
    values = list(labels)
    return rr.StateConfiguration(
        values=values, labels=[labels[v][0] for v in values], colors=[labels[v][1] for v in values]
    )


@lru_cache(maxsize=512)
def _series_style(color: tuple[int, int, int], name: str, width: float, step: bool):
    """Return the :class:`rerun.SeriesLines` of one series, built once per process for each style.

    The styles depend on the catalog only (not on a run's data): a process writing several
    recordings converts each into Arrow once (a conversion costs about as much as its logging).
    """
    import rerun as rr

    return rr.SeriesLines(
        colors=[color],
        names=[name],
        widths=[width],
        interpolation_mode=rr.components.InterpolationMode.StepAfter if step else None,
    )


def _twin(key: str) -> str:
    """Return the series that the series ``key``, hidden, duplicates (its ``hidden_if_equal_to``)."""
    twin = SERIES[key].hidden_if_equal_to
    assert twin is not None, f"{key} has no twin, so it is never hidden"
    return twin


def new_stream(application_id: str, recording_id=None):
    """Make a new :class:`rerun.RecordingStream` of its own (not the global or the thread's default one)."""
    import rerun as rr

    if not isinstance(application_id, str) or not application_id:
        raise ConfigError(f"application_id = {application_id!r} is not allowed; allowed: a non-empty string")
    rec = rr.RecordingStream(application_id, recording_id=recording_id, make_default=False, make_thread_default=False)
    if not rr.is_enabled(rec):  # what rec.is_enabled() calls (rerun binds the function as a method)
        raise RuntimeError("Rerun is disabled in this process (RERUN=off?); no recording written")
    return rec


class LiveStream:
    """Stream one run to a Rerun viewer block by block while it is simulated.

    Open it with :meth:`connect` (a viewer or ``rerun --serve-grpc`` listening at a URL)
    or :meth:`spawn` (start a local viewer, or join the one already running); both raise
    :class:`ViewerUnavailable` with a one-line message when nothing can be reached. The
    first :meth:`send` (a :class:`RunRecording` of the first block, ``t_end`` set to the
    run's length) sends the blueprint and the static parts; every later one hands over a
    block with its ``sample_offset``, and the blocks handed over are sent together every
    ``interval_s`` (default 0.2 s of wall time, at most five updates a second; 0 sends every
    block on its own: fewer, larger chunks cost the recorder less per sample).
    :meth:`close` sends what is left and the description with the metrics, flushes and
    disconnects; a viewer that went away meanwhile costs nothing but the stream.
    """

    def __init__(self, rec, url: str, interval_s: float = 0.0):
        self.rec, self.url = rec, url
        self.interval_s = float(interval_s)
        self.logger: RunLogger | None = None
        self._blueprint_runs: list[CheckedRun] | None = None
        self._queue: list[tuple] = []
        self._last = _now()

    @classmethod
    def connect(
        cls,
        url: str | None = None,
        *,
        application_id: str = "udesmc",
        timeout: float = 1.0,
        interval_s: float = DEFAULT_INTERVAL_S,
    ) -> LiveStream:
        """Join the viewer (or gRPC server) at ``url`` (default :data:`DEFAULT_VIEWER_URL`)."""
        url = url or DEFAULT_VIEWER_URL
        reachable(url, timeout)
        rec = new_stream(application_id)
        rec.connect_grpc(url)
        return cls(rec, url, interval_s)

    @classmethod
    def spawn(
        cls, *, port: int = 9876, application_id: str = "udesmc", interval_s: float = DEFAULT_INTERVAL_S
    ) -> LiveStream:
        """Join the viewer listening on ``port`` of this machine, or start one (:func:`start_viewer`)."""
        url = f"rerun+http://127.0.0.1:{port}/proxy"
        try:
            reachable(url, 0.5)
        except ViewerUnavailable:
            start_viewer(port)
        rec = new_stream(application_id)
        rec.connect_grpc(url)
        return cls(rec, url, interval_s)

    def send(self, block: RunRecording) -> None:
        """Queue one block of the run and send what is queued once ``interval_s`` has passed.

        The first block goes at once and also sets the stream up (blueprint, static parts);
        later ones are sent together when at least ``interval_s`` seconds (wall time) have
        passed since the last send, and the rest by :meth:`close`. Blocks must follow each
        other (each ``sample_offset`` the end of the one before).
        """
        if self.logger is None:
            (run,) = check_runs([block])
            self.logger = RunLogger(self.rec, run, live=True)
            self.logger.decide_hidden(run.series)
            self.logger.watch_history()
            self._blueprint_runs = [run]
            self._send_blueprint()
            self.rec.send_recording_name(run.name)
            self.logger.start(self.logger.text())
            self._send(block.sample_offset, run.time, run.series, run.theta, run.alpha)
            return
        self._queue.append(
            check_block(f"run {block.name!r}", block.time, block.series, block.theta, block.alpha)
            + (block.sample_offset,)
        )
        if _now() - self._last >= self.interval_s:
            self._flush_queue()

    def _flush_queue(self) -> None:
        if not self._queue:
            return
        q, self._queue = self._queue, []
        if len(q) == 1:
            time, series, theta, alpha, offset = q[0]
        else:
            time = np.concatenate([b[0] for b in q])
            series = {k: np.concatenate([b[1][k] for b in q]) for k in q[0][1]}
            theta = None if q[0][2] is None else np.concatenate([b[2] for b in q])
            alpha = None if q[0][3] is None else np.concatenate([b[3] for b in q])
            offset = q[0][4]
        self._send(offset, time, series, theta, alpha)

    def _send(self, offset, time, series, theta, alpha) -> None:
        assert self.logger is not None  # set up by the first send()
        self.logger.send(offset, time, series, theta, alpha)
        self._last = _now()
        if self.logger.unhidden:
            self.logger.unhidden = False
            self._send_blueprint()

    def _send_blueprint(self) -> None:
        lg = self.logger
        assert lg is not None and self._blueprint_runs is not None  # set up by the first send()
        blueprint, _ = build_blueprint(
            self._blueprint_runs, {lg.run.name: lg.hidden}, {lg.run.name: lg.extra_series()}, fixed_ranges=False
        )
        self.rec.send_blueprint(blueprint, make_active=True, make_default=True)

    def close(self, metrics: Mapping | None = None) -> str | None:
        """Send the final description, flush and disconnect; returns a warning line or None."""
        try:
            if self.logger is not None:
                self._flush_queue()
                self.logger.describe(self.logger.text(metrics or {}))
            self.rec.flush(timeout_sec=_FLUSH_TIMEOUT_S)
        except Exception as exc:  # the viewer went away: the file is what matters
            return f"the live stream to {self.url} ended early: {(str(exc).splitlines() or [''])[0]}"
        finally:
            self.rec.disconnect()
        return None
