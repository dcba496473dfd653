"""The design rule of the estimators (``docs/estimation.md``): the observer bandwidth from h, q and the law's gains.

The ESO's bandwidth w_o trades two things against each other:

* robustness: on the nominal plant the loop's eigenvalues are the law's and the observer's
  (separation), at any w_o; on the true plant the lumped uncertainty e (the 40 % parameter
  error and d) is cancelled through e_hat, and the slower the observer, the later: the loop's
  slowest mode loses damping as w_o falls (``udesmc compare``'s linear check shows it);
* noise: the quantisation error of the encoders, white with variance q^2/12 per encoder, reaches
  the command through the observer and the law's gains, and its RMS above 20 Hz grows about as
  w_o^4.5-w_o^8 (e_hat is the fourth derivative of y scaled by 1/b).

The rule takes the fastest observer whose predicted quantisation noise in the command above
20 Hz (:func:`udesmc.estimation.linear.noise_rms`, the exact sampled loop of the nominal plant,
the ESO and the law's linear part) stays within ``NOISE_SHARE`` of the status rule's floor
(0.1 V): w_o = max {w : noise_above_20Hz(w; h, q, law) <= NOISE_SHARE x 0.1 V}, capped at
``MAX_WH`` / h. The differentiator's bound defaults to what the physics allows
(:func:`levant_bound`); the Kalman filter's process noise to the uncertainty bound
(:data:`DEFAULT_RATE_BOUND`).

The rule gives stability, not accuracy: at the bandwidth it allows (73 rad/s at 1 kHz with 4096 counts)
the ESO's estimate of e lags by 5 e'/w_o, which the law's compliance s b/(k c_0) = 3.5 rad/V turns into
tracking error (``docs/estimation.md``).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from udesmc import errors, metrics
from udesmc.control.model_following import ModelFollowingController, design, resolved_eps
from udesmc.control.smc import ControllerConfig
from udesmc.estimation import linear
from udesmc.estimation.observer import eso_design, kalman_design
from udesmc.rig import analytic
from udesmc.rig.parameters import RigParameters
from udesmc.signals import reference_model

__all__ = [
    "DEFAULT_RATE_BOUND",
    "HF_CUTOFF_HZ",
    "MAX_WH",
    "NOISE_SHARE",
    "eso_bandwidth",
    "law_part",
    "levant_bound",
    "observer_noise",
    "separated_bandwidths",
]

#: share of the status rule's floor (0.1 V RMS above 20 Hz) the predicted quantisation noise may take
NOISE_SHARE = 0.5
#: the status rule's cutoff, Hz (udesmc.testbed.scenario.HF_CUTOFF_HZ)
HF_CUTOFF_HZ = 20.0
#: largest w_o h: the observer's poles exp(-w_o h) stay above exp(-1) (the cap of noise-free sensors)
MAX_WH = 1.0
#: the Kalman filter's bound on |d'|, V/s: super-twisting's default L (docs/assumptions.md), the same
#: uncertainty bound: 2 V/s of the disturbance 2 sin t and the parameter error's share
DEFAULT_RATE_BOUND = 20.0
#: laws with a UDE, and the combination modes that take the law's UDE
UDE_LAWS = ("ude1", "ude2", "proposed")


def _smc_matrix(nominal: RigParameters, law: str, k, tau, rho, eps, h, poles, design_model) -> tuple:
    """(M, order, s b, eps) of the model-following law's one product (v = [x, z_m, r, d, xi])."""
    d = design(nominal, poles, design_model, *reference_model("unity_dc"))
    eps = resolved_eps(eps, rho, d.sb)
    cfg = ControllerConfig(law=law, k=k, tau=tau, eps=eps, rho=rho, sample_time=h)
    engine = ModelFollowingController(cfg, d.A, d.B, d.s, d.T, d.A_m, d.B_m, lambda t: 0.0)
    st = engine.smc.kernel_state
    return st.M[0], st.order, st.sb, eps


