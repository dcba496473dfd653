"""Uncertain LTI plant x' = (A + dA) x + (b + db) u + b v(t) (eq. 1-3), batched.

Between controller samples the input u is held (ZOH). Each integration step
of length delta is taken exactly for the LTI part,

    x(t + delta) = Phi x + Gamma u + int_0^delta e^{A_t (delta - s)} b v(t + s) ds,

with Phi = e^{A_t delta} and Gamma from the augmented matrix exponential
(scipy.linalg.expm), and the disturbance integral by 3-point Gauss-Legendre
quadrature (exact for polynomial v up to degree 5 over a step; the sawtooth's
jump inside a step is the only first-order error, and the step halving test of
the Sec. 5 report measures it).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg

from udesmc import errors
from udesmc.lti import zoh

__all__ = [
    "SEC5_A",
    "SEC5_B",
    "SEC5_DA",
    "SEC5_DB",
    "SEC5_S",
    "SampledLinearPlant",
    "UncertainLinearPlant",
    "initial_state",
]

#: the plant of the paper's Sec. 5 example as printed: nominal A, b, the uncertainty dA, db (matched:
#: dA = b [-1, -2], db = -0.4 b) and the sliding vector s
SEC5_A = np.array([[0.0, 1.0], [-2.0, -3.0]])
SEC5_B = np.array([0.0, 1.0])
SEC5_DA = np.array([[0.0, 0.0], [-1.0, -2.0]])
SEC5_DB = np.array([0.0, -0.4])
SEC5_S = np.array([4.0, 1.0])
for _matrix in (SEC5_A, SEC5_B, SEC5_DA, SEC5_DB, SEC5_S):
    _matrix.flags.writeable = False

_GL_NODES = 0.5 * (1.0 + np.array([-np.sqrt(3.0 / 5.0), 0.0, np.sqrt(3.0 / 5.0)]))
_GL_WEIGHTS = 0.5 * np.array([5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0])


def initial_state(x0, n: int, N: int) -> np.ndarray:
    """x0 (None: zeros; (n,), (1, n) or (N, n), finite) as a new (N, n) array, or ConfigError."""
    x0_arr = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float)
    if x0_arr.shape not in ((n,), (N, n), (1, n)):
        raise errors.ConfigError(f"x0 has shape {x0_arr.shape}; allowed: ({n},) or ({N}, {n})")
    if not np.all(np.isfinite(x0_arr)):
        raise errors.ConfigError(f"x0 = {x0!r} is not allowed; allowed: finite reals")
    return np.array(np.broadcast_to(x0_arr, (N, n)))


class UncertainLinearPlant:
    """Batched uncertain LTI plant with a matched disturbance.

    Parameters
    ----------
    A, b : arrays (n, n), (n,)
        Nominal model (known to the controller).
    delta_A, delta_b : arrays (n, n) or (N, n, n), (n,) or (N, n)
        Uncertainties; the true plant is A + delta_A, b + delta_b. They must be
        matched (Assumption 1, eq. 2): delta_A = b D, delta_b = b E.
    disturbance_input : array (n,) or None
        Direction of the disturbance; None means b (matched, d = b v).
    """

    def __init__(self, A, b, delta_A=None, delta_b=None, disturbance_input=None):
        A = np.asarray(A, dtype=float)
        n = A.shape[0] if A.ndim == 2 else -1
        self.A = errors.shape("A", A, (n, n))
        self.b = errors.shape("b", b, (n,))
        dA = np.zeros((n, n)) if delta_A is None else np.asarray(delta_A, dtype=float)
        db = np.zeros(n) if delta_b is None else np.asarray(delta_b, dtype=float)
        if dA.shape[-2:] != (n, n) or dA.ndim not in (2, 3):
            raise errors.ConfigError(f"delta_A has shape {dA.shape}; allowed: ({n}, {n}) or (N, {n}, {n})")
        if db.shape[-1:] != (n,) or db.ndim not in (1, 2):
            raise errors.ConfigError(f"delta_b has shape {db.shape}; allowed: ({n},) or (N, {n})")
        self.delta_A, self.delta_b, self.n = dA, db, n
        self.disturbance_input = (
            self.b if disturbance_input is None else errors.shape("disturbance_input", disturbance_input, (n,))
        )
        # matched decomposition: delta_A = b D, delta_b = b E
        bp = np.linalg.pinv(self.b[:, None])[0]
        self.D = bp @ dA if dA.ndim == 2 else np.einsum("i,nij->nj", bp, dA)
        self.E = db @ bp
        residual = np.max(np.abs(np.asarray(dA) - self.b[:, None] * self.D[..., None, :])) + np.max(
            np.abs(db - np.asarray(self.E)[..., None] * self.b)
        )
        self.matched = bool(residual < 1e-12 * max(1.0, np.max(np.abs(dA)), np.max(np.abs(db))))
        self._cache = {}

    # -------------------------------------------------------------- structure
    def true_matrices(self, batch: int):
        """(A_t, b_t) of shapes (N, n, n), (N, n)."""
        At = np.broadcast_to(self.A + self.delta_A, (batch, self.n, self.n))
        bt = np.broadcast_to(self.b + self.delta_b, (batch, self.n))
        return At, bt

    def lumped_uncertainty(self, x: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Return the true lumped uncertainty e = D x + E u + v (eq. 3).

        ``x`` has shape (N, ..., n) and ``u``, ``v`` shape (N, ...). Exact when
        the uncertainty is matched (``self.matched``); otherwise the
        least-squares projection onto b.
        """
        x = np.asarray(x, dtype=float)
        if self.D.ndim == 1:
            Dx = x @ self.D
        else:
            Dx = np.einsum("nj,n...j->n...", self.D, x)
        E = np.asarray(self.E, dtype=float)
        E = E.reshape(E.shape + (1,) * (np.ndim(u) - E.ndim)) if E.ndim else E
        return Dx + E * u + v

    def sample_map(self, step: float, substeps: int, batch: int):
        """Exact map over one controller sample of ``substeps`` steps of length ``step``.

        Returns (Phi_h, Gamma_h, Psi_h, nodes): x[k+1] = Phi_h x[k] + Gamma_h u[k]
        + sum_q Psi_h[q] v(t_k + nodes[q]), with Phi_h (N, n, n) or (n, n) when
        the plant is shared by the batch, Gamma_h (N, n) or (n,), Psi_h
        (N, Q, n) or (Q, n) and Q = 3 substeps quadrature nodes (s).
        """
        key = (float(step), int(substeps), int(batch))
        if key in self._cache:
            return self._cache[key]
        shared = self.delta_A.ndim == 2 and self.delta_b.ndim == 1
        At, bt = self.true_matrices(1 if shared else batch)
        n, m = self.n, int(substeps)
        nodes = np.concatenate([(j + _GL_NODES) * step for j in range(m)])
        uniq = {}
        out = []
        for i in range(At.shape[0]):
            tag = (At[i].tobytes(), bt[i].tobytes())
            if tag not in uniq:
                phi, gam = zoh(At[i], bt[i], step)
                quad = np.stack(
                    [
                        w * step * linalg.expm(At[i] * step * (1.0 - c)) @ self.disturbance_input
                        for c, w in zip(_GL_NODES, _GL_WEIGHTS, strict=True)
                    ]
                )
                # compose the m substeps: substep j's inputs are propagated by phi^(m-1-j)
                phi_h, gam_h = np.eye(n), np.zeros(n)
                psi_h = np.zeros((3 * m, n))
                for j in range(m):
                    phi_h, gam_h = phi @ phi_h, phi @ gam_h + gam
                    psi_h[: 3 * j] = psi_h[: 3 * j] @ phi.T
                    psi_h[3 * j : 3 * j + 3] = quad
                uniq[tag] = (phi_h, gam_h, psi_h)
            out.append(uniq[tag])
        phi_h, gam_h, psi_h = (np.stack(z) for z in zip(*out, strict=True))
        if shared:
            phi_h, gam_h, psi_h = phi_h[0], gam_h[0], psi_h[0]
        self._cache[key] = (phi_h, gam_h, psi_h, nodes)
        return self._cache[key]


