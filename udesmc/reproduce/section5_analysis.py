"""The analysis of the Sec. 5 runs: tables, Fig. 3, bounds, ablation, calibration, step convergence, readings.

:func:`analyse` reduces the results of :mod:`udesmc.reproduce.section5_runs`
to a :class:`Section5Analysis`, whose :meth:`Section5Analysis.to_json` is
``section5.json``. Every value it holds comes from the definition or the
results; the report (:mod:`udesmc.reproduce.section5_report`) only formats it.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from udesmc import __version__
from udesmc.reproduce.section5_runs import READINGS, Batch, BatchResult, Setup, key

__all__ = [
    "DECADE",
    "READING_FORMULAS",
    "STEP_CHANGE_TARGET",
    "Section5Analysis",
    "analyse",
    "calibrate",
    "edge_step",
    "is_default",
    "ratio_per_decade",
    "table_values",
]

#: the largest relative change of an RMS value under step halving that the report accepts
STEP_CHANGE_TARGET = 0.01
#: a decade of eps: the most a standard boundary layer's RMS of sigma grows per decade (docs/section5.md)
DECADE = 10.0

#: the law each reading of eq. (9) runs (ControllerConfig.sat_reading), for the report
READING_FORMULAS = {
    "standard": "u_n = -rho sat(sigma s b / eps)",
    "gain": "u_n = -(rho / eps) sat(sigma s b / eps)",
    "constant": "u_n = -rho / eps inside the layer, -rho sgn(sigma s b) outside",
}


@dataclass(frozen=True)
class Section5Analysis:
    """Everything ``section5.json`` and ``section5.md`` report (JSON-ready dicts and lists)."""

    table1: dict
    table2: dict
    table3: dict
    fig3: dict
    bounds: dict
    ablation: list
    #: (gate_variable, integrator_policy) -> (abs(u(0)), sup abs(e~) over the window), for the report only
    ablation_extra: dict
    calibration: dict
    readings: dict
    assumptions: dict
    paper: dict
    #: disturbance -> {"e1-e2": the paper's Table 1 ratio per decade of eps}, for the report only
    paper_ratio_per_decade: dict
    #: disturbance -> number of disturbance periods in the RMS window, for the report only
    periods_in_window: dict

    def paper_faster_than_a_layer(self) -> list[tuple[str, str, float]]:
        """(disturbance, "e1-e2", ratio) where the paper's Table 1 grows more than ``DECADE`` per decade of eps."""
        return [
            (dn, span, v)
            for dn, row in self.paper_ratio_per_decade.items()
            for span, v in row.items()
            if math.isfinite(v) and v > DECADE
        ]

    def to_json(self) -> dict:
        """``section5.json``: the earlier keys in their order, then ``readings``."""
        return {
            "assumptions": self.assumptions,
            "table1": self.table1,
            "table2": self.table2,
            "table3": self.table3,
            "fig3": self.fig3,
            "bounds": self.bounds,
            "ablation": self.ablation,
            "calibration": self.calibration,
            "paper": self.paper,
            "readings": self.readings,
        }


def table_values(d: dict, batches: dict[str, Batch], results: dict[str, BatchResult], prefix: str = ""):
    """Tables 1-3 (RMS of sigma) from the batches ``prefix + "sat"`` and ``prefix + "proposed"``."""
    t1, t2, t3 = d["table1"], d["table2"], d["table3"]
    sat_b, prop_b = batches[prefix + "sat"], batches[prefix + "proposed"]
    sat_r, prop_r = results[prefix + "sat"].metrics, results[prefix + "proposed"].metrics
    table1 = {
        dn: {key(eps): float(sat_r["rms_sigma"][sat_b.index(f"{dn}/{key(eps)}")]) for eps in t1["eps"]}
        for dn in t1["disturbances"]
    }
    table2 = {
        dn: {key(tau): float(prop_r["rms_sigma"][prop_b.index(f"table2/{dn}/{key(tau)}")]) for tau in t2["tau"]}
        for dn in t2["disturbances"]
    }
    table3 = {
        "sat": table1[t3["disturbance"]][key(t3["eps"])],
        "ude1": table2[t3["disturbance"]][key(t3["tau"])],
        "ude2": float(prop_r["rms_sigma"][prop_b.index("table3/ude2")]),
    }
    return table1, table2, table3


def calibrate(d: dict, batches: dict[str, Batch], results: dict[str, BatchResult]):
    """Grid point minimising the mean squared log10 error against Table 1.

    Returns the best point, its objective, the five best (objective, point) and the number of
    points. Entries of Table 1 that the paper has no value for (a definition with other eps) are
    left out of the objective; with none left, every objective is NaN and the first grid point
    (in the definition's order) is returned.
    """
    b, r = batches["calibration"], results["calibration"].metrics["rms_sigma"]
    paper = d["paper"]["table1"]
    scores: dict[tuple[float, float, float], list[float]] = {}
    for i, e in enumerate(b.elements):
        rho_text, amp_text, freq_text, dn, eps = e.tag.split("/")
        point = (float(rho_text), float(amp_text), float(freq_text))
        errs = scores.setdefault(point, [])
        if paper.get(dn, {}).get(eps):
            errs.append(math.log10(max(r[i], 1e-300) / paper[dn][eps]) ** 2)
    if not any(scores.values()):
        ranked = [(float("nan"), point) for point in scores]
    else:
        ranked = sorted(((float(np.mean(v)), k) for k, v in scores.items()))
    best_score, (rho_c, amp, freq) = ranked[0]
    best = {"rho": rho_c, "amplitude": amp, "frequency_rad_s": freq}
    return best, best_score, ranked[:5], len(scores)


