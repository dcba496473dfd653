"""A controller behind an estimator: the law receives x_hat from the estimator instead of the sensors' output.

:class:`EstimatedController` wraps any protocol controller (a built-in law, a baseline or a user's
class). At every sample it

1. runs the estimator on the sensors' output y (the encoders' positions; the estimator ignores
   the sensors' velocity estimates): x_hat, z_hat and, for the ESO and the Kalman filter, e_hat;
2. steps the wrapped law with x_hat as its measurement ("feed"); with ``combine`` "replace" or
   "both" the law also takes e_hat through its external-estimate input
   (:func:`udesmc.control.smc_kernel.use_external`): "replace" puts -e_hat where the UDE's term
   was (sign and sat subtract it), "both" subtracts it besides the UDE's;
3. advances the estimator's prediction with the applied voltage (the command of ``delay``
   samples ago, within the amplifier's limit).

Its kernel state (:data:`EstimatedState`) holds the estimator's and the law's states; its role
``control`` runs the three steps compiled, so the loop's per-sample body is the same as for a bare
law. The signals are the law's, then ``est_y``, ``est_y_dot``, ``est_y_ddot``, ``est_y_dddot``
(z_hat) and ``est_e`` (e_hat; not for the differentiator, which has none).

A user's class sees x_hat as ``y`` in ``step(t, y)`` and the whole estimate in
``context.estimate`` (:class:`udesmc.control.protocol.Estimate`: its arrays are filled before
each step).
"""

from __future__ import annotations

import numpy as np

from udesmc import jit
from udesmc.control.laws import ESTIMATOR_SIGNALS
from udesmc.estimation.observer import ObserverDesign

__all__ = ["EstimatedController", "EstimatedState", "ESTIMATE_SIGNALS"]

#: the signals the estimator adds (z_hat, then e_hat; declared in udesmc.control.laws)
ESTIMATE_SIGNALS = ESTIMATOR_SIGNALS

estimate = jit.role("estimate", 1)
predict = jit.role("predict", 1)
control = jit.role("control", 6)


@jit.kernel
def estimated_control(st, t, y, decay, r, u_out, sig_out):
    """One sample of the estimator and the law (the module docstring; the role ``control``)."""
    est = st.est
    estimate(est, y)
    n = st.n_law
    control(st.law, t, est.xhat, decay, r, u_out, sig_out[:n])
    sig_out[n : n + 4] = est.zhat.T  # z_hat's four components
    if st.has_e:
        sig_out[n + 4] = est.ehat
    predict(est, u_out)


#: the kernel state of a controller behind an estimator
EstimatedState = jit.state("EstimatedState", "est law n_law has_e", control=estimated_control)


class EstimatedController:
    """``inner`` behind the estimator whose kernel state is ``est_state`` (see the module docstring).

    Parameters
    ----------
    inner : controller
        The wrapped protocol controller (already built with the context that carries the estimate).
    est_state : kernel state
        :data:`udesmc.estimation.observer.ObserverState` or :data:`udesmc.estimation.levant.LevantState`.
    kernels : (estimate, predict, reset)
        The estimator's two kernels and its reset function.
    has_e : bool
        The estimator has an e_hat (its signal ``est_e`` is recorded).
    info : dict
        What is reported about the estimator (name, combine, bandwidths, ...).
    """

    def __init__(self, inner, est_state, kernels, has_e: bool, info: dict):
        self.inner, self.est_state = inner, est_state
        self._estimate, self._predict, self._reset = kernels
        self.has_e, self.info = bool(has_e), dict(info)
        self.sample_time = inner.sample_time
        self.batch = getattr(inner, "batch", est_state.xhat.shape[0])
        self.follows_reference_model = bool(getattr(inner, "follows_reference_model", False))
        self._names = ESTIMATE_SIGNALS if self.has_e else ESTIMATE_SIGNALS[:4]
        self._signals: dict[str, np.ndarray] = {}
        #: the observer design of each run (:class:`~udesmc.estimation.observer.ObserverDesign`; None for the
        #: differentiator), for the linear check
        self.designs: list[ObserverDesign] | None = None

    # ------------------------------------------------------------------ protocol
    @property
    def signals(self) -> dict:
        """The law's signals, then z_hat (and e_hat) of the same sample."""
        return self._signals

    def reset(self) -> None:
        """Reset the law and the estimator (the estimator starts from rest)."""
        self.inner.reset()
        self._reset(self.est_state)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Estimate from the sensors' output ``y``, step the law on x_hat, advance the prediction."""
        st = self.est_state
        self._estimate(st, y)
        u = self.inner.step(t, st.xhat)
        sig = dict(self.inner.signals)
        for j, name in enumerate(self._names[:4]):
            sig[name] = st.zhat[:, j].copy()
        if self.has_e:
            sig["est_e"] = st.ehat.copy()
        self._signals = sig
        self._predict(st, np.asarray(u, dtype=float))
        return u

    # ------------------------------------------------------------- compiled loop
    @property
    def kernel_signals(self):
        """The law's kernel signals and the estimator's (None when the law has none)."""
        inner = getattr(self.inner, "kernel_signals", None)
        if inner is None:
            return None
        return tuple(inner) + tuple((name, False) for name in self._names)

    def kernel(self):
        """Return the kernel state of the compiled loop, or None when the law has no kernel."""
        inner = self.inner.kernel() if callable(getattr(self.inner, "kernel", None)) else None
        if inner is None or self.kernel_signals is None:
            return None
        return EstimatedState(self.est_state, inner, len(self.inner.kernel_signals), self.has_e)

    def kernel_inputs(self, times: np.ndarray):
        """Return the law's block inputs (decay, r) at ``times``."""
        return self.inner.kernel_inputs(times)
