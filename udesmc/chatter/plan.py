"""Planning the chatter study: the definition ``experiments/chatter.toml`` as typed jobs.

Each part of the study becomes a list of :class:`Task`: a job that says what to
run (:class:`RigJob`: testbed runs; :class:`LinearJob`: the Sec. 5 loop with
lag and delay; both executed by :mod:`udesmc.chatter.running`) and a key that
says what its result belongs to (:class:`CatalogueKey`, :class:`FeasibilityKey`,
:class:`ScalingKey`, :class:`RigCaseKey`, :class:`RigScanKey`,
:class:`LinearLawKey`, :class:`LinearScanKey`).

The catalogue of effects is the definition's ``[effects]`` with the entries of every registered
effect (:func:`catalogue`, :mod:`udesmc.rig.effects`): a definition places a registered entry with
``NAME = "registered"``, and the entries it does not name follow its own.

The definition's ``set = [...]`` lists are its declarative input:
:meth:`Definition.parse` parses each once (:func:`udesmc.testbed.config.apply_overrides`);
every other configuration is derived from those with :func:`dataclasses.replace`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from udesmc.chatter import prediction
from udesmc.chatter.catalogue import REGISTERED, catalogue, load_chatter_definition, with_catalogue
from udesmc.chatter.rig_loop import PREDICTED_LAWS, rig_critical_eps
from udesmc.plants.linear import SEC5_A, SEC5_B, SEC5_DA, SEC5_DB, SEC5_S
from udesmc.testbed import config as cfgmod
from udesmc.testbed.config import TestbedConfig

__all__ = [
    "REGISTERED",
    "SEC5_A",
    "SEC5_B",
    "SEC5_DA",
    "SEC5_DB",
    "SEC5_S",
    "CatalogueKey",
    "Definition",
    "FeasibilityKey",
    "LinearCase",
    "LinearJob",
    "LinearLawKey",
    "LinearPlan",
    "LinearScanKey",
    "LinearSetup",
    "RigCaseKey",
    "RigJob",
    "RigScanKey",
    "ScalingKey",
    "ScanPoint",
    "Task",
    "catalogue",
    "catalogue_tasks",
    "feasibility_tasks",
    "linear_job",
    "linear_plan",
    "linear_tasks",
    "load_chatter_definition",
    "rig_prediction_tasks",
    "rig_variants",
    "scaling_tasks",
    "with_catalogue",
    "with_controller",
    "with_plant",
    "with_sample_time",
    "with_t_final",
]


# ------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class RigJob:
    """Testbed runs advanced as one batch (:func:`udesmc.testbed.scenario.run_scenarios`).

    configs : the batch (they may differ only in per-run values; their ``plant.engine`` runs them).
    predict_above_hz : predict each run's limit cycle (sign and sat laws),
        searching above this frequency, Hz; None: no prediction.
    sustain : flag per run whether the high-frequency part of sigma is sustained.
    """

    configs: tuple[TestbedConfig, ...]
    predict_above_hz: float | None = None
    sustain: bool = False


@dataclass(frozen=True)
class LinearSetup:
    """``[prediction.linear]`` after ``--quick``: the controller and the run of the Sec. 5 loop."""

    k: float
    rho: float
    sample_time: float
    x0: tuple[float, ...]
    t_final: float
    window_start: float


@dataclass(frozen=True)
class LinearJob:
    """One batch of the Sec. 5 loop: one law, per element an actuator lag (s), a delay (s) and eps."""

    law: str
    lags: tuple[float, ...]
    delays_s: tuple[float, ...]
    eps: tuple[float, ...]
    setup: LinearSetup


# ------------------------------------------------------------------- keys
@dataclass(frozen=True)
class CatalogueKey:
    """One catalogue effect with one law (one run)."""

    effect: str
    law: str


@dataclass(frozen=True)
class FeasibilityKey:
    """One cell row of the feasibility map: law, rate and compute delay, one run per tau."""

    law: str
    rate_hz: float
    compute_delay_samples: int
    taus: tuple[float, ...]


@dataclass(frozen=True)
class ScalingKey:
    """One law at one sample time (one run)."""

    law: str
    sample_time: float


@dataclass(frozen=True)
class RigCaseKey:
    """The sign or sat run of one rig prediction variant."""

    variant: str
    law: str


@dataclass(frozen=True)
class RigScanKey:
    """The sat law of one rig variant at eps = factor x eps_star, one run per factor."""

    variant: str
    eps_star: float
    factors: tuple[float, ...]


@dataclass(frozen=True)
class LinearLawKey:
    """One law at every Sec. 5 case, element i for case i."""

    law: str


@dataclass(frozen=True)
class ScanPoint:
    """One element of a layer-width scan of the Sec. 5 loop: phi = factor x phi*(case)."""

    case: int
    factor: float


@dataclass(frozen=True)
class LinearScanKey:
    """The sat law of the Sec. 5 loop at the widths of ``points``, element i for points[i]."""

    points: tuple[ScanPoint, ...]


@dataclass(frozen=True)
class Task:
    """A job and the key its result belongs to."""

    key: object
    job: RigJob | LinearJob


@dataclass(frozen=True)
class LinearCase:
    """One Sec. 5 loop: actuator lag and transport delay, s."""

    lag: float
    delay: float

    @property
    def name(self) -> str:
        """Return the case's label, e.g. ``sec5_linear/lag=1ms,delay=0.5ms``."""
        return f"sec5_linear/lag={self.lag * 1e3:g}ms,delay={self.delay * 1e3:g}ms"


