"""The closed-loop testbed: scenario configuration, assembly and runs (Sec. 6 setting).

:mod:`udesmc.testbed.config` maps TOML files and ``--set key=value`` onto
frozen dataclasses, with the limits that span fields and the safe reading of
TOML files in :mod:`udesmc.testbed.checks`; :mod:`udesmc.testbed.scenario`
builds the plant, sensors, controller and signals from a config and runs them;
:mod:`udesmc.testbed.run` is ``udesmc run``.
"""

__all__: list[str] = []
