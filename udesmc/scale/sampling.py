"""The sampling arguments of ``udesmc montecarlo`` and their checks, without the study's imports.

The command line checks ``--n``, ``--seed`` and ``--sampling`` with :func:`check_sampling` before
it imports :mod:`udesmc.scale.montecarlo` (scipy.stats, the simulation), so a bad value is refused
at once; :func:`udesmc.scale.montecarlo.sample_factors` makes the same checks.
"""

from __future__ import annotations

import numpy as np

from udesmc import errors

__all__ = ["MAX_PLANTS", "SAMPLINGS", "check_sampling"]

#: the ways plants are drawn: a seeded Latin hypercube or plain uniform sampling
SAMPLINGS = ("lhs", "random")
#: most plants of one study (--n): montecarlo.json keeps every plant's factors and metrics (about 1 kB each)
MAX_PLANTS = 100_000


def check_sampling(n, seed, sampling: str) -> None:
    """Refuse a bad ``--n`` (an integer 1 <= n <= MAX_PLANTS), ``--seed`` (an integer >= 0) or ``--sampling``."""
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise errors.ConfigError(f"--seed = {seed!r} is not allowed; allowed: an integer >= 0")
    errors.integer("--n", n, 1, MAX_PLANTS)
    errors.choice("sampling", sampling, SAMPLINGS)