def is_default(best: dict, s: Setup) -> bool:
    """Return whether the calibrated values equal the defaults for every disturbance."""
    return best["rho"] == s.rho and all(
        dist.kind == "constant"
        or (dist.amplitude == best["amplitude"] and dist.frequency_rad_s == best["frequency_rad_s"])
        for dist in s.disturbances.values()
    )


def ratio_per_decade(row: dict, eps_values) -> dict:
    """{"e1-e2": (rms(e2) / rms(e1)) ** (1 / log10(e2 / e1))} for consecutive eps of one Table 1 row."""
    out = {}
    for e1, e2 in zip(eps_values[:-1], eps_values[1:], strict=True):
        r1, r2 = row.get(key(e1), float("nan")), row.get(key(e2), float("nan"))
        out[f"{key(e1)}-{key(e2)}"] = (r2 / r1) ** (1.0 / math.log10(e2 / e1)) if r1 > 0 and r2 > 0 else float("nan")
    return out


def edge_step(reading: str, s: Setup, rho: float, eps: float, sample_time: float) -> float:
    """H (1 + E) (s b)^2 abs(u_n at the layer edge, inside) / eps: how far sigma s b moves in one sample, in eps.

    abs(u_n) just inside the edge is rho for the standard reading and rho/eps for the gain and
    constant readings. Below about 1 the sampled layer follows the continuous one; at 2 and
    above one sample crosses the whole layer, so the sampled law chatters across it.
    """
    u_edge = rho if reading == "standard" else rho / eps
    return sample_time * (1.0 + s.E) * s.sb**2 * u_edge / eps


def _readings(d: dict, s: Setup, batches, results) -> dict:
    eps_values = list(d["table1"]["eps"])
    paper = d["paper"]["table1"]
    out = {}
    for name in READINGS:
        b = batches["sat" if name == "standard" else f"readings/{name}"]
        m = results[b.name].metrics

        def per_entry(values, batch=b):
            return {
                dn: {key(eps): float(values[batch.index(f"{dn}/{key(eps)}")]) for eps in eps_values}
                for dn in d["table1"]["disturbances"]
            }

        table = per_entry(m["rms_sigma"])
        out[name] = {
            "formula": READING_FORMULAS[name],
            "table1": table,
            "ratio_per_decade": {dn: ratio_per_decade(row, eps_values) for dn, row in table.items()},
            "ratio_to_paper": {
                dn: {ek: (v / paper[dn][ek] if paper.get(dn, {}).get(ek) else float("nan")) for ek, v in row.items()}
                for dn, row in table.items()
            },
            "fraction_outside": per_entry(m["fraction_outside"]),
            "edge_step_over_eps": {key(eps): edge_step(name, s, s.rho, eps, b.sample_time) for eps in eps_values},
        }
    return out


def _bounds(d: dict, s: Setup, batches, results):
    """Eq. (39)-(40) with mu measured on the Table 2 run named by [bounds], and the mu alternatives."""
    pb, pr = batches["proposed"], results["proposed"].metrics
    i = pb.index(f"table2/{d['bounds']['disturbance']}/{key(d['bounds']['tau'])}")
    tau, k = d["bounds"]["tau"], s.k
    mu = float(pr["mu_measured"][i])
    denom = 1.0 / tau - abs(s.sb) / 2.0
    bounds = {
        "sigma_bound": abs(s.sb) * mu / (k * denom),
        "sigma_max_measured": float(pr["sigma_max_window"][i]),
        "estimation_error_bound": mu / denom,
        "estimation_error_max_measured": float(pr["estimation_error_max_window"][i]),
    }
    mu_v = s.disturbances[d["bounds"]["disturbance"]].derivative_bound()
    bounds_mu = {
        "mu_measured_sup_de_dt": mu,
        "sup_dv_dt": mu_v,
        "sup_dv_dt_over_1_plus_E": mu_v / (1 + s.E),
        "used": "mu_measured_sup_de_dt (sup |de/dt| over rms_window, from the simulated e)",
    }
    return bounds, bounds_mu


def _ablation(d: dict, batches, results):
    pb, pr = batches["proposed"], results["proposed"].metrics
    ablation, extra = [], {}
    for gate, pol in itertools.product(d["ablation"]["gate_variables"], d["ablation"]["integrator_policies"]):
        j = pb.index(f"ablation/{gate}/{pol}")
        ablation.append(
            {
                "gate_variable": gate,
                "integrator_policy": pol,
                "rms_sigma": float(pr["rms_sigma"][j]),
                "peak_control": float(pr["peak_control"][j]),
            }
        )
        extra[(gate, pol)] = (float(pr["initial_control"][j]), float(pr["estimation_error_max_window"][j]))
    return ablation, extra


