"""The process settings a command or a worker process makes before it loads numpy or numba.

Importing :mod:`udesmc` changes nothing in the process. The ``udesmc`` command
(:func:`udesmc.cli.main`), the worker processes of :mod:`udesmc.parallel` and of
``udesmc sweep``, and the test session call :func:`set_process_environment` first;
a library user who wants the same settings calls it before importing numpy (or
sets the variables in the shell). A value already set by the user always wins.

The reasons for each value: ``docs/assumptions.md``, [perf].
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

__all__ = ["PROCESS_ENVIRONMENT", "set_process_environment"]

#: variable -> value the commands use, unless the user has set the variable
PROCESS_ENVIRONMENT = {
    # The testbed's matrix products are tiny; multi-threaded OpenBLAS spends milliseconds waking its
    # threads for each on a loaded machine (a 5x5 expm: 8 ms against 0.013 ms on one thread). OpenBLAS
    # reads the variable when numpy loads it, so it must be set before numpy is imported.
    "OPENBLAS_NUM_THREADS": "1",
    # numba's LLVM level for the compiled loop (udesmc/jit.py, OPT_LEVEL): -O1 compiles in 18 s, not 25 s,
    # and runs as fast; numba reads it when it is imported.
    "NUMBA_OPT": "1",
}


def set_process_environment(environ: MutableMapping[str, str] | None = None) -> dict[str, str]:
    """Set every variable of :data:`PROCESS_ENVIRONMENT` that is not set yet.

    Parameters
    ----------
    environ : mutable mapping, optional
        The environment to change (default ``os.environ``).

    Returns
    -------
    dict
        The variables this call set (empty when the user had set all of them).
    """
    env = os.environ if environ is None else environ
    done = {}
    for name, value in PROCESS_ENVIRONMENT.items():
        if name not in env:
            env[name] = value
            done[name] = value
    return done
