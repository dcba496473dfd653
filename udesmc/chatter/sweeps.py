"""Baselines whose tuning knob is a controller option, with one value per run so a sweep runs in lockstep.

The testbed batches configs that differ only in per-run values (k, tau, eps, rho, ...);
``controller.options`` must be equal within a batch. The LQR's weight R and super-twisting's
bound L are options, so a sweep over them would be one run per value. These subclasses read
one value per run from a list option instead, and are otherwise the built-in classes:

``LQRSweep``
    :class:`udesmc.control.lqr.LQR` with ``options.R_per_run`` (N numbers > 0): run i uses
    K_i from R_i (and the shared ``Q``).
``SuperTwistingSweep``
    :class:`udesmc.control.super_twisting.SuperTwisting` with ``options.L_per_run``: run i uses
    (k1, k2) = (1.5 sqrt(L_i), 1.1 L_i).

Each run of a batch equals the built-in class run alone with the scalar option
(``tests/chatter/test_chatter_fronts.py``). The trade-off fronts use them by the names
``"udesmc.chatter.sweeps:LQRSweep"`` and ``"udesmc.chatter.sweeps:SuperTwistingSweep"``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from udesmc import errors
from udesmc.control.lqr import LQR, _weights, lqr_gain
from udesmc.control.protocol import ControllerContext
from udesmc.control.super_twisting import SuperTwisting, gains_from_bound

__all__ = ["LQRSweep", "SuperTwistingSweep", "SWEEPS"]

#: built-in law -> (sweep class spec, the option it sweeps)
SWEEPS = {
    "lqr": ("udesmc.chatter.sweeps:LQRSweep", "R"),
    "super_twisting": ("udesmc.chatter.sweeps:SuperTwistingSweep", "L"),
}


def _per_run(ctx: ControllerContext, key: str) -> tuple[ControllerContext, np.ndarray]:
    opts = dict(ctx.options or {})
    name = f"{key}_per_run"
    if name not in opts:
        raise errors.ConfigError(f"controller.options.{name} is missing; allowed: {ctx.batch} numbers > 0")
    values = np.atleast_1d(np.asarray(opts.pop(name), dtype=float))
    if values.shape != (ctx.batch,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
        raise errors.ConfigError(
            f"controller.options.{name} = {values.tolist()!r} is not allowed; allowed: "
            f"{ctx.batch} numbers > 0 (one per run)"
        )
    return dataclasses.replace(ctx, options=opts), values


class LQRSweep(LQR):
    """The LQR with one R per run (``options.R_per_run``); ``K`` has shape (N, n)."""

    def __init__(self, ctx: ControllerContext):
        ctx, R = _per_run(ctx, "R")
        super().__init__(ctx)
        Q, _ = _weights(dict(ctx.options), np.asarray(ctx.A).shape[0])
        self.K = np.array([lqr_gain(ctx.A, ctx.B, Q, r)[0] for r in R])
        self.P = None
        self._K1 = self.K[:, 0].copy()

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Return u = -K_i (y_i - [r, 0, 0, 0]) of every run i, with its own gain row K_i."""
        r = self.reference(t)
        u = -np.einsum("ij,ij->i", y, self.K)
        u += self._K1 * r
        self.signals = {"theta_ref": np.array(r, dtype=float)}
        return u


class SuperTwistingSweep(SuperTwisting):
    """Super-twisting with one bound L per run (``options.L_per_run``); k1, k2 have shape (N,)."""

    def __init__(self, ctx: ControllerContext):
        ctx, L = _per_run(ctx, "L")
        super().__init__(ctx)
        gains = np.array([gains_from_bound(x) for x in L])
        self.L, self.k1, self.k2 = L, gains[:, 0], gains[:, 1]
