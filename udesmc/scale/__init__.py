"""Scale: batched Monte Carlo over the uncertainty set (:mod:`udesmc.scale.montecarlo`) and parameter
sweeps (:mod:`udesmc.scale.sweep`) on an executor (:mod:`udesmc.scale.executors`: a local process
pool or a Dask cluster).
"""

__all__: list[str] = []