@dataclass
class LinearPlan:
    """The Sec. 5 loop's cases, their loop models W and the widths phi* that remove their cycles."""

    setup: LinearSetup
    cases: list[LinearCase]
    responses: list
    phi_star: list
    scan_factors: tuple[float, ...]
    scan_cases: list[int]


# ---------------------------------------------------------- derivations
def with_controller(cfg: TestbedConfig, **changes) -> TestbedConfig:
    """Return ``cfg`` with the controller fields in ``changes`` replaced."""
    return dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, **changes))


def with_plant(cfg: TestbedConfig, **changes) -> TestbedConfig:
    """Return ``cfg`` with the plant fields in ``changes`` replaced."""
    return dataclasses.replace(cfg, plant=dataclasses.replace(cfg.plant, **changes))


def with_t_final(cfg: TestbedConfig, t_final: float) -> TestbedConfig:
    """Return ``cfg`` with the run's final time ``t_final``, s."""
    return dataclasses.replace(cfg, run=dataclasses.replace(cfg.run, t_final=float(t_final)))


def with_sample_time(cfg: TestbedConfig, h: float) -> TestbedConfig:
    """Set the controller sample time h; the physics step stays where it divides h (and is <= h), else becomes h."""
    ratio = h / cfg.plant.timestep
    ts = min(cfg.plant.timestep, h) if abs(ratio - round(ratio)) < 1e-9 else h
    return with_plant(with_controller(cfg, sample_time=float(h)), timestep=float(ts))


