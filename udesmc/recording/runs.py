"""What a recording is made of: :class:`RunRecording` and its checks.

A run is plain numpy arrays (time, series by entity path, the rig's angles) plus what the
viewer needs to lay it out (strides, the deflection gain, the voltage limit, the end of the
time axes, the configuration and metrics for the description). :func:`check_runs` turns
runs into :class:`CheckedRun` objects or raises one :class:`~udesmc.errors.ConfigError`
line naming the field, its value and what is allowed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from udesmc.errors import ConfigError, fmt_value
from udesmc.recording.scene import RigGeometry

__all__ = ["RunRecording", "CheckedRun", "check_runs", "check_block", "entity_prefix", "escape_path", "sample_stride"]


@dataclass
class RunRecording:
    """One run's signals, ready to be recorded.

    Attributes
    ----------
    name : str
        Run name, e.g. ``"mujoco/proposed/tau=0.001"``; with several runs in one file it
        becomes the entity prefix (:func:`entity_prefix`). Names must be unique per file.
    time : numpy.ndarray
        (T,) sample instants, s; finite and strictly increasing. Every loop sample: the
        recorder takes every ``series_stride``-th (and ``scene_stride``-th) itself.
    series : dict of str to numpy.ndarray
        Entity path (see ``docs/recording.md``, e.g. ``"tracking/y"``) to a (T,) array in
        the signal's SI unit. NaN shows as a gap. Paths may not start with ``rig`` or
        ``about``; ``control/branch`` holds the branch code 0/1 (and ``identify/window`` its code,
        :data:`~udesmc.recording.catalog.WINDOW_LABELS`).
    theta, alpha : numpy.ndarray or None
        (T,) servo angle and link deflection, rad; the 3D scene is recorded only with
        theta (alpha None means a rigid link).
    geometry : RigGeometry
        Dimensions of the 3D scene.
    series_stride, scene_stride : int
        Keep every n-th sample of the time series / of the 3D scene (1 = every sample);
        samples are taken, not filtered (:func:`sample_stride` from a rate in Hz).
    deflection_gain : float
        The scene draws the link at theta + deflection_gain * alpha (1 = true).
    voltage_limit : float or None
        Amplifier limit, V: drawn as lines at +-limit in the voltage view (None or 0: none).
    t_end : float or None
        End of every time axis, s (the run's length); None: the last time.
    sample_offset : int
        Index of ``time[0]`` in the run's samples (non-zero for the later blocks of a
        live stream): the strides count from sample 0.
    config, metrics : mapping or None
        Shown in the run's description (a Markdown text document).
    units : dict of str to str
        Units of series keys outside the catalog (a controller's own signals).
    guide : str or None
        How to read this recording (Markdown), in the description in place of the
        testbed's sampling notes and view guide (a recording that is not a closed-loop run,
        such as ``udesmc identify``'s); None: the testbed's.
    """

    name: str
    time: np.ndarray
    series: dict[str, np.ndarray] = field(default_factory=dict)
    theta: np.ndarray | None = None
    alpha: np.ndarray | None = None
    geometry: RigGeometry = field(default_factory=RigGeometry)
    series_stride: int = 1
    scene_stride: int = 1
    deflection_gain: float = 1.0
    voltage_limit: float | None = None
    t_end: float | None = None
    sample_offset: int = 0
    config: Mapping | None = None
    metrics: Mapping | None = None
    units: dict[str, str] = field(default_factory=dict)
    guide: str | None = None


def kept_rows(offset: int, n: int, stride: int) -> slice:
    """Return the recorded samples j of a block starting at sample ``offset``: (offset + j) % stride == 0."""
    return slice((-offset) % stride, n, stride)


@dataclass(frozen=True)
class CheckedRun:
    """A validated run: float arrays, entity paths escaped, the prefix of its entities."""

    run: RunRecording
    prefix: str  # "" for a single run, else the escaped run prefix followed by "/"
    time: np.ndarray
    series: dict[str, np.ndarray]  # key as given -> values
    paths: dict[str, str]  # key as given -> escaped entity path below the prefix
    theta: np.ndarray | None
    alpha: np.ndarray | None
    t_end: float

    @property
    def name(self) -> str:
        """Return the run's name (:attr:`RunRecording.name`)."""
        return self.run.name

    def path(self, key: str) -> str:
        """Full entity path (with the run's prefix) of a series key or a fixed path like ``rig``."""
        return self.prefix + self.paths.get(key, key)


def sample_stride(sample_time: float, rate_hz: float) -> int:
    """Every how many samples a signal sampled at ``sample_time`` is kept for ``rate_hz``.

    The largest n >= 1 with 1 / (n h) >= rate (the kept rate is at least the one asked
    for); ``rate_hz`` = 0 keeps every sample.
    """
    if not (isinstance(sample_time, (int, float)) and math.isfinite(sample_time) and sample_time > 0):
        raise ConfigError(f"sample_time = {sample_time!r} is not allowed; allowed: a time > 0 s")
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz >= 0):
        raise ConfigError(f"rate = {rate_hz!r} Hz is not allowed; allowed: a rate >= 0 Hz (0 = every sample)")
    if rate_hz == 0:
        return 1
    return max(1, int(math.floor(1.0 / (sample_time * rate_hz) + 1e-9)))


