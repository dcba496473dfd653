"""Exogenous signals: the matched disturbance v(t) of eq. (2), the reference r(t) and the reference model.

A :class:`Disturbance` describes one signal; :class:`DisturbanceBank` evaluates
N of them at once (one per batch element), so a whole table of runs advances
in one loop. :class:`Reference` is the reference input r(t) and
:class:`ReferenceModel` the model of eq. (48) that the plant is to follow,
advanced exactly at the control samples.

=============  ==============================================  =====================
kind           v(t)                                            parameters
=============  ==============================================  =====================
sinusoidal     a sin(w t + phi)                                a, w (rad/s), phi
sawtooth       a (2 frac(t/T + phi/(2 pi)) - 1)  (ramps up,    a, T = 2 pi/w (s)
               drops at t = T, 2T, ...; paper-errata item 7)
triangular     a (2/pi) asin(sin(w t + phi))                   a, w
constant       a                                               a
zero           0                                               -
=============  ==============================================  =====================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from udesmc import errors, jit
from udesmc.lti import zoh

__all__ = [
    "KINDS",
    "MODEL_GAIN",
    "PRINTED_MODEL_ROW",
    "REFERENCE_KINDS",
    "REFERENCE_MODELS",
    "Disturbance",
    "DisturbanceBank",
    "ModelState",
    "Reference",
    "ReferenceModel",
    "clamp",
    "model_step",
    "product_into",
    "reference_model",
    "values_at",
]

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
        """Sup |dv/dt| over smooth stretches (the sawtooth's jumps excluded)."""
        a, w = abs(self.amplitude), self.frequency_rad_s
        return {
            "sinusoidal": a * w,
            "sawtooth": a * w / math.pi,
            "triangular": 2 * a * w / math.pi,
            "constant": 0.0,
            "zero": 0.0,
        }[self.kind]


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
        out = self._values(self.omega[:, None] * t.reshape(1, -1) + self.phase[:, None])
        return out[:, 0] if scalar else out

    def each(self, times) -> np.ndarray:
        """Return v_i(t_ij) at times of each element's own: ``times`` (N, M) gives (N, M).

        Each element gets the numbers ``bank(t)`` gives at the same times (the same operations element
        by element).
        """
        times = np.asarray(times, dtype=float)
        return self._values(self.omega[:, None] * times + self.phase[:, None])

    def _values(self, arg: np.ndarray) -> np.ndarray:
        """Return amplitude_i x waveform_i(arg): ``arg`` (N, M) is omega_i t + phase_i."""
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
        return out


# ---------------------------------------------------------------- references
REFERENCE_KINDS = ("step", "square", "sinusoidal", "zero")
#: eq. (48): last row of A_m as printed, and the input gain
PRINTED_MODEL_ROW = (0.0, -560.0, -320.0, -85.0)
MODEL_GAIN = 160.0
REFERENCE_MODELS = ("unity_dc", "printed")


@dataclass(frozen=True)
class Reference:
    """The reference input r(t), the same for every run of a batch.

    ==========  ===================================  ==============
    kind        r(t)                                 parameters
    ==========  ===================================  ==============
    step        a for t >= 0                         a (rad)
    square      a sgn(sin w t) (a at sin w t = 0)    a, w (rad/s)
    sinusoidal  a sin(w t)                           a, w
    zero        0                                    -
    ==========  ===================================  ==============
    """

    kind: str = "step"
    amplitude: float = 0.5
    frequency_rad_s: float = 0.5

    def __post_init__(self):
        errors.choice("reference.kind", self.kind, REFERENCE_KINDS)
        errors.finite("reference.amplitude", self.amplitude)
        errors.positive("reference.frequency_rad_s", self.frequency_rad_s)

    def __call__(self, t: float) -> float:
        """r(t) as a float."""
        a, w = float(self.amplitude), float(self.frequency_rad_s)
        if self.kind == "step":
            return a
        if self.kind == "square":
            return a if math.sin(w * t) >= 0 else -a
        if self.kind == "sinusoidal":
            return a * math.sin(w * t)
        return 0.0

    def at(self, times) -> np.ndarray:
        """R at each of ``times`` (M,), the same numbers as calling it at each time."""
        times = np.asarray(times, dtype=float)
        if self.kind in ("step", "zero"):
            return np.full(times.shape, self(0.0))
        return np.array([self(t) for t in times.tolist()])


class ReferenceBank:
    """N references r_i(t), one per element, as a reference model's ``reference``.

    ``bank(t)`` gives (N,) at a shared time; :meth:`at` gives the values at the times of
    a block, shared (M,) or each element's own (M, N), each element's numbers those of
    its :class:`Reference` (:meth:`Reference.at`).
    """

    def __init__(self, references: Sequence[Reference]):
        if len(references) == 0:
            raise errors.ConfigError("references = [] is not allowed; allowed: at least one Reference")
        self.references = list(references)
        self._buf = np.zeros(len(self.references))

    def __call__(self, t: float) -> np.ndarray:
        """Return r_i(t) (N,) at a shared time (a buffer, refilled per call)."""
        for i, ref in enumerate(self.references):
            self._buf[i] = ref(t)
        return self._buf

    def at(self, times) -> np.ndarray:
        """Return (M, N): element i's reference at ``times`` (M,) or at its own ``times[:, i]`` (M, N)."""
        times = np.asarray(times, dtype=float)
        if all(ref.kind in ("step", "zero") for ref in self.references):  # constant in time: r_i(0) everywhere
            values = np.array([ref(0.0) for ref in self.references])
            return np.array(np.broadcast_to(values, (times.shape[0], len(self.references))))
        if times.ndim == 1:
            return np.stack([ref.at(times) for ref in self.references], axis=1)
        return np.stack([ref.at(times[:, i]) for i, ref in enumerate(self.references)], axis=1)


def reference_model(variant: str = "unity_dc") -> tuple[np.ndarray, np.ndarray]:
    """(A_m, B_m) of the reference model, eq. (48), in the phase variables [y, y', y'', y'''].

    ``"printed"``: the last row [0, -560, -320, -85] as printed; its zero makes
    the model an integrator (a constant r ramps y_m at 160/560 r per second).
    ``"unity_dc"`` (default): -160 in place of the zero (paper-errata item 5),
    so y_m -> r for a constant r; poles -81.1, -1.76 +- 1.60j, -0.35.
    """
    errors.choice("reference_model", variant, REFERENCE_MODELS)
    row = np.array(PRINTED_MODEL_ROW)
    if variant == "unity_dc":
        row[0] = -MODEL_GAIN
    A_m = np.zeros((4, 4))
    A_m[0, 1] = A_m[1, 2] = A_m[2, 3] = 1.0
    A_m[3] = row
    B_m = np.array([0.0, 0.0, 0.0, MODEL_GAIN])
    return A_m, B_m


class ReferenceModel:
    """The reference model z_m' = A_m z_m + B_m r, advanced exactly at the control samples.

    r is held over each sample (ZOH, :func:`udesmc.lti.zoh`), which is exact for
    the step and piecewise exact for the square wave. Optional outputs
    y_extra = C z_m + D r (``outputs=(C, D)``) come out of the same matrix
    product as the next state.

    Parameters
    ----------
    A_m, B_m : arrays (n, n), (n,)
    reference : callable
        r(t) -> a float or an (N,) array.
    sample_time : float
        h, s.
    batch : int
        N.
    outputs : (C, D), optional
        C (m, n) and D (m,): extra outputs per sample (``extra``, shape (N, m)).
    """

    def __init__(self, A_m, B_m, reference, sample_time: float, batch: int, outputs=None):
        A_m = errors.shape("A_m", A_m, (None, None))
        n = A_m.shape[0]
        B_m = errors.shape("B_m", B_m, (n,))
        self.A_m, self.B_m, self.n, self.batch = A_m, B_m, n, int(batch)
        self.reference = reference
        ad, bd = zoh(A_m, B_m, sample_time)
        if outputs is None:
            C, D = np.zeros((0, n)), np.zeros(0)
        else:
            C, D = (np.asarray(v, dtype=float) for v in outputs)
            C = C.reshape(-1, n)
            D = D.reshape(-1)
        m = C.shape[0]
        # one product gives the next state (columns 0..n-1) and the outputs (columns n..), into one
        # buffer whose column blocks are the state's nxt and extra
        N = self.batch
        both, r = np.zeros((N, n + m)), np.zeros(N)
        self.kernel_state = ModelState(
            fused=np.hstack([ad.T, C.T]),
            fused_r=np.concatenate([bd, D]),
            z=np.zeros((N, n)),
            nxt=both[:, :n],
            r=r,
            extra=both[:, n:],
            both=both,
            r_column=r.reshape(N, 1),
            work=np.zeros((N, n + m)),
            work_r=np.zeros((N, n + m)),
        )
        self._r = np.zeros(N)
        self.reset()

    @property
    def z_m(self) -> np.ndarray:
        """The model state at the current sample (N, n)."""
        return self.kernel_state.z

    @property
    def r(self) -> np.ndarray:
        """R at the current sample (N,)."""
        return self.kernel_state.r

    @property
    def extra(self) -> np.ndarray:
        """The outputs C z_m + D r at the current sample (N, m)."""
        return self.kernel_state.extra

    def reset(self, z_m0=None, ids=None) -> None:
        """z_m(0) = ``z_m0`` (default 0, as in Sec. 6) for the elements ``ids`` (default all)."""
        st = self.kernel_state
        rows = slice(None) if ids is None else ids
        z0 = np.zeros(st.nxt.shape) if z_m0 is None else np.broadcast_to(np.asarray(z_m0, dtype=float), st.nxt.shape)
        st.nxt[rows] = z0[rows]
        st.z[rows] = st.nxt[rows]
        st.r[rows] = 0.0
        st.extra[rows] = 0.0

    def step(self, t: float) -> np.ndarray:
        """Return the model state z_m (N, n) at sample time t; r(t) is then held until the next sample.

        After the call ``r`` holds r(t) and ``extra`` the outputs C z_m + D r.
        """
        st = self.kernel_state
        self._r[:] = self.reference(t)
        model_step(st, self._r, st.z, st.r)
        return st.z

    def kernel(self):
        """Return the kernel state for the compiled loop."""
        return self.kernel_state

    def kernel_inputs(self, times: np.ndarray) -> np.ndarray:
        """R at the samples ``times`` (M, N) (:func:`values_at`)."""
        return values_at(self.reference, times, self.batch)


def values_at(reference, times, batch: int) -> np.ndarray:
    """Return the reference r(t) at every time of ``times`` (M,), as a new (M, N) array.

    ``reference.at(times)`` when the callable has that method (vectorised, the same
    numbers), else one call ``reference(t)`` per time (a float or an (N,) array each).
    """
    at = getattr(reference, "at", None)
    if at is not None:
        vals = np.asarray(at(times), dtype=float)
    else:
        vals = np.array(
            [
                np.array(np.broadcast_to(np.asarray(reference(t), dtype=float), (batch,)))
                for t in np.asarray(times).tolist()
            ]
        )
    return np.array(np.broadcast_to(vals.reshape(len(times), -1), (len(times), batch)))


def _product_into_compiled(a, b, out):
    out[:] = a @ b


@jit.kernel(compiled=_product_into_compiled)
def product_into(a, b, out):
    """Out = a @ b (a 2-D, b 2-D or 1-D): numpy's matmul into ``out``, C-contiguous as the temporary of ``a @ b``.

    The same BLAS call as ``a @ b``, hence the same numbers.
    """
    np.matmul(a, b, out=out)


def _clamp_compiled(z, low, high, work, out):
    np.maximum(z, low, work)  # numba takes a ufunc's output as a positional argument only
    np.minimum(work, high, out)


@jit.kernel(compiled=_clamp_compiled)
def clamp(z, low, high, work, out):
    """Out = np.minimum(np.maximum(z, low), high), through ``work`` (np.clip's wrapper costs numpy 2x the ufuncs)."""
    np.maximum(z, low, out=work)
    np.minimum(work, high, out=out)


@jit.kernel
def model_step(st, r, z_out, r_out):
    """Advance the reference model's kernel state one sample with r (N,) held (the role ``model_step``).

    z_m becomes the next state (into ``st.z`` and ``z_out``), r goes into ``st.r`` and ``r_out``. The
    product [z_m next | outputs] = z_m [Ad^T | C^T] + r [Bd | D] goes into ``st.both``, whose column
    blocks are ``st.nxt`` and ``st.extra`` (the ufuncs write into it: no array made per sample).
    """
    z, r_now = st.z, st.r
    z[...] = st.nxt  # [...] =: numpy's cheapest copy into a whole array
    r_now[...] = r
    product_into(z, st.fused, st.work)  # both = z @ fused + r.reshape(-1, 1) * fused_r
    np.multiply(st.r_column, st.fused_r, st.work_r)
    np.add(st.work, st.work_r, st.both)
    z_out[...] = z
    r_out[...] = r_now


#: the reference model's kernel state: the fused [Ad^T | C^T] and [Bd | D], z_m now, z_m next, r, outputs,
#: [z_m next | outputs] (of which nxt and extra are views), r as a column (a view), two work buffers (a
#: ufunc whose output is one of its inputs costs numpy 3x)
ModelState = jit.state("ModelState", "fused fused_r z nxt r extra both r_column work work_r", model_step=model_step)
