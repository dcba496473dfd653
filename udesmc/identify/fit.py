"""The fit: bounded least squares on the training windows, then honest 95 % intervals.

:func:`run_fit` calls :func:`mujoco.sysid.optimize` (its ``"mujoco"`` backend,
:func:`mujoco.minimize.least_squares`, a box-constrained Levenberg-Marquardt method whose
finite-difference Jacobian evaluates all its columns in one call, hence one rollout batch)
on the decision vector of scaled values (each key's value over its scale, so that every
variable is of order 1), and stops when a step moves the estimate by less than
:data:`CONVERGED_SE` standard errors. The runner fits twice: the keys alone with every window
from its measured start, then from there the keys with every window's start
(:class:`udesmc.identify.replay.MujocoReplay`, ``free_starts``): the start corrections are
nuisance parameters, so the error of a start measured from noisy, quantised positions is not
left in the residual, where it lasts the whole window.

:func:`intervals` turns the Jacobian J and the residual r at the optimum into intervals that
stay honest when the residuals are not independent (quantisation, a model error that lasts):
the keys' covariance is the keys' block of the sandwich
``H^-1 M H^-1`` with ``H = J^T J`` and M the Newey-West (Bartlett) sum of the lagged
products of ``g_k = J_k^T r_k`` within each window, with a bandwidth of twice the residuals'
integrated autocorrelation time (Sokal's automatic window). With independent residuals it
equals the textbook ``s^2 H^-1`` that :func:`mujoco.sysid.calculate_intervals` returns,
which is reported beside it. The quantile is Student's t with n/tau - p degrees of freedom.

A parameter is *identifiable* when its interval is finite and its half-width is at most
:data:`IDENTIFIABLE_HALF_WIDTH` of its scale; the report names the strongly correlated pairs
(|rho| > :data:`STRONG_CORRELATION`) and the direction of the smallest eigenvalue of the keys'
information once the starts are fitted too (the Schur complement of the scaled ``J^T J``,
:func:`key_information`).
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass

import numpy as np
from scipy import stats

__all__ = [
    "FD_STEP",
    "IDENTIFIABLE_HALF_WIDTH",
    "CONVERGED_SE",
    "MAX_ITERATIONS",
    "SINGULAR_RATIO",
    "STRONG_CORRELATION",
    "FitResult",
    "autocorrelation_time",
    "intervals",
    "key_information",
    "run_fit",
]

#: a parameter is identifiable when its 95 % half-width is at most this fraction of its scale
IDENTIFIABLE_HALF_WIDTH = 0.1
#: correlations above this (in magnitude) are reported as strong
STRONG_CORRELATION = 0.95
#: eigenvalues of the scaled J^T J below this fraction of the largest are treated as zero
SINGULAR_RATIO = 1e-12
#: the finite-difference step of the Jacobian, in scaled units (relative to each key's scale)
FD_STEP = 1e-6
#: iterations of the least-squares solver at most
MAX_ITERATIONS = 40
#: the fit stops when its last step moved the estimate by less than this many standard errors: a
#: reduction of the objective y below CONVERGED_SE^2 y / n (n residuals; y / n is half the residual
#: variance, so 2 dy / s^2 is the step's squared length in standard errors)
CONVERGED_SE = 0.01


@dataclass
class FitResult:
    """The optimum (scaled decision vector), the Jacobian and residual there, and the solver's log."""

    x: np.ndarray
    x0: np.ndarray
    jacobian: np.ndarray
    residual: np.ndarray
    summary: dict


class _Converged(Exception):
    """The iteration callback's stop: the last step was shorter than :data:`CONVERGED_SE` standard errors."""

    def __init__(self, trace):
        super().__init__("converged")
        self.trace = list(trace)


def _stop_when_converged(trace) -> None:
    """Raise :class:`_Converged` after a step shorter than CONVERGED_SE (callback of mujoco.minimize.least_squares)."""
    last = trace[-1]
    if last.residual is None or last.jacobian is None:
        return
    if 0.0 <= last.reduction < CONVERGED_SE**2 * last.objective / last.residual.size:
        raise _Converged(trace)


def run_fit(replay, max_iterations: int = MAX_ITERATIONS, start=None) -> FitResult:
    """Fit the replay's keys on its windows; return the optimum with J and r evaluated there.

    ``start``: the decision vector to start from (default the replay's initial values). The solver
    stops at its own tolerances or when a step moves the estimate by less than :data:`CONVERGED_SE`
    standard errors; the point returned is the one that step started from, with its J and r.
    """
    tb = replay.toolbox
    if start is not None:
        replay.params.update_from_vector(np.asarray(start, dtype=float))
    x0 = replay.params.as_vector().copy()
    log = io.StringIO()
    t0 = time.perf_counter()
    try:
        _, result = tb.optimize(
            replay.params,
            replay.residual_fn,
            optimizer="mujoco",
            verbose=False,
            max_iters=max_iterations,
            eps=FD_STEP,
            xtol=1e-7,
            gtol=1e-10,
            x_scale=None,
            output=log,
            iter_callback=_stop_when_converged,
        )
        x = np.asarray(result.x, dtype=float).ravel()
        residual = replay.residuals(x)
        jacobian = np.asarray(result.jac, dtype=float)
        objective = result.extras.get("objective", [])
        lines = [line for line in log.getvalue().splitlines() if line.startswith("Terminated")]
        termination = lines[-1] if lines else ""
    except _Converged as stop:
        last = stop.trace[-1]
        x = np.asarray(last.candidate, dtype=float).ravel()
        residual = np.asarray(last.residual, dtype=float).ravel()
        jacobian = np.asarray(last.jacobian, dtype=float)
        objective = [entry.objective for entry in stop.trace]
        termination = (
            f"converged after {len(stop.trace) - 1} iterations: the next step moved the estimate by less than "
            f"{CONVERGED_SE:g} standard errors (objective reduction {last.reduction:.3g})"
        )
    elapsed = time.perf_counter() - t0
    summary = {
        "method": "mujoco.sysid.optimize, optimizer 'mujoco' (mujoco.minimize.least_squares: box-constrained "
        "Levenberg-Marquardt, forward-difference Jacobian in one rollout batch)",
        "iterations": max(0, len(objective) - 1),
        "objective_initial": float(objective[0]) if objective else None,
        "objective_final": float(0.5 * residual @ residual),
        "termination": termination,
        "seconds": elapsed,
        "fd_step_scaled": FD_STEP,
        "residuals": int(residual.size),
    }
    return FitResult(x, x0, jacobian, residual, summary)