def law_part_from_matrix(M, order: int, sb: float, law: str, combine: str, rho: float, eps: float):
    """Return the sampled linear part of a paper law inside its layer from its product matrix ``M``.

    ``M`` is the model-following law's one product (v = [x (4), z_m (4), r, d, xi (order)] ->
    [sigma, sigma*, u_eq, e_lin, xi_next, z_m next], :func:`udesmc.control.smc_state.product_matrix`); the
    exogenous input is w = [z_m, r] (the modified surface's d is 0 from rest). ``combine`` "replace":
    u = u_eq(x_hat) - e_hat (the UDE's term replaced); "feed": u_eq + the law's own continuous part (the
    UDE's integrator chain as the kernel discretises it); "both": feed, and e_hat subtracted. Sat keeps its
    layer gain rho s b/eps in every mode (e_hat subtracted unless "feed"), sign its relay (left out here).
    """
    errors.choice("combine", combine, ("replace", "feed", "both"))
    ix, iw, ixi = slice(0, 4), slice(4, 9), slice(10, 10 + order)
    c_e = 0.0 if combine == "feed" else 1.0
    sig = {"H_s": np.zeros(0), "D_s": M[ix, 0].copy(), "D_sw": M[iw, 0].copy()}
    static = {"F": np.zeros((0, 0)), "G": np.zeros((0, 4)), "H": np.zeros(0), "G_w": np.zeros((0, 5))}
    if law == "sat":  # -rho sat(sigma s b/eps), its linear zone: kept in every mode (no UDE to replace)
        g = rho * sb / eps
        return linear.LawLinearPart(D=M[ix, 2] - g * M[ix, 0], D_w=M[iw, 2] - g * M[iw, 0], c_e=c_e, **static, **sig)
    if combine == "replace" or not order:  # the UDE's term replaced by e_hat; sign: its relay left out
        return linear.LawLinearPart(D=M[ix, 2].copy(), D_w=M[iw, 2].copy(), c_e=c_e, **static, **sig)
    sig["H_s"] = M[ixi, 0].copy()
    return linear.LawLinearPart(
        F=np.ascontiguousarray(M[ixi, 4 : 4 + order].T),
        G=np.ascontiguousarray(M[ix, 4 : 4 + order].T),
        H=-M[ixi, 3],
        D=M[ix, 2] - M[ix, 3],
        c_e=c_e,
        G_w=np.ascontiguousarray(M[iw, 4 : 4 + order].T),
        D_w=M[iw, 2] - M[iw, 3],
        **sig,
    )


def law_part(
    nominal: RigParameters,
    law: str,
    combine: str,
    h: float,
    k: float = 5.0,
    tau: float = 1e-3,
    rho: float = 5.0,
    eps: float = 0.0,
    poles=(-10.0, -10.0, -10.0),
    design_model: str = "physical",
) -> linear.LawLinearPart:
    """Return the sampled linear part of a paper law inside its layer (:func:`law_part_from_matrix`)."""
    M, o, sb, eps_r = _smc_matrix(nominal, law, k, tau, rho, eps, h, poles, design_model)
    return law_part_from_matrix(M, o, sb, law, combine, rho, eps_r)


def observer_noise(
    design_, select, plant: RigParameters, law_lin, h: float, resolution: float, delay: int = 0, total: bool = True
):
    """Predict the RMS of u (V, ``total`` and ``above`` 20 Hz) from white quantisation noise q^2/12 per encoder.

    The loop is closed through the ``plant``. Also ``per_count_above`` (V RMS above 20 Hz per count RMS of
    noise) and the loop's largest eigenvalue ``eig``; ``total=False`` leaves the total out (what the rule needs).
    """
    A, B = analytic.theta_alpha_model(plant)
    loop = linear.closed_loop(A, B[:, 0], h, design_, select, law_lin, delay)
    lam = linear.largest_eigenvalue(loop.A, h)
    n = linear.noise_rms(loop, h, resolution**2 / 12.0, HF_CUTOFF_HZ, total=total)
    per_count = math.sqrt(12.0) * n["above"]  # the same loop for noise of one count RMS (variance q^2)
    return {**n, "per_count_above": per_count, "eig": lam}


def select_matrix(kind: str) -> np.ndarray:
    """Return the estimator's measurement from [theta, alpha]: y = theta + alpha (ESO, levant), or both."""
    return np.array([[1.0], [1.0]]) if kind in ("eso", "levant") else np.eye(2)


@functools.lru_cache(maxsize=256)
def _eso_bandwidth(nominal, law, combine, h, resolution, k, tau, rho, eps, poles, design_model, delay, budget, order):
    law_lin = law_part(nominal, law, combine, h, k, tau, rho, eps, poles, design_model)
    Az, Bz = analytic.phase_variable_model(nominal, variant=design_model)
    T = analytic.phase_variable_transform(nominal)
    top = MAX_WH / h
    sel = select_matrix("eso")

    def noise(w):
        d = eso_design(Az, Bz[:, 0], T, h, w, order)
        return observer_noise(d, sel, nominal, law_lin, h, resolution, delay, total=False)["above"]

    grid = np.geomspace(5.0, top, 48)
    # the largest grid point within the budget, searched from the top (the points below it are not needed)
    ok = next((w for w in grid[::-1] if noise(w) <= budget), None)
    if ok is None:
        raise errors.ConfigError(
            f"no ESO bandwidth between 5 and {top:g} rad/s keeps the predicted quantisation noise below "
            f"{budget:g} V above {HF_CUTOFF_HZ:g} Hz (h = {h:g} s, q = {resolution:.4g} rad); allowed: set "
            "controller.observer_bandwidth"
        )
    lo = ok
    if lo >= top:
        return float(top)
    hi = grid[np.searchsorted(grid, lo) + 1]
    for _ in range(30):  # bisection to 1e-9 relative on the last crossing
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if noise(mid) <= budget else (lo, mid)
    return float(lo)


