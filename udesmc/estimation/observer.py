"""Linear observers of the rig from its encoders: the extended state observer (ESO) and the Kalman filter.

Both are current-estimate (filter-form) observers of an extended model

    xi' = A_e xi + B_e V,   measured m = C_e xi,

exactly discretised at the controller's sample time h (ZOH on the applied voltage V, the
extended state held over the sample): xi_{k+1} = Phi xi_k + Gam V_k. At sample k the
observer corrects its prediction with the measurement m_k and the filter gain M,

    xi_k|k = xi_k|k-1 + M (m_k - C_e xi_k|k-1),   xi_k+1|k = Phi xi_k|k + Gam V_k,

so the estimate the law uses at sample k already contains m_k, and the error of either
estimate obeys e_k+1 = (Phi - Phi M C_e) e_k (the predicted one) or (I - M C_e) Phi (the
filtered one), the same eigenvalues.

* **ESO** (:func:`eso_design`): the phase-variable model of eq. (46), z = [y, y', y'', y'''],
  extended by the lumped uncertainty e (V, matched: z'''' = a.z + b (V + e), e' = 0), measured
  m = y = theta + alpha. M places all five eigenvalues at exp(-w_o h) (Ackermann's formula,
  :func:`place_repeated`), the discrete image of five poles at -w_o.
* **Kalman** (:func:`kalman_design`): the theta-alpha model of eq. (41) extended by the matched
  disturbance d (V, a random walk), both encoders measured, m = [theta, alpha], measurement
  noise q^2/12 per encoder (uniform quantisation) and process noise on d alone; M is the
  steady-state gain from ``scipy.linalg.solve_discrete_are``.

:func:`observe` and :func:`predict` are the kernels (:mod:`udesmc.jit`): numpy here and in the
compiled loop alike. Their outputs are x_hat = [theta, alpha, theta', alpha'] (what a law
receives as its measurement), z_hat = [y, y', y'', y'''] and e_hat (V).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from udesmc import errors, jit
from udesmc.lti import zoh
from udesmc.signals import clamp, product_into

__all__ = [
    "ObserverDesign",
    "ObserverState",
    "eso_design",
    "kalman_design",
    "kalman_noise",
    "new_observer_state",
    "observe",
    "place_repeated",
    "predict",
    "riccati_residual",
]


@dataclass(frozen=True)
class ObserverDesign:
    """One observer's matrices: xi_k+1 = Phi xi_k + Gam V_k, m = C xi, filter gain M.

    ``to_x`` (n, 4) and ``to_z`` (n, 4) map the observer state to x_hat and z_hat, ``to_e`` (n,) to
    e_hat; ``P`` is the predicted error covariance of the Kalman filter (None for the ESO).
    """

    Phi: np.ndarray
    Gam: np.ndarray
    C: np.ndarray
    M: np.ndarray
    to_x: np.ndarray
    to_z: np.ndarray
    to_e: np.ndarray
    P: np.ndarray | None = None

    @property
    def error_matrix(self) -> np.ndarray:
        """Phi - Phi M C: the error dynamics of the predicted estimate."""
        return self.Phi - self.Phi @ self.M @ self.C


def _extended(A, b, order: int = 1):
    """Append a matched input e (or d) and its first ``order`` - 1 derivatives to the model (A, b).

    ``order`` 1: e constant, [[A, b], [0, 0]] and [b; 0]; 2: e' constant, [[A, b, 0], [0, 0, 1],
    [0, 0, 0]] and [b; 0; 0]; 3: e'' constant (a chain of ``order`` integrators behind e).
    """
    if order not in (1, 2, 3):
        raise errors.ConfigError(f"disturbance model order = {order!r} is not allowed; allowed: 1, 2, 3")
    n = A.shape[0]
    Ae = np.zeros((n + order, n + order))
    Ae[:n, :n], Ae[:n, n] = A, b
    for j in range(order - 1):
        Ae[n + j, n + j + 1] = 1.0
    Be = np.zeros(n + order)
    Be[:n] = b
    return Ae, Be


def place_repeated(Phi: np.ndarray, C: np.ndarray, lam: float) -> np.ndarray:
    """Gain L (n,) with every eigenvalue of Phi - L C at ``lam`` (one output; Ackermann's formula).

    L = p(Phi) O^-1 e_n with p(s) = (s - lam)^n and O the observability matrix. The state is scaled
    first (each coordinate by the size of its row of O) so that O is well conditioned; scipy's
    ``place_poles`` refuses a pole repeated more often than the outputs.
    """
    n = Phi.shape[0]
    C = np.asarray(C, dtype=float).reshape(n)
    obs = np.vstack([C @ np.linalg.matrix_power(Phi, k) for k in range(n)])
    scale = np.abs(obs).max(axis=0)
    scale[scale == 0] = 1.0
    Os = obs / scale  # the observability matrix of the scaled state xi_s = D xi, D = diag(scale)
    Phis = (Phi * scale[:, None]) / scale[None, :]
    if np.linalg.matrix_rank(Os) < n:
        raise errors.ConfigError("the observer's model is not observable from its measurement")
    coeffs = np.poly(np.full(n, lam))
    p = np.zeros((n, n))
    for c in coeffs:
        p = p @ Phis + c * np.eye(n)
    Ls = p @ np.linalg.solve(Os, np.eye(n)[:, -1])
    return Ls / scale


def eso_design(A_z, b_z, T, h: float, bandwidth: float, order: int = 1) -> ObserverDesign:
    """Design the ESO on the phase-variable model (A_z, b_z) of eq. (46), all poles at -``bandwidth``.

    ``T`` is z = T x (the nominal transformation, :func:`udesmc.rig.analytic.phase_variable_transform`);
    ``order`` 1 extends z by e (e' = 0), 2 by e and e' (e'' = 0).
    """
    errors.positive("controller.observer_bandwidth", bandwidth)
    errors.positive("sample_time", h)
    A_z, b_z, T = np.asarray(A_z, float), np.asarray(b_z, float).reshape(4), np.asarray(T, float)
    Ae, Be = _extended(A_z, b_z, order)
    n = 4 + order
    Phi, Gam = zoh(Ae, Be, h)
    C = np.eye(n)[:1]
    L = place_repeated(Phi, C[0], math.exp(-bandwidth * h))
    M = np.linalg.solve(Phi, L)[:, None]  # filter gain: Phi M = L
    to_z = np.zeros((n, 4))
    to_z[:4] = np.eye(4)
    to_x = np.zeros((n, 4))
    to_x[:4] = np.linalg.inv(T).T  # x_hat = T^-1 z_hat
    return ObserverDesign(Phi, Gam, C, M, to_x, to_z, np.eye(n)[4])


def kalman_noise(h: float, resolution: float, rate_bound: float, order: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Return (Q, R) of :func:`kalman_design`.

    R = q^2/12 per encoder; Q on the last disturbance state alone, the variance (``rate_bound`` h)^2
    of its increment over one sample.
    """
    n = 4 + order
    Q = np.zeros((n, n))
    Q[n - 1, n - 1] = (rate_bound * h) ** 2
    return Q, np.eye(2) * resolution**2 / 12.0


def kalman_design(A, B, T, h: float, resolution: float, rate_bound: float, order: int = 2) -> ObserverDesign:
    """Design the steady-state Kalman filter on the theta-alpha model (A, B) of eq. (41), both encoders.

    The matched disturbance d is appended (``order`` 1: d a random walk; 2: d' a random walk, d its
    integral).

    Measurement noise q^2/12 per encoder (``resolution`` q, rad); process noise: the last disturbance
    state's increment over one sample has the standard deviation ``rate_bound`` h, the uncertainty bound
    on |d'| (V/s, order 1) or |d''| (V/s^2, order 2) taken as its one-sigma rate. The gain M = P C^T
    (C P C^T + R)^-1 with P from ``scipy.linalg.solve_discrete_are``.
    """
    errors.positive("sample_time", h)
    errors.positive("encoder resolution", resolution)
    errors.positive("controller.disturbance_rate_bound", rate_bound)
    import scipy.linalg

    A, B, T = np.asarray(A, float), np.asarray(B, float).reshape(4), np.asarray(T, float)
    Ae, Be = _extended(A, B, order)
    n = 4 + order
    Phi, Gam = zoh(Ae, Be, h)
    C = np.eye(n)[:2]
    Q, R = kalman_noise(h, resolution, rate_bound, order)
    P = scipy.linalg.solve_discrete_are(Phi.T, C.T, Q, R)  # the predicted error covariance
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    to_x = np.zeros((n, 4))
    to_x[:4] = np.eye(4)
    to_z = np.zeros((n, 4))
    to_z[:4] = T.T  # z_hat = T x_hat
    return ObserverDesign(Phi, Gam, C, M, to_x, to_z, np.eye(n)[4], P)


def riccati_residual(design: ObserverDesign, Q, R) -> float:
    """Max |Phi P Phi^T - Phi P C^T (C P C^T + R)^-1 C P Phi^T + Q - P| of the Kalman design (0 when exact)."""
    Phi, C, P = design.Phi, design.C, design.P
    S = C @ P @ C.T + R
    res = Phi @ P @ Phi.T - Phi @ P @ C.T @ np.linalg.solve(S, C @ P @ Phi.T) + Q - P
    return float(np.abs(res).max())


# ------------------------------------------------------------------------------------------ kernels
@jit.kernel
def _rows(a, M, out):
    """Out = a @ M[0] (M shared: (1, p, q)) or out[i] = a[i] @ M[i] (M per element: (N, p, q))."""
    if M.shape[0] == 1:
        product_into(a, M[0], out)
    else:
        for i in range(a.shape[0]):
            out[i : i + 1] = a[i : i + 1] @ M[i]


@jit.kernel
def observe(st, y):
    """Correct the prediction with this sample's measurement (the role ``estimate``).

    ``y`` is the sensors' output (N, 4); x_hat, z_hat and e_hat are written into the state.
    """
    product_into(y, st.select, st.meas)  # meas = y @ select
    product_into(st.xp, st.c_t, st.pred)  # innov = meas - xp @ c_t
    np.subtract(st.meas, st.pred, st.innov)
    _rows(st.innov, st.m_t, st.corr)
    np.add(st.xp, st.corr, st.xf)  # xf = xp + corr
    product_into(st.xf, st.to_x, st.xhat)  # xhat = xf @ to_x
    product_into(st.xf, st.to_z, st.zhat)  # zhat = xf @ to_z
    product_into(st.xf, st.to_e, st.ehat)  # ehat = xf @ to_e


@jit.kernel
def predict(st, u):
    """Advance the prediction over the sample with this sample's command ``u`` (the role ``predict``).

    The applied voltage is the command of ``delay`` samples ago within +-``limit``.
    """
    k = st.count[0]
    ring = st.hist.shape[0]
    st.hist[k % ring] = u
    applied = st.hist[(k + 1) % ring]
    if st.limit > 0.0:  # applied = np.minimum(np.maximum(applied, -limit), limit)
        clamp(applied, st.low, st.high, st.clamp_work, st.clamped)
        applied = st.clamped
    st.count[0] = k + 1
    _rows(st.xf, st.phi_t, st.xq)  # xp = xf @ phi_t + applied.reshape(-1, 1) * gam
    np.multiply(applied.reshape(-1, 1), st.gam, st.ag)
    np.add(st.xq, st.ag, st.xp)


#: the kernel state of a linear observer (matrices transposed for row-vector products; per element
#: (N, ...) or shared (1, ...) where a run's observer may differ); ``low``/``high`` the voltage bounds as
#: arrays, ``pred``, ``xq``, ``ag``, ``clamped``, ``clamp_work`` work buffers (no array made per sample)
ObserverState = jit.state(
    "ObserverState",
    "select c_t m_t phi_t gam to_x to_z to_e limit low high xp xf meas pred innov corr xhat zhat ehat hist count "
    "xq ag clamped clamp_work",
    estimate=observe,
    predict=predict,
)


def new_observer_state(designs, select, batch: int, limit: float, delay: int, ehat=None):
    """Return the :data:`ObserverState` of ``designs`` (one, or one per element, sharing C and the outputs).

    ``select`` (4, n_meas) picks the measurement from the sensors' output; ``limit`` (V, 0: none) and
    ``delay`` (samples) describe how the command becomes the applied voltage; ``ehat`` is the (N,)
    array e_hat is written into (a law's external-estimate input, or a new one).
    """
    designs = list(designs)
    d0 = designs[0]
    n, nm = d0.Phi.shape[0], d0.C.shape[0]
    same = all(np.array_equal(d.M, d0.M) and np.array_equal(d.Phi, d0.Phi) for d in designs)
    use = [d0] if same else designs
    if not same and len(designs) != batch:
        raise errors.ConfigError(f"{len(designs)} observer designs for a batch of {batch}; allowed: 1 or {batch}")
    c = np.ascontiguousarray
    return ObserverState(
        select=c(np.asarray(select, dtype=float)),
        c_t=c(d0.C.T),
        m_t=c(np.stack([d.M.T for d in use])),
        phi_t=c(np.stack([d.Phi.T for d in use])),
        gam=c(np.stack([d.Gam for d in use])) if not same else c(d0.Gam[None, :]),
        to_x=c(d0.to_x),
        to_z=c(d0.to_z),
        to_e=c(d0.to_e),
        limit=float(limit),
        low=np.array([-float(limit)]),
        high=np.array([float(limit)]),
        xp=np.zeros((batch, n)),
        xf=np.zeros((batch, n)),
        meas=np.zeros((batch, nm)),
        pred=np.zeros((batch, nm)),
        innov=np.zeros((batch, nm)),
        corr=np.zeros((batch, n)),
        xhat=np.zeros((batch, 4)),
        zhat=np.zeros((batch, 4)),
        ehat=np.zeros(batch) if ehat is None else ehat,
        hist=np.zeros((int(delay) + 1, batch)),
        count=np.zeros(1, dtype=np.int64),
        xq=np.zeros((batch, n)),
        ag=np.zeros((batch, n)),
        clamped=np.zeros(batch),
        clamp_work=np.zeros(batch),
    )


def reset_observer(st) -> None:
    """Start from rest: zero prediction, no command yet."""
    for arr in (st.xp, st.xf, st.xhat, st.zhat, st.ehat, st.hist, st.count):
        arr[...] = 0