@dataclass
class Definition:
    """``experiments/chatter.toml`` for one run: its tables, ``--quick``, and each ``set`` list parsed once.

    base : ``[base]`` over the testbed defaults (its own t_final).
    effects : per catalogue entry of the run, ``[base]`` with the entry's ``set`` (and the quick t_final).
    feasibility, scaling : ``[base]`` with the part's ``set`` and ``engine`` (and the quick t_final).
    rig : ``[prediction.rig].set`` and ``engine`` over the testbed defaults (and the quick t_final);
        ``rig_mujoco`` with ``mujoco_set`` on top.
    plugins : user controllers added to the catalogue (and the fronts): name as given -> the law it runs.
    """

    d: dict
    quick: bool
    base: TestbedConfig
    effects: dict
    feasibility: TestbedConfig
    scaling: TestbedConfig
    rig: TestbedConfig
    rig_mujoco: TestbedConfig
    plugins: dict = dataclasses.field(default_factory=dict)

    @classmethod
    def parse(cls, d: dict, quick: bool, plugins: dict | None = None) -> Definition:
        """Parse the definition ``d`` (its catalogue completed, :func:`with_catalogue`) for one run."""
        d = with_catalogue(d)
        q = d["quick"]

        def quick_t(cfg, key):
            return with_t_final(cfg, q[key]) if quick else cfg

        base = cfgmod.apply_overrides(TestbedConfig(), d["base"]["set"])
        names = q["effects"] if quick and "effects" in q else list(d["effects"])
        effects = {
            name: quick_t(cfgmod.apply_overrides(base, e["set"]), "t_final")
            for name, e in d["effects"].items()
            if name in names
        }

        def part(cfg, table):
            return with_plant(cfgmod.apply_overrides(cfg, table["set"]), engine=table["engine"])

        pr = d["prediction"]["rig"]
        rig = part(TestbedConfig(), pr)
        return cls(
            d,
            quick,
            base,
            effects,
            feasibility=quick_t(part(base, d["feasibility"]), "feasibility_t_final"),
            scaling=quick_t(part(base, d["scaling"]), "t_final"),
            rig=quick_t(rig, "rig_t_final"),
            rig_mujoco=quick_t(cfgmod.apply_overrides(rig, pr["mujoco_set"]), "rig_t_final"),
            plugins=dict(plugins or {}),
        )

    def pick(self, quick_key: str, key: str, table: dict):
        """``[quick].quick_key`` with --quick, else ``table[key]``."""
        return self.d["quick"][quick_key] if self.quick else table[key]


# ------------------------------------------------------------- the parts
def catalogue_tasks(defn: Definition) -> list[Task]:
    """Every catalogue effect with every law (and plugin); predictions for the linear effects' sign and sat runs."""
    d = defn.d
    f_min = float(d["prediction"]["rig"]["f_min_hz"])
    tasks = []
    for name, cfg in defn.effects.items():
        for law in list(d["controllers"]["laws"]) + list(defn.plugins):
            predict = bool(d["effects"][name].get("predict")) and law in PREDICTED_LAWS
            spec = defn.plugins.get(law, law)
            tasks.append(
                Task(
                    CatalogueKey(name, law),
                    RigJob((with_controller(cfg, law=spec),), predict_above_hz=f_min if predict else None),
                )
            )
    return tasks


def feasibility_tasks(defn: Definition) -> list[Task]:
    """Every (law, rate, compute delay) of the map, one batch over the taus."""
    f = defn.d["feasibility"]
    taus = defn.pick("feasibility_taus", "taus", f)
    tasks = []
    for law in f["laws"]:
        for rate in f["rates_hz"]:
            for nd in f["compute_delay_samples"]:
                cfg = with_plant(with_controller(defn.feasibility, law=law), computation_delay_samples=nd)
                cfg = with_sample_time(cfg, 1.0 / rate)
                configs = tuple(with_controller(cfg, tau=float(tau)) for tau in taus)
                tasks.append(Task(FeasibilityKey(law, rate, nd, tuple(taus)), RigJob(configs)))
    return tasks


def scaling_tasks(defn: Definition) -> list[Task]:
    """Every scaling law at every sample time."""
    sc = defn.d["scaling"]
    return [
        Task(ScalingKey(law, h), RigJob((with_sample_time(with_controller(defn.scaling, law=law), h),)))
        for law in sc["laws"]
        for h in defn.pick("scaling_sample_times", "sample_times", sc)
    ]


def rig_variants(defn: Definition) -> list[tuple[str, TestbedConfig]]:
    """(name, config) of each rig prediction variant."""
    pr = defn.d["prediction"]["rig"]
    out = [
        (f"delay_{n}_samples", with_plant(defn.rig, computation_delay_samples=n))
        for n in defn.pick("rig_delay_samples", "delay_samples", pr)
    ]
    for h, n in defn.pick("rig_low_rate", "low_rate", pr):
        cfg = with_plant(
            with_controller(defn.rig, sample_time=float(h)),
            timestep=float(min(h, pr["low_rate_max_timestep"])),
            computation_delay_samples=n,
        )
        out.append((f"h_{h * 1e3:g}ms_delay_{n}", cfg))
    out.append(("mujoco_actuator_delay", defn.rig_mujoco))
    return out