def _step_convergence(batches, results) -> dict:
    """Every table entry at half the step against the reported one."""
    pb, pr = batches["proposed"], results["proposed"].metrics
    h_sat, h_prop = results["half/sat"].metrics["rms_sigma"], results["half/proposed"].metrics["rms_sigma"]
    conv: list[dict[str, Any]] = []
    for j, e in enumerate(batches["half/sat"].elements):
        a, b2 = float(results["sat"].metrics["rms_sigma"][j]), float(h_sat[j])
        conv.append({"run": f"sat/{e.tag}", "rms": a, "rms_half_step": b2, "relative_change": abs(b2 - a) / a})
    for j, e in enumerate(batches["half/proposed"].elements):
        a = float(pr["rms_sigma"][pb.index(e.tag)])
        b2 = float(h_prop[j])
        conv.append({"run": f"proposed/{e.tag}", "rms": a, "rms_half_step": b2, "relative_change": abs(b2 - a) / a})
    return {"max_relative_change": max(c["relative_change"] for c in conv), "runs": conv}


def analyse(
    d: dict, s: Setup, batches: dict[str, Batch], results: dict[str, BatchResult], quick: bool, calibration_fit: tuple
) -> Section5Analysis:
    """Reduce the results to the report's numbers.

    ``batches`` and ``results`` hold every batch of :func:`~udesmc.reproduce.section5_runs.build_batches`
    and the two calibrated ones (``calibrated/sat``, ``calibrated/proposed``); ``calibration_fit``
    is what :func:`calibrate` returned.
    """
    table1, table2, table3 = table_values(d, batches, results)
    c1, c2, c3 = table_values(d, batches, results, prefix="calibrated/")
    paper = d["paper"]
    f3 = results["fig3"].metrics
    fig3 = {
        "conventional_peak_control": float(f3["peak_control"][0]),
        "modified_peak_control": float(f3["peak_control"][1]),
    }
    bounds, bounds_mu = _bounds(d, s, batches, results)
    ablation, abl_extra = _ablation(d, batches, results)
    step_conv = _step_convergence(batches, results)
    assumptions = {
        "A": s.A,
        "b": s.b,
        "delta_A": s.delta_A,
        "delta_b": s.delta_b,
        "x0": s.x0,
        "k": s.k,
        "s": s.s,
        "rho": s.rho,
        "alpha": s.alpha,
        "disturbances": {
            n: {"kind": v.kind, "amplitude": v.amplitude, "frequency_rad_s": v.frequency_rad_s, "period_s": v.period}
            for n, v in s.disturbances.items()
        },
        "t_final": s.t_final,
        "rms_window": list(s.rms_window),
        "sample_time": s.sample_time,
        "integration_step": s.integration_step,
        "gate_variable": s.gate_variable,
        "integrator_policy": s.integrator_policy,
        "integrator_rule": s.integrator_rule,
        "sat_reading": f"{READING_FORMULAS['standard']} (docs/paper-errata.md, item 1)",
        "table2_law": f"proposed (eq. 31-32), first-order UDE, eps = {d['table2']['eps']:g}",
        "table3_ude_law": "proposed (eq. 31-32) with the first- / second-order UDE inside the layer",
        "fig3_law": f"ude1 (eq. 18 / eq. 24-25, no switching), tau = {d['fig3']['tau']:g} s",
        "rms_variable": "sigma = s x over rms_window",
        "bounds_mu": bounds_mu,
        "step_convergence": step_conv,
        "quick": quick,
        "udesmc_version": __version__,
    }
    best, best_score, ranked, n_grid = calibration_fit
    cal_def = d["calibration"]
    calibration = {
        "fitted_to": "table1 only",
        "parameters": cal_def["parameters"],
        "grid": {p: (cal_def["quick"] if quick else cal_def)[p] for p in cal_def["parameters"]},
        "grid_points": n_grid,
        "objective": "mean over Table 1 of log10(ours/paper)^2",
        "best": best,
        "best_objective": best_score,
        "runner_up": [
            {"objective": sc, "rho": r, "amplitude": a, "frequency_rad_s": f} for sc, (r, a, f) in ranked[1:]
        ],
        "table1": c1,
        "table2": c2,
        "table3": c3,
    }
    eps_values = list(d["table1"]["eps"])
    window = s.rms_window[1] - s.rms_window[0]
    return Section5Analysis(
        table1=table1,
        table2=table2,
        table3=table3,
        fig3=fig3,
        bounds=bounds,
        ablation=ablation,
        ablation_extra=abl_extra,
        calibration=calibration,
        readings=_readings(d, s, batches, results),
        assumptions=assumptions,
        paper={"table1": paper["table1"], "table2": paper["table2"], "table3": paper["table3"]},
        paper_ratio_per_decade={dn: ratio_per_decade(row, eps_values) for dn, row in paper["table1"].items()},
        periods_in_window={dn: window / s.disturbances[dn].period for dn in d["table1"]["disturbances"]},
    )
