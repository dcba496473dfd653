"""Levant's super-twisting algorithm on the model-following sliding variable, explicit or implicit.

With the equivalent control of the ``sign`` law (conventional surface, eq. 5
and 7: u_eq = -(s A e + s w + k sigma)/(s b)), the sliding variable in volt
seconds, q = sigma/(s b), obeys q' = -k q + u_n + e with e the lumped
uncertainty (V). The super-twisting term is (Levant 1993)

    u_n = -k1 |q|^(1/2) sgn(q) + z,   z' = -k2 sgn(q),

which makes q = q' = 0 in finite time when |e'| <= L, with the common gains
k1 = 1.5 sqrt(L), k2 = 1.1 L. On the sliding set z = -e: ``e_hat`` = -z.

Discretisations (``controller.options.discretization``):

``"explicit"`` (forward Euler)
    u_n,k = -k1 |q_k|^(1/2) sgn(q_k) + z_k,  z_{k+1} = z_k - h k2 sgn(q_k).
    Sampling alone leaves q chattering with an amplitude of order h^2.
``"implicit"`` (backward Euler; Brogliato, Polyakov and Efimov, "The implicit discretization of the
super-twisting sliding-mode control algorithm", IEEE Trans. Autom. Control 65(8), 2020, and the tutorial
of Brogliato and Polyakov, Int. J. Robust Nonlinear Control 31, 2021)
    the controller solves the nominal step q_{k+1} = a + h u_n with a = (1 - h k) q_k for the
    next sample, with the set-valued sign g in Sgn(q_{k+1}):

        u_n = -k1 |q_{k+1}|^(1/2) g + z_{k+1},   z_{k+1} = z_k - h k2 g.

    With w = a + h z_k the solution is explicit (derived here from the two equations):
    if |w| <= h^2 k2, then q_{k+1} = 0 and g = w/(h^2 k2); otherwise g = sgn(w) and
    |q_{k+1}| = s^2 with s = (-h k1 + sqrt(h^2 k1^2 + 4 (|w| - h^2 k2)))/2, the positive root of
    s^2 + h k1 s + h^2 k2 = |w|. Then u_n = (q_{k+1} - a)/h. The nominal q reaches 0 in
    finitely many steps and stays there; the command is continuous in the measurement.

Options: ``L`` (V/s, default ``DEFAULT_L``), ``k1``, ``k2`` (override the rule),
``discretization`` (default ``"implicit"``). The reaching gain k and the sliding
poles are the ``[controller]`` keys, as for the sign law.
"""

from __future__ import annotations

import math

import numpy as np

from udesmc import errors
from udesmc.control.model_following import ModelFollowingSMC
from udesmc.control.protocol import ControllerContext

__all__ = ["DEFAULT_L", "DISCRETIZATIONS", "SuperTwisting", "gains_from_bound", "sta_explicit", "sta_implicit"]

DISCRETIZATIONS = ("explicit", "implicit")
#: bound on |e'| in V/s: the Sec. 6 disturbance 2 sin t alone gives 2 V/s; the 40 % parameter
#: error adds terms proportional to the (step-driven) state and command (docs/assumptions.md)
DEFAULT_L = 20.0


def gains_from_bound(L: float) -> tuple[float, float]:
    """(k1, k2) = (1.5 sqrt(L), 1.1 L), the common rule for |perturbation'| <= L."""
    errors.positive("controller.options.L", L)
    return 1.5 * math.sqrt(L), 1.1 * L


def sta_explicit(q: np.ndarray, z: np.ndarray, h: float, k1, k2) -> tuple[np.ndarray, np.ndarray]:
    """(u_n, z_next) of the forward-Euler super-twisting step."""
    sg = np.sign(q)
    return -k1 * np.sqrt(np.abs(q)) * sg + z, z - h * k2 * sg


def sta_implicit(
    a: np.ndarray, z: np.ndarray, h: float, k1, k2
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(u_n, z_next, q_next, outside) of the backward-Euler super-twisting step.

    ``a`` is the predicted q without u_n; q_next = a + h u_n is the solution of the
    implicit step (0 where |a + h z| <= h^2 k2; ``outside`` is True elsewhere).
    """
    w = a + h * z
    edge = h * h * k2
    outside = np.abs(w) > edge
    root = 0.5 * (-h * k1 + np.sqrt(h * h * k1 * k1 + 4.0 * np.maximum(np.abs(w) - edge, 0.0)))
    g = np.where(outside, np.sign(w), w / edge)
    q_next = np.where(outside, np.sign(w) * root * root, 0.0)
    z_next = z - h * k2 * g
    return (q_next - a) / h, z_next, q_next, outside


class SuperTwisting(ModelFollowingSMC):
    """``super_twisting``: u = u_eq + u_n with the super-twisting u_n (see the module docstring).

    ``signals``: sigma, sigma_star (= sigma), u_eq, u_n, e_hat (= -z, the
    integral term's estimate of the lumped uncertainty), branch (True where the
    sample is predicted off the sliding set, |w| > h^2 k2).
    """

    law = "sign"  # the engine computes sigma and u_eq of the sign law; its switching term is replaced
    #: a plain attribute here, set per instance by __init__ and step (the base class's property reads the engine's)
    signals: dict[str, np.ndarray] = {}
    # the bound and the gains: one per run in udesmc.chatter.sweeps.SuperTwistingSweep
    L: float | np.ndarray
    k1: float | np.ndarray
    k2: float | np.ndarray

    def __init__(self, ctx: ControllerContext):
        super().__init__(ctx)
        opts = dict(ctx.options or {})
        unknown = set(opts) - {"L", "k1", "k2", "discretization"}
        if unknown:
            raise errors.ConfigError(
                f"controller.options.{sorted(unknown)[0]} is not allowed for super_twisting; "
                "allowed: L, k1, k2, discretization"
            )
        self.L = float(errors.positive("controller.options.L", opts.get("L", DEFAULT_L)))
        k1, k2 = gains_from_bound(self.L)
        self.k1 = float(errors.positive("controller.options.k1", opts.get("k1", k1)))
        self.k2 = float(errors.positive("controller.options.k2", opts.get("k2", k2)))
        self.discretization = errors.choice(
            "controller.options.discretization", opts.get("discretization", "implicit"), DISCRETIZATIONS
        )
        smc = self.engine.smc
        self._sb = smc.sb
        self._decay = 1.0 - self.sample_time * smc.k
        self.signals = {}
        self.reset()

    def reset(self) -> None:
        """Forget every state of the law and of its reference model, and the integral term z."""
        super().reset()
        self.z = np.zeros(self.batch)

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Return the voltage u_eq + u_n (N,) at ``t``, u_n by super-twisting, from the measured state ``y``."""
        self.engine.step(t, y)
        sig = self.engine.signals
        q = sig["sigma"] / self._sb
        h = self.sample_time
        a = self._decay * q
        if self.discretization == "implicit":
            u_n, z_next, _, outside = sta_implicit(a, self.z, h, self.k1, self.k2)
        else:
            u_n, z_next = sta_explicit(q, self.z, h, self.k1, self.k2)
            outside = np.abs(a + h * self.z) > h * h * self.k2
        e_hat = -self.z
        self.z = z_next
        u_eq = sig["u_eq"]
        self.signals = {
            "sigma": sig["sigma"],
            "sigma_star": sig["sigma_star"],
            "u_eq": u_eq,
            "u_n": u_n,
            "e_hat": e_hat,
            "branch": outside,
        }
        return u_eq + u_n
