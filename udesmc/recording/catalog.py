"""The entity tree of a recording and the views that show it: plain data, no Rerun.

Every time series the project records has an entry in :data:`SERIES` (entity path ->
label with unit, colour, line width) and every designed time-series or state view an
entry in :data:`VIEWS` (name with unit, the entity paths it shows, its group). The
blueprint (:mod:`udesmc.recording.blueprint`), the series logger
(:mod:`udesmc.recording.stream`) and ``docs/recording.md`` read these tables, so a
path, its unit and its view are written down once.

A series key outside :data:`SERIES` gets a view of its own (:func:`view_plan`); that
is how the ``signals`` of a controller brought through the controller protocol appear,
one view per name under ``controller/<name>``.

Units: angles in rad; sigma = s^T (z - z_m) with s = [c0, c1, c2, 1] on the phase
variables z = [y, y', y'', y'''] (rad, rad/s, rad/s^2, rad/s^3) is in rad/s^3; voltages,
the lumped uncertainty e and its estimate in V (e is matched: it enters like u).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    "SERIES",
    "VIEWS",
    "STATE_LABELS",
    "STATES",
    "WINDOW_LABELS",
    "SeriesSpec",
    "ViewSpec",
    "PlannedView",
    "view_plan",
    "series_label",
    "GROUPS",
]


@dataclass(frozen=True)
class SeriesSpec:
    """How one time series is drawn.

    Attributes
    ----------
    label : str
        Legend entry, with the unit in parentheses.
    unit : str
        SI unit of the values ("-" for a state code).
    meaning : str
        One sentence for ``docs/recording.md`` and the recording's description.
    color : tuple of int
        RGB.
    width : float
        Line width in UI points; a wider line drawn under a thinner one keeps both visible
        where they overlap.
    hidden_if_equal_to : str or None
        Another series key: this series is left out of the recording while it equals that
        one sample for sample (sigma* on the conventional surface, or from a state where
        the modified surface's initial term vanishes).
    step : bool
        Drawn as steps (a piecewise constant signal).
    """

    label: str
    unit: str
    meaning: str
    color: tuple[int, int, int]
    width: float = 1.5
    hidden_if_equal_to: str | None = None
    step: bool = False


#: every time series the simulation layer writes (testbed.scenario.recording_series), by entity path
SERIES: dict[str, SeriesSpec] = {
    "tracking/y_m": SeriesSpec(
        "y_m, reference model (rad)",
        "rad",
        "output y_m = z_m[0] of the reference model (eq. 48) the plant is to follow",
        (255, 127, 14),
        4.0,
    ),
    "tracking/y": SeriesSpec(
        "y = θ + α, plant (rad)",
        "rad",
        "link angle y = theta + alpha of the plant (the first phase variable)",
        (31, 119, 180),
    ),
    "tracking/r": SeriesSpec(
        "r, reference input (rad)",
        "rad",
        "reference r(t), the input of the reference model",
        (160, 160, 160),
        1.0,
        step=True,
    ),
    "tracking/error": SeriesSpec("y − y_m (rad)", "rad", "tracking error y - y_m", (214, 39, 40)),
    "angles/theta": SeriesSpec(
        "θ, servo angle (rad)", "rad", "servo (chassis) angle theta, the true state", (44, 160, 44)
    ),
    "angles/alpha": SeriesSpec(
        "α, link deflection (rad)",
        "rad",
        "link deflection alpha relative to the chassis, the true state",
        (148, 103, 189),
    ),
    "control/voltage": SeriesSpec(
        "V, applied voltage (V)",
        "V",
        "motor voltage applied: the command after the loop delay and the amplifier limit",
        (31, 119, 180),
    ),
    "control/limit_upper": SeriesSpec(
        "+limit (V)", "V", "the amplifier's upper limit, +plant.voltage_limit", (220, 60, 60), 1.0
    ),
    "control/limit_lower": SeriesSpec(
        "−limit (V)", "V", "the amplifier's lower limit, -plant.voltage_limit", (220, 60, 60), 1.0
    ),
    "control/u_eq": SeriesSpec(
        "u_eq, equivalent control (V)", "V", "equivalent-control part of the law (eq. 7, 24, 31)", (44, 160, 44)
    ),
    "control/u_n": SeriesSpec(
        "u_n, switching / UDE part (V)",
        "V",
        "robust part of the law: switching, saturated or UDE (eq. 8, 9, 25, 32)",
        (214, 39, 40),
    ),
    "control/branch": SeriesSpec(
        "branch of eq. 32",
        "-",
        "active branch of eq. 32: inside the layer (continuous: UDE or sat's linear zone) or outside (-rho sgn)",
        (148, 103, 189),
        step=True,
    ),
    "sliding/sigma": SeriesSpec(
        "σ = sᵀ(z − z_m) (rad/s³)", "rad/s^3", "sliding variable sigma = s^T (z - z_m) (eq. 5)", (31, 119, 180)
    ),
    "sliding/sigma_star": SeriesSpec(
        "σ*, modified surface (rad/s³)",
        "rad/s^3",
        "sigma* = sigma - sigma(0) exp(-alpha t) of the modified surface (eq. 21); "
        "recorded only when it differs from sigma somewhere in the run",
        (255, 127, 14),
        hidden_if_equal_to="sliding/sigma",
    ),
    "estimator/e_true": SeriesSpec(
        "e, true lumped uncertainty (V)",
        "V",
        "true lumped uncertainty e of eq. (3), known to the simulator",
        (44, 160, 44),
        4.0,
    ),
    "estimator/e_hat": SeriesSpec(
        "ê, UDE estimate (V)",
        "V",
        "UDE estimate of e (-u_n of the UDE branch; 0 for laws without a UDE)",
        (31, 119, 180),
    ),
    "estimator/error": SeriesSpec("ê − e (V)", "V", "estimation error e_hat - e", (214, 39, 40)),
    "disturbance/d": SeriesSpec(
        "d, matched disturbance (V)", "V", "matched disturbance voltage d(t) at the motor", (140, 86, 75)
    ),
    # udesmc identify (identify.rrd): a measured record against its replay, window by window
    **{
        f"identify/{angle}/measured": SeriesSpec(
            f"{symbol} measured (rad)",
            "rad",
            f"{name} of the record (the encoder's reading, offsets included)",
            (40, 40, 40),
            1.0,
        )
        for angle, symbol, name in (("theta", "θ", "servo angle theta"), ("alpha", "α", "link deflection alpha"))
    },
    **{
        f"identify/{angle}/{model}": SeriesSpec(
            f"{symbol} {model} model (rad)",
            "rad",
            f"{name} of the {model} model replayed open loop from the measured voltage, each window from its "
            "measured start (the record's fitted offsets and drifts added); a gap between windows",
            color,
            width,
        )
        for angle, symbol, name in (("theta", "θ", "servo angle theta"), ("alpha", "α", "link deflection alpha"))
        for model, color, width in (("baseline", (255, 127, 14), 1.5), ("calibrated", (31, 119, 180), 4.0))
    },
    **{
        f"identify/{angle}_error/{model}": SeriesSpec(
            f"{symbol} measured − {model} (rad)",
            "rad",
            f"prediction error of the {model} model: measured minus simulated {name}, window by window",
            color,
        )
        for angle, symbol, name in (("theta", "θ", "servo angle theta"), ("alpha", "α", "link deflection alpha"))
        for model, color in (("baseline", (255, 127, 14)), ("calibrated", (31, 119, 180)))
    },
    "identify/voltage": SeriesSpec(
        "V, measured voltage (V)",
        "V",
        "the record's motor voltage, the replay's input (held over each sample)",
        (44, 160, 44),
    ),
    "identify/window": SeriesSpec(
        "window",
        "-",
        "the windows as states: training windows (the fit's) and validation windows (held out), alternating shades; "
        "a gap where no window is",
        (148, 103, 189),
        step=True,
    ),
}
#: the phase variables and the lumped uncertainty, true and estimated (recorded with controller.estimator
#: other than "measured"): key stem, symbol, unit, meaning
_ESTIMATED = (
    ("y", "y", "rad", "link angle y = theta + alpha"),
    ("y_dot", "y′", "rad/s", "y', the second phase variable"),
    ("y_ddot", "y″", "rad/s^2", "y'', the third phase variable"),
    ("y_dddot", "y‴", "rad/s^3", "y''', the fourth phase variable"),
    ("e", "e", "V", "lumped uncertainty e (matched, in volts)"),
)
for _stem, _sym, _unit, _meaning in _ESTIMATED:
    SERIES[f"estimation/{_stem}"] = SeriesSpec(
        f"{_sym}, true ({_unit})", _unit, f"{_meaning} of the plant, true (the simulator's)", (44, 160, 44), 4.0
    )
    SERIES[f"estimation/{_stem}_hat"] = SeriesSpec(
        f"{_sym}, estimated ({_unit})", _unit, f"{_meaning}: the estimator's estimate", (214, 39, 40)
    )

#: the states of control/branch: value -> (label, colour); the value is the code of eq. 32's branch
STATE_LABELS: dict[str, tuple[str, tuple[int, int, int]]] = {
    "0": ("0: inside the layer (continuous branch)", (44, 160, 44)),
    "1": ("1: outside the layer (−ρ sgn)", (214, 39, 40)),
}

#: the windows of identify.rrd as states: value -> (label, colour), alternating shades within a span
WINDOW_LABELS: dict[str, tuple[str, tuple[int, int, int]]] = {
    "1": ("training window 1, 3, 5, …", (31, 119, 180)),
    "2": ("training window 2, 4, 6, …", (120, 170, 215)),
    "3": ("validation window 1, 3, 5, …", (255, 127, 14)),
    "4": ("validation window 2, 4, 6, …", (255, 187, 120)),
}
#: every series drawn as states (a StateTimelineView): key -> its labelled values
STATES: dict[str, dict[str, tuple[str, tuple[int, int, int]]]] = {
    "control/branch": STATE_LABELS,
    "identify/window": WINDOW_LABELS,
}

#: view groups in layout order: group -> title of its row
GROUPS = {
    "tracking": "does the plant follow the model?",
    "control": "what does the controller do?",
    "sliding": "does it chatter? (sliding variable, estimator)",
    "controller": "the controller's own signals",
    "identify_theta": "servo angle θ: measured against the replayed models",
    "identify_alpha": "link deflection α: measured against the replayed models",
    "identify_input": "the record's voltage and the windows",
    "estimation": "what does the estimator see? (true and estimated)",
}


@dataclass(frozen=True)
class ViewSpec:
    """A designed view: its name (with unit), the series it shows, its group and kind.

    ``column`` places the view in its group's row; views of one group with the same
    column are stacked, each ``share`` of the height. ``name_alone`` is the name when
    only the first key is drawn.
    """

    name: str
    keys: tuple[str, ...]
    group: str
    column: int
    kind: str = "series"  # "series" (TimeSeriesView) or "state" (StateTimelineView)
    name_alone: str | None = None
    share: float = 1.0  # height share within a stacked column


VIEWS: tuple[ViewSpec, ...] = (
    ViewSpec("link angle y, model y_m, reference r (rad)", ("tracking/y_m", "tracking/y", "tracking/r"), "tracking", 0),
    ViewSpec("tracking error y − y_m (rad)", ("tracking/error",), "tracking", 1),
    ViewSpec("servo angle θ (rad)", ("angles/theta",), "tracking", 2),
    ViewSpec("link deflection α (rad)", ("angles/alpha",), "tracking", 2),
    ViewSpec(
        "applied voltage, ±{limit} V limits (V)",
        ("control/voltage", "control/limit_upper", "control/limit_lower"),
        "control",
        0,
        name_alone="applied voltage (V)",
    ),
    ViewSpec("u_eq and u_n (V)", ("control/u_eq", "control/u_n"), "control", 1),
    ViewSpec("branch of eq. 32", ("control/branch",), "control", 2, kind="state", share=0.8),
    ViewSpec("disturbance d (V)", ("disturbance/d",), "control", 2, share=1.2),
    ViewSpec(
        "sliding variable σ, σ* (rad/s³)",
        ("sliding/sigma", "sliding/sigma_star"),
        "sliding",
        0,
        name_alone="sliding variable σ (rad/s³)",
    ),
    ViewSpec(
        "lumped uncertainty e, estimate ê (V)",
        ("estimator/e_true", "estimator/e_hat"),
        "sliding",
        1,
        name_alone="true lumped uncertainty e (V)",
    ),
    ViewSpec("estimation error ê − e (V)", ("estimator/error",), "sliding", 2),
    *(
        view
        for angle, symbol in (("theta", "θ"), ("alpha", "α"))
        for view in (
            ViewSpec(
                f"{symbol}: measured, baseline and calibrated model (rad)",
                tuple(f"identify/{angle}/{m}" for m in ("measured", "baseline", "calibrated")),
                f"identify_{angle}",
                0,
            ),
            *(
                ViewSpec(f"{symbol} error, {m} (rad)", (f"identify/{angle}_error/{m}",), f"identify_{angle}", column)
                for column, m in ((1, "baseline"), (2, "calibrated"))
            ),
        )
    ),
    ViewSpec("measured voltage (V)", ("identify/voltage",), "identify_input", 0),
    ViewSpec(
        "windows: training (fitted) and validation (held out)", ("identify/window",), "identify_input", 1, "state"
    ),
    *(
        ViewSpec(
            f"{sym}: true and estimated ({unit})", (f"estimation/{stem}", f"estimation/{stem}_hat"), "estimation", i
        )
        for i, (stem, sym, unit, _) in enumerate(_ESTIMATED)
    ),
)


@dataclass(frozen=True)
class PlannedView:
    """A view of the blueprint with the series keys it shows (those present in the run)."""

    name: str
    keys: tuple[str, ...]
    group: str
    column: int
    kind: str = "series"
    drawn: int = 1  # how many of the keys are drawn (not hidden): a legend only with more than one
    share: float = 1.0


def series_label(key: str, units: dict[str, str] | None = None) -> str:
    """Legend entry of ``key``: the catalog's label, else the key with its unit."""
    if key in SERIES:
        return SERIES[key].label
    unit = (units or {}).get(key)
    name = key.split("/", 1)[1] if key.startswith("controller/") else key
    return f"{name} ({unit})" if unit else f"{name} (unit of the controller)"


def view_plan(
    keys: Iterable[str],
    hidden: Iterable[str] = (),
    voltage_limit: float | None = None,
    units: dict[str, str] | None = None,
) -> list[PlannedView]:
    """Plan the time-series and state views for a run holding the series ``keys``.

    A catalog view is kept when its first series is present (the first is the one the
    view is about); a key outside the catalog gets a view of its own in the group
    ``controller``. Every key is in exactly one view.

    Parameters
    ----------
    keys : iterable of str
        The run's series keys (unescaped entity paths), including the limit lines.
    hidden : iterable of str
        Keys present in the run but not drawn (so far): a view whose other keys are all
        hidden takes its ``name_alone``. They stay in the view's contents, so a series
        that starts to differ later in a live stream shows up where it belongs.
    voltage_limit : float or None
        Shown in the voltage view's name.
    units : dict, optional
        Units of keys outside the catalog.

    Returns
    -------
    list of PlannedView
        In layout order.
    """
    present = list(dict.fromkeys(keys))
    have, hide = set(present), set(hidden)
    plan: list[PlannedView] = []
    for spec in VIEWS:
        if spec.keys[0] not in have:
            continue
        shown = tuple(k for k in spec.keys if k in have)
        alone = spec.name_alone is not None and all(k in hide for k in shown[1:])
        name = spec.name_alone if alone and spec.name_alone is not None else spec.name  # alone implies not None
        if "{limit}" in name:
            name = name.format(limit=f"{voltage_limit:g}")
        drawn = sum(k not in hide for k in shown)
        plan.append(PlannedView(name, shown, spec.group, spec.column, spec.kind, drawn, spec.share))
    covered = {k for v in plan for k in v.keys}
    own = [key for key in present if key not in covered]
    for i, key in enumerate(own):
        label = series_label(key, units)
        title = f"controller signal {label}" if key.startswith("controller/") else label
        plan.append(PlannedView(title, (key,), "controller", i))
    return plan
