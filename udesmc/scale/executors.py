"""The executors of ``udesmc sweep``: a local process pool or a Dask cluster, and their checks.

``local``: a :class:`concurrent.futures.ProcessPoolExecutor` whose workers start with
:func:`udesmc.parallel.worker_init` (SIGINT left to the main process, killed with it even
on SIGKILL) and are stopped at once when the sweep is interrupted or fails.

``dask``: ``distributed.Client.get_executor()`` on the scheduler at ``--scheduler`` (checked
first: a ``tcp://``, ``tls://``, ``ws://`` or ``wss://`` HOST:PORT that accepts a connection
within ``CONNECT_TIMEOUT_S``; Dask moves pickled data, and unpickling runs code, so connect
only to a scheduler you trust) or on a new ``LocalCluster`` on 127.0.0.1 without a
dashboard, whose worker processes ignore SIGINT and exit with this process (distributed
watches its parent). ``--workers`` is at most ``MAX_WORKERS_PER_CPU`` x the CPU count.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
from urllib.parse import urlsplit

from udesmc import errors, runtime
from udesmc.parallel import new_pool, terminate

__all__ = [
    "CONNECT_TIMEOUT_S",
    "EXECUTORS",
    "MAX_WORKERS_PER_CPU",
    "SCHEDULER_SCHEMES",
    "check_scheduler",
    "check_workers",
    "make_executor",
    "max_workers",
]

EXECUTORS = ("local", "dask")
#: --workers at most this many per CPU core (each worker is a process with its own MuJoCo models)
MAX_WORKERS_PER_CPU = 4
#: seconds a --scheduler has to answer
CONNECT_TIMEOUT_S = 5.0
#: schemes a --scheduler address may have (distributed's network transports)
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")


def max_workers() -> int:
    """Return the largest --workers: ``MAX_WORKERS_PER_CPU`` x the CPU count."""
    return MAX_WORKERS_PER_CPU * (os.cpu_count() or 1)


def check_scheduler(address: str) -> str:
    """Return ``address`` if it is a Dask scheduler address that accepts a connection in time.

    The address is ``scheme://HOST:PORT`` or ``HOST:PORT``, with a scheme in ``SCHEDULER_SCHEMES``,
    and must accept a connection within ``CONNECT_TIMEOUT_S``.
    """
    allowed = f"allowed: {' or '.join(s + '://HOST:PORT' for s in SCHEDULER_SCHEMES)} of a scheduler you trust"
    text = str(address).strip()
    parts = urlsplit(text if "://" in text else f"tcp://{text}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if (
        parts.scheme not in SCHEDULER_SCHEMES
        or not parts.hostname
        or port is None
        or parts.path not in ("", "/")
        or parts.query
        or parts.fragment
    ):
        raise errors.ConfigError(f"--scheduler = {address!r} is not allowed; {allowed}")
    try:
        with socket.create_connection((parts.hostname, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise errors.ConfigError(
            f"--scheduler = {address!r}: nothing answers there within {CONNECT_TIMEOUT_S:g} s ({reason}); {allowed}"
        ) from None
    return text


def check_workers(workers) -> int | None:
    """``--workers`` if it is None or an integer 1 <= n <= :func:`max_workers`."""
    if workers is None:
        return None
    cap = max_workers()
    if not isinstance(workers, int) or isinstance(workers, bool) or not 1 <= workers <= cap:
        raise errors.ConfigError(
            f"--workers = {workers!r} is not allowed; allowed: an integer 1 <= n <= {cap} "
            f"({MAX_WORKERS_PER_CPU} x the {os.cpu_count() or 1} CPU cores)"
        )
    return workers


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the block runs, then the previous handler again.

    A process spawned meanwhile starts with SIGINT ignored (an ignored signal stays ignored
    across exec, and Python then installs no KeyboardInterrupt handler), so a Ctrl-C to the
    process group reaches only this process. A SIGINT during the block itself is lost.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


@contextlib.contextmanager
def make_executor(kind: str = "local", workers: int | None = None, scheduler: str | None = None):
    """Open a ``concurrent.futures.Executor`` (context manager) of the given kind."""
    errors.choice("--executor", kind, EXECUTORS)
    check_workers(workers)
    if kind == "local":
        if scheduler is not None:
            raise errors.ConfigError(
                f"--scheduler = {scheduler!r} is not allowed with --executor local; allowed: "
                "--executor dask --scheduler ADDRESS, or no --scheduler"
            )
        pool = new_pool(workers or os.cpu_count() or 1)
        try:
            yield pool
        except BaseException:
            # interrupted or failed: stop the running points now (a rerun resumes them) and drop the queued ones
            terminate(pool)
            raise
        pool.shutdown(wait=True)
        return
    if scheduler is not None and workers is not None:
        raise errors.ConfigError(
            f"--workers = {workers!r} is not allowed with --scheduler (the cluster there has its "
            "own workers); allowed: one of them"
        )
    address = check_scheduler(scheduler) if scheduler is not None else None
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise errors.ConfigError("--executor = 'dask' needs the optional extra: pip install 'udesmc[dask]'") from None
    with contextlib.ExitStack() as stack:
        if address is not None:
            try:
                client = stack.enter_context(Client(address, timeout=CONNECT_TIMEOUT_S))
            except (OSError, TimeoutError, ValueError) as exc:
                raise errors.ConfigError(
                    f"--scheduler = {scheduler!r}: no Dask scheduler answered ({exc}); allowed: "
                    "the address of a running scheduler you trust"
                ) from None
        else:
            # no dashboard, and distributed's HTTP endpoint on a free loopback port, not 8787; the worker
            # processes start with SIGINT ignored: Ctrl-C reaches the whole process group, and only this
            # process reports it
            runtime.set_process_environment()  # inherited by the cluster's worker processes
            with _sigint_ignored():
                cluster = LocalCluster(
                    n_workers=workers or 1,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                    silence_logs=logging.CRITICAL,
                )  # its log lines (e.g. tasks cancelled by Ctrl-C) are not ours
            stack.enter_context(cluster)
            client = stack.enter_context(Client(cluster))
        yield client.get_executor()
