"""The record of a batched closed-loop run: arrays over (batch, samples)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from udesmc import errors

__all__ = ["LOOP_SERIES", "Trajectory", "first_bad_sample"]

#: what the loop itself records (the controller's signals come on top, by name)
LOOP_SERIES = ("x", "u", "disturbance", "reference", "z_m")


@dataclass
class Trajectory:
    """Sampled signals of N runs at the controller's sample instants.

    Attributes
    ----------
    t : (K,) s
    x : (N, K, n) the plant's true state (for the rig [theta, alpha, theta', alpha'])
    u : (N, K) the command as computed (before any loop delay and the plant's limit)
    disturbance : (N, K) d(t_k), in the plant's input unit
    signals : dict of str to (N, K) arrays
        The controller's ``signals`` after each step, by name (may be empty).
    extra : dict of further (N, K, ...) arrays: the loop's ``reference`` (N, K) and
        ``z_m`` (N, K, 4) when a reference model runs, and what the caller adds
        (plant specific: applied voltage, phase variables, the true lumped uncertainty).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    disturbance: np.ndarray
    signals: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def batch(self) -> int:
        """Return the number of runs N."""
        return self.x.shape[0]

    def signal(self, name: str) -> np.ndarray:
        """Return the controller signal ``name`` (N, K); a clear error when the controller has none."""
        try:
            return self.signals[name]
        except KeyError:
            have = ", ".join(sorted(self.signals)) or "none"
            raise errors.ConfigError(f"signal {name!r} was not recorded; allowed: {have}") from None

    def window(self, t_start: float, t_end: float | None = None) -> slice:
        """Sample slice with t_start <= t <= t_end."""
        t_end = self.t[-1] if t_end is None else t_end
        i0 = int(np.searchsorted(self.t, t_start - 1e-12))
        i1 = int(np.searchsorted(self.t, t_end + 1e-12))
        return slice(i0, i1)

    def select(self, index) -> Trajectory:
        """Return the runs ``index`` (an int or a sequence) as a new Trajectory."""
        idx = [index] if np.ndim(index) == 0 else list(index)
        return Trajectory(
            self.t,
            self.x[idx],
            self.u[idx],
            self.disturbance[idx],
            signals={k: v[idx] for k, v in self.signals.items()},
            extra={k: v[idx] for k, v in self.extra.items()},
        )


def first_bad_sample(block: np.ndarray, limit: float):
    """Return (run, sample) of the first bad sample of ``block`` (N, K) or (N, K, n), or None.

    A sample is bad when it is not finite or has a component with |value| >= limit; None if
    there is none.
    """
    a = np.abs(np.nan_to_num(block, nan=np.inf))
    if a.ndim == 3:
        a = a.max(axis=2)
    bad = a >= limit
    if not bad.any():
        return None
    k = int(np.nonzero(bad.any(axis=0))[0][0])
    return int(np.nonzero(bad[:, k])[0][0]), k
