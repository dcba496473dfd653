"""The implicit (backward-Euler) sign law of Acary and Brogliato, on the model-following sliding variable.

Acary and Brogliato, "Implicit Euler numerical scheme and chattering-free
implementation of sliding mode systems", Systems & Control Letters 59 (2010)
284-293. The explicit sign law u_n = -rho sgn(sigma_k s b) switches at every
sample once sigma is small: sampling alone makes it chatter with an amplitude of
order h. The implicit law solves the set-valued sign for the next sample instead:

    sigma_{k+1} = sigma_pred + h s b u_n,   u_n in -rho Sgn(s b sigma_{k+1}),

whose unique solution is the projection

    u_n = -proj_[-rho, rho](sigma_pred / (h s b)).

Where |sigma_pred| <= h |s b| rho the law puts sigma_{k+1} = 0 exactly (the
sliding set is reached in finitely many steps and the command is continuous in
sigma); farther away it is the sign law. No gain is switched at the sample rate
by sampling alone.

The sliding variable, the equivalent control and the gains are those of the
``sign`` law (:class:`udesmc.control.model_following.Sign`: conventional
surface, eq. 5 and 7, per-run k and rho): u = u_eq + u_n with
u_eq = -(s A e + s w + k sigma)/(s b), so the nominal sliding dynamics are
sigma' = -k sigma + s b u_n and the prediction is their forward-Euler step,
sigma_pred = (1 - h k) sigma_k (exact for an integrator plant).
"""

from __future__ import annotations

import numpy as np

from udesmc.control.model_following import ModelFollowingSMC
from udesmc.control.protocol import ControllerContext

__all__ = ["ImplicitSMC", "implicit_sign"]


def implicit_sign(sigma_pred: np.ndarray, hsb: float, rho) -> tuple[np.ndarray, np.ndarray]:
    """(u_n, outside) of the implicit sign law for the predicted sliding variable.

    u_n = -proj_[-rho, rho](sigma_pred / hsb) with ``hsb`` = h s b; ``outside``
    is True where the projection is active (|sigma_pred| > |hsb| rho: the sign
    branch), False where sigma_{k+1} = sigma_pred + hsb u_n = 0.
    """
    z = sigma_pred / hsb
    outside = np.abs(z) > rho
    return -np.minimum(np.maximum(z, -rho), rho), outside


class ImplicitSMC(ModelFollowingSMC):
    """``implicit_smc``: u = u_eq + u_n with the implicit sign law (see the module docstring).

    ``signals``: sigma, sigma_star (= sigma), u_eq, u_n, e_hat (= -u_n: on the
    sliding set the implicit u_n is the discrete equivalent control, minus the
    lumped uncertainty) and branch (True where the projection is active).
    """

    law = "sign"  # the engine computes sigma and u_eq of the sign law; its switching term is replaced
    #: a plain attribute here, set per instance by __init__ and step (the base class's property reads the engine's)
    signals: dict[str, np.ndarray] = {}

    def __init__(self, ctx: ControllerContext):
        super().__init__(ctx)
        smc = self.engine.smc
        self.rho = np.array(smc.rho(np.zeros((self.batch, smc.n)), 0.0), dtype=float)
        self._hsb = self.sample_time * smc.sb
        self._decay = 1.0 - self.sample_time * smc.k
        self.signals = {}

    def step(self, t: float, y: np.ndarray) -> np.ndarray:
        """Return the voltage u_eq + u_n (N,) at ``t``, u_n by the implicit sign law, from the measured state ``y``."""
        self.engine.step(t, y)
        sig = self.engine.signals
        u_eq = sig["u_eq"]
        u_n, outside = implicit_sign(self._decay * sig["sigma"], self._hsb, self.rho)
        self.signals = {
            "sigma": sig["sigma"],
            "sigma_star": sig["sigma_star"],
            "u_eq": u_eq,
            "u_n": u_n,
            "e_hat": -u_n,
            "branch": outside,
        }
        return u_eq + u_n