def autocorrelation_time(residual: np.ndarray) -> float:
    """Integrated autocorrelation time of (windows, K, channels) residuals: 1 + 2 sum of rho_l, Sokal's window."""
    r = residual - residual.mean(axis=1, keepdims=True)
    n = r.shape[1]
    size = 1 << int(np.ceil(np.log2(2 * n)))
    spectrum = np.fft.rfft(r, size, axis=1)
    acov = np.fft.irfft(spectrum * np.conj(spectrum), size, axis=1)[:, :n].sum(axis=(0, 2))
    if acov[0] <= 0:
        return 1.0
    rho = acov / acov[0]
    tau = 1.0
    for lag in range(1, n):
        tau = 1.0 + 2.0 * rho[1 : lag + 1].sum()
        if lag >= 5.0 * max(tau, 1.0):
            break
    return float(max(tau, 1.0))


def _inverse(h: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pseudo-inverse of the symmetric ``h`` (eigenvalues below SINGULAR_RATIO of the largest dropped)."""
    lam, vec = np.linalg.eigh(h)
    keep = lam > SINGULAR_RATIO * max(lam.max(), 0.0)
    inv = (vec[:, keep] / lam[keep]) @ vec[:, keep].T
    return inv, lam, vec


def key_information(h: np.ndarray, p: int) -> np.ndarray:
    """Return the information about the first ``p`` variables left after the others are fitted too.

    The Schur complement ``H_kk - H_kn H_nn^+ H_nk`` of the nuisance block (the windows' start
    corrections) in ``h``; ``h`` itself when there is none.
    """
    if p == h.shape[0]:
        return h
    nuisance_inv, _, _ = _inverse(h[p:, p:])
    return h[:p, :p] - h[:p, p:] @ nuisance_inv @ h[p:, :p]


def intervals(fit: FitResult, shape: tuple[int, int, int], scales: np.ndarray, toolbox) -> dict:
    """95 % intervals, covariance and correlation of the fitted values (physical units), see the module docstring.

    ``scales`` are the keys'; decision variables after them (the windows' start corrections) are
    nuisance parameters: they widen the keys' intervals (the marginal covariance) and are not reported.
    """
    n_windows, length, channels = shape
    p_all, p = fit.x.size, scales.size
    r = fit.residual.reshape(n_windows, length, channels)
    jac = fit.jacobian.reshape(n_windows, length, channels, p_all)
    h = fit.jacobian.T @ fit.jacobian
    inv, _, _ = _inverse(h)
    info = key_information(h, p)
    lam, vec = np.linalg.eigh(info)
    tau = autocorrelation_time(r)
    bandwidth = int(min(length - 1, max(1, np.ceil(2.0 * tau))))
    g = np.einsum("wkc,wkcp->wkp", r, jac)
    meat = np.einsum("wkp,wkq->pq", g, g)
    for lag in range(1, bandwidth + 1):
        gamma = np.einsum("wkp,wkq->pq", g[:, lag:], g[:, :-lag])
        meat += (1.0 - lag / (bandwidth + 1.0)) * (gamma + gamma.T)
    dof = max(1.0, fit.residual.size / tau - p_all)
    cov = (inv @ meat @ inv)[:p, :p] * fit.residual.size / max(1.0, fit.residual.size - p_all)
    quantile = float(stats.t.ppf(0.975, dof))
    undetermined = np.zeros(p, dtype=bool)
    dropped = lam <= SINGULAR_RATIO * max(lam.max(), 0.0)
    if dropped.any():
        undetermined |= np.any(np.abs(vec[:, dropped]) > 1e-6, axis=1)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    half = np.where(undetermined, np.inf, quantile * sd)
    _, iid_half = toolbox.calculate_intervals([fit.residual], fit.jacobian)
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, 0.0)
    np.fill_diagonal(corr, 1.0)
    smallest = int(np.argmin(lam))
    return {
        "half_width": half * scales,
        "half_width_iid": np.asarray(iid_half, dtype=float)[:p] * scales,
        "std": sd * scales,
        "covariance": cov * np.outer(scales, scales),
        "correlation": corr,
        "condition_number": float(lam.max() / lam.min()) if lam.min() > 0 else float("inf"),
        "eigenvalues": lam,
        "weakest_direction": vec[:, smallest],
        "autocorrelation_time": tau,
        "bandwidth": bandwidth,
        "dof": dof,
        "quantile": quantile,
        "relative_half_width": half,
        "nuisance": p_all - p,
    }
