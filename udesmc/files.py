"""Writing output so that a fault ends the command: a full file system, an I/O error, a write that stalls.

Every file a command writes (the report members of :class:`udesmc.reports.ReportWriter`, the Rerun
recording's bytes) goes through :func:`write_new`. It creates the file, hands the bytes to a helper
thread that writes them in pieces of :data:`PIECE_BYTES`, and waits for it in slices of
:data:`SLICE_S` seconds, so that

- an ``OSError`` of the write or the close (``ENOSPC``: the file system is full, ``EDQUOT``,
  ``EIO``, ``EROFS``, ...) becomes one :class:`~udesmc.errors.OutputError` naming the file and the
  error (the command line: one line, exit code 5);
- a write that makes no progress for :data:`STALL_S` seconds (a file system that stopped
  answering) is an :class:`~udesmc.errors.OutputError` too: the calling thread gives up on it
  and the helper thread, stuck in the kernel, is left to finish or to end with the process;
- SIGINT and SIGTERM reach the main thread while it waits (a signal handler runs between two
  slices), also while the helper thread is blocked in the kernel.

In every one of these cases the file is removed again before the error propagates.
:func:`finish_within` runs other blocking work (Rerun's encoding of a recording into memory) the
same way, with a deadline.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from udesmc.errors import OutputError

__all__ = ["PIECE_BYTES", "SLICE_S", "STALL_S", "finish_within", "write_new"]

#: a write that makes no progress for this long (s) is a fault: the command stops with OutputError
STALL_S = 5.0
#: bytes handed to one ``os.write`` call (progress is measured between pieces)
PIECE_BYTES = 1 << 20
#: the waiting thread wakes up this often (s) to check progress and to let signal handlers run
SLICE_S = 0.05

T = TypeVar("T")


def _write_piece(fd: int, piece: memoryview) -> int:
    """One ``os.write`` (the seam the tests replace to make a write fail or stall)."""
    return os.write(fd, piece)


class _Job:
    """What the helper thread reports: bytes done so far, the exception it raised, whether it ended."""

    def __init__(self) -> None:
        self.done = 0
        self.error: BaseException | None = None
        self.result: Any = None  # what the job's function returned (finish_within: its T)
        self.ended = threading.Event()


def _wait(job: _Job, shown, stall_s: float | None, deadline_s: float | None, what: str) -> None:
    """Wait for ``job`` in slices; OutputError when it stalls for ``stall_s`` or runs past ``deadline_s``."""
    start = last_change = time.monotonic()
    last = job.done
    while not job.ended.wait(SLICE_S):
        now = time.monotonic()
        if job.done != last:
            last, last_change = job.done, now
        elif stall_s is not None and now - last_change > stall_s:
            raise OutputError(shown, f"{what} made no progress for {stall_s:g} s (the file system does not respond)")
        if deadline_s is not None and now - start > deadline_s:
            raise OutputError(shown, f"{what} did not finish within {deadline_s:g} s")


def write_new(path, data, *, name=None, stall_s: float | None = None) -> None:
    """Create ``path`` (which must not exist) with mode 0644 and write ``data`` into it.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create (``O_CREAT | O_EXCL``: an existing file is an error, never overwritten).
    data : bytes-like
        What to write.
    name : str or os.PathLike, optional
        The file named in an error message (default ``path``): a report member's name when
        ``path`` is its hidden partial file.
    stall_s : float, optional
        A write that makes no progress for this long is a fault (default :data:`STALL_S`, read
        when the call is made).

    Raises
    ------
    OutputError
        On an ``OSError`` while creating, writing or closing the file, or a stalled write;
        ``path`` is removed first. Any other exception of the waiting thread (an interruption)
        also removes ``path`` and propagates.
    """
    path = Path(path)
    shown = path if name is None else name
    stall_s = STALL_S if stall_s is None else stall_s
    view = memoryview(data).cast("B")
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
    except OSError as exc:
        raise OutputError(shown, exc) from None
    job = _Job()

    def work():
        try:
            while job.done < len(view):
                job.done += _write_piece(fd, view[job.done : job.done + PIECE_BYTES])
        except BaseException as exc:  # noqa: BLE001 - reported to the waiting thread
            job.error = exc
        finally:
            try:
                os.close(fd)
            except OSError as exc:  # a file system that reports a failed write only at the close
                job.error = job.error or exc
            job.ended.set()

    try:
        threading.Thread(target=work, name=f"udesmc write {path.name}", daemon=True).start()
        _wait(job, shown, stall_s, None, "the write")
        if job.error is not None:
            if isinstance(job.error, OSError):
                raise OutputError(shown, job.error) from None
            raise job.error
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(path)
        raise


def finish_within(fn: Callable[[], T], deadline_s: float, name, what: str) -> T:
    """``fn()`` run in a helper thread while the calling thread waits in slices (signals work).

    Raises
    ------
    OutputError
        Naming ``name``, when ``fn`` has not returned after ``deadline_s`` seconds (the helper
        thread is left to finish or to end with the process).
    BaseException
        What ``fn`` raised.
    """
    job = _Job()

    def work():
        try:
            job.result = fn()
        except BaseException as exc:  # noqa: BLE001 - re-raised in the waiting thread
            job.error = exc
        finally:
            job.ended.set()

    threading.Thread(target=work, name=f"udesmc {what}", daemon=True).start()
    _wait(job, name, None, deadline_s, what)
    if job.error is not None:
        raise job.error
    return job.result
