"""Sensor layer between the rig and the controller (batched, numpy + scipy only).

The controller sees ``x_meas = [theta, alpha, theta', alpha']`` built from:

==================  ==========================================================
option              effect
==================  ==========================================================
encoder_counts      positions rounded to 2 pi / counts (0: ideal). SRV02-E and
                    the flexible-joint encoder: 4096 counts/rev
                    (``docs/rig-parameters.md``).
noise_std_rad       white Gaussian noise on the positions, rad (seeded
                    ``numpy.random.Generator``; 0: none).
velocity            ``"ideal"``: the true velocities (+ noise of the same std
                    in rad/s if any); ``"highpass"``: Quanser's estimate,
                    H(s) = w_c^2 s / (s^2 + 2 zeta w_c s + w_c^2) applied to the
                    measured positions, w_c = 2 pi 23.87 rad/s, zeta = 0.9
                    (Quanser's rotflex setup script, ``docs/rig-parameters.md``),
                    discretised by the bilinear rule at the controller's
                    sample time.
==================  ==========================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from udesmc import errors, jit

__all__ = ["SEED_MAX", "VELOCITY_ESTIMATES", "NoSensors", "SensorConfig", "SensorState", "Sensors", "measure_kernel"]

VELOCITY_ESTIMATES = ("ideal", "highpass")
#: largest noise seed (numpy's SeedSequence takes any integer >= 0; 64 bits are plenty)
SEED_MAX = 2**64 - 1


@dataclass(frozen=True)
class SensorConfig:
    """Options of :class:`Sensors`; the defaults are ideal sensors.

    Parameters
    ----------
    encoder_counts : int
        Counts per revolution of both encoders (0 = no quantization).
    noise_std_rad : float
        Standard deviation of the position noise, rad.
    velocity : str
        One of ``VELOCITY_ESTIMATES``.
    highpass_cutoff_hz : float
        w_c / (2 pi) of the high-pass velocity filter, Hz.
    highpass_damping : float
        zeta of the filter.
    seed : int
        Seed of the noise generator.
    """

    encoder_counts: int = 0
    noise_std_rad: float = 0.0
    velocity: str = "ideal"
    highpass_cutoff_hz: float = 23.87
    highpass_damping: float = 0.9
    seed: int = 0

    def __post_init__(self):
        errors.integer("sensors.encoder_counts", self.encoder_counts, 0)
        errors.positive("sensors.noise_std_rad", self.noise_std_rad, allow_zero=True)
        errors.choice("sensors.velocity", self.velocity, VELOCITY_ESTIMATES)
        errors.positive("sensors.highpass_cutoff_hz", self.highpass_cutoff_hz)
        errors.positive("sensors.highpass_damping", self.highpass_damping)
        errors.integer("sensors.seed", self.seed, 0, SEED_MAX)

    @property
    def ideal(self) -> bool:
        """Return True when the measurement is the true state (no quantisation, no noise, ideal velocity)."""
        return self.encoder_counts == 0 and self.noise_std_rad == 0 and self.velocity == "ideal"


class Sensors:
    """Batched measurement model; :meth:`measure` is called once per control sample.

    The measurement of one sample is :func:`measure_kernel` on the kernel state
    :attr:`kernel_state` (:mod:`udesmc.jit`): numpy here, compiled in the
    compiled closed loop. The noise of a sample is drawn from ``rng`` as one
    array (2, N, 2) (positions, then velocities; (1, N, 2) with the high-pass
    velocity estimate), so :meth:`kernel_inputs` can draw a block of samples at
    once from the same stream.
    """

    def __init__(self, config: SensorConfig, sample_time: float, batch: int, rng: np.random.Generator | None = None):
        self.config, self.batch = config, int(batch)
        errors.positive("sample_time", sample_time)
        self.rng = rng if rng is not None else np.random.default_rng(config.seed)
        #: one generator per element instead of ``rng`` (None: ``rng`` draws for the batch)
        self.rngs: list[np.random.Generator] | None = None
        self.resolution = 2 * math.pi / config.encoder_counts if config.encoder_counts else 0.0
        N = self.batch
        highpass = config.velocity == "highpass"
        ad, bd, cd, dd = np.zeros((2, 2)), np.zeros(2), np.zeros(2), 0.0
        if highpass:
            from scipy import signal  # here: the configuration layer imports this module, and a command
            # that stops at a bad setting should not pay scipy.signal's 0.5 s import

            wc, z = 2 * math.pi * config.highpass_cutoff_hz, config.highpass_damping
            num, den = [wc * wc, 0.0], [1.0, 2 * z * wc, wc * wc]
            A, B, C, D = signal.tf2ss(num, den)
            ad_2d, bd_2d, cd_2d, dd_2d, _ = signal.cont2discrete((A, B, C, D), sample_time, method="bilinear")
            ad, bd, cd = np.asarray(ad_2d), np.asarray(bd_2d)[:, 0], np.asarray(cd_2d)[0]
            dd = float(np.asarray(dd_2d)[0, 0])
        self._ad, self._bd, self._cd, self._dd = ad, bd, cd, dd  # the filter (compare.linear reads them)
        #: noise arrays per sample: positions and (ideal velocity) velocities
        self._draws = (1 if highpass else 2) if config.noise_std_rad else 0
        # the filter state of the two positions as (2N, 2), so that both products are 2-D
        self.kernel_state = SensorState(
            ideal=config.ideal,
            noisy=bool(config.noise_std_rad),
            resolution=self.resolution,
            step=np.array([self.resolution]),
            highpass=highpass,
            xf=np.zeros((2 * N, 2)),
            cd=np.ascontiguousarray(cd.reshape(2, 1)),
            dd=dd,
            ad_t=np.ascontiguousarray(ad.T),
            bd=np.ascontiguousarray(bd.reshape(1, 2)),
            pos=np.zeros((N, 2)),
            work=np.zeros((2, N, 2)),
            out=np.zeros((N, 4)),
        )
        self._out = self.kernel_state.out
        self._no_noise = np.zeros((0, N, 2))
        self.reset()

    @property
    def _xf(self) -> np.ndarray:
        """The high-pass filter state (N, 2 positions, 2)."""
        return self.kernel_state.xf.reshape(self.batch, 2, 2)

    def reset(self, x0: np.ndarray | None = None, ids=None) -> None:
        """Start the filters at rest at the positions of x0 (default 0), of the elements ``ids`` (default all)."""
        xf = self._xf
        rows = slice(None) if ids is None else ids
        xf[rows] = 0.0
        if self.kernel_state.highpass and x0 is not None:
            # filter state for the two positions; starting from a constant input p0,
            # the steady state of a high-pass filter has output 0
            p0 = np.asarray(x0, dtype=float)[..., :2]
            ss = np.linalg.solve(np.eye(2) - self._ad, self._bd)  # state per unit constant input
            xf[rows] = (np.broadcast_to(p0, (self.batch, 2))[..., None] * ss)[rows]

    def draw(self, samples: int | None = None) -> np.ndarray:
        """Draw the noise of one sample (draws, N, 2), or of ``samples`` samples (samples, draws, N, 2).

        With ``rngs`` (one generator per element) element i's noise comes from ``rngs[i]``, the
        numbers a batch of one element with that generator draws.
        """
        shape = (self._draws, self.batch, 2) if samples is None else (samples, self._draws, self.batch, 2)
        if not self._draws:
            return np.zeros(shape)
        if self.rngs is None:
            return self.rng.normal(0.0, self.config.noise_std_rad, size=shape)
        out = np.empty(shape)
        for i, rng in enumerate(self.rngs):
            out[..., i, :] = rng.normal(0.0, self.config.noise_std_rad, size=shape[:-2] + (1, 2))[..., 0, :]
        return out

    def measure(self, x_true: np.ndarray) -> np.ndarray:
        """Measured [theta, alpha, theta', alpha'] (N, 4) from the true state.

        The result is an internal buffer, overwritten by the next call: copy it to keep it.
        """
        return measure_kernel(self.kernel_state, x_true, self.draw() if self._draws else self._no_noise)

    def kernel(self):
        """Return the kernel state for the compiled loop."""
        return self.kernel_state

    def kernel_inputs(self, times: np.ndarray) -> np.ndarray:
        """Return the noise of the samples at ``times`` (M, draws, N, 2), in the order :meth:`measure` draws it."""
        return self.draw(len(times))


def _round_half_even_compiled(x, out):
    out[:] = np.round(x)


@jit.kernel(compiled=_round_half_even_compiled)
def round_half_even(x, out):
    """Out = np.round(x): to the nearest integer, halves to even; numpy's np.round is np.rint for 0 decimals."""
    np.rint(x, out)