class SampledLinearPlant:
    """N copies of an :class:`UncertainLinearPlant` advanced exactly, one control period per call.

    Satisfies :class:`udesmc.plants.Plant`. Each control period of ``substeps``
    integration steps is one exact map (:meth:`UncertainLinearPlant.sample_map`):
    x[k+1] = Phi_h x[k] + Gamma_h u[k] + sum_q Psi_h[q] v(t_k + offset_q), the
    offsets being 3-point Gauss-Legendre nodes of every integration step.

    Parameters
    ----------
    plant : UncertainLinearPlant
    batch : int
        N.
    timestep : float
        The integration step delta, s.
    """

    input_limit = None

    def __init__(self, plant: UncertainLinearPlant, batch: int, timestep: float):
        self.plant, self.n = plant, plant.n
        self.state_names = tuple(f"x{i + 1}" for i in range(self.n))
        if not isinstance(batch, (int, np.integer)) or batch < 1:
            raise errors.ConfigError(f"batch = {batch!r} is not allowed; allowed: an integer >= 1")
        self.batch = int(batch)
        self.timestep = float(errors.positive("integration_step", timestep))
        # (Phi_h or its transpose when shared, Gamma_h, Psi_h, shared): set by disturbance_offsets
        self._map: tuple[np.ndarray, np.ndarray, np.ndarray, bool] | None = None
        self.x = np.zeros((self.batch, self.n))

    def reset(self, x0=None) -> None:
        """Set the state of every copy to ``x0`` ((n,) or (N, n); default the origin)."""
        n, N = self.n, self.batch
        self.x = initial_state(x0, n, N)

    def state(self, out: np.ndarray) -> np.ndarray:
        """Write the state x (N, n) into ``out`` and return it."""
        out[:] = self.x
        return out

    def disturbance_offsets(self, substeps: int) -> np.ndarray:
        """Prepare the exact map of a control period of ``substeps`` steps; return its quadrature nodes (Q,), s."""
        phi, gam, psi, nodes = self.plant.sample_map(self.timestep, substeps, self.batch)
        self._map = (phi.T if phi.ndim == 2 else phi, gam, psi, phi.ndim == 2)
        return nodes

    def advance(self, u: np.ndarray, disturbance: np.ndarray) -> None:
        """One control period with ``u`` (N,) held; ``disturbance`` (N, Q) at the offsets."""
        assert self._map is not None, "disturbance_offsets() prepares the map before the first advance()"
        phi, gam, psi, shared = self._map
        if shared:
            self.x = self.x @ phi + u[:, None] * gam + disturbance @ psi
        else:
            self.x = np.einsum("nij,nj->ni", phi, self.x) + u[:, None] * gam + np.einsum("nq,nqi->ni", disturbance, psi)

    def warnings(self) -> int:
        """Return 0: the exact map raises no numerical warnings."""
        return 0

    def close(self) -> None:
        """Do nothing: the plant holds no resources."""
