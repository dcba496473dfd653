"""Exogenous signals: the matched disturbance v(t) of eq. (2) and reference inputs.

A :class:`Disturbance` describes one signal; :class:`DisturbanceBank` evaluates
N of them at once (one per batch element), so a whole table of runs advances
in one loop.

=============  ==============================================  =====================
kind           v(t)                                            parameters
=============  ==============================================  =====================
sinusoidal     a sin(w t + phi)                                a, w (rad/s), phi
sawtooth       a (2 frac(t/T + phi/(2 pi)) - 1)  (ramps up,    a, T = 2 pi/w (s)
               drops at t = T, 2T, ...; ERRATA item 7)
triangular     a (2/pi) asin(sin(w t + phi))                   a, w
constant       a                                               a
zero           0                                               -
=============  ==============================================  =====================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from collections.abc import Sequence

import numpy as np

from udesmc import errors

KINDS = ("sinusoidal", "sawtooth", "triangular", "constant", "zero")


@dataclass(frozen=True)
class Disturbance:
    """One scalar disturbance signal v(t).

    Parameters
    ----------
    kind : str
        One of ``KINDS``.
    amplitude : float
        Peak value a, in the unit of the input it is matched to (eq. 2).
    frequency_rad_s : float
        Angular frequency w in rad/s; the sawtooth's period is 2 pi / w.
    phase_rad : float
        Phase offset phi in rad.
    """

    kind: str = "sinusoidal"
    amplitude: float = 2.0
    frequency_rad_s: float = 1.0
    phase_rad: float = 0.0

    def __post_init__(self):
        errors.choice("disturbance.kind", self.kind, KINDS)
        errors.finite("disturbance.amplitude", self.amplitude)
        errors.positive("disturbance.frequency_rad_s", self.frequency_rad_s)
        errors.finite("disturbance.phase_rad", self.phase_rad)

    @property
    def period(self) -> float:
        """Period 2 pi / w in seconds."""
        return 2.0 * math.pi / self.frequency_rad_s

    def derivative_bound(self) -> float:
        """sup |dv/dt| over smooth stretches (the sawtooth's jumps excluded)."""
        a, w = abs(self.amplitude), self.frequency_rad_s
        return {"sinusoidal": a * w, "sawtooth": a * w / math.pi,
                "triangular": 2 * a * w / math.pi, "constant": 0.0, "zero": 0.0}[self.kind]


class DisturbanceBank:
    """N disturbances evaluated together: ``bank(t)`` returns shape (N,)."""

    def __init__(self, disturbances: Sequence[Disturbance]):
        if len(disturbances) == 0:
            raise errors.ConfigError("disturbances = [] is not allowed; allowed: at least one Disturbance")
        self.items = tuple(disturbances)
        self.amplitude = np.array([d.amplitude if d.kind != "zero" else 0.0 for d in self.items])
        self.omega = np.array([d.frequency_rad_s for d in self.items])
        self.phase = np.array([d.phase_rad for d in self.items])
        kinds = np.array([d.kind for d in self.items])
        self._masks = {k: kinds == k for k in KINDS if np.any(kinds == k)}

    def __len__(self) -> int:
        return len(self.items)

    def __call__(self, t) -> np.ndarray:
        """Values v_i(t): shape (N,) for a scalar t, (N, M) for times of shape (M,)."""
        t = np.asarray(t, dtype=float)
        scalar = t.ndim == 0
        tt = t.reshape(1, -1)
        arg = self.omega[:, None] * tt + self.phase[:, None]
        out = np.zeros(arg.shape)
        for kind, mask in self._masks.items():
            if kind == "sinusoidal":
                out[mask] = np.sin(arg[mask])
            elif kind == "sawtooth":
                cyc = arg[mask] / (2.0 * np.pi)
                out[mask] = 2.0 * (cyc - np.floor(cyc)) - 1.0
            elif kind == "triangular":
                out[mask] = (2.0 / np.pi) * np.arcsin(np.sin(arg[mask]))
            elif kind == "constant":
                out[mask] = 1.0
        out *= self.amplitude[:, None]
        return out[:, 0] if scalar else out
