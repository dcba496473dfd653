"""Relay limit cycles with a bias: the sampled loop's switching patterns and the continuous loop's asymmetric cycle.

A constant (or slowly varying) input e0 at the plant, such as the Sec. 6
disturbance d = 2 sin t V, makes the relay u_n = -c sgn(sigma) switch
asymmetrically: the average of u_n must cancel e0, so the pattern is no longer
the square wave +,-,+,- of :func:`udesmc.chatter.prediction.sampled_relay_cycles`
but, e.g., +,-,- with a duty cycle (1 - e0/c)/2. Formulas and derivations:
``docs/chatter-metrics.md``, "Cycles with a bias".

=============================  ==============================================
function                       what it gives
=============================  ==============================================
SampledLoop.of_plant           the exact sampled sliding loop in state-space
                               form (the delay as a shift register), its W_d
                               and its DC gain
SampledLoop.periodic_solution  Tsypkin's periodic solution of a switching
                               pattern with a bias term, and the interval of
                               biases for which the pattern is a cycle
biased_sampled_cycles          the pattern the loop settles on for each bias
                               (iterating the exact discrete map), its mean
                               switching frequency, period, duty, amplitude
windowed_cycle                 the Welch peak of a pattern whose bias follows
                               d(t) slowly over a window (quasi-static)
biased_relay_continuous        the continuous asymmetric relay cycle with a
                               bias (Tsypkin's two switching conditions
                               summed over harmonics; the LPRS for e0 = 0)
=============================  ==============================================
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from udesmc import metrics
from udesmc.chatter.prediction import Response
from udesmc.lti import zoh

__all__ = ["BiasedCycle", "SampledLoop", "biased_relay_continuous", "biased_sampled_cycles", "windowed_cycle"]

#: longest switching pattern (in samples) reported as periodic; longer or aperiodic ones are quasi-periodic
PATTERN_MAX = 64


@dataclass(frozen=True)
class SampledLoop:
    """The sampled sliding loop X[n+1] = F X[n] + G u_n[n] + G_e e0, sigma[n] = H X[n].

    X = [z, u[n-1], ..., u[n-d]]: the plant state (exact ZOH of the true plant) and the
    commands still in the delay line; u[n] = K z[n] + u_n[n] is the equivalent control of
    eq. (7) plus the switching term, applied d samples later; the bias e0 enters the plant
    with the applied voltage, without delay. ``relay_sign`` = sgn(s b): the law is
    u_n = -c sgn(relay_sign sigma).
    """

    F: np.ndarray
    G: np.ndarray
    G_e: np.ndarray
    H: np.ndarray
    h: float
    relay_sign: float
    n_plant: int

    @classmethod
    def of_plant(
        cls, A_true, b_true, s, A_nominal, b_nominal, k: float, h: float, delay_samples: int = 0
    ) -> SampledLoop:
        """Return the loop of :func:`udesmc.chatter.prediction.sampled_loop_response` in state-space form."""
        s, A_n, b_n = np.asarray(s, float), np.asarray(A_nominal, float), np.asarray(b_nominal, float)
        sb = float(s @ b_n)
        K = -(s @ A_n + k * s) / sb
        Phi, Gam = zoh(A_true, b_true, h)
        n, d = Phi.shape[0], int(delay_samples)
        F = np.zeros((n + d, n + d))
        G, G_e = np.zeros(n + d), np.zeros(n + d)
        G_e[:n] = Gam
        if d == 0:
            F[:n, :n] = Phi + np.outer(Gam, K)
            G[:n] = Gam
        else:
            F[:n, :n] = Phi
            F[:n, n + d - 1] = Gam  # the oldest command is applied now
            F[n, :n] = K  # u[n] enters the delay line
            G[n] = 1.0
            for j in range(1, d):
                F[n + j, n + j - 1] = 1.0  # shift
        H = np.zeros(n + d)
        H[:n] = s
        return cls(F, G, G_e, H, float(h), float(np.sign(sb)), n)

    def response(self, theta, inp: str = "u_n") -> np.ndarray:
        """W_d(e^{j theta}) = H (e^{j theta} I - F)^-1 G (``inp="e"``: the bias input G_e)."""
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        g = self.G if inp == "u_n" else self.G_e
        eye = np.eye(self.F.shape[0])
        out = np.array([self.H @ np.linalg.solve(np.exp(1j * t) * eye - self.F, g) for t in th])
        return out if np.ndim(theta) else out[0]

    def dc_gain(self) -> float:
        """W_d(1) = H (I - F)^-1 G: equal for u_n and the bias (at z = 1 the delay is the identity)."""
        return float(self.H @ np.linalg.solve(np.eye(self.F.shape[0]) - self.F, self.G))

    def periodic_solution(self, pattern, c: float, bias: float = 0.0):
        """Return the periodic sigma[n] of a switching pattern and the biases for which it is a relay cycle.

        Returns (sigma, (e_lo, e_hi)): the periodic sigma[n] of u_n[n] = c q[n] (q = +-1, period N)
        with the bias, and the biases for which q is a cycle of the relay.

        sigma = c IDFT(W_d(2 pi k/N) Q_k) over k = 1..N-1 plus the constant W_d(1)(c mean(q) + e0)
        (Tsypkin's periodic solution; the bias enters only the k = 0 term). The relay reproduces q
        where relay_sign sigma[n] q[n] < 0 at every n; that is linear in e0 and holds on the
        open interval (e_lo, e_hi) (empty when e_lo >= e_hi).
        """
        q = np.asarray(pattern, dtype=float)
        N = q.size
        Q = np.fft.fft(q)
        Wk = np.zeros(N, dtype=complex)
        if N > 1:
            Wk[1:] = self.response(2 * np.pi * np.arange(1, N) / N)
        periodic = c * np.real(np.fft.ifft(Wk * Q))
        dc = self.dc_gain()
        sigma = periodic + dc * (c * q.mean() + bias)
        # relay_sign (periodic + dc (c qbar + e0)) q < 0  <=>  e0 (relay_sign dc q) < -relay_sign periodic q - ...
        a = self.relay_sign * dc * q  # coefficient of e0 in each condition
        b = self.relay_sign * (periodic + dc * c * q.mean()) * q
        lo = np.max(np.where(a < 0, -b / np.where(a < 0, a, 1.0), -np.inf))
        hi = np.min(np.where(a > 0, -b / np.where(a > 0, a, 1.0), np.inf))
        return sigma, (float(lo), float(hi))


@dataclass(frozen=True)
class BiasedCycle:
    """The switching the sampled loop settles on at one bias.

    f_hz : mean rate of switching cycles (a - to + switch starts one), Hz; None: no switching.
    amplitude : half the peak-to-peak of sigma over the settled record.
    line_power : power of u_n's spectral line at f_hz (|mean(u_n e^{-j 2 pi f t})|^2), V^2.
    pattern : "+"/"-" string of one period when the record is periodic with period <= PATTERN_MAX, else None
        (quasi-periodic: the duty cycle is irrational or the period longer).
    duty : fraction of the samples with u_n = +c.
    bias_interval : for a periodic pattern, the biases (e_lo, e_hi) for which Tsypkin's condition holds.
    """

    bias: float
    f_hz: float | None
    amplitude: float
    line_power: float
    pattern: str | None
    duty: float
    bias_interval: tuple[float, float] | None

    def as_dict(self) -> dict:
        """Return the cycle as a JSON-ready dict (bias in V, frequency in Hz, pattern and its bias interval)."""
        return {
            "bias_v": self.bias,
            "f_ch_hz": self.f_hz,
            "amplitude": self.amplitude,
            "pattern": self.pattern,
            "period_samples": None if self.pattern is None else len(self.pattern),
            "duty_cycle": self.duty,
            "pattern_bias_interval_v": None if self.bias_interval is None else list(self.bias_interval),
        }


def _period(q: np.ndarray, n_max: int) -> int | None:
    for N in range(1, min(n_max, q.size // 3) + 1):
        if np.array_equal(q[N:], q[:-N]):
            return N
    return None


def settle_time(loop: SampledLoop, time_constants: float = 6.0, cap_s: float = 4.0) -> float:
    """``time_constants`` times the slowest decaying mode of F (s), at most ``cap_s``.

    Inside a locked pattern the relay does not react to a slow offset of sigma, so the record
    must wait for the linear loop's slowest stable mode (1/k for the sliding variable); modes
    with abs(lambda) >= 1 are left to the relay (its equivalent gain holds them).
    """
    lam = np.abs(np.linalg.eigvals(loop.F))
    stable = lam[(lam < 1.0) & (lam > 0.0)]
    if stable.size == 0:
        return cap_s
    rate = -np.log(stable.max()) / loop.h
    return float(min(cap_s, time_constants / rate))


def iterate(loop: SampledLoop, c: float, biases: np.ndarray, n_settle: int, n_keep: int):
    """Iterate the exact discrete map under u_n = -c sgn(relay_sign sigma) with a constant bias per column.

    Returns (sigma, u_n), each (n_keep, B), recorded after ``n_settle`` samples.

    Starts from rest with the delay line holding -e0 (the average command that balances the
    bias) and sigma just off zero.
    """
    e = np.asarray(biases, dtype=float)
    X = np.zeros((e.size, loop.F.shape[0]))
    X[:, loop.n_plant :] = -e[:, None]
    FT, G, H = loop.F.T, loop.G, loop.H
    bias_in = np.outer(e, loop.G_e)
    sig = np.empty((n_keep, e.size))
    un = np.empty((n_keep, e.size))
    # X = X @ FT + np.outer(u, G) + bias_in, its terms into buffers (np.outer is this product, and the
    # matmul into a C-contiguous buffer the BLAS call of X @ FT: the same numbers)
    x_f, u_g, total = np.empty_like(X), np.empty_like(X), np.empty_like(X)
    G_row = G[None, :]
    for n in range(n_settle + n_keep):
        s_n = X @ H
        if n == 0:
            s_n = s_n + 1e-12  # leave the switching surface at the first sample
        u = -c * np.sign(loop.relay_sign * s_n)
        np.matmul(X, FT, out=x_f)
        np.multiply(u[:, None], G_row, out=u_g)
        np.add(x_f, u_g, out=total)
        np.add(total, bias_in, out=X)
        if n >= n_settle:
            sig[n - n_settle], un[n - n_settle] = s_n, u
    return sig, un


def biased_sampled_cycles(
    loop: SampledLoop,
    c: float,
    biases,
    settle_s: float | None = None,
    keep_s: float | None = None,
    n_max: int = PATTERN_MAX,
) -> list[BiasedCycle]:
    """Return the settled switching of u_n = -c sgn(relay_sign sigma) for each constant bias (one batch).

    The exact discrete map (:func:`iterate`) settles for ``settle_s`` (default :func:`settle_time`)
    and is recorded for ``keep_s`` (default max(0.5 s, 2000 samples)). A periodic record (period
    <= ``n_max``) is checked against :meth:`SampledLoop.periodic_solution` (its bias interval
    must contain the bias), and its amplitude is that of the exact periodic solution; a
    quasi-periodic record's amplitude is half its peak-to-peak.
    """
    settle_s = settle_time(loop) if settle_s is None else settle_s
    keep_s = max(0.5, 2000 * loop.h) if keep_s is None else keep_s
    e = np.atleast_1d(np.asarray(biases, dtype=float))
    h = loop.h
    n_keep = int(round(keep_s / h))
    sig, un = iterate(loop, c, e, int(round(settle_s / h)), n_keep)
    t = np.arange(n_keep) * h
    out = []
    for i, e0 in enumerate(e):
        q = np.sign(un[:, i])
        starts = np.nonzero((q[1:] > 0) & (q[:-1] < 0))[0] + 1
        amp = 0.5 * float(sig[:, i].max() - sig[:, i].min())
        if starts.size < 2:
            out.append(BiasedCycle(float(e0), None, amp, 0.0, None, float(np.mean(q > 0)), None))
            continue
        f = (starts.size - 1) / ((starts[-1] - starts[0]) * h)
        power = float(np.abs(np.mean(un[:, i] * np.exp(-2j * np.pi * f * t))) ** 2)
        N = _period(q[starts[0] :], n_max)
        pattern, interval = None, None
        if N is not None:
            word = q[starts[0] : starts[0] + N]
            pattern = "".join("+" if x > 0 else "-" for x in word)
            periodic, interval = loop.periodic_solution(word, c, float(e0))
            amp = 0.5 * float(periodic.max() - periodic.min())
        out.append(BiasedCycle(float(e0), float(f), amp, power, pattern, float(np.mean(q > 0)), interval))
    return out


def windowed_cycle(
    loop: SampledLoop,
    c: float,
    bias: Callable[[np.ndarray], np.ndarray],
    t0: float,
    t1: float,
    nperseg: int,
    samples: int = 161,
    settle_s: float | None = None,
) -> dict | None:
    """Return the Welch peak of u_n while the bias follows ``bias(t)`` slowly over [t0, t1] (quasi-static).

    The bias is sampled at ``samples`` equally spaced times. Each sample's settled switching
    (:func:`iterate`, max(2 ``nperseg``, 2000) samples recorded) stands for the same share of the
    window, so the window's Welch spectrum is predicted as the mean of the samples' Welch spectra
    (segment ``nperseg``, the measurement's). Its peak can be a broad band when the pattern
    changes with the bias (a delay makes several patterns alternate): the prediction is the
    power-weighted mean frequency of the contiguous bins around the peak that hold at least half
    its power (``band_hz`` gives their edges); for a sharp line it is the peak bin. The amplitude
    (half the peak-to-peak of sigma) is the largest over the samples. None when no sample switches.
    """
    ts = np.linspace(t0, t1, samples)
    e = np.asarray(bias(ts), dtype=float)
    h = loop.h
    settle = settle_time(loop) if settle_s is None else settle_s
    sig, un = iterate(loop, c, e, int(round(settle / h)), max(2 * nperseg, 2000))
    if not np.any(np.diff(np.sign(un), axis=0)):
        return None
    f, psd = metrics.welch_psd(un.T, h, nperseg)
    total = psd.mean(axis=0)
    total[0] = 0.0
    k = int(np.argmax(total))
    lo, hi = k, k
    while lo > 1 and total[lo - 1] >= 0.5 * total[k]:
        lo -= 1
    while hi < total.size - 1 and total[hi + 1] >= 0.5 * total[k]:
        hi += 1
    band = slice(lo, hi + 1)
    f_pred = float(np.sum(f[band] * total[band]) / np.sum(total[band]))
    at = biased_sampled_cycles(loop, c, [e[int(np.argmax(psd[:, k]))]], settle_s=settle)[0]
    return {
        "f_ch_hz": f_pred,
        "peak_bin_hz": float(f[k]),
        "band_hz": [float(f[lo]), float(f[hi])],
        "amplitude": 0.5 * float(np.max(sig.max(axis=0) - sig.min(axis=0))),
        "bias_range_v": [float(e.min()), float(e.max())],
        "window_s": [float(t0), float(t1)],
        "welch_resolution_hz": float(f[1] - f[0]),
        "at_peak": at.as_dict(),
        "method": "sampled relay with a bias (exact ZOH loop, Tsypkin's condition; quasi-static over d(t))",
    }


# ------------------------------------------------------------------ the continuous loop
@functools.lru_cache(maxsize=8)
def _pulse_harmonics(theta: float, c: float, terms: int) -> tuple[np.ndarray, np.ndarray]:
    """(k, U_k) for k = 1 .. terms of the pulse train (a root search asks for the same theta many times; read only)."""
    k = np.arange(1, terms + 1)
    U = (c / (1j * np.pi * k)) * (1.0 - np.exp(-2j * np.pi * k * theta))
    k.flags.writeable = U.flags.writeable = False  # shared by the cache's callers
    return k, U


def _harmonics(W: Response, omega: float, theta: float, c: float, terms: int):
    k, U = _pulse_harmonics(float(theta), float(c), int(terms))
    return k, W(k * omega) * U


def _sigma_periodic(W: Response, omega: float, theta: float, c: float, t, terms: int) -> np.ndarray:
    """Return the periodic part (no DC) of sigma(t) for u_n = +c on [0, theta T), -c on [theta T, T)."""
    k, WU = _harmonics(W, omega, theta, c, terms)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    # np.exp(1j * np.outer(t, k * omega)): 1j x is exactly 0 + j x for these x >= 0, written in place
    phase = np.empty((t.size, k.size), dtype=complex)
    phase.real = 0.0
    np.outer(t, k * omega, out=phase.imag)
    np.exp(phase, out=phase)
    return 2.0 * np.real(phase @ WU)


def _valid_root(Ws, r: float, theta: float, c: float, terms: int) -> bool:
    """Sigma < 0 while u_n = +c and > 0 while u_n = -c over one period (the relay reproduces the pattern)."""
    T = 2 * np.pi / r
    ts = np.linspace(0.0, T, 256, endpoint=False)
    s = _sigma_periodic(Ws, r, theta, c, ts, terms)
    s = s - s[0]  # sigma(0) = 0 fixes the DC
    on = ts < theta * T
    tol = 1e-9 * np.abs(s).max()
    return bool(np.all(s[1:][on[1:]] < tol) and np.all(s[~on][1:] > -tol))


def biased_relay_continuous(
    W: Response,
    c: float,
    bias: float,
    w_min: float,
    w_max: float,
    terms: int = 4001,
    scan_terms: int = 401,
    scan_points: int = 300,
    relay_sign: float = 1.0,
):
    """Find the continuous relay cycle with a constant bias: u_n = +c for theta T, -c for (1 - theta) T.

    Unknowns omega = 2 pi/T and theta. Conditions (Tsypkin's for asymmetric oscillations):
    sigma(0) = 0 (sigma falling: the relay switches to +c) and sigma(theta T) = 0 (rising), with
    sigma = W(0)(c (2 theta - 1) + e0) + 2 Re sum_k W(j k omega) U_k e^{j k omega t},
    U_k = c (1 - e^{-j 2 pi k theta})/(j pi k). Their difference fixes omega for a given theta
    (the lowest root above ``w_min`` at which sigma has the signs the relay needs, scanned with
    ``scan_terms`` harmonics and refined with ``terms``); the DC balance then corrects
    theta = (1 - e0/c)/2 - sigma~(0)/(2 c W(0)) (a fixed point; no correction when W has an
    integrator, W(0) infinite). For e0 = 0, theta = 1/2 and the first condition is the LPRS's
    Im J(omega) = 0. Returns (f_hz, amplitude, theta), or None when no cycle exists (|e0| >= c,
    or no root).
    """
    if abs(bias) >= c:
        return None

    def Ws(w):
        return relay_sign * W(w)

    w0 = complex(Ws(np.array([1e-6 * w_min]))[0])
    W0 = w0.real if abs(w0.imag) <= 1e-3 * abs(w0.real) else np.inf

    def diff(w, th, n):
        return float(np.diff(_sigma_periodic(Ws, w, th, c, [th * 2 * np.pi / w, 0.0], n))[0])

    checked: dict[tuple[float, float], bool] = {}

    def valid(w, th):  # _valid_root, once per (omega, theta): the last check often repeats the first
        if (w, th) not in checked:
            checked[(w, th)] = _valid_root(Ws, w, th, c, terms)
        return checked[(w, th)]

    theta = 0.5 * (1.0 - bias / c)
    grid = np.geomspace(w_min, w_max, scan_points)
    v = np.array([diff(w, theta, scan_terms) for w in grid])
    omega = None
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]:
        r = optimize.brentq(diff, grid[i], grid[i + 1], args=(theta, terms), xtol=1e-10, rtol=1e-12)
        if valid(r, theta):
            omega = r
            break
    for _ in range(6):
        if omega is None:
            return None
        s0 = float(_sigma_periodic(Ws, omega, theta, c, [0.0], terms)[0])
        new = 0.5 * (1.0 - bias / c) - s0 / (2 * c * W0)
        if abs(new - theta) < 1e-10:
            break
        theta = new
        lo, hi = omega / 1.05, omega * 1.05
        if diff(lo, theta, terms) * diff(hi, theta, terms) > 0:
            return None
        omega = optimize.brentq(diff, lo, hi, args=(theta, terms), xtol=1e-10, rtol=1e-12)
    if omega is None or not valid(omega, theta):
        return None
    T = 2 * np.pi / omega
    s = _sigma_periodic(Ws, omega, theta, c, np.linspace(0.0, T, 1024, endpoint=False), terms)
    return omega / (2 * np.pi), 0.5 * float(s.max() - s.min()), theta