def rig_prediction_tasks(defn: Definition) -> list[Task]:
    """Return the rig prediction's tasks.

    Per variant: the sign law, and where the sampled loop has a critical width eps*, the sat law at
    ``sat_fraction`` eps* and (on the analytic plant only: a MuJoCo scan costs minutes) a scan of widths
    around eps*.
    """
    pr = defn.d["prediction"]["rig"]
    f_min = float(pr["f_min_hz"])
    tasks = []
    for name, cfg in rig_variants(defn):
        sign = with_controller(cfg, law="sign")
        eps_star = rig_critical_eps(sign, f_min)
        tasks.append(Task(RigCaseKey(name, "sign"), RigJob((sign,), f_min, True)))
        if eps_star is None:  # no -180 deg crossing above f_min: no cycle to predict or remove
            continue
        sat = with_controller(cfg, law="sat", eps=float(pr["sat_fraction"] * eps_star))
        tasks.append(Task(RigCaseKey(name, "sat"), RigJob((sat,), f_min, True)))
        if cfg.plant.engine == "analytic":
            factors = tuple(pr["bisection_factors"])
            grid = tuple(with_controller(cfg, law="sat", eps=float(fac * eps_star)) for fac in factors)
            tasks.append(Task(RigScanKey(name, eps_star, factors), RigJob(grid, None, True)))
    return tasks


def linear_plan(defn: Definition) -> LinearPlan:
    """Return the Sec. 5 cases of the run, their W (delay rounded to samples, plus h/2 for the ZOH) and phi*."""
    pl = defn.d["prediction"]["linear"]
    idx = defn.d["quick"]["linear_cases"] if defn.quick else list(range(len(pl["cases"])))
    setup = LinearSetup(
        k=pl["k"],
        rho=pl["rho"],
        sample_time=pl["sample_time"],
        x0=tuple(pl["x0"]),
        t_final=defn.pick("linear_t_final", "t_final", pl),
        window_start=defn.pick("linear_window_start", "window_start", pl),
    )
    cases = [LinearCase(*pl["cases"][i]) for i in idx]
    h = setup.sample_time
    responses = [
        prediction.sliding_loop_response(
            SEC5_A + SEC5_DA, SEC5_B + SEC5_DB, SEC5_S, SEC5_A, SEC5_B, setup.k, c.lag, round(c.delay / h) * h + h / 2
        )
        for c in cases
    ]
    phi_star = [prediction.critical_boundary_layer(W, setup.rho) for W in responses]
    scan_cases = [i for i in range(len(cases)) if idx[i] in pl["bisection_cases"]]
    return LinearPlan(setup, cases, responses, phi_star, tuple(pl["bisection_factors"]), scan_cases)


def linear_job(lin: LinearPlan, law: str, cases: list[int], eps: list[float]) -> LinearJob:
    """Return the Sec. 5 loop with ``law`` at the given cases (repeats allowed), element i with eps[i]."""
    return LinearJob(
        law, tuple(lin.cases[i].lag for i in cases), tuple(lin.cases[i].delay for i in cases), tuple(eps), lin.setup
    )


def linear_tasks(defn: Definition, lin: LinearPlan) -> list[Task]:
    """Return the sign law and the sat law at ``sat_fraction`` phi* on every case; the first width scan."""
    every = list(range(len(lin.cases)))
    fraction = defn.d["prediction"]["linear"]["sat_fraction"]
    points = tuple(ScanPoint(i, f) for i in lin.scan_cases for f in lin.scan_factors)
    return [
        Task(LinearLawKey("sign"), linear_job(lin, "sign", every, [1.0] * len(every))),
        Task(LinearLawKey("sat"), linear_job(lin, "sat", every, [fraction * p for p in lin.phi_star])),
        Task(
            LinearScanKey(points),
            linear_job(lin, "sat", [p.case for p in points], [p.factor * lin.phi_star[p.case] for p in points]),
        ),
    ]
