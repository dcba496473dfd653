"""ReportWriter.figure: the PNG savefig(bbox_inches="tight") makes, byte for byte, from one draw of the figure."""

from __future__ import annotations

import io

import numpy as np
import pytest
from matplotlib.figure import Figure

from udesmc.reports import ReportWriter, figure


def _make(layout: str):
    fig, axes = figure(2, 1, figsize=(5, 3.5), sharex=True, layout="constrained" if layout == "constrained" else None)
    t = np.linspace(0.0, 2.0, 100)
    axes[0].plot(t, np.sin(7 * t), label=r"$\sigma$ (rad)")
    axes[0].set_title("a title that reaches past the axes on both sides of the figure, to be cut")
    axes[0].legend(loc="upper right")
    axes[1].semilogy(t, 1e-3 + t**4)  # log ticks: mathtext labels
    axes[1].set_xlabel("time (s)")
    axes[1].set_ylabel(r"$|u|$ (V)")
    if layout == "tight_layout":
        fig.tight_layout()  # leaves a placeholder layout engine on the figure
    return fig


@pytest.mark.parametrize(("layout", "draws"), [("none", 1), ("tight_layout", 1), ("constrained", 2)])
def test_a_report_figure_is_the_bbox_tight_png_byte_for_byte_from_one_draw(layout, draws, tmp_path, monkeypatch):
    """A layout engine that runs at draw time (constrained) keeps savefig's own tight pass and its draw first."""
    reference = io.BytesIO()
    _make(layout).savefig(reference, format="png", dpi=110, bbox_inches="tight")
    count = []
    draw = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: count.append(1) or draw(self, renderer))
    writer = ReportWriter(tmp_path)
    writer.figure("fig.png", _make(layout))
    writer.commit()
    assert len(count) == draws
    assert (tmp_path / "fig.png").read_bytes() == reference.getvalue()