@jit.kernel
def measure_kernel(st, x_true, noise):
    """Measure one sample into ``st.out`` and return it; ``noise`` (draws, N, 2) as :meth:`Sensors.draw`."""
    out = st.out
    if st.ideal:
        out[...] = x_true
        return out
    pos, work = st.pos, st.work
    if st.noisy:
        np.add(x_true[:, :2], noise[0], pos)  # pos = x_true[:, :2] + noise[0]
    else:
        pos[...] = x_true[:, :2]
    if st.resolution != 0.0:  # pos = np.round(pos / resolution) * resolution
        np.divide(pos, st.step, work[0])  # (never a ufunc's input as its output: that costs numpy 3x)
        round_half_even(work[0], work[1])
        np.multiply(work[1], st.step, pos)
    out[:, :2] = pos
    if not st.highpass:
        if st.noisy:
            np.add(x_true[:, 2:], noise[1], out[:, 2:])  # out[:, 2:] = x_true[:, 2:] + noise[1]
        else:
            out[:, 2:] = x_true[:, 2:]
    else:
        xf = st.xf
        out[:, 2:] = (xf @ st.cd).reshape(-1, 2) + st.dd * pos
        xf[:] = xf @ st.ad_t + pos.reshape(-1, 1) * st.bd
    return out


@jit.kernel
def _identity(st, x_true, noise):
    return x_true


#: the sensors' kernel state: options (``step``: the resolution as an array (1,), which a ufunc takes at a
#: fraction of numpy's cost for a float), the high-pass filter (state as (2N, 2)), buffers (``work``: two
#: (N, 2) for the quantisation)
SensorState = jit.state(
    "SensorState", "ideal noisy resolution step highpass xf cd dd ad_t bd pos work out", measure=measure_kernel
)
#: the kernel state of "no sensors" (y = x)
NoSensors = jit.state("NoSensors", "none", measure=_identity)
