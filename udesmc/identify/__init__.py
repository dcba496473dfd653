"""Identification: calibrate the rig model of a config to a measured record (``udesmc identify``).

:mod:`~udesmc.identify.data` reads and checks a record, :mod:`~udesmc.identify.windows` cuts
it into multiple-shooting windows, :mod:`~udesmc.identify.replay` replays the measured voltage
through the MuJoCo rig on ``mujoco.sysid``, :mod:`~udesmc.identify.fit` fits and computes the
intervals, :mod:`~udesmc.identify.report` writes the files (``identify.rrd`` through
:mod:`~udesmc.identify.rrd`), :mod:`~udesmc.identify.runner` is the command,
:mod:`~udesmc.identify.demo` makes the synthetic lab record of ``--demo``. See
``docs/identification.md``.
"""

__all__ = []
