"""The UDE's integrator chain in sampled-data form.

Eq. (25) needs I1 = int sigma*; eq. (30) also needs I2 = int int sigma*. The
chain xi' = Ac xi + Bc sigma*, y = xi with Ac = [[0, 0], [1, 0]], Bc = [1, 0]
(order 2) or Ac = [0], Bc = [1] (order 1) is discretised at the controller's
sample time h with :func:`scipy.signal.cont2discrete`:

* ``"zoh"``: exact if sigma* is held constant over each sample (rectangle
  rule, I1[k+1] = I1[k] + h sigma*[k]); matches ``lsim(..., interp=False)``.
* ``"foh"``: exact if sigma* is linear between samples (trapezoid for I1,
  its exact double integral for I2); matches ``lsim(..., interp=True)``. It
  has a direct feedthrough: y[k] uses sigma*[k], which the controller has.
* ``"bilinear"`` (Tustin), ``"euler"``, ``"backward_diff"``: the classical
  rules, offered for comparison.
"""

from __future__ import annotations

from typing import Literal, cast

import numpy as np

from udesmc import errors

__all__ = ["RULES", "IntegratorChain"]

RULES = ("foh", "zoh", "bilinear", "euler", "backward_diff")
_ScipyMethod = Literal["foh", "zoh", "bilinear", "euler", "backward_diff"]  # the names of RULES in scipy.signal


class IntegratorChain:
    """Batched discrete integrator chain of order 1 or 2.

    Parameters
    ----------
    order : int
        1 (eq. 25) or 2 (eq. 30).
    sample_time : float
        h in seconds.
    rule : str
        One of ``RULES``.
    batch : int
        N, the number of independent chains.
    """

    def __init__(self, order: int, sample_time: float, rule: str, batch: int):
        if order not in (1, 2):
            raise errors.ConfigError(f"ude_order = {order!r} is not allowed; allowed: 1, 2")
        errors.positive("sample_time", sample_time)
        errors.choice("integrator_rule", rule, RULES)
        self.order, self.rule, self.h = order, rule, float(sample_time)
        if order == 1:
            ac, bc = np.zeros((1, 1)), np.ones((1, 1))
        else:
            ac, bc = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[1.0], [0.0]])
        from scipy import signal  # here: the configuration layer reads this package's option names, and
        # a command that stops at a bad setting should not pay scipy.signal's 0.5 s import

        # scipy's name of the rule: the same names (errors.choice above allowed only RULES)
        method = cast(_ScipyMethod, {"euler": "euler", "backward_diff": "backward_diff"}.get(rule, rule))
        ad, bd, cd, dd, _ = signal.cont2discrete((ac, bc, np.eye(order), np.zeros((order, 1))), self.h, method=method)
        self.ad, self.bd = np.asarray(ad), np.asarray(bd)[:, 0]
        self.cd, self.dd = np.asarray(cd), np.asarray(dd)[:, 0]
        self._cd_inv = np.linalg.inv(self.cd)
        self._unit_order1 = order == 1 and self.ad[0, 0] == 1.0
        self.state = np.zeros((batch, order))
        self._fresh = np.ones(batch, dtype=bool)
        self._any_fresh = True

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Restart the integrals (all elements, or where ``mask`` is True).

        The integrals are zero at the next sample seen by :meth:`output` or
        :meth:`advance`. With a direct feedthrough (``"foh"``, ``"bilinear"``,
        ``"backward_diff"``) that needs that sample's sigma, so the restart is
        completed there (:meth:`start`).
        """
        if mask is None:
            self.state[:] = 0.0
            self._fresh[:] = True
            self._any_fresh = True
        elif mask.any():
            self.state[mask] = 0.0
            self._fresh |= mask
            self._any_fresh = True

    def prepare(self, sigma: np.ndarray) -> None:
        """Complete pending restarts with this sample's sigma (see :meth:`reset`)."""
        if self._any_fresh:
            self.start(sigma, self._fresh.copy())
            self._fresh[:] = False
            self._any_fresh = False

    def start(self, sigma: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Make the integrals zero at the current sample (where ``mask``)."""
        mask = np.ones(len(sigma), dtype=bool) if mask is None else mask
        self.set_output(np.zeros((len(sigma), self.order)), sigma, mask)

    def output(self, sigma: np.ndarray) -> np.ndarray:
        """Integrals [I1, (I2)] at the current sample, shape (N, order)."""
        self.prepare(sigma)
        return self.state @ self.cd.T + sigma[:, None] * self.dd

    def set_output(self, target: np.ndarray, sigma: np.ndarray, mask: np.ndarray) -> None:
        """Set the state where ``mask`` so that ``output(sigma)`` equals ``target``."""
        want = (target - sigma[:, None] * self.dd) @ self._cd_inv.T
        self.state[mask] = want[mask]

    def advance(self, sigma: np.ndarray, mask: np.ndarray | None = None) -> None:
        """State update xi[k+1] = Ad xi[k] + Bd sigma[k] (only where ``mask``)."""
        self.prepare(sigma)
        if mask is not None and not mask.all():
            new = self.state @ self.ad.T + sigma[:, None] * self.bd
            self.state = np.where(mask[:, None], new, self.state)
        elif self._unit_order1:
            self.state += sigma[:, None] * self.bd  # order 1 with Ad = 1 (every rule here)
        else:
            new = self.state @ self.ad.T
            new += sigma[:, None] * self.bd
            self.state = new

    def output_gains(self, coef: np.ndarray):
        """Fold output weights into the state.

        For c (N, order) weights on y, returns (g_sigma (N,), g_state (N, order)) with
        c . output(sigma) = g_sigma sigma + g_state . state.
        """
        return coef @ self.dd, coef @ self.cd
