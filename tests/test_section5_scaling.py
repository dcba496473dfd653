"""The eps-scaling bound of the standard boundary layer (docs/section5.md) as a property of the sat law.

Claim: for the Sec. 5 plant under u = u_eq - rho sat(sigma s b / eps) with rho independent of
eps, RMS(sigma; eps = 0.2) / RMS(sigma; eps = 0.02) stays below 11 over a window of whole
disturbance periods after the transient, for any rho, disturbance amplitude and frequency,
sinusoid or sawtooth. Inside the layer the loop is linear and the continuous-time ratio is at
most 10 at every frequency (docs/section5.md); the test also checks that our sampled loop is
that continuous loop wherever it stays in the layer.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from udesmc import metrics
from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.plants import UncertainLinearPlant
from udesmc.signals import Disturbance, DisturbanceBank
from udesmc.simulation import simulate_linear

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
DELTA_A = np.array([[0.0, 0.0], [-1.0, -2.0]])
DELTA_B = np.array([0.0, -0.4])
S = np.array([4.0, 1.0])
X0 = np.array([1.0, 0.0])
K = 5.0
SB = float(S @ B)
ONE_PLUS_E = 1.0 + float(DELTA_B @ B)  # b_true = (1 + E) b

EPS = (0.02, 0.2)
H = 1e-3  # sample time = integration step
RHO = (0.03, 30.0)  # log-uniform
AMPLITUDE = (0.1, 10.0)  # log-uniform
OMEGA = (1.0, 10.0)  # rad/s, log-uniform
T_SETTLE = 4.0  # s, the earliest window start
MAX_WINDOW = 2 * math.pi  # s, the longest window (whole periods)
CASES = 100  # cases per hypothesis example, simulated as one batch
BOUND = 11.0
THEORY_TOLERANCE = 0.01  # sampled in-layer ratio vs the continuous one
#: fixed in-layer cases (rho, amplitude, omega, sawtooth, start fraction, periods) added to every batch
IN_LAYER = (
    (20.0, 1.0, 1.0, False, 0.0, 1),
    (20.0, 1.0, 5.0, True, 0.3, 3),
    (5.0, 0.5, 2.0, False, 0.7, 2),
    (25.0, 3.0, 8.0, True, 0.5, 5),
)


def edge_step(rho: float, eps: float) -> float:
    """h (1 + E) (s b)^2 rho / eps: how far sigma s b moves in one sample at the layer edge, in eps."""
    return H * ONE_PLUS_E * SB**2 * rho / eps


def in_layer_response(c: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """sigma/v of the continuous in-layer loop at j omega: u = -(s A + k s) x / s b - c s x, c = rho s b / eps.

    Written from the plant matrices (not from the derivation's polynomials): A_cl = A_t - b_t (K_x + c s),
    H = s (j omega I - A_cl)^-1 b with the 2x2 inverse in closed form. Broadcasts c and omega.
    """
    At, bt = A + DELTA_A, B + DELTA_B
    kx = (S @ A + K * S) / SB
    c = np.asarray(c, float)[..., None, None]
    Acl = At - bt[:, None] * (kx + c * S[None, :])  # (..., 2, 2)
    jw = 1j * np.asarray(omega, float)
    m00, m01 = jw - Acl[..., 0, 0], -Acl[..., 0, 1]
    m10, m11 = -Acl[..., 1, 0], jw - Acl[..., 1, 1]
    det = m00 * m11 - m01 * m10
    x0 = (m11 * B[0] - m01 * B[1]) / det
    x1 = (-m10 * B[0] + m00 * B[1]) / det
    return S[0] * x0 + S[1] * x1


def theory_rms(rho, eps, amplitude, omega, sawtooth, harmonics: int = 2000) -> np.ndarray:
    """RMS of sigma of the continuous in-layer loop in the periodic steady state, over whole periods.

    Parseval: the sinusoid is its fundamental, the sawtooth the harmonics n of amplitude 2 a/(pi n)
    (up to ``harmonics``; the loop's response falls off above its fast pole, below 1000 rad/s here).
    """
    c = np.asarray(rho) * SB / eps
    n = np.arange(1, harmonics + 1)
    Hn = in_layer_response(c[:, None], np.asarray(omega)[:, None] * n)  # (cases, harmonics)
    saw = np.sqrt(np.sum(np.abs(Hn) ** 2 * (2.0 / (np.pi * n)) ** 2, axis=1) / 2)
    sine = np.abs(Hn[:, 0]) / math.sqrt(2)
    return np.abs(amplitude) * np.where(sawtooth, saw, sine)


def log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)


_case = st.tuples(
    log_uniform(*RHO),
    log_uniform(*AMPLITUDE),
    log_uniform(*OMEGA),
    st.booleans(),
    st.floats(0.0, 1.0, exclude_max=True),
    st.integers(1, 10),
)


def _simulate(cases):
    """Both eps for every case in one batch: (ratio, in-layer flag, theory ratio) per case."""
    rho, amp, omega, saw, start_frac, periods = (np.array(v) for v in zip(*cases, strict=True))
    period = 2 * np.pi / omega
    periods = np.maximum(1, np.minimum(periods, np.floor(MAX_WINDOW / period + 1e-9))).astype(int)
    start = T_SETTLE + start_frac * period
    end = start + periods * period
    dists = [Disturbance("sawtooth" if sw else "sinusoidal", a, w) for a, w, sw in zip(amp, omega, saw, strict=True)]
    n = len(cases)
    cfg = ControllerConfig(law="sat", k=K, rho=np.concatenate([rho, rho]), eps=np.repeat(EPS, n), sample_time=H)
    ctrl = SlidingModeController(cfg, A, B, S, batch=2 * n)
    traj = simulate_linear(
        UncertainLinearPlant(A, B, DELTA_A, DELTA_B),
        ctrl,
        DisturbanceBank(dists + dists),
        X0,
        float(end.max()) + H,
        record=("sigma", "branch"),
    )
    t = traj.t[None, :]
    in_window = (t >= np.tile(start, 2)[:, None]) & (t < np.tile(end, 2)[:, None])
    rms = np.array([metrics.rms(row[mask])[0] for row, mask in zip(traj.signals["sigma"], in_window, strict=True)])
    settled = (t >= T_SETTLE) & (t < np.tile(end, 2)[:, None])
    inside = ~np.any(traj.signals["branch"] & settled, axis=1)
    theory = theory_rms(rho, EPS[1], amp, omega, saw) / theory_rms(rho, EPS[0], amp, omega, saw)
    return rms[n:] / rms[:n], inside[:n] & inside[n:], theory


def test_discretisation_premise_edge_step_below_one():
    """The step and the rho range keep one sample's move of sigma s b at the edge below 0.9 layer widths.

    h (1 + E) (s b)^2 rho / eps at the largest rho and the smallest eps: below 1 the sampled layer
    is a stable first-order loop with its pole at 1 - (edge step) > 0, and one sample cannot
    cross the layer, so no chattering at the sample rate is possible.
    """
    assert edge_step(RHO[1], EPS[0]) <= 0.9


@pytest.mark.claims
@settings(
    max_examples=3,
    deadline=None,
    phases=(Phase.explicit, Phase.reuse, Phase.generate),
    suppress_health_check=[HealthCheck.too_slow],
)
@given(st.lists(_case, min_size=CASES, max_size=CASES))
def test_rms_ratio_per_decade_of_eps_stays_below_11_for_the_standard_sat_law(cases):
    """RMS(eps = 0.2) / RMS(eps = 0.02) < 11 for random rho, amplitude, frequency, kind and window.

    Cases: rho log-uniform in [0.03, 30], amplitude in [0.1, 10], omega in [1, 10] rad/s,
    sinusoid or sawtooth, a window of 1-10 whole periods (at most 2 pi s) starting a random
    fraction of a period after 4 s. Hypothesis draws 100 cases per example and the test runs
    them (both eps) as one batch of 200 loops, 3 examples: the first is Hypothesis's simplest
    (all cases equal, run once), so 200 random cases, plus four fixed in-layer cases per batch.
    Not shrunk (each attempt is a whole batch); the message names the worst case.

    Why whole periods: over whole periods the window RMS is the periodic RMS, which the
    frequency-response bound controls. Over a fraction of a period it depends on the phase,
    which differs between the two eps: near a zero crossing of sigma(eps = 0.02) the ratio is
    unbounded (quarter-period windows give 10.7 already). Why omega >= 1 rad/s and 4 s: the run
    length (each batch is at most 4 + 2 pi + 2 pi s); the bound itself holds at every frequency.

    Why the discretisation (h = 1 ms, exact plant steps) does not change the claim: the edge
    step h (1 + E) (s b)^2 rho / eps is at most 0.9 (test above), so the sampled in-layer loop
    is stable and, since a zero-order hold keeps the DC gain, equals the continuous one up to
    O(omega h) = 1 % at 10 rad/s. Checked on every case that stays in the layer from 4 s on
    (the fixed ones and about half of the random ones): the simulated ratio equals the
    continuous-time ratio of Parseval's formula within 1 % (measured: below 0.2 %), and that
    continuous ratio is at most 10 (docs/section5.md). A failure of the first means our sat law
    is not the continuous boundary layer; of the bound, that the scaling argument is wrong.
    """
    unique = list(dict.fromkeys(cases)) + list(IN_LAYER)
    ratio, inside, theory = _simulate(unique)
    assert np.all(np.isfinite(ratio)), "a run gave a non-finite RMS"
    worst = int(np.argmax(ratio))
    assert ratio[worst] < BOUND, (
        f"RMS ratio {ratio[worst]:.4g} >= {BOUND} for (rho, amplitude, omega, sawtooth, "
        f"start fraction, periods) = {unique[worst]}"
    )
    assert inside[-len(IN_LAYER) :].all(), "a fixed in-layer case left the layer: the theory check has no anchor"
    dev = np.abs(ratio / theory - 1.0)
    bad = int(np.argmax(np.where(inside, dev, 0.0)))
    assert dev[bad] <= THEORY_TOLERANCE or not inside[bad], (
        f"in-layer case {unique[bad]}: sampled ratio {ratio[bad]:.5g} vs continuous {theory[bad]:.5g}"
    )
    assert np.all(theory < 10.0), f"continuous in-layer ratio {theory.max():.5g} >= 10"


# --------------------------------------------------------------------------- the derivation, in the frequency domain
def _alpha_beta(p):
    """The derivation's polynomials for the Sec. 5 plant: alpha = det(pI - A_0), beta = s adj(pI - A_0) b_t."""
    return p**2 + 8.6 * p + 13.8, 0.6 * (p + 4.0)


def _ude1_response(tau, omega):
    """sigma/v of the continuous first-order UDE loop inside the layer, from the matrices (states x, int sigma)."""
    At, bt = A + DELTA_A, B + DELTA_B
    kx = (S @ A + K * S) / SB
    tau = np.asarray(tau, float)[..., None, None]
    Acl = np.zeros(np.broadcast(tau, np.zeros((3, 3))).shape)
    # u = -kx x - (sigma + k I)/(tau s b), sigma = s x
    Acl[..., :2, :2] = At - bt[:, None] * (kx + S[None, :] / (tau * SB))
    Acl[..., :2, 2] = -bt * (K / (tau[..., 0] * SB))
    Acl[..., 2, :2] = S
    jw = 1j * np.asarray(omega, float)[..., None, None]
    rhs = np.broadcast_to(np.array([B[0], B[1], 0.0]), Acl.shape[:-1])[..., None]
    z = np.linalg.solve(jw * np.eye(3) - Acl, rhs)[..., 0]
    return z[..., :2] @ S


def test_in_layer_transfer_functions_are_the_derivations():
    """The matrix forms of the in-layer loops equal the closed forms of docs/section5.md.

    Sat layer: H_c = (p + 4)/(alpha + c beta); first-order UDE: H_tau = tau p beta/(0.6 (tau p alpha + (p + k) beta)),
    with alpha = p^2 + 8.6 p + 13.8 and beta = 0.6 (p + 4). Relative residual below 1e-10 on a grid
    of c (1e-3 to 1e6), tau (1e-5 to 10 s) and w (1e-3 to 1e5 rad/s). A failure means the
    derivation's polynomials are not those of the Sec. 5 loop.
    """
    w = np.logspace(-3, 5, 81)
    p = 1j * w
    al, be = _alpha_beta(p)
    for c in np.logspace(-3, 6, 19):
        closed = (be / 0.6) / (al + c * be)
        assert np.max(np.abs(in_layer_response(np.full_like(w, c), w) / closed - 1)) < 1e-10, c
    tau = np.logspace(-5, 1, 13)[:, None]
    closed = tau * p * be / 0.6 / (tau * p * al + (p + K) * be)
    assert (
        np.max(
            np.abs(_ude1_response(np.broadcast_to(tau, closed.shape), np.broadcast_to(w, closed.shape)) / closed - 1)
        )
        < 1e-10
    )


@pytest.mark.claims
def test_sat_ratio_per_decade_of_eps_lies_between_1_and_10_at_every_frequency():
    """|H_{c/10}(jw)| / |H_c(jw)| in [1, 10] for c = rho s b/eps over nine decades and w over eight.

    The frequency-domain form of the bound: Re(alpha conj(beta)) = 0.6 (55.2 + 4.6 w^2) > 0. A
    failure means the scaling argument is wrong for this plant.
    """
    w = np.logspace(-3, 5, 2001)[None, :]
    c = np.logspace(-3, 6, 451)[:, None]
    ratio = np.abs(in_layer_response(c / 10, w)) / np.abs(in_layer_response(c, w))
    assert ratio.max() <= 10.0 and ratio.min() >= 1.0 - 1e-12, (ratio.min(), ratio.max())


@pytest.mark.claims
def test_first_order_ude_ratio_per_decade_of_tau_stays_below_10_2():
    """Inside the layer, RMS of sigma grows at most 10.19x per decade of tau (first-order UDE, continuous time).

    |H_{10 tau}(jw)| / |H_tau(jw)| from the closed form (checked against the matrices above) on
    tau = 1e-5 .. 10 s (601 points) and w = 1e-3 .. 1e5 rad/s (4001 points): the supremum lies in
    (10, 10.2) (10.19 at tau = 5.9 ms, w = 2.3 rad/s) since Re(jw alpha conj((jw + k) beta)) < 0,
    and at w = 1 rad/s, tau = 1 ms it is 10.016 (a pin, rel. 1e-4: the closed form r1 below, printed once
    with `print(r1)` in this test). A failure means the
    statement of docs/section5.md on tau is wrong.
    """
    w = np.logspace(-3, 5, 4001)[None, :]
    tau = np.logspace(-5, 1, 601)[:, None]
    p = 1j * w
    al, be = _alpha_beta(p)

    def H(t):
        return t * p * be / (t * p * al + (p + K) * be)

    ratio = np.abs(H(10 * tau)) / np.abs(H(tau))
    assert 10.0 < ratio.max() < 10.2, ratio.max()
    p1 = 1j
    al1, be1 = _alpha_beta(p1)
    r1 = abs(10 * (1e-3 * p1 * al1 + (p1 + K) * be1) / (1e-2 * p1 * al1 + (p1 + K) * be1))
    assert r1 == pytest.approx(10.0157, rel=1e-4)