def eso_bandwidth(
    nominal: RigParameters,
    h: float,
    resolution: float,
    law: str = "proposed",
    combine: str = "replace",
    k: float = 5.0,
    tau: float = 1e-3,
    rho: float = 5.0,
    eps: float = 0.0,
    poles=(-10.0, -10.0, -10.0),
    design_model: str = "physical",
    delay: int = 0,
    share: float = NOISE_SHARE,
    order: int = 1,
) -> float:
    """Return the ESO's bandwidth w_o (rad/s) of the rule (module docstring) for this law, h and q."""
    errors.positive("sample_time", h)
    errors.positive("encoder resolution", resolution)
    law = law if law in ("sign", "sat", *UDE_LAWS) else "proposed"  # baselines and plugins: the paper law's gains
    budget = share * metrics.StatusRule().hf_rms_floor_volts
    return _eso_bandwidth(
        nominal,
        law,
        combine,
        float(h),
        float(resolution),
        float(k),
        float(tau),
        float(rho),
        float(eps),
        tuple(float(p) for p in poles),
        design_model,
        int(delay),
        float(budget),
        int(order),
    )


def levant_bound(nominal: RigParameters, voltage_limit: float, disturbance: float, uncertainty: float = 0.4) -> float:
    """Return L (rad/s^4), a bound on the fourth derivative of y, |a.z + b (V + e)|.

    The input path (1 + u) b (V_max + |d|max), with u the uncertainty bound (b may be 40 % larger); the
    model's own terms are left to the margin of that factor.
    """
    _, Bz = analytic.phase_variable_model(nominal)
    v = voltage_limit if voltage_limit > 0 else 10.0
    return float((1.0 + uncertainty) * Bz[3, 0] * (v + abs(disturbance)))


def kalman_for(nominal: RigParameters, h: float, resolution: float, rate_bound: float, order: int = 2):
    """Return the Kalman design of ``nominal`` (:func:`udesmc.estimation.observer.kalman_design`)."""
    A, B = analytic.theta_alpha_model(nominal)
    return kalman_design(A, B[:, 0], analytic.phase_variable_transform(nominal), h, resolution, rate_bound, order)


def separated_bandwidths(
    nominal: RigParameters,
    h: float,
    resolution: float,
    ratio: float,
    order: int = 2,
    k: float = 5.0,
    tau: float = 1e-3,
    rho: float = 5.0,
    design_model: str = "physical",
    delay: int = 0,
    share: float = NOISE_SHARE,
) -> tuple[float, float]:
    """Return (w_o, w_c) of ADRC's separation rule with the noise budget (``docs/estimation.md``, "what was tried").

    The sliding poles sit at -w_c = -w_o / ``ratio`` (triple) and w_o is the fastest ESO (disturbance model
    ``order``) whose predicted quantisation noise above 20 Hz, for the law at w_c with reaching gain ``k``,
    stays within ``share`` of the status rule's floor: the fixed point of :func:`eso_bandwidth` and the
    separation. The noise grows with w_o both through the observer and through the law's gains, so the
    largest such w_o is found by bisection (to 1e-9 relative).
    """
    errors.positive("sample_time", h)
    errors.positive("encoder resolution", resolution)
    errors.positive("separation ratio", ratio)
    budget = share * metrics.StatusRule().hf_rms_floor_volts
    Az, Bz = analytic.phase_variable_model(nominal, variant=design_model)
    T = analytic.phase_variable_transform(nominal)
    sel = select_matrix("eso")

    def within(w):
        poles = (-w / ratio,) * 3
        law_lin = law_part(nominal, "proposed", "replace", h, k, tau, rho, 0.0, poles, design_model)
        d = eso_design(Az, Bz[:, 0], T, h, w, order)
        return observer_noise(d, sel, nominal, law_lin, h, resolution, delay, total=False)["above"] <= budget

    lo, hi = 5.0, MAX_WH / h
    if not within(lo):
        raise errors.ConfigError(
            f"separation ratio = {ratio!r}: no ESO bandwidth from {lo:g} rad/s keeps the predicted quantisation "
            f"noise below {budget:g} V above {HF_CUTOFF_HZ:g} Hz (h = {h:g} s); allowed: a larger ratio"
        )
    if within(hi):
        return float(hi), float(hi / ratio)
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if within(mid) else (lo, mid)
    return float(lo), float(lo / ratio)
