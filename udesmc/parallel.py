"""Map a function over work items in worker processes, or in this process when that is cheaper.

Worker processes (of :func:`map_or_serial` and of ``udesmc sweep``'s pool) inherit the
process settings of :mod:`udesmc.runtime` (:func:`new_pool` makes them first) and start
with :func:`worker_init`: they make those settings too (for a worker started otherwise),
leave SIGINT to the main process (Ctrl-C reaches the whole process group; the main
process alone reports it, in one line) and die with it, even when it is killed by
SIGKILL (Linux's ``PR_SET_PDEATHSIG``). :func:`terminate` stops a
pool's workers at once instead of waiting for their running tasks.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

from udesmc import runtime

__all__ = ["map_or_serial", "new_pool", "terminate", "worker_init"]

#: prctl option: the signal this process gets when the thread that created it exits (linux/prctl.h)
PR_SET_PDEATHSIG = 1
#: seconds terminate() waits for a worker after SIGTERM before SIGKILL
TERMINATE_GRACE_S = 5.0


def worker_init(parent_pid: int | None = None) -> None:
    """Set up a worker process: SIGINT ignored, SIGTERM the default (exit), killed when the parent dies.

    ``parent_pid``: the creating process; if it is already gone (it died before the
    parent-death signal was set), the worker exits at once.
    """
    runtime.set_process_environment()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):  # no libc prctl: the pool's own broken-pipe checks remain
            pass
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)


def new_pool(workers: int) -> ProcessPoolExecutor:
    """Make a ``ProcessPoolExecutor`` of ``workers`` processes started with :func:`worker_init`.

    The settings of :mod:`udesmc.runtime` are made in this process first, so that a worker
    started by spawning inherits them before it imports numpy.
    """
    runtime.set_process_environment()
    return ProcessPoolExecutor(max_workers=workers, initializer=worker_init, initargs=(os.getpid(),))


def terminate(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: queued items are cancelled and the workers are ended (SIGTERM, then SIGKILL)."""
    stop = getattr(pool, "terminate_workers", None)  # Python >= 3.14
    if stop is not None:
        stop()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())  # the pool's workers (no public API before 3.14)
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(TERMINATE_GRACE_S)
        if p.is_alive():
            p.kill()
            p.join()


def map_or_serial(fn: Callable, items: Iterable, workers: int, progress: Callable[[float], None] | None = None) -> list:
    """``[fn(item) for item in items]``, in that order, on ``workers`` processes.

    With ``workers <= 1`` or a single item the calls run in this process (no
    pool start-up, and exceptions keep their plain tracebacks). ``fn`` and the
    items must be picklable when a pool is used. Items are submitted in the
    order given, so a caller that sorts the slowest first balances the workers.
    An exception or an interruption stops the other workers at once.
    ``progress`` is called with the fraction of results received, in order.
    """
    items = list(items)
    out = []

    def collect(results):
        for r in results:
            out.append(r)
            if progress is not None:
                progress(len(out) / len(items))
        return out

    if workers > 1 and len(items) > 1:
        pool = new_pool(min(workers, len(items)))
        try:
            collect(pool.map(fn, items))
        except BaseException:
            terminate(pool)
            raise
        pool.shutdown(wait=True)
        return out
    return collect(fn(item) for item in items)
