"""Controllers: the protocol every controller satisfies, the paper's laws and the baselines (numpy/scipy only).

* :mod:`udesmc.control.protocol`: ``Controller`` and ``ControllerContext`` (``Cls(context)``).
* :mod:`udesmc.control.laws`: the names of the laws, surfaces, options and signals, declared once;
  :mod:`udesmc.control.defaults`: the tables of the controller knobs' defaults.
* :mod:`udesmc.control.registry`: ``controller.law`` -> a class (built-in names,
  ``module:Class``, ``file.py:Class``); :mod:`udesmc.control.guard` wraps a user's class.
* :mod:`udesmc.control.smc`: the laws (eq. 6-9, 18, 23-25, 30, 31-32) in one batched
  sampled-data controller; :mod:`udesmc.control.integrators`: the UDE's integrator chain;
  :mod:`udesmc.control.surface`: the initial term of the modified surface (eq. 21).
* :mod:`udesmc.control.model_following`: the Sec. 6 form and the five built-in SMC classes.
* The baselines: :mod:`udesmc.control.lqr`, :mod:`udesmc.control.super_twisting`,
  :mod:`udesmc.control.implicit_smc`.
"""

__all__ = [
    "BRANCH_INSIDE",
    "BRANCH_OUTSIDE",
    "GATE_VARIABLES",
    "INTEGRATOR_POLICIES",
    "INTEGRATOR_RULES",
    "LAWS",
    "SURFACES",
    "ControllerConfig",
    "SlidingModeController",
]


def __getattr__(name):
    """Import the names above on first use.

    The configuration layer imports :mod:`udesmc.control.registry`, and a command that stops at a
    bad setting should not pay for the laws' imports (scipy.signal alone takes 0.5 s).
    """
    if name in __all__:
        import importlib

        return getattr(importlib.import_module("udesmc.control.smc"), name)
    raise AttributeError(f"module 'udesmc.control' has no attribute {name!r}")
