"""The record of a batched run: arrays over (batch, samples)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


FIELDS = ("x", "u", "sigma", "sigma_star", "u_eq", "u_n", "e_hat", "e_true", "disturbance", "branch")


@dataclass
class Trajectory:
    """Sampled signals of N runs at the controller's sample instants.

    Attributes
    ----------
    t : (K,) s
    x : (N, K, n) plant state in the controller's coordinates
    u : (N, K) control applied over [t_k, t_k+1)
    sigma, sigma_star, u_eq, u_n, e_hat : (N, K) the controller's signals
    e_true : (N, K) the true lumped uncertainty e (eq. 3), known to the simulator
    disturbance : (N, K) v(t_k)
    branch : (N, K) int8, 0 inside the layer / continuous branch, 1 outside
    extra : dict of further (N, K, ...) arrays (plant specific)
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    sigma: np.ndarray
    sigma_star: np.ndarray
    u_eq: np.ndarray
    u_n: np.ndarray
    e_hat: np.ndarray
    e_true: np.ndarray
    disturbance: np.ndarray
    branch: np.ndarray
    extra: dict = field(default_factory=dict)

    @classmethod
    def allocate(cls, batch: int, samples: int, n: int, dt: float, fields=None) -> "Trajectory":
        """Preallocated arrays for ``samples`` sample instants k dt.

        ``fields`` (default: all) names the arrays to keep; the others are
        zero-size placeholders of shape (N, 0), so memory stays bounded when
        only a metric is wanted.
        """
        keep = set(FIELDS if fields is None else fields)
        unknown = keep - set(FIELDS)
        if unknown:
            from udesmc.errors import ConfigError
            raise ConfigError(f"record = {sorted(unknown)!r} is not allowed; allowed: {', '.join(FIELDS)}")

        def z(name, *tail, dtype=float):
            return np.zeros((batch, samples if name in keep else 0, *tail), dtype=dtype)

        return cls(t=np.arange(samples) * dt, x=z("x", n), u=z("u"), sigma=z("sigma"),
                   sigma_star=z("sigma_star"), u_eq=z("u_eq"), u_n=z("u_n"), e_hat=z("e_hat"),
                   e_true=z("e_true"), disturbance=z("disturbance"), branch=z("branch", dtype=np.int8))

    @property
    def batch(self) -> int:
        return self.x.shape[0]

    def window(self, t_start: float, t_end: float | None = None) -> slice:
        """Sample slice with t_start <= t <= t_end."""
        t_end = self.t[-1] if t_end is None else t_end
        i0 = int(np.searchsorted(self.t, t_start - 1e-12))
        i1 = int(np.searchsorted(self.t, t_end + 1e-12))
        return slice(i0, i1)

    def select(self, index) -> "Trajectory":
        """The runs ``index`` (an int or a sequence) as a new Trajectory."""
        idx = [index] if np.ndim(index) == 0 else list(index)
        pick = lambda a: a[idx]  # noqa: E731
        return Trajectory(self.t, *(pick(getattr(self, f)) for f in (
            "x", "u", "sigma", "sigma_star", "u_eq", "u_n", "e_hat", "e_true", "disturbance", "branch")),
            extra={k: v[idx] for k, v in self.extra.items()})


def first_bad_sample(block: np.ndarray, limit: float):
    """(run, sample) of the first sample of ``block`` (N, K, n) that is not finite
    or has a component with |value| >= limit; None if there is none."""
    bad = ~np.isfinite(block).all(axis=2) | (np.abs(np.nan_to_num(block, nan=np.inf)).max(axis=2) >= limit)
    if not bad.any():
        return None
    k = int(np.nonzero(bad.any(axis=0))[0][0])
    return int(np.nonzero(bad[:, k])[0][0]), k
