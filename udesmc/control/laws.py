"""The names of the paper's sliding-mode family, declared once.

Every other module takes these tuples from here: the controller
(:mod:`udesmc.control.smc`), its per-sample kernel (:mod:`udesmc.control.smc_kernel`,
whose integer codes are the positions in these tuples), the controller registry
(:mod:`udesmc.control.registry`), the estimators (:mod:`udesmc.estimation`) and the
configuration's checks. What each law and option means: ``docs/control-laws.md``; the
estimators: ``docs/estimation.md``.
"""

from __future__ import annotations

__all__ = [
    "BRANCH_INSIDE",
    "BRANCH_OUTSIDE",
    "DISTURBANCE_ORDERS",
    "ESTIMATORS",
    "ESTIMATORS_WITH_E",
    "ESTIMATOR_SIGNALS",
    "ESTIMATOR_COMBINES",
    "GATE_VARIABLES",
    "INTEGRATOR_POLICIES",
    "LAWS",
    "LAW_CLASSES",
    "PAPER_SURFACE",
    "SAT_READINGS",
    "SIGNALS",
    "SURFACES",
]

#: the laws, in the order of the kernel's law codes
LAWS = ("sign", "sat", "ude1", "ude2", "proposed")
#: each law's protocol class in :mod:`udesmc.control.model_following` (the built-in controllers)
LAW_CLASSES = {"sign": "Sign", "sat": "Sat", "ude1": "UDE1", "ude2": "UDE2", "proposed": "Proposed"}
#: the sliding surfaces: eq. (5) and the modified surface of eq. (21)
SURFACES = ("conventional", "modified")
#: the paper's surface for each law (Sec. 2 conventional; Sec. 3 modified)
PAPER_SURFACE = {
    "sign": "conventional",
    "sat": "conventional",
    "ude1": "modified",
    "ude2": "modified",
    "proposed": "modified",
}
#: the variable of eq. (32)'s layer test and of its sign outside the layer (an open choice of the paper)
GATE_VARIABLES = ("sigma", "sigma_star")
#: what the UDE integrators do while the proposed law is outside the layer (an open choice of eq. 32)
INTEGRATOR_POLICIES = ("integrate", "freeze", "reset", "bumpless")
#: readings of the inside-layer term of eq. (9), in the order of the kernel's codes; the first is the default
SAT_READINGS = ("standard", "gain", "constant")
#: the signals every law of the family records, each (N,) per step: sigma (eq. 5), sigma_star (eq. 21;
#: sigma on the conventional surface), u_eq (eq. 7/24), u_n (eq. 8/9/25/30/32), e_hat (the UDE estimate
#: of e; 0 for laws without a UDE) and branch (True = ``BRANCH_OUTSIDE``, outside the layer)
SIGNALS = ("sigma", "sigma_star", "u_eq", "u_n", "e_hat", "branch")
#: the continuous branch: sat's linear zone, or the UDE
BRANCH_INSIDE = 0
#: the discontinuous branch -rho sgn(.)
BRANCH_OUTSIDE = 1
#: the values of ``controller.estimator``: what a law receives (docs/estimation.md); the first is the default
ESTIMATORS = ("measured", "eso", "kalman", "levant")
#: the estimators with an estimate of the lumped uncertainty e
ESTIMATORS_WITH_E = ("eso", "kalman")
#: the values of ``controller.estimator_combine``: how a built-in law uses the estimator's e_hat; the first is
#: the default
ESTIMATOR_COMBINES = ("auto", "replace", "feed", "both")
#: the values of ``controller.disturbance_order``: the estimator's own model (0), e' = 0 (1), e'' = 0 (2),
#: e''' = 0 (3)
DISTURBANCE_ORDERS = (0, 1, 2, 3)
#: the signals an estimator adds to its law's, each (N,) per step: its z_hat (y and its first three
#: derivatives) and e_hat (the last one only for ``ESTIMATORS_WITH_E``)
ESTIMATOR_SIGNALS = ("est_y", "est_y_dot", "est_y_ddot", "est_y_dddot", "est_e")
