"""LTI plant behind a first-order actuator lag and a transport delay, batched, stepped exactly.

Element i of the batch is

    x' = A_t x + b_t v + e d,    v' = (u_d - v) / lag_i    (lag_i = 0: v = u_d),
    u_d(t) = u(t - n_i h),

with the command u held over each control period h (ZOH), a delay of n_i whole
control periods (u_d = 0 before the first delayed command arrives) and the
disturbance d, entering along e (default b_t: matched), held at its value at
the start of the period. The
actuator state v is part of the augmented state [x, v], and each period is one
exact map of it (:func:`udesmc.lti.zoh` of the augmented matrix), so the plant
has no integration error. The closed loop sees x only (:meth:`state`).
"""

from __future__ import annotations

import numpy as np

from udesmc import errors
from udesmc.lti import zoh
from udesmc.plants.linear import initial_state

__all__ = ["LaggedLinearPlant"]


def _augmented(A_t: np.ndarray, b_t: np.ndarray, e: np.ndarray, lag: float):
    """(M, g_u, g_d) of the augmented system X' = M X + g_u u_d + g_d d, X = [x, v]."""
    n = A_t.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A_t
    g_d = np.concatenate([e, [0.0]])
    if lag > 0:
        M[:n, n], M[n, n] = b_t, -1.0 / lag
        g_u = np.zeros(n + 1)
        g_u[n] = 1.0 / lag
    else:  # v = u_d: the command enters through b_t directly; slot n stays at zero
        g_u = np.concatenate([b_t, [0.0]])
    return M, g_u, g_d


