"""The report of ``udesmc montecarlo``: ``montecarlo.json``, ``montecarlo.md`` and the histograms.

:func:`write_report` takes the results dict of :func:`udesmc.scale.montecarlo.run_montecarlo` and
writes every file through one :class:`~udesmc.reports.ReportWriter` (all or nothing).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from udesmc.reports import ReportWriter, figure, md_table
from udesmc.scale.montecarlo import HISTOGRAMS, METRICS, metric_value

__all__ = ["write_report"]


def _markdown(res: dict, figures: list[str]) -> str:
    spec = res["specification"]
    lines = [
        "# Monte Carlo over the uncertainty set",
        "",
        f"{res['n']} plants, {res['sampling']} sampling, seed {res['seed']}: each of "
        f"{', '.join(res['uncertainty_set']['factors'])} scaled independently and uniformly in "
        f"[{res['uncertainty_set']['low']:g}, {res['uncertainty_set']['high']:g}]. "
        f"Batches of {res['batch_size']} plants; {res['elapsed_s']:.1f} s.",
        "",
        f"Specification: RMS(y - y_m) <= {spec['tracking_rms_max_rad']:g} rad and at most "
        f"{100 * spec['saturation_fraction_max']:g} % of the samples in voltage saturation; a diverged run fails.",
        "",
        md_table(
            [
                "controller",
                "meets spec",
                "diverged",
                "RMS(y-y_m) median",
                "p95",
                "max",
                "max abs V median",
                "TV rate median",
                "HF ratio median",
            ],
            [
                [
                    law,
                    f"{100 * c['fraction_meeting_spec']:.1f} %",
                    c["diverged"],
                    c["summary"]["tracking_rms_x1"]["median"],
                    c["summary"]["tracking_rms_x1"]["p95"],
                    c["summary"]["tracking_rms_x1"]["max"],
                    c["summary"]["max_abs_voltage"]["median"],
                    c["summary"]["chatter_tv_rate"]["median"],
                    c["summary"]["chatter_hf_ratio"]["median"],
                ]
                for law, c in res["controllers"].items()
            ],
        ),
        "",
        "## Worst plant (largest RMS(y - y_m)) per controller",
        "",
        md_table(
            ["controller", "plant", *res["uncertainty_set"]["factors"], "RMS(y-y_m)", "meets spec"],
            [
                [
                    law,
                    str(c["worst_plant"]["index"]),
                    *c["worst_plant"]["factors"].values(),
                    "diverged"
                    if c["worst_plant"]["metrics"] is None
                    else c["worst_plant"]["metrics"]["tracking_rms"]["x1"],
                    "yes" if c["worst_plant"]["meets_spec"] else "no",
                ]
                for law, c in res["controllers"].items()
            ],
        ),
        "",
        "## Distributions",
        "",
    ]
    for key, (_, label) in METRICS.items():
        rows = [
            [law, *(c["summary"][key][q] for q in ("min", "p05", "median", "p95", "max"))]
            for law, c in res["controllers"].items()
        ]
        lines += [f"**{label}**", "", md_table(["controller", "min", "p5", "median", "p95", "max"], rows), ""]
    lines += [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def write_report(res: dict, out) -> list[Path]:
    """montecarlo.json, montecarlo.md and the histograms (and traces.npz if kept)."""
    writer = ReportWriter(out)
    figs = []
    for key in HISTOGRAMS:
        fig, ax = figure(1, 1, figsize=(6, 3.5))
        for law, c in res["controllers"].items():
            v = np.array([metric_value(r["metrics"], key) for r in c["runs"]])
            v = v[np.isfinite(v)]
            if v.size:
                spread = np.ptp(v) > 1e-9 * max(1.0, np.max(np.abs(v)))
                ax.hist(v, bins=min(30, max(5, v.size // 4)) if spread else 1, alpha=0.5, label=law)
        if key == "tracking_rms_x1":
            ax.axvline(res["specification"]["tracking_rms_max_rad"], color="k", ls="--", lw=1, label="specification")
        ax.set_xlabel(METRICS[key][1])
        ax.set_ylabel("plants")
        ax.legend()
        name = f"hist_{key}.png"
        writer.figure(name, fig)
        figs.append(name)
    body = {k: v for k, v in res.items() if k != "traces"}
    writer.json("montecarlo.json", body)
    writer.text("montecarlo.md", _markdown(body, figs))
    if "traces" in res:
        writer.npz(
            "traces.npz",
            {
                f"{law}/{i}/{sig}": arr
                for law, trs in res["traces"].items()
                for i, tr in enumerate(trs)
                for sig, arr in (tr or {}).items()
            },
        )
    return writer.commit()
