"""Every default of udesmc in one view, gathered from the tables that declare them.

The pattern of python-control's ``config.defaults``: each default is declared once, next to
the code that owns it, and this module gathers them:

* ``controller.*``: :data:`udesmc.testbed.config.CONTROLLER_DEFAULTS` (derived from the tables of
  :mod:`udesmc.control.defaults`);
* ``plant.*``: :data:`udesmc.testbed.plant_config.PLANT_DEFAULTS` and the settings of every
  registered effect (:mod:`udesmc.rig.effects`);
* ``sensors.*``, ``reference.*``, ``disturbance.*``, ``run.*``: the fields of their dataclasses;
* ``smc.*``: the sliding-mode engine's own defaults (:data:`udesmc.control.defaults.SMC_DEFAULTS`,
  for :class:`udesmc.control.smc.ControllerConfig`: the Sec. 5 example);
* ``model.*``: the rig model's own (:class:`udesmc.rig.options.ModelOptions`, for
  :func:`udesmc.rig.builder.build_model`).

Unlike python-control's, these defaults cannot be changed for the process (there is no
``set_defaults``, so no ``reset_defaults``): a run's every value is in its configuration
(TOML, ``--set``), and its ``summary.json`` records them all.
"""

from __future__ import annotations

__all__ = ["defaults"]


def defaults() -> dict[str, object]:
    """Every default by dotted key (``"controller.k"``, ``"plant.friction"``, ``"smc.eps"``, ...).

    Returns
    -------
    dict
        A new dict (changing it changes nothing), in the order of the sections above.
    """
    from udesmc.control.defaults import SMC_DEFAULTS
    from udesmc.rig.options import ModelOptions
    from udesmc.testbed.config import TestbedConfig

    out: dict[str, object] = {}
    for section, values in TestbedConfig().to_dict().items():
        out.update({f"{section}.{key}": value for key, value in values.items()})
    out.update({f"smc.{key}": value for key, value in SMC_DEFAULTS.items()})
    model = ModelOptions()
    out.update({f"model.{key}": getattr(model, key) for key in ModelOptions.names()})
    return out
