"""Typed results of testbed runs: one record per run with named fields, where dicts travelled before.

:class:`RunMetrics` (with :class:`TrackingRMS` and :class:`ChatterMetrics`) is what
:func:`udesmc.testbed.scenario.run_metrics` and the online metrics of :mod:`udesmc.scale.online`
give per run; :class:`ResponseMetrics` what :func:`udesmc.testbed.scenario.response_metrics`
gives; :class:`ScenarioResult` holds a batch. Every record also reads as the mapping it replaces
(``m["tracking_rms"]["x1"]`` is ``m.tracking_rms.x1``), and :meth:`Record.to_dict` gives the plain
dict that the reports write, with the same keys in the same order as before.

The metrics' definitions: ``docs/chatter-metrics.md`` and ``docs/status-rule.md``. ``f_ch_hz``
has one meaning in every command: the dominant frequency of the applied voltage where the
status rule sees a cycle (:func:`udesmc.metrics.cycle_frequency`), else None (JSON null);
``f_dominant_hz`` is that Welch peak in every case.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, cast

__all__ = ["ChatterMetrics", "Record", "ResponseMetrics", "RunMetrics", "ScenarioResult", "TrackingRMS"]


class Record(Mapping):
    """A frozen dataclass that also reads as a read-only mapping of its fields."""

    def __getitem__(self, key: str):
        """Return the field ``key``."""
        if key not in self._names():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        """Iterate over the field names."""
        return iter(self._names())

    def __len__(self) -> int:
        """Return the number of fields."""
        return len(self._names())

    @classmethod
    def _names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cast(Any, cls)))

    def to_dict(self) -> dict:
        """Return the record as plain data (nested records as dicts), for JSON."""
        return {name: _plain(getattr(self, name)) for name in self._names()}


def _plain(value):
    return value.to_dict() if isinstance(value, Record) else value


@dataclass(frozen=True)
class TrackingRMS(Record):
    """RMS over the whole run of each phase variable's error z - z_m (z = T x from the true state)."""

    x1: float
    x2: float
    x3: float
    x4: float


@dataclass(frozen=True)
class ChatterMetrics(Record):
    """The chatter metrics of one run over the chatter window (``docs/chatter-metrics.md``).

    Attributes
    ----------
    rms_sigma, amplitude : float
        RMS and half peak-to-peak of sigma (0 for a controller without one).
    f_ch_hz : float or None
        The chatter frequency: ``f_dominant_hz`` where the status rule sees a cycle, else None.
    tv_rate : float
        Total variation of the applied voltage per second, V/s.
    hf_ratio : float
        E_HF: the voltage's energy above 20 Hz over its total energy.
    zero_crossing_rate : float
        Sign changes of sigma per second.
    f_dominant_hz : float
        The Welch peak of the applied voltage, Hz (without a cycle: the slow motion).
    """

    rms_sigma: float
    amplitude: float
    f_ch_hz: float | None
    tv_rate: float
    hf_ratio: float
    zero_crossing_rate: float
    f_dominant_hz: float


@dataclass(frozen=True)
class RunMetrics(Record):
    """The metrics of one testbed run (:func:`udesmc.testbed.scenario.run_metrics`).

    Attributes
    ----------
    tracking_rms : TrackingRMS
        Model-following error RMS per phase variable.
    max_abs_control, max_abs_voltage : float
        max |u| commanded and max |V| applied, V.
    saturation_fraction : float
        Fraction of samples in voltage saturation.
    fraction_outside_layer : float
        Fraction of samples outside the boundary layer (0 for a controller without ``branch``).
    estimation_error_max : float or None
        max |e_true - e_hat| over the chatter window (None without a UDE estimate).
    chatter : ChatterMetrics
        The chatter metrics (after the initial transient).
    """

    tracking_rms: TrackingRMS
    max_abs_control: float
    max_abs_voltage: float
    saturation_fraction: float
    fraction_outside_layer: float
    estimation_error_max: float | None
    chatter: ChatterMetrics


@dataclass(frozen=True)
class ResponseMetrics(Record):
    """The step response and status of one run (:func:`udesmc.testbed.scenario.response_metrics`).

    Attributes
    ----------
    step : dict or None
        :func:`udesmc.metrics.step_metrics` of y = theta + alpha for a step reference, else None.
    rms_y_minus_r : float
        RMS of y - r after the chatter window's start, rad.
    hf_rms_volts : float
        RMS of the applied voltage above 20 Hz in that window, V.
    status : str
        ``"stable"``, ``"chatters"`` or ``"diverges"`` (:func:`udesmc.metrics.status`).
    """

    step: dict | None
    rms_y_minus_r: float
    hf_rms_volts: float
    status: str


@dataclass
class ScenarioResult:
    """A batch of runs: the configs, the design, the trajectory and one :class:`RunMetrics` per run."""

    configs: list
    design: Any
    trajectory: Any
    metrics: list[RunMetrics]

    @property
    def batch(self) -> int:
        """Return N, the number of runs."""
        return len(self.configs)

    def metrics_dicts(self) -> list[dict]:
        """Return the metrics of every run as plain dicts (:meth:`Record.to_dict`)."""
        return [m.to_dict() for m in self.metrics]
