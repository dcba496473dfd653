"""Whole runs into ``.rrd`` bytes in memory (:func:`encode_recording`), and into a file (:func:`write_recording`).

Rerun's file writer never writes to a disk here. Given a file on a full disk, its writer thread
fails and the flush then blocks the calling thread in native code, where neither a signal nor a
timeout reaches it. Instead the writer (``RecordingStream.save``, which encodes the chunks on
its own thread while they are logged) writes into a pipe whose other end a helper thread of
ours reads into memory (:class:`_PipeSink`): a pipe that is always drained never blocks, and
the flush is waited for in slices with a deadline (:func:`udesmc.files.finish_within`), so
SIGINT and SIGTERM are handled at once. (:class:`rerun.BinaryStream` gives the same bytes but
encodes only when it is read, after the logging: 20-30 % more time than the pipelined writer.)
The bytes are then written by the caller (:class:`udesmc.reports.ReportWriter`, with the
command's other files) or by :func:`write_recording`, both through :func:`udesmc.files.write_new`.
"""

from __future__ import annotations

import os
import pathlib
import threading
import uuid
from collections.abc import Sequence

from udesmc import files
from udesmc.errors import OutputError
from udesmc.recording.blueprint import build_blueprint
from udesmc.recording.runs import CheckedRun, RunRecording, check_runs
from udesmc.recording.stream import RunLogger, new_stream

__all__ = ["ENCODE_DEADLINE_S", "ENCODE_S_PER_VALUE", "encode_recording", "write_recording"]

#: encoding a recording into memory may take this long (s), plus ENCODE_S_PER_VALUE per recorded sample
#: (measured: 0.02 s for the default run's 3.4 MB after the logging, 0.25 s for 30 MB at every sample, on the
#: loaded 2-core machine)
ENCODE_DEADLINE_S = 4.0
#: s per recorded sample: 2 us, more than 10 times the measured 0.14 us, so that only a stuck encoder reaches it
ENCODE_S_PER_VALUE = 2e-6
#: bytes per read of the pipe
_READ_BYTES = 1 << 20


class _PipeSink:
    """A pipe whose write end Rerun's file writer gets (by path) and whose read end a thread drains into memory.

    The thread reads until end of file (Rerun closes its end at ``disconnect``, or when the stream
    is dropped) and never stops before: should it fail to keep the data (memory), it goes on
    reading and drops them, so that the writer is never blocked by a full pipe.
    """

    def __init__(self) -> None:
        self._read_fd, self._write_fd = os.pipe()
        self.path = f"/proc/self/fd/{self._write_fd}" if os.path.isdir("/proc/self/fd") else f"/dev/fd/{self._write_fd}"
        self._chunks: list[bytes] = []
        self._failed: BaseException | None = None
        self._ended = threading.Event()
        threading.Thread(target=self._drain, name="udesmc rrd pipe", daemon=True).start()

    def _drain(self) -> None:
        try:
            while True:
                chunk = os.read(self._read_fd, _READ_BYTES)
                if not chunk:
                    break
                if self._failed is None:
                    try:
                        self._chunks.append(chunk)
                    except MemoryError as exc:  # keep draining: the writer must never block
                        self._failed, self._chunks = exc, []
        except OSError as exc:
            self._failed = exc
        finally:
            os.close(self._read_fd)
            self._ended.set()

    def writer_opened(self) -> None:
        """Close this process's copy of the write end (Rerun's writer holds its own)."""
        os.close(self._write_fd)

    def data(self, deadline_s: float, name) -> bytes:
        """Everything Rerun wrote, once it has closed the pipe (within ``deadline_s``), or OutputError."""
        files.finish_within(self._ended.wait, deadline_s, name, "encoding the recording")
        if self._failed is not None:
            raise OutputError(name, f"the recording could not be kept in memory ({type(self._failed).__name__})")
        return b"".join(self._chunks)


