"""The runs of the Sec. 5 study: the setup read from the definition, the batches, and running them.

A :class:`Batch` is a set of runs of one law that advance together in one
closed loop (:func:`run_batch`); :func:`build_batches` derives every batch of
the report from ``experiments/section5.toml`` (:func:`read_setup` checks it and
applies ``--quick``). Every run is an :class:`Element`, derived from the
definition's defaults with :func:`dataclasses.replace`. The analysis of the
results is :mod:`udesmc.reproduce.section5_analysis`.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field, replace

import numpy as np

from udesmc import errors, metrics
from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.control.defaults import SMC_DEFAULTS
from udesmc.control.laws import SAT_READINGS
from udesmc.parallel import map_or_serial
from udesmc.plants import UncertainLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear

__all__ = [
    "FIXED",
    "HEAD_SECONDS",
    "READINGS",
    "TRACE_STRIDE",
    "Batch",
    "BatchResult",
    "Element",
    "Setup",
    "build_batches",
    "calibrated_batches",
    "key",
    "read_setup",
    "run_all",
    "run_batch",
]

#: keep every TRACE_STRIDE-th sample of the traces used for figures
TRACE_STRIDE = 10
#: the first HEAD_SECONDS of a traced run are kept at full rate, for the initial-control figure (Fig. 3)
HEAD_SECONDS = 0.2
#: the printed readings of eq. (9) that the report runs for Table 1 (``ControllerConfig.sat_reading``): all of them
READINGS = SAT_READINGS


@dataclass(frozen=True)
class Element:
    """One run of a batch: the per-run values (defaults: the engine's, :data:`udesmc.control.defaults.SMC_DEFAULTS`)."""

    disturbance: Disturbance
    eps: float = SMC_DEFAULTS["eps"]
    tau: float = SMC_DEFAULTS["tau"]
    rho: float = SMC_DEFAULTS["rho"]
    ude_order: int = SMC_DEFAULTS["ude_order"]
    gate_variable: str = SMC_DEFAULTS["gate_variable"]
    integrator_policy: str = SMC_DEFAULTS["integrator_policy"]
    surface: str | None = SMC_DEFAULTS["surface"]
    tag: str = ""


@dataclass(frozen=True)
class Setup:
    """The values every batch needs, read from the definition (``--quick`` applied)."""

    A: np.ndarray
    b: np.ndarray
    delta_A: np.ndarray
    delta_b: np.ndarray
    x0: np.ndarray
    s: np.ndarray
    k: float
    rho: float
    alpha: float
    gate_variable: str
    integrator_policy: str
    integrator_rule: str
    sample_time: float
    integration_step: float
    t_final: float
    rms_window: tuple[float, float]
    hf_cutoff_hz: float
    disturbances: dict[str, Disturbance]

    @property
    def sb(self) -> float:
        """S b, the input gain of the sliding variable."""
        return float(self.s @ self.b)

    @property
    def sigma0(self) -> float:
        """sigma(0) = s x0."""
        return float(self.s @ self.x0)

    @property
    def E(self) -> float:
        """The input uncertainty E of delta_b = b E (Assumption 1)."""
        return float(np.linalg.pinv(self.b[:, None])[0] @ self.delta_b)

    def element(self, disturbance: Disturbance, **values) -> Element:
        """Return an :class:`Element` with the definition's rho, gate variable and integrator policy, and ``values``."""
        base = Element(
            disturbance, rho=self.rho, gate_variable=self.gate_variable, integrator_policy=self.integrator_policy
        )
        return replace(base, **values)


@dataclass(frozen=True)
class Batch:
    """Runs of one law advanced together, and what to compute from them."""

    name: str
    law: str
    elements: tuple[Element, ...]
    setup: Setup
    sample_time: float
    integration_step: float
    t_final: float
    window: tuple[float, float]
    traces: tuple[int, ...] = ()  # element indices whose decimated traces are kept
    record: tuple[str, ...] | None = None
    decimate: int = 1
    sat_reading: str = "standard"  # ControllerConfig.sat_reading (law "sat" only)

    def index(self, tag: str) -> int:
        """Position of the element tagged ``tag``."""
        return [e.tag for e in self.elements].index(tag)


@dataclass
class BatchResult:
    """What a run of one :class:`Batch` gives: its metrics per element, the time axis, the kept traces, seconds."""

    name: str
    metrics: dict = field(default_factory=dict)  # name -> (N,) array
    t: np.ndarray | None = None
    traces: dict = field(default_factory=dict)  # element index -> {signal: array}
    seconds: float = 0.0


def _controller(batch: Batch) -> SlidingModeController:
    s = batch.setup
    el = batch.elements
    surfaces = tuple(e.surface for e in el)
    cfg = ControllerConfig(
        law=batch.law,
        surface=None if all(v is None for v in surfaces) else surfaces,
        k=s.k,
        alpha=s.alpha,
        integrator_rule=s.integrator_rule,
        sample_time=batch.sample_time,
        eps=np.array([e.eps for e in el]),
        tau=np.array([e.tau for e in el]),
        rho=np.array([e.rho for e in el]),
        ude_order=tuple(e.ude_order for e in el),
        gate_variable=tuple(e.gate_variable for e in el),
        integrator_policy=tuple(e.integrator_policy for e in el),
        sat_reading=batch.sat_reading,
    )
    return SlidingModeController(cfg, s.A, s.b, s.s, batch=len(el))


def run_batch(batch: Batch) -> BatchResult:
    """Simulate a batch and reduce it to metrics (and a few decimated traces)."""
    t0 = time.perf_counter()
    s = batch.setup
    plant = UncertainLinearPlant(s.A, s.b, s.delta_A, s.delta_b)
    ctrl = _controller(batch)
    bank = DisturbanceBank([e.disturbance for e in batch.elements])
    traj = simulate_linear(
        plant, ctrl, bank, s.x0, batch.t_final, batch.integration_step, record=batch.record, decimate=batch.decimate
    )
    w = traj.window(*batch.window)
    dt = traj.t[1] - traj.t[0]
    res = BatchResult(batch.name)
    m = res.metrics
    m["rms_sigma"] = metrics.rms(traj.signals["sigma"][:, w])
    if batch.record is None:
        m["peak_control"] = metrics.peak_abs(traj.u)
        m["initial_control"] = metrics.initial_abs(traj.u)
        m["sigma_max_window"] = metrics.peak_abs(traj.signals["sigma"][:, w])
        m["sigma_star_max_window"] = metrics.peak_abs(traj.signals["sigma_star"][:, w])
        e_tilde = traj.extra["e_true"] - traj.signals["e_hat"]
        m["estimation_error_max_window"] = metrics.peak_abs(e_tilde[:, w])
        m["mu_measured"] = metrics.peak_abs(np.diff(traj.extra["e_true"][:, w], axis=1) / dt)
        m["e_max_window"] = metrics.peak_abs(traj.extra["e_true"][:, w])
        m["fraction_outside"] = traj.signals["branch"][:, w].mean(axis=1)
        chat = metrics.chatter_metrics(traj.u[:, w], traj.signals["sigma"][:, w], dt, s.hf_cutoff_hz)
        for key, val in chat.items():
            m[f"chatter_{key}"] = val
        res.t = traj.t[::TRACE_STRIDE]
        head = int(HEAD_SECONDS / dt) + 1
        for i in batch.traces:
            res.traces[i] = {
                "x1": traj.x[i, ::TRACE_STRIDE, 0],
                "x2": traj.x[i, ::TRACE_STRIDE, 1],
                "u": traj.u[i, ::TRACE_STRIDE],
                "sigma": traj.signals["sigma"][i, ::TRACE_STRIDE],
                "sigma_star": traj.signals["sigma_star"][i, ::TRACE_STRIDE],
                "e": traj.extra["e_true"][i, ::TRACE_STRIDE],
                "e_hat": traj.signals["e_hat"][i, ::TRACE_STRIDE],
                "t_head": traj.t[:head],
                "u_head": traj.u[i, :head],
            }
    elif "branch" in batch.record:
        m["fraction_outside"] = traj.signals["branch"][:, w].mean(axis=1)
    res.seconds = time.perf_counter() - t0
    return res


def run_all(batches: dict[str, Batch], workers: int) -> dict[str, BatchResult]:
    """Run the batches, the longest first, on ``workers`` processes."""
    order = sorted(batches, key=lambda k: -len(batches[k].elements) * batches[k].t_final / batches[k].sample_time)
    return dict(zip(order, map_or_serial(run_batch, [batches[k] for k in order], workers), strict=True))


# --------------------------------------------------------------------------- setup
#: structure of the definition this runner implements (other values are read from the TOML)
FIXED = {
    ("table1", "law"): "sat",
    ("table2", "law"): "proposed",
    ("ablation", "law"): "proposed",
    ("bounds", "law"): "proposed",
    ("fig3", "law"): "ude1",
    ("table3", "runs"): {
        "sat": {"law": "sat"},
        "ude1": {"law": "proposed", "ude_order": 1},
        "ude2": {"law": "proposed", "ude_order": 2},
    },
}


def _check_definition(d: dict) -> None:
    """Refuse a definition whose laws differ from the runner's (it reads each artifact's laws from its own code)."""
    for (sec, key), want in FIXED.items():
        if d[sec].get(key) != want:
            raise errors.ConfigError(
                f"section5.toml [{sec}] {key} = {d[sec].get(key)!r} is not supported; allowed: {want!r}"
            )
    # the bounds are measured on a Table 2 run, and Table 3's runs are Table 1 and Table 2 runs
    b, t1, t2, t3 = d["bounds"], d["table1"], d["table2"], d["table3"]
    checks = [
        ("bounds", key, b[key], ok, allowed)
        for key, ok, allowed in (
            ("ude_order", b["ude_order"] == t2["ude_order"], t2["ude_order"]),
            ("eps", b["eps"] == t2["eps"], t2["eps"]),
            ("tau", b["tau"] in t2["tau"], t2["tau"]),
            ("disturbance", b["disturbance"] in t2["disturbances"], t2["disturbances"]),
        )
    ]
    checks += [
        ("table3", key, t3[key], ok, allowed)
        for key, ok, allowed in (
            ("eps", t3["eps"] in t1["eps"] and t3["eps"] == t2["eps"], "in table1 eps and equal to table2 eps"),
            ("tau", t3["tau"] in t2["tau"], t2["tau"]),
            (
                "disturbance",
                t3["disturbance"] in t1["disturbances"] and t3["disturbance"] in t2["disturbances"],
                "one of table1 and table2 disturbances",
            ),
        )
    ]
    for sec, key, value, ok, allowed in checks:
        if not ok:
            raise errors.ConfigError(
                f"section5.toml [{sec}] {key} = {value!r} is not supported; "
                f"allowed: that of a Table {'2' if sec == 'bounds' else '1 and 2'} run "
                f"({allowed!r})"
            )
    if len(t1["eps"]) < 2 or list(t1["eps"]) != sorted(set(t1["eps"])):
        raise errors.ConfigError(
            f"section5.toml [table1] eps = {t1['eps']!r} is not supported; allowed: at least two increasing values"
        )


def read_setup(d: dict, quick: bool) -> Setup:
    """Return the values every batch needs, with --quick applied; checked."""
    _check_definition(d)
    plant, ctl, run = d["plant"], d["controller"], d["run"]
    q = d.get("quick", {}) if quick else {}
    w0, w1 = (float(v) for v in q.get("rms_window", run["rms_window"]))
    s = Setup(
        A=np.array(plant["A"], float),
        b=np.array(plant["b"], float),
        delta_A=np.array(plant["delta_A"], float),
        delta_b=np.array(plant["delta_b"], float),
        x0=np.array(plant["x0"], float),
        s=np.array(ctl["s"], float),
        k=float(ctl["k"]),
        rho=float(ctl["rho"]),
        alpha=float(ctl["alpha"]),
        gate_variable=ctl["gate_variable"],
        integrator_policy=ctl["integrator_policy"],
        integrator_rule=ctl["integrator_rule"],
        sample_time=float(q.get("sample_time", ctl["sample_time"])),
        integration_step=float(q.get("integration_step", run["integration_step"])),
        t_final=float(q.get("t_final", run["t_final"])),
        rms_window=(w0, w1),
        hf_cutoff_hz=float(run["hf_cutoff_hz"]),
        disturbances={name: Disturbance(**spec) for name, spec in d["disturbances"].items()},
    )
    errors.positive("sample_time", s.sample_time)
    errors.positive("t_final", s.t_final)
    if not 0 <= w0 < w1 <= s.t_final + 1e-9:
        raise errors.ConfigError(f"rms_window = {s.rms_window!r} is not allowed; allowed: 0 <= start < end <= t_final")
    return s


def key(v: float) -> str:
    """Return the JSON key of an eps or tau value ("0.02", "2")."""
    return f"{v:g}"


# --------------------------------------------------------------------------- batches
def _table_batches(d: dict, s: Setup, calibrated: dict | None) -> tuple[Batch, Batch]:
    """Return the sat batch (Table 1) and the proposed one (Table 2, Table 3's ude2, uncalibrated the ablation)."""
    common = (s, s.sample_time, s.integration_step, s.t_final, s.rms_window)  # Batch's fields after the elements
    dist = s.disturbances
    t1, t2, t3, ab = d["table1"], d["table2"], d["table3"], d["ablation"]

    def with_cal(disturbance: Disturbance) -> Disturbance:
        if calibrated is None:
            return disturbance
        return Disturbance(disturbance.kind, calibrated["amplitude"], calibrated["frequency_rad_s"])

    rho = s.rho if calibrated is None else calibrated["rho"]
    sat_el = tuple(
        s.element(with_cal(dist[dn]), eps=eps, rho=rho, tag=f"{dn}/{key(eps)}")
        for dn in t1["disturbances"]
        for eps in t1["eps"]
    )
    prop_el = [
        s.element(
            with_cal(dist[dn]),
            eps=t2["eps"],
            tau=tau,
            ude_order=t2["ude_order"],
            rho=rho,
            tag=f"table2/{dn}/{key(tau)}",
        )
        for dn in t2["disturbances"]
        for tau in t2["tau"]
    ]
    prop_el.append(
        s.element(
            with_cal(dist[t3["disturbance"]]),
            eps=t3["eps"],
            tau=t3["tau"],
            ude_order=t3["runs"]["ude2"]["ude_order"],
            rho=rho,
            tag="table3/ude2",
        )
    )
    if calibrated is None:
        for gate, pol in itertools.product(ab["gate_variables"], ab["integrator_policies"]):
            prop_el.append(
                s.element(
                    dist[ab["disturbance"]],
                    eps=ab["eps"],
                    tau=ab["tau"],
                    ude_order=ab["ude_order"],
                    gate_variable=gate,
                    integrator_policy=pol,
                    tag=f"ablation/{gate}/{pol}",
                )
            )
    tags = [e.tag for e in prop_el]
    prop_traces = (tags.index(f"table2/{t3['disturbance']}/{key(t3['tau'])}"), tags.index("table3/ude2"))
    sat_traces = ([e.tag for e in sat_el].index(f"{t3['disturbance']}/{key(t3['eps'])}"),)
    prefix = "" if calibrated is None else "calibrated/"
    return (
        Batch(prefix + "sat", "sat", sat_el, *common, traces=sat_traces),
        Batch(prefix + "proposed", "proposed", tuple(prop_el), *common, traces=prop_traces),
    )


def calibrated_batches(d: dict, s: Setup, calibrated: dict) -> dict[str, Batch]:
    """Tables 1-3 again with the calibrated rho, amplitude and frequency (the out-of-sample check)."""
    sat, prop = _table_batches(d, s, calibrated)
    return {sat.name: sat, prop.name: prop}


def build_batches(d: dict, s: Setup, quick: bool) -> dict[str, Batch]:
    """Every batch of the report except the calibrated ones (:func:`calibrated_batches`)."""
    sat, prop = _table_batches(d, s, None)
    out = {"sat": sat, "proposed": prop}
    dist = s.disturbances
    f3 = d["fig3"]
    out["fig3"] = Batch(
        "fig3",
        f3["law"],
        tuple(
            s.element(dist[f3["disturbance"]], tau=f3["tau"], surface=srf, tag=srf)
            for srf in ("conventional", "modified")
        ),
        traces=(0, 1),
        setup=s,
        sample_time=s.sample_time,
        integration_step=s.integration_step,
        t_final=float(f3["t_final"]),
        window=(0.0, float(f3["t_final"])),
    )

    # step halving: the reported tables again at half the sample time and integration step (their RMS of sigma only)
    def halved(batch: Batch, **values) -> Batch:
        h2, step2 = s.sample_time / 2, s.integration_step / 2
        return replace(batch, traces=(), record=("sigma",), sample_time=h2, integration_step=step2, **values)

    out["half/sat"] = halved(sat, name="half/sat")
    out["half/proposed"] = halved(
        prop, name="half/proposed", elements=tuple(e for e in prop.elements if not e.tag.startswith("ablation"))
    )
    # the printed readings of eq. (9): Table 1 again with each non-standard reading (standard = "sat"), sigma, branch
    for reading in READINGS[1:]:
        out[f"readings/{reading}"] = replace(
            sat, name=f"readings/{reading}", traces=(), record=("sigma", "branch"), sat_reading=reading
        )
    # calibration grid (sat law, Table 1 only)
    t1, cal = d["table1"], d["calibration"]
    grid = cal["quick"] if quick else cal
    cal_el = []
    for rho_c, amp, freq in itertools.product(grid["rho"], grid["amplitude"], grid["frequency_rad_s"]):
        for dn in t1["disturbances"]:
            for eps in t1["eps"]:
                cal_el.append(
                    s.element(
                        Disturbance(dist[dn].kind, amp, freq),
                        eps=eps,
                        rho=rho_c,
                        tag=f"{rho_c}/{amp}/{freq}/{dn}/{key(eps)}",
                    )
                )
    h_cal = max(float(cal["sample_time"]), s.sample_time)
    out["calibration"] = replace(
        sat,
        name="calibration",
        elements=tuple(cal_el),
        traces=(),
        record=("sigma",),
        decimate=5,
        sample_time=h_cal,
        integration_step=h_cal,
    )
    return out