def escape_path(field_name: str, path) -> str:
    """``path`` with each ``/``-separated part escaped as Rerun requires."""
    import rerun as rr

    if not isinstance(path, str) or not path:
        raise ConfigError(f"{field_name} = {path!r} is not allowed; allowed: a non-empty string")
    parts = path.split("/")
    if any(part == "" for part in parts):
        raise ConfigError(
            f"{field_name} = {path!r} is not allowed; allowed: '/'-separated non-empty parts "
            "(no leading, trailing or doubled '/')"
        )
    return "/".join(rr.escape_entity_path_part(part) for part in parts)


def entity_prefix(name: str) -> str:
    r"""Return the entity-path prefix of a run named ``name`` in a multi-run file.

    The name is split at ``/`` and each part escaped with
    :func:`rerun.escape_entity_path_part`, e.g. ``"mujoco/proposed/tau=0.001"`` ->
    ``"mujoco/proposed/tau\=0.001"`` (``=`` and spaces are escaped, ``.`` is not).

    Raises
    ------
    ConfigError
        If ``name`` is not a non-empty string or has an empty part.
    """
    return escape_path("RunRecording.name", name)


def _signal(field_name: str, value, n: int) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{field_name} = {fmt_value(value)} is not numeric; allowed: a ({n},) float array") from None
    if arr.shape != (n,):
        raise ConfigError(f"{field_name} has shape {arr.shape}; allowed: ({n},), the shape of time")
    return arr


def _time(where: str, value) -> np.ndarray:
    try:
        time = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: time = {fmt_value(value)} is not numeric; allowed: a (T,) float array") from None
    if time.ndim != 1 or time.size == 0:
        raise ConfigError(f"{where}: time has shape {time.shape}; allowed: (T,) with T >= 1")
    if not np.all(np.isfinite(time)):
        k = int(np.flatnonzero(~np.isfinite(time))[0])
        raise ConfigError(f"{where}: time[{k}] = {float(time[k])!r} is not allowed; allowed: finite seconds")
    steps = np.diff(time)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ConfigError(
            f"{where}: time[{k}:{k + 2}] = {fmt_value(time[k : k + 2])} is not allowed; allowed: strictly increasing"
        )
    return time


