"""A PD law on the servo angle with link-rate damping, written as a user would (udesmc.control.protocol)."""

import numpy as np


class PD:
    """u = kp (r - theta) - kd theta' + ka alpha' (gains from [controller.options])."""

    def __init__(self, ctx):
        self.sample_time = ctx.sample_time  # run at the controller rate of the scenario
        self.reference = ctx.reference  # r(t), (N,) rad
        self.kp = float(ctx.options.get("kp", 4.74))  # V/rad: Quanser's PD gain for this rig
        self.kd = float(ctx.options.get("kd", 0.213))  # V s/rad: kp times Quanser's c = 0.045 s
        self.ka = float(ctx.options.get("ka", 0.2))  # V s/rad on alpha': damps the link mode
        self.signals = {}

    def reset(self):
        """Start a new run: nothing to reset (the PD law has no internal state)."""

    def step(self, t, y):
        """Return the voltage (N,) at time ``t`` from the measurement ``y`` (N, 4)."""
        theta, theta_dot, alpha_dot = y[:, 0], y[:, 2], y[:, 3]
        error = self.reference(t) - theta
        self.signals = {"error": np.array(error)}
        return self.kp * error - self.kd * theta_dot + self.ka * alpha_dot