class LaggedLinearPlant:
    """N copies of x' = A_t x + b_t v with per-element actuator lag and transport delay.

    Satisfies :class:`udesmc.plants.Plant` (see the module docstring for the
    model). The control period is the plant's ``timestep`` times the loop's
    substeps; the delays count control periods.

    Parameters
    ----------
    A_true, b_true : arrays (n, n), (n,)
        The true plant (shared by the batch).
    lags : float or array (N,)
        Actuator time constants, s (>= 0; 0: no lag).
    delay_samples : int or array (N,)
        Transport delays in control periods (integers >= 0).
    timestep : float
        The plant's step, s: the map is exact over any whole number of steps.
    batch : int, optional
        N; default: the length of ``lags`` or ``delay_samples``.
    disturbance_input : array (n,), optional
        e, the direction of the disturbance; default b_true.
    """

    input_limit = None

    def __init__(
        self, A_true, b_true, lags, delay_samples, timestep: float, batch: int | None = None, disturbance_input=None
    ):
        A_t = np.asarray(A_true, dtype=float)
        n = A_t.shape[0] if A_t.ndim == 2 else -1
        self.A_true = errors.shape("A_true", A_t, (n, n))
        self.b_true = errors.shape("b_true", b_true, (n,))
        self.disturbance_input = (
            self.b_true if disturbance_input is None else errors.shape("disturbance_input", disturbance_input, (n,))
        )
        lags_arr, delays_arr = np.atleast_1d(np.asarray(lags, float)), np.atleast_1d(np.asarray(delay_samples))
        N = max(lags_arr.size, delays_arr.size) if batch is None else batch
        if not isinstance(N, (int, np.integer)) or N < 1:
            raise errors.ConfigError(f"batch = {N!r} is not allowed; allowed: an integer >= 1")
        try:
            self.lags = np.array(np.broadcast_to(lags_arr, (N,)))
            delays_arr = np.broadcast_to(delays_arr, (N,))
        except ValueError:
            raise errors.ConfigError(
                f"lags ({lags_arr.size}) and delay_samples ({delays_arr.size}) do not match "
                f"the batch; allowed: 1 or {N} values each"
            ) from None
        errors.positive("lag", self.lags, allow_zero=True)
        if not np.issubdtype(delays_arr.dtype, np.integer) or np.any(delays_arr < 0):
            raise errors.ConfigError(f"delay_samples = {delays_arr.tolist()!r} is not allowed; allowed: integers >= 0")
        self.delays = np.array(delays_arr, dtype=int)
        self.batch, self.n = int(N), n
        self.timestep = float(errors.positive("timestep", timestep))
        self.state_names = tuple(f"x{i + 1}" for i in range(n))
        self._maps: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._map: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # set by disturbance_offsets
        self._ring = int(self.delays.max()) + 1
        self._idx = np.arange(self.batch)
        self._delay_range = int(self.delays.min()), int(self.delays.max())
        self._uniform_delay = self._delay_range[0] == self._delay_range[1]
        # row r: where u_d of every element sits in the flattened ring at a period k with k % ring = r
        # (the entries (k - n_i) % ring, i of the ring), taken at a fraction of the cost of the 2-D index
        rows = (np.arange(self._ring)[:, None] - self.delays[None, :]) % self._ring
        self._flat = rows * self.batch + self._idx[None, :]
        self._no_command = np.zeros(self.batch)
        # the terms of advance's map, written in place (the same operations as the expression in its comment)
        self._phi_x, self._u_gam, self._sum, self._d_gam = (np.zeros((self.batch, n + 1)) for _ in range(4))
        self.reset()

    def period_map(self, substeps: int = 1):
        """(Phi (N, n+1, n+1), Gamma_u (N, n+1), Gamma_d (N, n+1)) of one control period of ``substeps`` steps.

        X[k+1] = Phi X[k] + Gamma_u u_d[k] + Gamma_d d[k] for the augmented state X = [x, v].
        """
        if substeps not in self._maps:
            h = self.timestep * substeps
            per_lag = {}
            for lag in self.lags:
                lag = float(lag)
                if lag not in per_lag:
                    M, g_u, g_d = _augmented(self.A_true, self.b_true, self.disturbance_input, lag)
                    phi, gam_u = zoh(M, g_u, h)
                    per_lag[lag] = (phi, gam_u, zoh(M, g_d, h)[1])
            phi_n, gam_u_n, gam_d_n = (np.stack([per_lag[float(lag)][j] for lag in self.lags]) for j in range(3))
            self._maps[substeps] = (phi_n, gam_u_n, gam_d_n)
        return self._maps[substeps]

    def reset(self, x0=None) -> None:
        """Set x of every plant to ``x0`` ((n,) or (N, n); default rest), the actuator and the delay line to 0."""
        n, N = self.n, self.batch
        x0_arr = initial_state(x0, n, N)
        self.X = np.zeros((N, n + 1))
        self.X[:, :n] = x0_arr
        self._x = self.X[:, :n]  # advance updates X in place: the view stays valid
        self._pending = np.zeros((self._ring, N))  # ring buffer of the last max(n_i) + 1 commands
        self._k = 0

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write the plant state x (N, n), without the actuator output, into ``out`` and return it."""
        out[:] = self._x
        return out

    @property
    def actuator(self) -> np.ndarray:
        """The actuator outputs v (N,) (the delayed command itself where the lag is 0), a copy."""
        return self.X[:, self.n].copy()

    def disturbance_offsets(self, substeps: int) -> np.ndarray:
        """Prepare the map of a control period of ``substeps`` steps; return [0.0]: d is held from its start."""
        self._map = self.period_map(substeps)
        return np.zeros(1)

    def advance(self, u: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period: command ``u`` (N,) enters the delay line; ``disturbance`` (N, 1) held."""
        k = self._k
        ring, (shortest, longest) = self._ring, self._delay_range
        self._pending[k % ring] = u
        if k < shortest:  # no delayed command has arrived anywhere
            ud = self._no_command
        elif self._uniform_delay:  # every delayed command has arrived: the row of k - d
            ud = self._pending[(k - longest) % ring]
        else:  # self._pending[(k - self.delays) % ring, self._idx]
            ud = self._pending.take(self._flat[k % ring])
            if k < longest:
                ud = np.where(k >= self.delays, ud, 0.0)
        assert self._map is not None, "disturbance_offsets() prepares the map before the first advance()"
        phi, gam_u, gam_d = self._map
        # X = einsum("nij,nj->ni", phi, X) + ud[:, None] * gam_u + disturbance[:, :1] * gam_d, into X
        np.einsum("nij,nj->ni", phi, self.X, out=self._phi_x)
        np.multiply(ud[:, None], gam_u, out=self._u_gam)
        np.add(self._phi_x, self._u_gam, out=self._sum)
        np.multiply(disturbance[:, :1], gam_d, out=self._d_gam)
        np.add(self._sum, self._d_gam, out=self.X)
        self._k = k + 1

    def warnings(self) -> int:
        """Return 0: the exact map raises no numerical warnings."""
        return 0

    def close(self) -> None:
        """Do nothing: the plant holds no resources."""