def _logged_values(checked: Sequence[CheckedRun]) -> int:
    """How many samples the recording holds (time series and scene): what its encoding costs."""
    total = 0
    for run in checked:
        n = run.time.size
        total += len(run.series) * -(-n // run.run.series_stride)
        if run.theta is not None:
            total += 8 * -(-n // run.run.scene_stride)  # two rotations and the spring strips per scene row
    return total


def encode_recording(
    runs: Sequence[RunRecording], *, application_id: str = "udesmc", name: str = "the recording"
) -> bytes:
    """Encode one or more runs with the default blueprint into ``.rrd`` bytes in memory.

    A new :class:`rerun.RecordingStream` writes into memory through a pipe (module docstring);
    the blueprint and each run go in through :class:`RunLogger` as one block, and the stream is
    flushed and closed in a helper thread while this thread waits in short slices
    (:func:`udesmc.files.finish_within`), so SIGINT and SIGTERM are handled at once, and an
    encoding that has not finished after
    :data:`ENCODE_DEADLINE_S` + :data:`ENCODE_S_PER_VALUE` per recorded sample is an
    :class:`~udesmc.errors.OutputError` naming ``name``. The bytes are the caller's to write
    (:class:`udesmc.reports.ReportWriter`, or :func:`write_recording`).

    Parameters
    ----------
    runs : sequence of RunRecording
        One run is logged at the root; several side by side under :func:`entity_prefix`
        of their names, each in a tab of the same layout.
    application_id : str
        Rerun application id (the viewer keys blueprints by it).
    name : str
        The file the bytes are for, named in an error message.

    Raises
    ------
    ConfigError
        On an invalid run (mismatched lengths, non-finite or non-increasing time, empty run,
        no runs, duplicate names, bad series keys, strides or gain).
    RuntimeError
        If Rerun is disabled in this process (e.g. ``RERUN=off``).
    OutputError
        If the encoding does not finish in time.
    """
    checked = check_runs(runs)
    rec = new_stream(application_id)
    sink = _PipeSink()
    try:
        rec.save(sink.path)  # before anything is logged
    finally:
        sink.writer_opened()
    loggers = [RunLogger(rec, run) for run in checked]
    hidden = {run.name: lg.decide_hidden(run.series) for run, lg in zip(checked, loggers, strict=True)}
    # the samples first: Rerun encodes them in its own thread while this one logs the static parts and
    # the blueprint (the order of a recording's messages does not change what the viewer shows)
    for run, lg in zip(checked, loggers, strict=True):
        lg.send(run.run.sample_offset, run.time, run.series, run.theta, run.alpha)
    for lg in loggers:
        lg.start(lg.text())
    blueprint, _ = build_blueprint(
        checked, hidden, {run.name: lg.extra_series() for run, lg in zip(checked, loggers, strict=True)}
    )
    rec.send_blueprint(blueprint, make_active=True, make_default=True)
    rec.send_recording_name(", ".join(run.name for run in checked))
    deadline = ENCODE_DEADLINE_S + ENCODE_S_PER_VALUE * _logged_values(checked)

    def finish():
        rec.flush(timeout_sec=deadline)
        rec.disconnect()  # closes Rerun's end of the pipe: the footer is written, the reader sees the end

    files.finish_within(finish, deadline, name, "encoding the recording")
    data = sink.data(deadline, name)
    if not data:
        raise OutputError(name, "Rerun wrote an empty recording")
    return data


def write_recording(path, runs: Sequence[RunRecording], *, application_id: str = "udesmc") -> pathlib.Path:
    """Write one or more runs into a Rerun ``.rrd`` file, with the default blueprint.

    :func:`encode_recording` into memory, then the bytes to a hidden partial file next to
    ``path`` (:func:`udesmc.files.write_new`: a full disk, an I/O error or a stalled write is
    an :class:`~udesmc.errors.OutputError` naming ``path``) and a rename. On any failure the
    partial file is removed and ``path`` is left as it was. A command writes the bytes through
    its :class:`udesmc.reports.ReportWriter` instead, with its other files.

    Parameters
    ----------
    path : str or os.PathLike
        Target ``.rrd`` file; its folder is created if missing.
    runs : sequence of RunRecording
        As :func:`encode_recording`.
    application_id : str
        Rerun application id (the viewer keys blueprints by it).

    Returns
    -------
    pathlib.Path
        The written file.

    Raises
    ------
    ConfigError, RuntimeError, OutputError
        As :func:`encode_recording`; OutputError also when the file cannot be written.
    """
    target = pathlib.Path(path)
    data = encode_recording(runs, application_id=application_id, name=str(target))
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(target, exc) from None
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex[:12]}.partial")
    files.write_new(tmp, data, name=target)
    try:
        os.replace(tmp, target)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError):
            raise OutputError(target, exc) from None
        raise
    return target
