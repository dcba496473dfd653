"""Scale: batched Monte Carlo over the uncertainty set and parameter sweeps on an executor.

The Monte Carlo is :mod:`udesmc.scale.montecarlo`, the sweeps :mod:`udesmc.scale.sweep`, and the
executors :mod:`udesmc.scale.executors` (a local process pool or a Dask cluster).
"""

__all__: list[str] = []
