"""Running the chatter study's jobs and reducing each run to a row of metrics; the status of a row.

:func:`run_jobs` executes :class:`~udesmc.chatter.plan.RigJob` and
:class:`~udesmc.chatter.plan.LinearJob` items on worker processes
(:func:`udesmc.parallel.map_or_serial`) and returns, per job, one row per run:
:class:`RigRow` (testbed runs; a diverging run is a row with status
``"diverges"``, never a crash) or :class:`LinearRow` (the Sec. 5 loop).
:func:`classify` gives a rig row its status by the project's one status rule
(:func:`udesmc.metrics.status`, ``docs/status-rule.md``); :func:`case_metrics`
adds the chatter frequency where the rule finds a cycle.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import signal

from udesmc import metrics
from udesmc.chatter import lagged_loop
from udesmc.chatter.plan import SEC5_A, SEC5_B, SEC5_DA, SEC5_DB, SEC5_S, LinearJob, RigJob
from udesmc.chatter.rig_loop import predict_rig
from udesmc.control.smc import ControllerConfig, SlidingModeController
from udesmc.errors import SimulationDiverged
from udesmc.parallel import map_or_serial
from udesmc.testbed.scenario import CHATTER_WINDOW_START, HF_CUTOFF_HZ, run_scenarios

__all__ = [
    "METRIC_KEYS",
    "SIGMA_KEYS",
    "LinearRow",
    "RigRow",
    "case_metrics",
    "classify",
    "hf_amplitude",
    "run_job",
    "run_jobs",
    "run_linear_job",
    "run_rig_job",
]

#: the chatter metrics every row carries (udesmc.metrics.chatter_metrics, docs/chatter-metrics.md);
#: the row's f_ch_hz is added by case_metrics with the study's status rule
METRIC_KEYS = ("rms_sigma", "amplitude", "f_dominant_hz", "tv_rate", "hf_ratio", "zero_crossing_rate")
#: metrics of sigma: None for a controller that has no sliding variable (a user's class, the LQR)
SIGMA_KEYS = ("rms_sigma", "amplitude", "zero_crossing_rate", "chatter_amplitude_hf")


def _flat(chatter: Mapping, i: int | None = None) -> dict:
    """Pick the METRIC_KEYS of a chatter mapping (element i of arrays, or scalars)."""
    pick = (lambda v: float(v[i])) if i is not None else float
    return {k: pick(chatter[k]) for k in METRIC_KEYS}


@dataclass
class RigRow:
    """One testbed run of a :class:`RigJob`.

    status : "ok" or "diverges" (the run raised SimulationDiverged at ``diverged_at_s``).
    metrics : the flat metrics (None when it diverged).
    prediction : :func:`udesmc.chatter.rig_loop.predict_rig` (None when not asked for).
    sustained : whether sigma's high-frequency part is sustained (None when not asked for).
    """

    status: str
    metrics: dict | None = None
    prediction: dict | None = None
    sustained: bool | None = None
    diverged_at_s: float | None = None

    @property
    def chatters_or_diverges(self) -> bool:
        """A layer-width scan counts the width as "not calm": a sustained cycle, or divergence."""
        return self.status != "ok" or self.sustained is not False


@dataclass
class LinearRow:
    """One element of a :class:`LinearJob`: metrics and whether the limit cycle is sustained."""

    metrics: dict
    sustained: bool


def classify(row: RigRow, rule: metrics.StatusRule) -> str:
    """Return the status of a run by :func:`udesmc.metrics.status` with the thresholds ``rule``.

    "diverges": numerical divergence, |theta| beyond the watchdog, or a commanded voltage beyond
    ``rule.control_diverges_volts`` (an unstable loop whose growth the plant's inertia has not yet turned
    into a large angle); "chatters": E_HF above ``rule.hf_ratio_chatters`` and the RMS of the voltage
    above 20 Hz above ``rule.hf_rms_floor_volts``; otherwise "stable".
    """
    if row.status == "diverges":
        return metrics.status(rule, diverged=True)
    m = row.metrics
    assert m is not None, "a run that did not diverge has metrics"
    return metrics.status(
        rule,
        diverged=False,
        hf_ratio=m["hf_ratio"],
        hf_rms=m["hf_rms_volts"],
        max_abs_theta=m["max_abs_theta"],
        max_abs_control=m["max_abs_control"],
    )


def case_metrics(row: RigRow, rule: metrics.StatusRule) -> dict | None:
    """Return the row's metrics with ``e_hf`` (= hf_ratio) and ``f_ch_hz``.

    ``f_ch_hz`` is the dominant frequency of the applied voltage where the rule finds a cycle
    (:func:`udesmc.metrics.cycle_frequency`), else None (not defined: no cycle).
    """
    m = row.metrics
    if m is None:
        return None
    f = metrics.cycle_frequency(rule, m["f_dominant_hz"], m["hf_ratio"], m["hf_rms_volts"])[0]
    return {**m, "e_hf": m["hf_ratio"], "f_ch_hz": f}


def hf_amplitude(x: np.ndarray, dt: float, cutoff_hz: float = HF_CUTOFF_HZ) -> np.ndarray:
    """Half peak-to-peak of x high-passed at cutoff_hz (4th-order Butterworth, zero phase): the chatter part."""
    sos = signal.butter(4, cutoff_hz, btype="highpass", fs=1.0 / dt, output="sos")
    y = signal.sosfiltfilt(sos, x, axis=-1)
    n = y.shape[-1]
    y = y[..., n // 10 : n - n // 10]  # drop the filter's edge transients
    return 0.5 * (y.max(axis=-1) - y.min(axis=-1))


def _sustained_hf(s: np.ndarray, dt: float) -> bool:
    """Sigma high-passed at HF_CUTOFF_HZ (causal) keeps SUSTAINED_RATIO of its peak-to-peak into the last quarter."""
    sos = signal.butter(4, HF_CUTOFF_HZ, btype="highpass", fs=1.0 / dt, output="sos")
    y = signal.sosfilt(sos, s)
    q = len(y) // 4
    return bool(np.ptp(y[-q:]) >= lagged_loop.SUSTAINED_RATIO * np.ptp(y[-2 * q : -q]) and np.ptp(y[-q:]) > 0)


def run_rig_job(job: RigJob) -> list[RigRow]:
    """Run the configs as one batch; on divergence rerun them one by one so each gets its own row."""
    try:
        res = run_scenarios(list(job.configs))
    except SimulationDiverged as exc:
        if len(job.configs) == 1:
            return [RigRow("diverges", diverged_at_s=exc.time)]
        return [row for cfg in job.configs for row in run_rig_job(RigJob((cfg,), job.predict_above_hz, job.sustain))]
    tr = res.trajectory
    dt = float(tr.t[1] - tr.t[0])
    w = tr.window(min(CHATTER_WINDOW_START, tr.t[-1] / 2))
    sigma = tr.signals.get("sigma")
    hf_amp = hf_amplitude(sigma[:, w], dt) if sigma is not None else None
    hf_rms = metrics.high_frequency_rms(tr.extra["voltage"][:, w], dt, HF_CUTOFF_HZ)
    rows = []
    for i, cfg in enumerate(job.configs):
        m = res.metrics[i]
        flat = _flat(m.chatter)
        flat.update(
            tracking_rms=m.tracking_rms.to_dict(),
            max_abs_control=m.max_abs_control,
            saturation_fraction=m.saturation_fraction,
            hf_rms_volts=float(hf_rms[i]),
            chatter_amplitude_hf=None if hf_amp is None else float(hf_amp[i]),
            fraction_outside_layer=m.fraction_outside_layer,
            max_abs_theta=float(np.max(np.abs(tr.x[i, :, 0]))),
        )
        if sigma is None:
            flat.update({k: None for k in SIGMA_KEYS})
        pred = predict_rig(cfg, job.predict_above_hz) if job.predict_above_hz is not None else None
        rows.append(RigRow("ok", flat, pred, _sustained_hf(sigma[i, w], dt) if job.sustain else None))
    return rows


def run_linear_job(job: LinearJob, hf_ratio_threshold: float = metrics.StatusRule.hf_ratio_chatters) -> list[LinearRow]:
    """Run the Sec. 5 true plant with per-element lag and delay, under the SMC of ``job.law`` (conventional surface).

    ``f_ch_hz`` is the Welch peak of the command where the cycle is sustained and E_HF exceeds
    ``hf_ratio_threshold``, else None (the Sec. 5 input is not a voltage: the rule's volt floor does
    not apply); ``f_dominant_hz`` is the Welch peak in every case.
    """
    st = job.setup
    h = st.sample_time
    n_delay = np.rint(np.asarray(job.delays_s) / h).astype(int)
    # one width per batch element (the controller broadcasts eps); ControllerConfig.eps is annotated float only
    cfg = ControllerConfig(
        law=job.law, surface="conventional", k=st.k, rho=st.rho, eps=np.asarray(job.eps, float), sample_time=h
    )
    ctl = SlidingModeController(cfg, SEC5_A, SEC5_B, SEC5_S, batch=len(job.lags))
    run = lagged_loop.simulate_lagged(
        ctl, SEC5_A + SEC5_DA, SEC5_B + SEC5_DB, job.lags, n_delay, list(st.x0), st.t_final
    )
    cyc = lagged_loop.measured_cycle(run, st.window_start)
    w = run.window(st.window_start)
    ch = metrics.chatter_metrics(run.u[:, w], run.signals["sigma"][:, w], h, HF_CUTOFF_HZ)
    rms_x = np.sqrt(np.mean(run.x[:, w] ** 2, axis=1))
    rows = []
    for i in range(len(job.lags)):
        m = _flat(ch, i)
        sustained = bool(cyc["sustained"][i])
        cycle = sustained and m["hf_ratio"] > hf_ratio_threshold
        m.update(
            tracking_rms={"x1": float(rms_x[i, 0]), "x2": float(rms_x[i, 1])},
            max_abs_control=float(np.max(np.abs(run.u[i]))),
            cycle_amplitude=float(cyc["amplitude"][i]),
            cycle_f_hz=float(cyc["f_ch_hz"][i]),
            e_hf=m["hf_ratio"],
            f_ch_hz=m["f_dominant_hz"] if cycle else None,
        )
        rows.append(LinearRow(m, sustained))
    return rows


def run_job(job: RigJob | LinearJob) -> list:
    """Run one job and return its rows."""
    return run_linear_job(job) if isinstance(job, LinearJob) else run_rig_job(job)


def run_jobs(jobs: list, workers: int) -> list[list]:
    """Run every job on ``workers`` processes and return their rows, in the order given."""
    return map_or_serial(run_job, jobs, workers)
