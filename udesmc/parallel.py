"""Map a function over work items in worker processes, or in this process when that is cheaper."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor

__all__ = ["map_or_serial"]


def map_or_serial(fn: Callable, items: Iterable, workers: int,
                  progress: Callable[[float], None] | None = None) -> list:
    """``[fn(item) for item in items]``, in that order, on ``workers`` processes.

    With ``workers <= 1`` or a single item the calls run in this process (no
    pool start-up, and exceptions keep their plain tracebacks). ``fn`` and the
    items must be picklable when a pool is used. Items are submitted in the
    order given, so a caller that sorts the slowest first balances the workers.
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
        with ProcessPoolExecutor(max_workers=min(workers, len(items))) as pool:
            return collect(pool.map(fn, items))
    return collect(fn(item) for item in items)
