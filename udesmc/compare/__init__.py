"""``udesmc compare``: every controller side by side on the paper scenario and the real rig's sensor chain.

:mod:`udesmc.compare.runner` runs the grid of ``experiments/compare.toml``,
:mod:`udesmc.compare.report` writes the report, :mod:`udesmc.compare.linear`
computes the sampled linear loop's eigenvalues through the sensor filter.
"""

__all__: list[str] = []
