"""Simulation loops: observe -> control -> actuate -> step the plant.

:mod:`udesmc.simulation.linear` runs the controllers on the analytic plants;
the MuJoCo loop of the rig builds on the same :class:`Trajectory`.
"""

from udesmc.simulation.trajectory import Trajectory
from udesmc.simulation.linear import simulate_linear

__all__ = ["Trajectory", "simulate_linear"]
