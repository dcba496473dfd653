"""The Sec. 5 figures: Fig. 2, 4 and 5 (states, control and sigma of the Table 3 runs) and Fig. 3.

Drawn from the runs of :mod:`udesmc.reproduce.section5_runs` and written through the report's
:class:`~udesmc.reports.ReportWriter` (all or nothing, with ``section5.md``).
"""

from __future__ import annotations

from udesmc.reports import ReportWriter, figure
from udesmc.reproduce.section5_runs import Setup, key

__all__ = ["write_figures"]


def write_figures(writer: ReportWriter, d: dict, s: Setup, batches, results) -> None:
    """Fig. 2, 4, 5 (states, control, sigma of the Table 3 runs) and Fig. 3 (initial control)."""
    sat_b, prop_b = batches["sat"], batches["proposed"]
    t3 = d["table3"]
    panels = [
        (
            "section5_fig2_sat.png",
            f"Fig. 2: sat boundary layer, eps = {t3['eps']:g}",
            results["sat"],
            sat_b.index(f"{t3['disturbance']}/{key(t3['eps'])}"),
        ),
        (
            "section5_fig4_ude1.png",
            f"Fig. 4: proposed, first-order UDE, tau = {t3['tau']:g} s",
            results["proposed"],
            prop_b.index(f"table2/{t3['disturbance']}/{key(t3['tau'])}"),
        ),
        (
            "section5_fig5_ude2.png",
            f"Fig. 5: proposed, second-order UDE, tau = {t3['tau']:g} s",
            results["proposed"],
            prop_b.index("table3/ude2"),
        ),
    ]
    for name, title, res, i in panels:
        tr = res.traces[i]
        fig, ax = figure(4, 1, figsize=(8, 9), sharex=True)
        ax[0].plot(res.t, tr["x1"], label="x1")
        ax[0].plot(res.t, tr["x2"], label="x2")
        ax[0].set_ylabel("states")
        ax[0].legend()
        m = res.t >= s.rms_window[0]
        ax[1].plot(res.t[m], tr["x1"][m], label="x1")
        ax[1].plot(res.t[m], tr["x2"][m], label="x2")
        ax[1].set_ylabel("states (window)")
        ax[2].plot(res.t, tr["u"])
        ax[2].set_ylabel("u")
        ax[3].plot(res.t[m], tr["sigma"][m])
        ax[3].set_ylabel("sigma (window)")
        ax[3].set_xlabel("t [s]")
        ax[0].set_title(title)
        writer.figure(name, fig)
    r3 = results["fig3"]
    fig, ax = figure(1, 2, figsize=(10, 3.5))
    for i, (label, a) in enumerate(
        zip(("conventional surface (eq. 18)", "modified surface (eq. 25)"), ax, strict=True)
    ):
        tr = r3.traces[i]
        a.plot(tr["t_head"], tr["u_head"])
        a.set_title(label)
        a.set_xlabel("t [s]")
        a.set_ylabel("u")
    fig.suptitle(f"Fig. 3: initial control of the first-order UDE-SMC, tau = {d['fig3']['tau']:g} s")
    writer.figure("section5_fig3_initial_control.png", fig)
