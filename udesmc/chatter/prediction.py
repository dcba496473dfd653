"""Predicting chatter: describing functions, harmonic balance and Boiko's LPRS.

Formulas of ``docs/chatter-metrics.md`` (implemented here with numpy/scipy; no
python-control). The loop is u_n = -F(sigma) with W(s) the linear transfer
from the controller's discontinuous/boundary-layer term u_n to sigma,
including every dynamic the controller ignores (actuator lag, transport and
computation delay, the ZOH as a delay of h/2) and the equivalent control u_eq,
which is a linear state feedback and passes through the same lag and delay.

A frequency response is a callable ``W(omega) -> complex array`` of real
angular frequencies (rad/s) so that delays enter exactly (e^{-j omega Delta}).

=========================  ==================================================
function                   what it gives
=========================  ==================================================
relay_df, hysteresis_df,   describing functions N(A) (docs/chatter-metrics.md)
saturation_df
sliding_loop_response      W(j omega) for u_n -> sigma of the SMC loop with lag
                           and delay (u_eq fed back through them)
harmonic_balance_relay     W(j Omega) N(A) = -1 for a relay (+ hysteresis)
harmonic_balance_sat       the same for c sat(sigma/phi)
lprs_closed_form           J(omega) for x' = A x + B u, y = C x (docs/chatter-metrics.md)
lprs_series                J(omega) from Boiko's series (any W, delays too)
lprs_relay                 the relay limit cycle from the LPRS (exact)
critical_boundary_layer    phi* = c |W(j Omega_pi)|: the width that removes it
=========================  ==================================================
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize

from udesmc import errors
from udesmc.lti import zoh

__all__ = [
    "SERIES_TERMS",
    "LimitCycle",
    "Response",
    "critical_boundary_layer",
    "first_order_lag_delay",
    "harmonic_balance_relay",
    "harmonic_balance_sat",
    "hysteresis_df",
    "lprs_closed_form",
    "lprs_relay",
    "lprs_series",
    "phase_crossover",
    "relay_df",
    "relay_periodic_output",
    "sampled_critical_boundary_layer",
    "sampled_harmonic_balance_sat",
    "sampled_loop_response",
    "sampled_relay_cycles",
    "saturation_df",
    "sliding_loop_response",
    "stability_rule",
]

Response = Callable[[np.ndarray], np.ndarray]


# ------------------------------------------------------------ describing functions
def relay_df(amplitude, c: float = 1.0):
    """N(A) = 4 c/(pi A) of the ideal relay c sign(sigma)."""
    A = np.asarray(amplitude, dtype=float)
    return 4.0 * c / (np.pi * A)


def hysteresis_df(amplitude, c: float, b: float):
    """N(A) of a relay c sign(.) with hysteresis +-b (A > b)."""
    A = np.asarray(amplitude, dtype=float)
    r = np.clip(b / A, 0.0, 1.0)
    return 4.0 * c / (np.pi * A) * np.sqrt(1.0 - r * r) - 1j * 4.0 * c * b / (np.pi * A * A)


def saturation_df(amplitude, c: float, phi: float):
    """N(A) of c sat(sigma/phi): (c/phi)(2/pi)(asin(r) + r sqrt(1 - r^2)), r = phi/A, for A > phi; c/phi below."""
    A = np.asarray(amplitude, dtype=float)
    r = np.clip(phi / A, 0.0, 1.0)
    n = (2.0 / np.pi) * (np.arcsin(r) + r * np.sqrt(1.0 - r * r))
    return (c / phi) * np.where(A > phi, n, 1.0)


# ------------------------------------------------------------- loop frequency response
def _closed_loop(M, g_in, s, A_nominal, b_nominal, k: float):
    """close(p, L) = s g/(1 - K g) with g = (p I - M)^-1 g_in L, K = -(s A_n + k s)/(s b_n).

    The equivalent control of eq. (7) closes the loop through the same actuator
    factor L (Sherman-Morrison); M, g_in are the continuous (A, b) with p = j w,
    or the sampled (Phi, Gamma) with p = e^{j theta}. Evaluated modally.
    """
    s, A_n, b_n = np.asarray(s, float), np.asarray(A_nominal, float), np.asarray(b_nominal, float)
    K = -(s @ A_n + k * s) / float(s @ b_n)
    lam, V = np.linalg.eig(np.asarray(M, float))
    Vinv_g = np.linalg.solve(V, np.asarray(g_in, float))
    sV, KV = s @ V, K @ V

    def close(p, L):
        res = Vinv_g[None, :] / (p[:, None] - lam[None, :])  # modal (p I - M)^-1 g_in
        sg, Kg = (res @ sV) * L, (res @ KV) * L
        return sg / (1.0 - Kg)

    return close


def sliding_loop_response(
    A_true, b_true, s, A_nominal, b_nominal, k: float, lag: float = 0.0, delay: float = 0.0
) -> Response:
    """W(j omega) from u_n to sigma = s x for the SMC loop with unmodelled lag and delay.

    Plant x' = A_true x + b_true v, actuator v = e^{-s delay}/(lag s + 1) u and
    u = K x + u_n with the equivalent control of eq. (7) on the conventional
    surface, K = -(s A_nominal + k s)/(s b_nominal). With g = (j w I - A_true)^-1
    b_true L(j w), L the lag and delay, W = s g/(1 - K g) (Sherman-Morrison).
    With lag = delay = 0 and an exact model, W = s b/(j w + k).
    """
    A_t = np.asarray(A_true, float)
    n = A_t.shape[0]
    close = _closed_loop(A_t, b_true, s, A_nominal, b_nominal, k)

    def W(omega):
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        out = close(1j * w, np.exp(-1j * w * delay) / (1j * w * lag + 1.0))
        return out if np.ndim(omega) else out[0]

    # the loop's state dimension, for callers; set through __dict__ because Response is a plain Callable type
    W.__dict__["order"] = n
    return W


def first_order_lag_delay(gain: float, pole: float, lag: float, delay: float) -> Response:
    """W(s) = gain e^{-s delay}/((s + pole)(lag s + 1)) (the ideal sliding dynamics with a lag and a delay)."""

    def W(omega):
        jw = 1j * np.asarray(omega, dtype=float)
        return gain * np.exp(-jw * delay) / ((jw + pole) * (lag * jw + 1.0))

    return W


# ------------------------------------------------------------------ harmonic balance
@dataclass(frozen=True)
class LimitCycle:
    """A predicted periodic motion: frequency (Hz), amplitude of sigma, and how it was found."""

    f_hz: float | None
    amplitude: float | None
    method: str
    exists: bool = True

    @property
    def omega(self) -> float | None:
        """Return the angular frequency of the cycle, rad/s (None without a cycle)."""
        return None if self.f_hz is None else 2.0 * np.pi * self.f_hz

    def as_dict(self) -> dict:
        """Return the cycle as a JSON-ready dict: frequency in Hz, amplitude of sigma, method."""
        return {"f_ch_hz": self.f_hz, "amplitude": self.amplitude, "method": self.method}


def _crossings(fun: Callable[[np.ndarray], np.ndarray], w_min: float, w_max: float, points: int = 4000):
    """Roots of a real scalar function of omega on a log grid, refined with brentq (ascending)."""
    w = np.geomspace(w_min, w_max, points)
    v = fun(w)
    roots = []
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0]:
        roots.append(optimize.brentq(lambda x: float(fun(np.array([x]))[0]), w[i], w[i + 1], xtol=1e-12, rtol=1e-12))
    return roots


def phase_crossover(W: Response, w_min: float = 1e-1, w_max: float = 1e6) -> float | None:
    """Lowest omega > 0 (rad/s) where arg W(j omega) = -180 deg (Im W = 0, Re W < 0); None if none."""
    for r in _crossings(lambda w: W(w).imag, w_min, w_max):
        if W(np.array([r]))[0].real < 0:
            return r
    return None


def harmonic_balance_relay(
    W: Response, c: float, b: float = 0.0, w_min: float = 1e-1, w_max: float = 1e6
) -> LimitCycle:
    """Solve W(j Omega) N(A) = -1 for u_n = -c sign(sigma) (hysteresis +-b).

    -1/N(A) has the constant imaginary part -pi b/(4 c), so Omega solves
    Im W(j Omega) = -pi b/(4 c) with Re W < 0 and A = (4 c/pi) |W(j Omega)|.
    """
    target = -np.pi * b / (4.0 * c)
    for r in _crossings(lambda w: W(w).imag - target, w_min, w_max):
        Wr = W(np.array([r]))[0]
        if Wr.real < 0:
            return LimitCycle(r / (2 * np.pi), 4.0 * c / np.pi * abs(Wr), "harmonic balance (relay DF)")
    return LimitCycle(None, None, "harmonic balance (relay DF)", exists=False)


def harmonic_balance_sat(W: Response, c: float, phi: float, w_min: float = 1e-1, w_max: float = 1e6) -> LimitCycle:
    """Solve W(j Omega) N_sat(A) = -1 for u_n = -c sat(sigma/phi); no cycle if phi >= c |W(j Omega_pi)|."""
    wpi = phase_crossover(W, w_min, w_max)
    method = "harmonic balance (saturation DF)"
    if wpi is None:
        return LimitCycle(None, None, method, exists=False)
    g = abs(W(np.array([wpi]))[0])
    if c * g <= phi:
        return LimitCycle(None, None, method, exists=False)
    A = optimize.brentq(lambda a: float(saturation_df(a, c, phi)) * g - 1.0, phi * (1 + 1e-12), phi * 1e9)
    return LimitCycle(wpi / (2 * np.pi), A, method)


def critical_boundary_layer(W: Response, c: float, w_min: float = 1e-1, w_max: float = 1e6) -> float | None:
    """phi* = c |W(j Omega_pi)|: c sat(sigma/phi) has no limit cycle for phi > phi* (docs/chatter-metrics.md)."""
    wpi = phase_crossover(W, w_min, w_max)
    return None if wpi is None else c * abs(W(np.array([wpi]))[0])


# -------------------------------------------------------------------------- LPRS
def lprs_closed_form(A, B, C, omega) -> np.ndarray:
    """Return Boiko's J(omega) for x' = A x + B u, y = C x (A invertible).

    From docs/chatter-metrics.md:

    Re J = -1/2 C [A^-1 + T (I - e^{AT})^-1 e^{AT/2}] B,
    Im J = (pi/4) C (I + e^{AT/2})^-1 (I - e^{AT/2}) A^-1 B,  T = 2 pi/omega.
    """
    A, B, C = np.asarray(A, float), np.asarray(B, float).reshape(-1), np.asarray(C, float).reshape(-1)
    n = A.shape[0]
    eye = np.eye(n)
    Ainv_B = np.linalg.solve(A, B)
    values = []
    for w in np.atleast_1d(omega):
        T = 2 * np.pi / w
        Eh = linalg.expm(A * T / 2)
        E = Eh @ Eh
        re = -0.5 * C @ (Ainv_B + T * np.linalg.solve(eye - E, Eh @ B))
        im = np.pi / 4 * C @ np.linalg.solve(eye + Eh, (eye - Eh) @ Ainv_B)
        values.append(re + 1j * im)
    out = np.array(values)
    return out if np.ndim(omega) else out[0]


#: harmonics summed by :func:`lprs_series`
SERIES_TERMS = 200_001


def lprs_series(W: Response, omega, terms: int = SERIES_TERMS) -> np.ndarray:
    """J(omega) = sum_k (-1)^{k+1} Re W(j k omega) + j sum_{k odd} Im W(j k omega)/k (Boiko).

    Valid for any linear W, delays included. The imaginary part converges like
    1/k^2 per term; the real (alternating) part is averaged over the last two
    partial sums to cancel the alternating tail.
    """
    values = []
    k = np.arange(1, terms + 1)
    odd = k[::2]
    sgn = np.where(k % 2 == 1, 1.0, -1.0)
    for w in np.atleast_1d(omega):
        Wk = W(k * w)
        re_terms = sgn * Wk.real
        partial = np.cumsum(re_terms[-2:]) + re_terms[:-2].sum()
        re = 0.5 * (partial[0] + partial[1])
        im = np.sum(W(odd * w).imag / odd)
        values.append(re + 1j * im)
    out = np.array(values)
    return out if np.ndim(omega) else out[0]


def relay_periodic_output(W: Response, omega: float, c: float, points: int = 1024, terms: int = 1001) -> np.ndarray:
    """sigma(t) over one period of the exact periodic response to u_n = c square(omega t) (odd harmonics)."""
    t = np.arange(points) * (2 * np.pi / omega) / points
    odd = np.arange(1, 2 * terms, 2)
    Wk = W(odd * omega)
    # np.exp(1j * np.outer(odd * omega, t)): 1j x is exactly 0 + j x for these x >= 0, written in place
    phase = np.empty((odd.size, t.size), dtype=complex)
    phase.real = 0.0
    np.outer(odd * omega, t, out=phase.imag)
    np.exp(phase, out=phase)
    return (4 * c / np.pi) * np.imag((Wk / odd)[:, None] * phase).sum(axis=0)


def lprs_relay(
    W: Response,
    c: float,
    b: float = 0.0,
    w_min: float = 1e-1,
    w_max: float = 1e5,
    terms: int = 20_001,
    scan_terms: int = 501,
    scan_points: int = 400,
) -> LimitCycle:
    """Find the relay limit cycle from the LPRS: Im J(Omega) = -pi b/(4 c); amplitude of the exact periodic sigma.

    Im J is scanned on a log grid with ``scan_terms`` harmonics (its terms fall like 1/k^2, so the
    sign pattern is already right), then each bracket is refined by brentq with ``terms``
    harmonics; the amplitude is (max - min)/2 of :func:`relay_periodic_output`.
    """
    target = -np.pi * b / (4.0 * c)
    odd_scan = np.arange(1, 2 * scan_terms, 2)
    odd = np.arange(1, 2 * terms, 2)

    def imj(w, k):
        return float(np.sum(W(k * w).imag / k)) - target

    w = np.geomspace(w_min, w_max, scan_points)
    v = np.array([imj(x, odd_scan) for x in w])
    method = "LPRS (Boiko, series)"
    for i in np.nonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0)[0].tolist():
        lo, hi = w[max(i - 1, 0)], w[min(i + 2, len(w) - 1)]
        flo, fhi = imj(lo, odd), imj(hi, odd)
        if flo * fhi > 0:
            lo, hi = w[i], w[i + 1]
            flo, fhi = imj(lo, odd), imj(hi, odd)
            if flo * fhi > 0:
                continue
        r = optimize.brentq(lambda x: imj(x, odd), lo, hi, xtol=1e-10, rtol=1e-10)
        # a genuine switching point: sigma crosses zero downwards when u switches to +c
        y = relay_periodic_output(W, r, c)
        if y[1] < y[0]:
            return LimitCycle(r / (2 * np.pi), 0.5 * float(y.max() - y.min()), method)
    return LimitCycle(None, None, method, exists=False)


def stability_rule(k: float, tau: float, sample_time: float, compute_delay: float) -> bool:
    """K + 1/tau <= pi/(4 Delta), Delta = t_compute + h/2 (docs/chatter-metrics.md): about 45 deg phase margin."""
    errors.positive("tau", tau)
    delta = compute_delay + 0.5 * sample_time
    return k + 1.0 / tau <= np.pi / (4.0 * delta)


# ------------------------------------------------------- the sampled (ZOH) loop, exact
def sampled_loop_response(
    A_true, b_true, s, A_nominal, b_nominal, k: float, h: float, delay_samples: int = 0
) -> Response:
    """W_d(e^{j theta}) from u_n[n] to sigma[n] of the sampled SMC loop, theta = omega h.

    z[n+1] = Phi z[n] + Gamma u[n - d] (exact ZOH of the true plant), u[n] = K z[n] + u_n[n] with
    the equivalent control of eq. (7); g = (e^{j theta} I - Phi)^-1 Gamma e^{-j theta d} and
    W_d = s g/(1 - K g). This is the loop the testbed runs (no h/2 approximation).
    """
    Phi, Gam = zoh(A_true, b_true, h)
    close = _closed_loop(Phi, Gam, s, A_nominal, b_nominal, k)

    def Wd(theta):
        z = np.exp(1j * np.atleast_1d(np.asarray(theta, dtype=float)))
        out = close(z, z ** (-float(delay_samples)))
        return out if np.ndim(theta) else out[0]

    # the sample time, for callers; set through __dict__ because Response is a plain Callable type
    Wd.__dict__["sample_time"] = h
    return Wd


def sampled_relay_cycles(Wd: Response, c: float, h: float, m_max: int) -> list[LimitCycle]:
    """Symmetric periodic motions of u_n[n] = -c sign(sigma[n]) with half-period m samples, m = 1..m_max.

    For the square sequence q (+1 for n < m, -1 for m <= n < 2m) the periodic response is
    sigma = IDFT(W_d(2 pi k/2m) DFT(q)) (exact, finitely many harmonics); the cycle exists when
    every sample has the sign the relay needs: sigma[n] < 0 where q = +1 and > 0 where q = -1
    (Tsypkin's condition for sampled relay systems). Amplitude: max |sigma[n]| at the samples.
    """
    found = []
    for m in range(1, m_max + 1):
        N = 2 * m
        q = np.where(np.arange(N) < m, 1.0, -1.0)
        Q = np.fft.fft(q)
        kk = np.arange(N)
        theta = 2 * np.pi * kk / N
        H = np.zeros(N, dtype=complex)
        odd = (kk % 2) == 1
        H[odd] = Wd(theta[odd])
        sig = c * np.real(np.fft.ifft(H * Q))
        if np.all(sig[:m] < 0) and np.all(sig[m:] > 0):
            found.append(
                LimitCycle(1.0 / (N * h), float(np.max(np.abs(sig))), "sampled relay (exact ZOH loop, Tsypkin)")
            )
    return found


def sampled_critical_boundary_layer(Wd: Response, c: float, theta_min: float = 1e-4):
    """(theta_pi, phi*_d): the lowest theta in [theta_min, pi] with Im W_d = 0, Re W_d < 0, and c |W_d| there."""
    th = np.linspace(theta_min, np.pi, 20000)
    v = Wd(th)
    im = v.imag
    for i in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) <= 0)[0]:
        r = th[i] if im[i] == 0 else optimize.brentq(lambda x: float(Wd(np.array([x]))[0].imag), th[i], th[i + 1])
        w = Wd(np.array([r]))[0]
        if w.real < 0:
            return r, c * abs(w)
    w = Wd(np.array([np.pi]))[0]
    return (np.pi, c * abs(w)) if w.real < 0 else (None, None)


def sampled_harmonic_balance_sat(Wd: Response, c: float, phi: float, h: float, theta_min: float = 1e-4) -> LimitCycle:
    """C sat(sigma/phi) on the sampled loop: in-layer instability iff phi < phi*_d; amplitude from the saturation DF."""
    th, star = sampled_critical_boundary_layer(Wd, c, theta_min)
    method = "sampled loop + saturation DF"
    if th is None or star <= phi:
        return LimitCycle(None, None, method, exists=False)
    g = star / c
    A = optimize.brentq(lambda a: float(saturation_df(a, c, phi)) * g - 1.0, phi * (1 + 1e-12), phi * 1e9)
    return LimitCycle(th / (2 * np.pi * h), A, method)
