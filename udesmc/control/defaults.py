"""The defaults of the controller knobs, one read-only table per owner, each value declared once.

The pattern of python-control's ``_statesp_defaults``: a table of defaults sits with
the code that owns it, the classes take their defaults from it, and
:func:`udesmc.config.defaults` gathers every table in one view. The tables live in
this small module (it imports nothing) so that the configuration layer reads them
without importing the laws.

* :data:`SMC_DEFAULTS`: the sliding-mode engine, :class:`udesmc.control.smc.ControllerConfig`.
* :data:`MODEL_FOLLOWING_DEFAULTS`: the ``[controller]`` keys the built-in laws read per run
  (:class:`udesmc.control.model_following.ModelFollowingSMC`), derived from the engine's table,
  and those of the estimator in front of the law, :data:`ESTIMATOR_DEFAULTS`
  (:class:`udesmc.estimation.setup.EstimatorSettings`).
* The testbed's ``[controller]`` table, :data:`udesmc.testbed.config.CONTROLLER_DEFAULTS`, is
  derived from these two (the law and the sample time from the engine, the rest from the
  model-following table).

One value differs on purpose, and it is declared once, as :data:`EPS_RULE`: the engine's
boundary-layer width is a number (``eps = 0.02`` in the unit of sigma s b, the width
of the Sec. 5 example), while the ``[controller]`` table's default ``eps = EPS_RULE = 0``
asks for the rule eps = rho TAU_LAYER (s b)^2 (:func:`udesmc.control.model_following.resolved_eps`):
the rig's s b is about 1.8e4, so a fixed width in the unit of sigma s b would not follow a
change of the sliding poles or of rho. ``tests/test_defaults.py`` fails when a class's default
and its table drift apart.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

__all__ = ["EPS_RULE", "ESTIMATOR_DEFAULTS", "MODEL_FOLLOWING_DEFAULTS", "RULE", "SMC_DEFAULTS", "TAU_LAYER"]

#: s: the layer-width rule's reference time constant (eps = EPS_RULE means rho TAU_LAYER (s b)^2)
TAU_LAYER = 1e-3
#: the ``controller.eps`` that asks for the layer-width rule instead of a width
EPS_RULE = 0.0
#: an estimator knob's value that asks for its design rule (docs/estimation.md) instead of a number
RULE = 0.0

#: the engine's defaults (:class:`udesmc.control.smc.ControllerConfig`; units there)
SMC_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "law": "proposed",
        "surface": None,  # None: the paper's surface for the law (udesmc.control.laws.PAPER_SURFACE)
        "k": 5.0,
        "eps": 0.02,
        "tau": 1e-3,
        "ude_order": 1,
        "rho": 5.0,
        "alpha": 5.0,
        "gate_variable": "sigma_star",
        "integrator_policy": "freeze",
        "integrator_rule": "foh",
        "sample_time": 1e-4,
        "sat_reading": "standard",
    }
)

#: the ``[controller]`` keys of the estimator in front of a law (:mod:`udesmc.estimation.setup`,
#: ``docs/estimation.md``): "measured" (the sensors' output), how a built-in law uses e_hat ("auto"), and
#: ``RULE`` for the observer bandwidth (the design rule), the Kalman filter's rate bound (20) and the
#: disturbance model (the estimator's own: 1 for the ESO, 2 for the Kalman filter)
ESTIMATOR_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        "estimator": "measured",
        "estimator_combine": "auto",
        "observer_bandwidth": RULE,
        "disturbance_rate_bound": RULE,
        "disturbance_order": 0,
    }
)

#: the ``[controller]`` keys the built-in laws read per run: the engine's gains and options, except
#: ``eps = EPS_RULE`` (the rule), and the design's sliding poles and design model
MODEL_FOLLOWING_DEFAULTS: Mapping[str, Any] = MappingProxyType(
    {
        **{key: SMC_DEFAULTS[key] for key in ("k", "tau")},
        "eps": EPS_RULE,
        **{key: SMC_DEFAULTS[key] for key in ("rho", "alpha", "ude_order", "gate_variable", "integrator_policy")},
        "sliding_poles": (-10.0, -10.0, -10.0),
        "design_model": "physical",
        **ESTIMATOR_DEFAULTS,
    }
)
