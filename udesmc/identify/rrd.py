"""``identify.rrd``: the measured record against the replayed models, in the recording's conventions.

One run of the entities ``identify/*`` of the recording catalogue (:mod:`udesmc.recording.catalog`,
docs/recording.md): the measured angles over the whole record, each model's prediction window by
window (a gap between windows), their errors, the voltage and the windows as a state lane, with a
description (:data:`GUIDE`) of how to read it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GUIDE", "recordings"]

#: how to read identify.rrd: the description's guide (its numbers are filled in per record)
GUIDE = """\
## How to read this recording

`udesmc identify` replayed the record's measured voltage through the rig model open loop,
window by window ({window:g} s each): every window starts from the measured state, so each
simulated curve starts on the measured one and drifts from it by the model's error.

- **servo angle θ** (top row): the measured record (thin black), the **baseline** model (the
  base config, orange) and the **calibrated** model (the fitted values, wide blue under the
  black); beside it each model's prediction error (measured − model), each on its own scale.
  Where orange leaves the black curve and blue stays under it, the calibration fixed the
  model; what is left of the calibrated error is the record's noise and quantisation, or
  what the model still lacks.
- **link deflection α** (second row): the same for the link.
- **the record's voltage and the windows** (bottom row): the measured voltage, the replay's
  input (held over each sample), and a lane of the windows: blue shades are the training
  windows the fit used, orange shades the validation windows held out from it (alternating
  shades mark where one window ends and the next starts); a gap is a stretch in no window,
  where the models are not drawn.

The models' curves include the record's fitted offsets and drifts (none for the baseline).
A jump of a model's curve at a window start is the error it built up over the window before.
Zoom on a stretch (scroll with Ctrl/Cmd over a view; double-click resets) to see a window.
NRMSE below: RMS error over the std of the measured angle, over the span's windows.

## Sampling

The record: {samples} samples at {rate:.6g} Hz (h = {step:.6g} s), every sample recorded, on
the timeline `sim_time` (the record's own times, s). The replay steps the physics at
{timestep:.6g} s ({substeps} steps per sample).
"""


def _round(value):
    return None if value is None else float(f"{value:.5g}")


def recordings(result, doc: dict) -> list:
    """Return the one run of ``identify.rrd``: measured, baseline and calibrated theta and alpha per window.

    The entities are the recording catalogue's ``identify/*`` (docs/recording.md): the measured
    angles over the whole record, each model's prediction window by window (a gap between windows),
    their errors, the voltage and the windows as a state lane.
    """
    from udesmc import recording

    p = result.problem
    r = p.record
    n = r.t.size
    measured = np.column_stack([r.theta, r.alpha])
    window = np.full(n, np.nan)
    sim = {model: np.full((n, 2), np.nan) for model in ("baseline", "calibrated")}
    for span, windows, code in (("train", p.train, 1), ("validate", p.validate, 3)):
        rows = windows.samples()
        for w, k0 in enumerate(windows.starts):
            window[k0 : rows[w, -1] + 1] = code + w % 2
        for model in sim:
            sim[model][rows] = result.predictions[span][model]
            sim[model][windows.starts] = measured[windows.starts]  # each window starts on the measured state
    series = {
        "identify/theta/measured": r.theta,
        "identify/alpha/measured": r.alpha,
        "identify/voltage": r.voltage,
        "identify/window": window,
    }
    for model, values in sim.items():
        for c, angle in enumerate(("theta", "alpha")):
            series[f"identify/{angle}/{model}"] = values[:, c]
            series[f"identify/{angle}_error/{model}"] = measured[:, c] - values[:, c]
    metrics = {  # 5 significant digits for reading (identify.json has them all)
        "nrmse": {
            model: {
                span: {c: _round(v) for c, v in doc[model][span]["nrmse"].items()} for span in ("train", "validate")
            }
            for model in sim
        },
        "parameters": {
            name: {k: _round(e[k]) for k in ("value", "low95", "high95", "truth") if k in e}
            | {"identifiable": e["identifiable"]}
            for name, e in doc["parameters"].items()
        },
    }
    replay = doc["replay"]
    guide = GUIDE.format(
        window=doc["window_s"],
        samples=doc["record"]["samples"],
        rate=1.0 / r.step,
        step=r.step,
        timestep=replay["timestep"],
        substeps=replay["substeps"],
    )
    config = {
        "record": doc["record"],
        "base_config": doc["base_config"],
        "fit": doc["fit"],
        "window_s": doc["window_s"],
        "spans": doc["spans"],
    }
    run = recording.RunRecording(
        name="udesmc identify: measured against the replayed models",
        time=r.t,
        series=series,
        config=config,
        metrics=metrics,
        guide=guide,
    )
    return [run]