def check_block(where: str, time, series, theta, alpha) -> tuple:
    """(time, series, theta, alpha) as float arrays of one length, or ConfigError."""
    time = _time(where, time)
    n = time.size
    if not isinstance(series, Mapping):
        raise ConfigError(f"{where}: series = {type(series).__name__} is not allowed; allowed: a dict")
    out = {key: _signal(f"{where}: series[{key!r}]", values, n) for key, values in series.items()}
    if theta is not None:
        theta = _signal(f"{where}: theta", theta, n)
        alpha = np.zeros(n) if alpha is None else _signal(f"{where}: alpha", alpha, n)
        if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(alpha))):
            raise ConfigError(f"{where}: theta or alpha has non-finite values; allowed: finite radians")
    elif alpha is not None:
        raise ConfigError(f"{where}: alpha is given but theta = None; allowed: theta with or without alpha")
    return time, out, theta, alpha


def _positive_int(where: str, name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{where}: {name} = {value!r} is not allowed; allowed: an integer >= 1")
    return int(value)


def check_runs(runs: Sequence[RunRecording]) -> list[CheckedRun]:
    """Validate ``runs`` (one or several, names unique) into :class:`CheckedRun` objects."""
    if isinstance(runs, RunRecording):
        runs = [runs]
    runs = list(runs)
    if not runs:
        raise ConfigError("runs = [] is not allowed; allowed: at least one RunRecording")
    several = len(runs) > 1
    checked: list[CheckedRun] = []
    seen: dict[str, str] = {}
    for i, run in enumerate(runs):
        if not isinstance(run, RunRecording):
            raise ConfigError(f"runs[{i}] = {type(run).__name__} is not allowed; allowed: a RunRecording")
        prefix = entity_prefix(run.name)
        if prefix in seen:
            raise ConfigError(
                f"RunRecording.name = {run.name!r} is not allowed; allowed: names unique per file "
                f"(already used by {seen[prefix]!r})"
            )
        seen[prefix] = run.name
        where = f"run {run.name!r}"
        time, series, theta, alpha = check_block(where, run.time, run.series, run.theta, run.alpha)
        paths = {}
        for key in series:
            escaped = escape_path(f"{where}: series key", key)
            if escaped.split("/")[0] in ("rig", "about"):
                raise ConfigError(
                    f"{where}: series key {key!r} is not allowed; allowed: any path outside 'rig/' and 'about'"
                )
            paths[key] = escaped
        if not series and theta is None:
            raise ConfigError(f"{where}: series = {{}} and theta = None; allowed: at least one signal to record")
        _positive_int(where, "series_stride", run.series_stride)
        _positive_int(where, "scene_stride", run.scene_stride)
        if (
            isinstance(run.sample_offset, bool)
            or not isinstance(run.sample_offset, (int, np.integer))
            or run.sample_offset < 0
        ):
            raise ConfigError(
                f"{where}: sample_offset = {run.sample_offset!r} is not allowed; allowed: an integer >= 0"
            )
        gain = run.deflection_gain
        if not (isinstance(gain, (int, float)) and math.isfinite(gain) and gain > 0):
            raise ConfigError(f"{where}: deflection_gain = {gain!r} is not allowed; allowed: a number > 0")
        limit = run.voltage_limit
        if limit is not None and not (isinstance(limit, (int, float)) and math.isfinite(limit) and limit >= 0):
            raise ConfigError(f"{where}: voltage_limit = {limit!r} is not allowed; allowed: None or a voltage >= 0")
        t_end = float(time[-1]) if run.t_end is None else run.t_end
        if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end >= time[-1]):
            raise ConfigError(
                f"{where}: t_end = {run.t_end!r} is not allowed; allowed: None or a time >= "
                f"the last sample ({time[-1]:g} s)"
            )
        if not isinstance(run.geometry, RigGeometry):
            raise ConfigError(f"{where}: geometry = {run.geometry!r} is not allowed; allowed: a RigGeometry")
        checked.append(
            CheckedRun(
                run=run,
                prefix=prefix + "/" if several else "",
                time=time,
                series=series,
                paths=paths,
                theta=theta,
                alpha=alpha,
                t_end=float(t_end),
            )
        )
    return checked
