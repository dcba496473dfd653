"""Sampled-data closed loop of an :class:`UncertainLinearPlant` and a controller."""

from __future__ import annotations

import numpy as np

from udesmc import errors
from udesmc.control.smc import SlidingModeController
from udesmc.plants.linear import UncertainLinearPlant
from udesmc.simulation.trajectory import Trajectory, first_bad_sample

#: |x| above this is taken as divergence
DIVERGENCE_LIMIT = 1e8
#: samples per block of precomputed disturbance values
BLOCK = 2048


def simulate_linear(plant: UncertainLinearPlant, controller: SlidingModeController, disturbance,
                    x0, t_final: float, integration_step: float | None = None, *,
                    record=None, decimate: int = 1) -> Trajectory:
    """Run N closed loops from x0 until t_final.

    The controller samples every ``controller.config.sample_time`` seconds and
    its output is held (ZOH); the plant advances in ``integration_step``
    steps, which must divide the sample time (default: the sample time).

    Parameters
    ----------
    plant : UncertainLinearPlant
    controller : SlidingModeController
        Its batch size N sets the number of runs.
    disturbance : callable
        v(t): a scalar t gives shape (N,), times of shape (M,) give (N, M)
        (e.g. a :class:`~udesmc.signals.DisturbanceBank`).
    x0 : array (n,) or (N, n)
        Initial states.
    t_final : float
        Run length in seconds (> 0).
    integration_step : float, optional
        Plant step delta in seconds.
    record : sequence of str, optional
        The :class:`Trajectory` fields to keep (default: all).
    decimate : int
        Keep every ``decimate``-th sample (default: every sample).

    Raises
    ------
    SimulationDiverged
        If the state becomes non-finite or exceeds ``DIVERGENCE_LIMIT``.
    """
    h = controller.config.sample_time
    errors.positive("t_final", t_final)
    delta = h if integration_step is None else errors.positive("integration_step", integration_step)
    substeps = errors.integer_multiple("sample_time", h, delta, "integration_step")
    N, n = controller.batch, plant.n
    x0_arr = np.asarray(x0, dtype=float)
    if x0_arr.shape not in ((n,), (N, n), (1, n)):
        raise errors.ConfigError(f"x0 has shape {x0_arr.shape}; allowed: ({n},) or ({N}, {n})")
    x = np.array(np.broadcast_to(x0_arr, (N, n)))
    if not np.all(np.isfinite(x)):
        raise errors.ConfigError(f"x0 = {x0!r} is not allowed; allowed: finite reals")
    if not isinstance(decimate, (int, np.integer)) or decimate < 1:
        raise errors.ConfigError(f"decimate = {decimate!r} is not allowed; allowed: an integer >= 1")
    samples = int(round(t_final / h)) + 1
    kept = (samples - 1) // decimate + 1
    traj = Trajectory.allocate(N, kept, n, h * decimate, fields=record)
    rec = {f: getattr(traj, f).shape[1] > 0 for f in ("x", "u", "sigma", "sigma_star", "u_eq", "u_n",
                                                      "e_hat", "e_true", "disturbance", "branch")}
    # e = D x + E u + v is computed after the loop when its inputs are kept
    post_e = rec["e_true"] and rec["x"] and rec["u"] and rec["disturbance"]
    online_e = rec["e_true"] and not post_e
    phi, gam, psi, nodes = plant.sample_map(delta, substeps, N)
    shared = phi.ndim == 2
    phiT = phi.T if shared else None
    controller.reset()
    sig = controller.signals
    Q = len(nodes)
    t_all = np.arange(samples) * h
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is reported, not warned about
        for k0 in range(0, samples, BLOCK):
            k1 = min(samples, k0 + BLOCK)
            tk = t_all[k0:k1]
            vk = disturbance(tk)
            vq = disturbance((tk[:, None] + nodes[None, :]).ravel()).reshape(N, k1 - k0, Q)
            vq = np.ascontiguousarray(vq.transpose(1, 0, 2))  # (block, N, Q)
            for k in range(k0, k1):
                u = controller.step(k * h, x)
                if k % decimate == 0:
                    j = k // decimate
                    if rec["x"]:
                        traj.x[:, j] = x
                    if rec["u"]:
                        traj.u[:, j] = u
                    if rec["sigma"]:
                        traj.sigma[:, j] = sig.sigma
                    if rec["sigma_star"]:
                        traj.sigma_star[:, j] = sig.sigma_star
                    if rec["u_eq"]:
                        traj.u_eq[:, j] = sig.u_eq
                    if rec["u_n"]:
                        traj.u_n[:, j] = sig.u_n
                    if rec["e_hat"]:
                        traj.e_hat[:, j] = sig.e_hat
                    if rec["branch"]:
                        traj.branch[:, j] = sig.branch
                    if rec["disturbance"]:
                        traj.disturbance[:, j] = vk[:, k - k0]
                    if online_e:
                        traj.e_true[:, j] = plant.lumped_uncertainty(x, u, vk[:, k - k0])
                if shared:
                    x = x @ phiT + u[:, None] * gam + vq[k - k0] @ psi
                else:
                    x = (np.einsum("nij,nj->ni", phi, x) + u[:, None] * gam
                         + np.einsum("nq,nqi->ni", vq[k - k0], psi))
            if not (np.all(np.isfinite(x)) and np.max(np.abs(x)) < DIVERGENCE_LIMIT):
                _raise_diverged(traj, rec["x"], decimate, k0, x, k1 * h, h)
    if post_e:
        traj.e_true[:] = plant.lumped_uncertainty(traj.x, traj.u, traj.disturbance)
    return traj


def _raise_diverged(traj: Trajectory, have_x: bool, decimate: int, k0: int, x: np.ndarray, t_end: float, h: float):
    """Raise with the time and state of the first recorded sample beyond the limit
    (or the state at the end of the block when x is not recorded)."""
    if have_x:
        j0 = k0 // decimate
        hit = first_bad_sample(traj.x[:, j0:], DIVERGENCE_LIMIT)
        if hit is not None:
            run, j = hit
            raise errors.SimulationDiverged((j0 + j) * decimate * h, traj.x[run, j0 + j], where=f"x of run {run}")
    run, _ = first_bad_sample(x[:, None, :], DIVERGENCE_LIMIT)
    raise errors.SimulationDiverged(t_end, x[run], where=f"x of run {run}")
