"""The closed loop's per-sample body compiled as one block (numba), for runs whose every part has a kernel.

:func:`udesmc.simulation.loop.closed_loop` runs a block of samples either
through the components' Python methods (``plant.state``, ``sensors.measure``,
``controller.step``, ...) or, when numba is installed (:mod:`udesmc.jit`) and
every component provides a kernel, through :func:`run_block` compiled. A
component provides a kernel with two methods:

* ``kernel()``: its kernel state (a :func:`udesmc.jit.state` namedtuple whose
  arrays the component's own methods use), or None (this run cannot be
  compiled: e.g. a bound function rho(x, t), MuJoCo's rollout stepping);
* ``kernel_inputs(times)``: what its per-sample kernel needs from Python for
  the samples ``times`` of a block (sensor noise drawn from its generator,
  reference values, the modified surface's decay), computed with the same
  numpy calls as its Python method makes per sample (plants have none).

The roles the kernel states provide: plant ``read(st, out)`` and
``advance(st, u, disturbance)``; sensors ``measure(st, x, noise) -> y``;
reference model ``model_step(st, r, z_out, r_out)``; controller
``control(st, t, y, decay, r, u_out, signals_out)``. Everything else of the
loop (allocation, the disturbance, the divergence check, the trajectory) stays
in :func:`~udesmc.simulation.loop.closed_loop`.
"""

from __future__ import annotations

import warnings

import numpy as np

from udesmc import jit
from udesmc.sensors import NoSensors

__all__ = ["CompiledBody", "NoModel", "advance", "control", "measure", "model_step", "read", "run_block"]

read = jit.role("read", 1)
advance = jit.role("advance", 2)
measure = jit.role("measure", 2)
model_step = jit.role("model_step", 3)
control = jit.role("control", 6)


@jit.kernel
def _no_model(st, r, z_out, r_out):
    pass


#: the kernel state of "no reference model"
NoModel = jit.state("NoModel", "none", model_step=_no_model)


def run_block(
    k0, k1, samples, h, plant, sensors, model, ctrl, xb, ub, zb, rb, sb, pending, dq, noise, mref, decay, cref
):
    """Samples k0 .. k1 - 1 of the loop (the module docstring), written into the block buffers
    xb (B, N, n), ub (B, N), zb (B, N, nm), rb (B, N), sb (B, S, N); ``pending`` is the delay ring.
    """
    ring = pending.shape[0]
    for k in range(k0, k1):
        j = k - k0
        x = xb[j]
        read(plant, x)
        y = measure(sensors, x, noise[j])
        model_step(model, mref[j], zb[j], rb[j])
        control(ctrl, k * h, y, decay[j], cref[j], ub[j], sb[j])
        if k + 1 == samples:
            break
        u = ub[j]
        if ring > 1:
            pending[k % ring] = u
            u = pending[(k + 1) % ring]
        advance(plant, u, dq[j])


class CompiledBody:
    """The compiled per-sample body of one run, or None from :meth:`of` when some part has no kernel."""

    def __init__(self, parts, states, n_signals):
        self.plant, self.sensors, self.model, self.controller = parts
        self.states = states
        self.n_signals = n_signals
        self.fn = jit.compile(run_block)
        self.warm = False
        self._claim = jit.WAIT  # claim() sets how the first call takes the compile lock

    @classmethod
    def of(cls, plant, sensors, reference_model, controller, signal_names):
        """The compiled body for these parts (None: numba missing or switched off, or a part without a kernel)."""
        if not jit.available():
            return None
        parts = (plant, sensors, reference_model, controller)
        if any(p is not None and not callable(getattr(p, "kernel", None)) for p in parts):
            return None
        if plant is None or controller is None or signal_names is None:
            return None
        states = [p.kernel() if p is not None else None for p in parts]
        if (
            states[0] is None
            or states[3] is None
            or (sensors is not None and states[1] is None)
            or (reference_model is not None and states[2] is None)
        ):
            return None
        states[1] = states[1] if sensors is not None else NoSensors(None)
        states[2] = states[2] if reference_model is not None else NoModel(None)
        return cls(parts, tuple(states), len(signal_names))

    def claim(self):
        """This body, ready for its run, or None for the numpy path: at a process's first compiled run
        the compile lock is taken now, and while another process compiles into the cache the run
        takes the numpy path (the same numbers) instead of waiting for it (:func:`udesmc.jit.claim_first_use`).
        """
        self._claim = jit.claim_first_use()
        return self if self._claim is not None else None

    def run(self, k0, k1, samples, h, tk, xb, ub, zb, rb, sb, pending, dq):
        """Run samples k0 .. k1 - 1 (times ``tk``) into the block buffers."""
        B, N = len(tk), xb.shape[1]
        noise = self.sensors.kernel_inputs(tk) if self.sensors is not None else np.zeros((B, 0, N, 2))
        mref = self.model.kernel_inputs(tk) if self.model is not None else np.zeros((B, N))
        decay, cref = self.controller.kernel_inputs(tk)
        args = (
            k0,
            k1,
            samples,
            h,
            *self.states,
            xb,
            ub,
            zb,
            rb,
            sb,
            pending,
            dq,
            np.ascontiguousarray(noise),
            mref,
            np.ascontiguousarray(decay),
            cref,
        )
        if self.warm:
            self.fn(*args)
            return
        claim, self._claim = self._claim, jit.WAIT
        try:
            with warnings.catch_warnings():  # numba's notes while it compiles (or loads) the block
                warnings.simplefilter("ignore")
                if claim is jit.WAIT:
                    with jit.first_use():
                        self.fn(*args)
                else:  # the lock taken in claim()
                    self.fn(*args)
        finally:
            if claim is not jit.WAIT:
                claim.close()
        jit.mark_loaded()
        self.warm = True
