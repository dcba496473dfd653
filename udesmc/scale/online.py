"""Run metrics computed while a batch runs, so that a batch keeps no trajectory.

:class:`OnlineMetrics` is an ``on_block`` callback of
:func:`udesmc.simulation.rig.simulate_rig`: it takes each block of samples as the loop hands it over and keeps only what
the metrics of :func:`udesmc.testbed.scenario.run_metrics` need: sums of
squares for the tracking RMS, maxima, counts, and the applied voltage and sigma
over the chatter window (the spectral metrics need the whole window). Memory:
16 bytes per plant and sample of the window (0.8 of a default 10 s run) against
about 300 for a full trajectory. The numbers equal those of ``run_metrics`` on
the full trajectory (``tests/scale/test_montecarlo.py``): the sums of squares
carry the running sum into each block's reduction, so the rows are added in
the same order; the true lumped uncertainty is computed per block, which may
change its last bit.

:func:`run_online` builds a batch (:func:`udesmc.testbed.scenario.build`) and
runs it this way.
"""

from __future__ import annotations

import numpy as np

from udesmc import metrics
from udesmc.simulation.rig import simulate_parts
from udesmc.testbed import scenario
from udesmc.testbed.results import RunMetrics, TrackingRMS

__all__ = ["BYTES_PER_PLANT_SAMPLE", "OnlineMetrics", "run_online"]

#: bytes kept per plant and sample by OnlineMetrics (voltage and sigma over the window), plus headroom
BYTES_PER_PLANT_SAMPLE = 24


class OnlineMetrics:
    """The metrics of :func:`~udesmc.testbed.scenario.run_metrics`, accumulated block by block.

    Parameters
    ----------
    batch : int
        N.
    times : array (K,)
        The sample times of the run (the loop's ``traj.t``).
    """

    def __init__(self, batch: int, times: np.ndarray):
        self.t = np.asarray(times, dtype=float)
        K = self.t.size
        self.dt = float(self.t[1] - self.t[0])
        start = min(scenario.CHATTER_WINDOW_START, self.t[-1] / 2)
        self.w0 = int(np.searchsorted(self.t, start - 1e-12))  # as Trajectory.window
        N, Kw = int(batch), K - self.w0
        self.N, self.K = N, K
        self.sq = np.zeros((N, 4))
        self.max_u = np.full(N, -np.inf)
        self.max_v = np.full(N, -np.inf)
        self.saturated = np.zeros(N, dtype=np.int64)
        self.outside = np.zeros(N, dtype=np.int64)
        self.est_max = np.full(N, -np.inf)
        self.volts = np.zeros((N, Kw))
        self.sigma = np.zeros((N, Kw))
        self.has = {"sigma": False, "branch": False, "e_hat": False}
        self.seen = 0

    def __call__(self, block, c0: int, c1: int) -> None:
        """Take the samples c0 .. c1 - 1 (a block Trajectory with z, z_m, voltage, saturated, e_true)."""
        B = block.u.shape[1]
        err = block.extra["z"] - block.extra["z_m"]
        # the running sum as the first row: numpy then adds the rows in the order a reduction over
        # the whole run does, so the sums are the same numbers
        self.sq = np.concatenate([self.sq[:, None, :], err * err], axis=1).sum(axis=1)
        self.max_u = np.maximum(self.max_u, np.max(np.abs(block.u), axis=1))
        volts = block.extra["voltage"]
        self.max_v = np.maximum(self.max_v, np.max(np.abs(volts), axis=1))
        self.saturated += np.count_nonzero(block.extra["saturated"], axis=1)
        sig = block.signals
        for name in self.has:
            self.has[name] = name in sig
        if "branch" in sig:
            self.outside += np.count_nonzero(sig["branch"], axis=1)
        lo = max(self.w0, c0)  # the part of the block inside the window
        if lo < c0 + B:
            rows = slice(lo - c0, B)
            cols = slice(lo - self.w0, c0 + B - self.w0)
            self.volts[:, cols] = volts[:, rows]
            if "sigma" in sig:
                self.sigma[:, cols] = sig["sigma"][:, rows]
            if "e_hat" in sig:
                gap = np.abs(block.extra["e_true"][:, rows] - sig["e_hat"][:, rows])
                self.est_max = np.maximum(self.est_max, np.max(gap, axis=1))
        self.seen += B

    def result(self, rule: metrics.StatusRule | None = None) -> list[RunMetrics]:
        """Return one :class:`~udesmc.testbed.results.RunMetrics` per run, as ``run_metrics`` gives.

        The chatter metrics come from the one definition, :func:`udesmc.testbed.scenario.chatter_metrics`
        (with the status rule ``rule``, default thresholds).
        """
        if self.seen != self.K:
            raise RuntimeError(f"OnlineMetrics saw {self.seen} of {self.K} samples")
        chat = scenario.chatter_metrics(self.volts, self.sigma, self.dt, rule)
        rms = np.sqrt(self.sq / self.K)
        out = []
        for i in range(self.N):
            out.append(
                RunMetrics(
                    tracking_rms=TrackingRMS(*(float(rms[i, j]) for j in range(4))),
                    max_abs_control=float(self.max_u[i]),
                    max_abs_voltage=float(self.max_v[i]),
                    saturation_fraction=float(self.saturated[i] / self.K),
                    fraction_outside_layer=float(self.outside[i] / self.K) if self.has["branch"] else 0.0,
                    estimation_error_max=float(self.est_max[i]) if self.has["e_hat"] else None,
                    chatter=chat[i],
                )
            )
        return out


def run_online(configs, stepping: str = "auto", base_dir=None) -> list[RunMetrics]:
    """Run the configs as one batch keeping no trajectory; the metrics of each run."""
    parts = scenario.build(configs, stepping=stepping, base_dir=base_dir)
    cfg = configs[0]
    samples = int(round(cfg.run.t_final / cfg.controller.sample_time)) + 1
    acc = OnlineMetrics(len(configs), np.arange(samples) * cfg.controller.sample_time)
    try:
        delay = cfg.plant.computation_delay_samples
        simulate_parts(parts, cfg.run.t_final, delay_samples=delay, record=(), on_block=acc)
    finally:
        parts.plant.close()
    return acc.result()
