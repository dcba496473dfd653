"""The run's description: a Markdown text document logged at ``about`` in the recording.

It states how the recording was sampled (samples are taken, not filtered), how to read
each view, the metrics and the configuration of the run. Plain text, no Rerun.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

from udesmc.recording.catalog import SERIES, STATE_LABELS, series_label

__all__ = ["describe_run", "HOW_TO_READ"]

#: what to look for, per view group
HOW_TO_READ = {
    "rig": "the rig at the time cursor: base, flexible-joint module (turning with θ, yellow hub anchors), link "
    "(red) and the two springs (yellow). Drag to orbit; double-click resets the eye.",
    "tracking": "does the plant follow the model? The plant's link angle y (thin blue) over the reference "
    "model's y_m (wide orange) and the reference r (grey); their difference y − y_m in its own view; "
    "the true servo angle θ and link deflection α.",
    "control": "what does the controller do? The voltage the motor gets, against the amplifier limits; the "
    "two parts of the law u_eq and u_n (u = u_eq + u_n before the limit); which branch of eq. 32 is "
    "active (a lane coloured by state); the matched disturbance d the law has to reject.",
    "sliding": "does it chatter? The sliding variable σ (and σ* where it differs); the true lumped uncertainty e "
    "(wide green) under its UDE estimate ê (thin blue), and their difference ê − e in its own view. "
    "Chatter shows as a fast oscillation of σ, u_n and the voltage: zoom in on a stretch (scroll "
    "with Ctrl/Cmd) to see it.",
    "controller": "the controller's own signals, one view each, in the controller's units.",
}


def _table(rows: Sequence[tuple[str, ...]], header: tuple[str, ...]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _flat(d: Mapping, prefix: str = "") -> list[tuple[str, str]]:
    out = []
    for key, value in d.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping) and value:
            out += _flat(value, name + ".")
        else:
            out.append((name, value if isinstance(value, str) else json.dumps(value, default=str)))
    return out


def _run_guide(sample_time: float, series_stride: int, scene_stride: int | None, deflection_gain: float) -> list:
    """Return the sampling notes and the view guide of a closed-loop run (Markdown lines)."""
    rate = 1.0 / sample_time
    kept = rate / series_stride
    parts = [
        "## Sampling",
        "",
        f"The loop ran at {rate:g} Hz (h = {sample_time:g} s). The time series hold every "
        f"{series_stride}{'th' if series_stride > 1 else 'st'} sample ({kept:g} Hz)"
        + (f", the 3D scene every {scene_stride}th ({rate / scene_stride:.4g} Hz)" if scene_stride else "")
        + ". Samples are **taken, not filtered** (no anti-alias filter): a component faster than "
        f"{kept / 2:g} Hz, such as chatter, is aliased to a lower frequency or missed. "
        "`--set run.record_rate_hz=0` records every sample.",
        "",
    ]
    if scene_stride:
        parts += [
            f"The 3D scene draws the link at θ + {deflection_gain:g} α "
            + (
                "(the true deflection)."
                if deflection_gain == 1
                else f"(the deflection magnified {deflection_gain:g} times; `run.deflection_gain`); the α view "
                "shows the true value."
            ),
            "",
        ]
    parts += ["## How to read the views", ""]
    parts += [f"- **{group}**: {text}" for group, text in HOW_TO_READ.items()]
    parts += ["", "Branch states: " + "; ".join(label for label, _ in STATE_LABELS.values()) + ".", ""]
    return parts


def describe_run(
    name: str,
    *,
    sample_time: float,
    series_stride: int,
    scene_stride: int | None,
    deflection_gain: float,
    entities: list[tuple[str, str]],
    config: Mapping | None,
    metrics: Mapping | None,
    units: Mapping[str, str] | None = None,
    live: bool = False,
    guide: str | None = None,
) -> str:
    """Return the Markdown description of one run.

    Parameters
    ----------
    name : str
        The run's name.
    sample_time : float
        Spacing of the run's samples (the loop's sample time), s.
    series_stride, scene_stride : int
        Every how many samples the time series and the 3D scene were kept (scene None:
        no scene).
    deflection_gain : float
        Magnification of alpha in the 3D scene.
    entities : list of (key, entity path)
        The recorded series, for the entity table.
    config, metrics : mapping or None
        Shown as tables (flattened dotted keys).
    units : mapping, optional
        Units of series outside the catalog.
    live : bool
        The text of a stream still running (no metrics yet).
    guide : str, optional
        How to read the recording (Markdown), in place of the sampling notes and the view
        guide of a closed-loop run.
    """
    parts = [f"# {name}", ""]
    if guide is not None:
        parts += [guide.strip(), ""]
    else:
        parts += _run_guide(sample_time, series_stride, scene_stride, deflection_gain)
    if metrics:
        parts += ["## Metrics", "", _table(_flat(metrics), ("metric", "value")), ""]
    elif live:
        parts += ["## Metrics", "", "(the run is still simulating; the metrics follow at its end)", ""]
    parts += [
        "## Entities",
        "",
        _table(
            [
                (
                    f"`{path}`",
                    SERIES[key].unit if key in SERIES else (units or {}).get(key, "?"),
                    SERIES[key].meaning if key in SERIES else series_label(key, dict(units or {})),
                )
                for key, path in entities
            ],
            ("entity", "unit", "meaning"),
        ),
        "",
    ]
    if config:
        parts += ["## Configuration", "", _table(_flat(config), ("key", "value")), ""]
    return "\n".join(parts)
