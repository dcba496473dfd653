"""The rig: parameters, the paper's analytic model, and the MuJoCo model builder.

Only this subpackage (and the simulation layer) imports mujoco; nothing here imports rerun.
"""

from udesmc.rig.parameters import RigParameters, disturbance_torque_per_volt

__all__ = ["RigParameters", "disturbance_torque_per_volt"]
