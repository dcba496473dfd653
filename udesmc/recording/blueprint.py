"""The default layout of a recording: rig and description on the left, the catalog's views on the right.

The views of the catalog are in one row per question.

Layout of one run (1600 x 1000 in mind)::

    +-------------+---------------------------------------------------+
    |             | y, y_m, r          | y - y_m         | theta          |
    |  rig (3D)   |                    |                 | alpha          |
    |             +--------------------+-----------------+----------------+
    |             | voltage, +-limit   | u_eq, u_n       | branch (state) |
    +-------------+                    |                 | d              |
    | about (text)+--------------------+-----------------+----------------+
    |             | sigma (, sigma*)   | e, e_hat        | e_hat - e      |
    |             +--------------------+-----------------+----------------+
    |             | controller: one view per own signal (if any)          |
    +-------------+-------------------------------------------------------+

Every view lists its entities explicitly, the viewer's automatic views and layout are
off, and every time axis spans [0, t_end] of the run (3 % margins). In a file each
time-series view has a fixed y range over its data in which the viewer labels ticks
(:func:`readable_range`). With several runs, each run gets the same layout in a tab of
its own, and each view has the same axes in every tab (the y range over all runs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from udesmc.recording.catalog import GROUPS, PlannedView, view_plan
from udesmc.recording.runs import CheckedRun, kept_rows

__all__ = ["DesignedView", "build_blueprint", "readable_range", "rig_eye", "TIMELINE"]

TIMELINE = "sim_time"
"""Name of the duration timeline every time series and scene transform is logged on."""


@dataclass(frozen=True)
class DesignedView:
    """One view of the blueprint, as plain data (for tests and the description).

    ``contents`` are entity paths with a leading ``/``; a path ending in ``/**`` means the
    entity and everything below it.
    """

    run: str
    name: str
    kind: str  # "series", "state", "3d" or "text"
    contents: tuple[str, ...]
    view: object  # the rerun.blueprint view


def rig_eye(geometry, target_height: float | None = None) -> tuple[tuple, tuple]:
    """(eye position, look target) framing the whole rig, the link at any angle.

    The eye looks from the front right and above, at a distance that fits the disc the
    link sweeps (radius ``geometry.reach``) into a 3D view about as wide as it is tall.
    """
    z = geometry.pivot_height * 0.5 if target_height is None else target_height
    target = (0.0, 0.0, z)
    azimuth, elevation = math.radians(-70.0), math.radians(45.0)
    distance = 2.7 * geometry.reach
    position = (
        distance * math.cos(elevation) * math.cos(azimuth),
        distance * math.cos(elevation) * math.sin(azimuth),
        z + distance * math.sin(elevation),
    )
    return position, target


def readable_range(lo: float, hi: float) -> tuple[float, float]:
    """Return a y range around [lo, hi] in which the viewer labels at least two ticks.

    The viewer labels ticks at powers of ten only (0, +-10 for sigma's +-6.9, none but 0
    otherwise); the range is the data's, 4 % padded, widened to the enclosing multiples
    of 10^floor(log10(hi - lo)) when fewer than two of them fall inside.
    """
    span = hi - lo if hi > lo else max(abs(hi), 1e-12)
    pad = 0.04 * span
    lo, hi = lo - pad, hi + pad
    step = 10.0 ** math.floor(math.log10(span))
    if math.floor(hi / step) - math.ceil(lo / step) + 1 < 2:
        lo = min(lo, math.floor(lo / step) * step - pad)
        hi = max(hi, math.ceil(hi / step) * step + pad)
    return lo, hi


def _finite_bounds(v: np.ndarray):
    """(min, max) of the finite values of ``v``, or None when it has none (or no values)."""
    if v.size == 0:
        return None
    lo, hi = float(v.min()), float(v.max())
    if math.isfinite(lo) and math.isfinite(hi):
        return lo, hi
    finite = v[np.isfinite(v)]
    return (float(finite.min()), float(finite.max())) if finite.size else None


def _y_ranges(runs: list[CheckedRun], plans: list[list[PlannedView]], extra: dict) -> dict[str, tuple]:
    """Return per view name a :func:`readable_range` of the recorded samples of the series in it.

    The range covers every run's recorded samples (every ``series_stride``-th).
    """
    ranges: dict[str, list[float]] = {}
    for run, plan in zip(runs, plans, strict=True):
        rows = kept_rows(run.run.sample_offset, run.time.size, run.run.series_stride)
        for view in plan:
            if view.kind != "series":
                continue
            values = [run.series[k][rows] for k in view.keys if k in run.series] + [
                extra[run.name][k] for k in view.keys if k in extra.get(run.name, {})
            ]
            bounds = [_finite_bounds(v) for v in values]
            bounds = [b for b in bounds if b is not None]
            if not bounds:
                continue
            lo, hi = min(b[0] for b in bounds), max(b[1] for b in bounds)
            cur = ranges.setdefault(view.name, [lo, hi])
            cur[0], cur[1] = min(cur[0], lo), max(cur[1], hi)
    return {name: readable_range(lo, hi) for name, (lo, hi) in ranges.items()}


# The property archetypes below depend on the run's length, the geometry or a flag only, not on the data:
# built once per process for each value (their conversion into Arrow is most of a view's cost in Python).
@lru_cache(maxsize=64)
def _time_axis(t_end: float):
    """Return the time axis [0, t_end] with margins of 3 %, so that the labels of the first and last ticks show."""
    import rerun as rr
    import rerun.blueprint as rrb

    margin = 0.03 * t_end
    return rrb.TimeAxis(
        view_range=rr.TimeRange(
            start=rrb.TimeRangeBoundary.absolute(seconds=-margin),
            end=rrb.TimeRangeBoundary.absolute(seconds=t_end + margin),
        )
    )


@lru_cache(maxsize=2)
def _legend(visible: bool):
    import rerun.blueprint as rrb

    return rrb.PlotLegend(corner=rrb.Corner2D.LeftTop, visible=visible)


@lru_cache(maxsize=16)
def _eye_controls(position: tuple, target: tuple):
    import rerun.blueprint as rrb

    return rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=position, look_target=target, eye_up=(0.0, 0.0, 1.0))


@lru_cache(maxsize=1)
def _line_grid():
    import rerun.blueprint as rrb

    return rrb.LineGrid3D(visible=True, spacing=0.05)


def _views_of_run(run: CheckedRun, plan: list[PlannedView], y_ranges: dict):
    import rerun.blueprint as rrb

    t_axis = _time_axis(run.t_end)
    designed: list[DesignedView] = []
    rows: dict[str, dict[int, list]] = {}  # group -> column -> (view, share)
    for view in plan:
        obj: rrb.View
        contents = tuple("/" + run.path(k) for k in view.keys)
        if view.kind == "state":
            obj = rrb.StateTimelineView(name=view.name, origin="/", contents=list(contents), time_view=t_axis)
        else:
            y = y_ranges.get(view.name)
            # a view of one series has its name and unit in the title: no legend over the curve
            legend = _legend(view.drawn > 1)
            obj = rrb.TimeSeriesView(
                name=view.name,
                origin="/",
                contents=list(contents),
                axis_x=t_axis,
                axis_y=rrb.ScalarAxis(range=y) if y else None,
                plot_legend=legend,
            )
        designed.append(DesignedView(run.name, view.name, view.kind, contents, obj))
        rows.setdefault(view.group, {}).setdefault(view.column, []).append((obj, view.share))
    return designed, rows


def _row(columns: dict[int, list], name: str):
    """One group's row: its columns side by side, the views of a column stacked; the first column wider."""
    import rerun.blueprint as rrb

    cells = [
        views[0][0] if len(views) == 1 else rrb.Vertical(*(v for v, _ in views), row_shares=[s for _, s in views])
        for _, views in sorted(columns.items())
    ]
    shares = [1.4 if i == 0 and len(cells) > 1 else 1.0 for i in range(len(cells))]
    return rrb.Horizontal(*cells, column_shares=shares, name=name)


def build_blueprint(
    runs: list[CheckedRun],
    hidden: dict[str, set] | None = None,
    extra_series: dict[str, dict] | None = None,
    fixed_ranges: bool = True,
):
    """Build the blueprint of ``runs`` and its views as :class:`DesignedView` objects.

    Parameters
    ----------
    runs : list of CheckedRun
    hidden : dict, optional
        Run name -> series keys present but not drawn (see :func:`view_plan`).
    extra_series : dict, optional
        Run name -> series the recorder adds (the limit lines) -> values, for the y ranges.
    fixed_ranges : bool
        Fix every time-series view's y range to :func:`readable_range` of its data (the
        same in every run's tab); False (a live stream, the data still to come): the
        viewer's automatic range.

    Returns
    -------
    (rerun.blueprint.Blueprint, list of DesignedView)
    """
    import rerun.blueprint as rrb

    hidden = hidden or {}
    extra_series = extra_series or {}
    plans = [
        view_plan(
            list(run.series) + list(extra_series.get(run.name, {})),
            hidden.get(run.name, ()),
            run.run.voltage_limit,
            run.run.units,
        )
        for run in runs
    ]
    several = len(runs) > 1
    y_ranges = _y_ranges(runs, plans, extra_series) if fixed_ranges else {}
    designed: list[DesignedView] = []
    tabs = []
    for run, plan in zip(runs, plans, strict=True):
        views, rows = _views_of_run(run, plan, y_ranges)
        left: list[rrb.View] = []
        if run.theta is not None:
            position, target = rig_eye(run.run.geometry)
            gain = run.run.deflection_gain
            drawn = "true deflection" if gain == 1 else f"deflection α drawn ×{gain:g}, true α in the α view"
            rig_name = f"rig ({drawn})"
            rig = rrb.Spatial3DView(
                name=rig_name,
                origin="/" + run.path("rig"),
                contents="$origin/**",
                eye_controls=_eye_controls(position, target),
                line_grid=_line_grid(),
            )
            views.insert(0, DesignedView(run.name, rig_name, "3d", ("/" + run.path("rig") + "/**",), rig))
            left.append(rig)
        about_name = "about this run (how to read, metrics, configuration)"
        about = rrb.TextDocumentView(name=about_name, origin="/" + run.path("about"), contents="$origin")
        views.append(DesignedView(run.name, about_name, "text", ("/" + run.path("about"),), about))
        left.append(about)
        right = [_row(rows[g], GROUPS[g]) for g in GROUPS if g in rows]
        shares = [1.3 if g == "tracking" else 1.0 for g in GROUPS if g in rows]
        column_left = rrb.Vertical(*left, row_shares=[3, 2][: len(left)], name="rig")
        layout = rrb.Horizontal(
            column_left, rrb.Vertical(*right, row_shares=shares, name="views"), column_shares=[1, 2.4], name=run.name
        )
        tabs.append(layout)
        designed += views
    root = tabs[0] if not several else rrb.Tabs(*tabs, name="runs")
    blueprint = rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        auto_layout=False,
        auto_views=False,
    )
    return blueprint, designed
