"""Plants simulated in Python (the MuJoCo rig lives in :mod:`udesmc.rig`)."""

from udesmc.plants.linear import UncertainLinearPlant

__all__ = ["UncertainLinearPlant"]
