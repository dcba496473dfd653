r"""Rerun recordings of closed-loop runs: time series, a 3D scene of the rig, a blueprint.

This package is the only part of udesmc that imports :mod:`rerun` (rerun-sdk 0.41); the
rest of the project hands it plain numpy arrays in :class:`RunRecording` objects. Its
modules, one job each:

- :mod:`~udesmc.recording.catalog`: the entity tree (path, unit, label, colour) and the
  designed views, as plain data; ``docs/recording.md`` documents the same table;
- :mod:`~udesmc.recording.runs`: :class:`RunRecording` and its checks;
- :mod:`~udesmc.recording.scene`: the rig's geometry and its 3D scene;
- :mod:`~udesmc.recording.blueprint`: the default layout;
- :mod:`~udesmc.recording.describe`: the run's description (a Markdown text document);
- :mod:`~udesmc.recording.columns`: Arrow record batches of many entities per call;
- :mod:`~udesmc.recording.stream`: logging runs (:class:`RunLogger`), live to a viewer
  (:class:`LiveStream`);
- :mod:`~udesmc.recording.rrd`: whole runs into ``.rrd`` bytes in memory
  (:func:`encode_recording`) or a file (:func:`write_recording`), never through Rerun's
  file sink;
- :mod:`~udesmc.recording.viewer`: finding or starting a viewer for a live stream;
- :mod:`~udesmc.recording.reading`: reading a file back.

Entity tree
-----------
With one run the entities sit at the root; with several, every entity of a run is
prefixed by :func:`entity_prefix` of the run's name (``"mujoco/proposed/tau=0.001"`` ->
``mujoco/proposed/tau\=0.001/...``). The time series are ``tracking/{y, y_m, r, error}``,
``angles/{theta, alpha}``, ``control/{voltage, limit_upper, limit_lower, u_eq, u_n,
branch}``, ``sliding/{sigma, sigma_star}``, ``estimator/{e_true, e_hat, error}``,
``disturbance/d`` and ``controller/<name>`` for a controller's own signals; the scene is
below ``rig``; the description is ``about``. All time series are on the duration
timeline ``sim_time`` (:data:`TIMELINE`).
"""

from __future__ import annotations

from udesmc.recording.blueprint import TIMELINE, DesignedView, build_blueprint
from udesmc.recording.catalog import SERIES, VIEWS, view_plan
from udesmc.recording.reading import read_recording_summary, read_scalars
from udesmc.recording.rrd import encode_recording, write_recording
from udesmc.recording.runs import RunRecording, check_runs, entity_prefix, sample_stride
from udesmc.recording.scene import RigGeometry, spring_strips
from udesmc.recording.stream import LiveStream, RunLogger
from udesmc.recording.viewer import DEFAULT_VIEWER_URL, ViewerUnavailable

__all__ = [
    "TIMELINE",
    "SERIES",
    "VIEWS",
    "DEFAULT_VIEWER_URL",
    "DesignedView",
    "LiveStream",
    "RigGeometry",
    "RunLogger",
    "RunRecording",
    "ViewerUnavailable",
    "build_blueprint",
    "check_runs",
    "entity_prefix",
    "read_recording_summary",
    "read_scalars",
    "sample_stride",
    "spring_strips",
    "view_plan",
    "encode_recording",
    "write_recording",
]
