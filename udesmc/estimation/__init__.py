"""Estimators between the sensors and the controller: ESO, Kalman filter, Levant's differentiator (docs/estimation.md).

``controller.estimator`` selects one for every law: ``"measured"`` (default: the law gets the
sensors' output, as without this package), ``"eso"``, ``"kalman"`` or ``"levant"``;
:func:`udesmc.estimation.setup.wrap` builds the controller behind it
(:class:`udesmc.estimation.estimated.EstimatedController`).
"""

from __future__ import annotations

from udesmc.control.laws import ESTIMATOR_COMBINES as COMBINES
from udesmc.control.laws import ESTIMATORS
from udesmc.control.laws import ESTIMATORS_WITH_E as WITH_E

__all__ = ["COMBINES", "ESTIMATORS", "WITH_E", "split_law"]


def split_law(spec: str) -> tuple[str, str]:
    """(law, estimator) of a ``LAW+ESTIMATOR`` name (``"proposed+eso"``); a plain name gives "measured".

    Only a suffix that is an estimator's name splits, so a file path with a '+' stays whole.
    """
    law, sep, est = spec.rpartition("+")
    if sep and law and est in ESTIMATORS[1:]:
        return law, est
    return spec, "measured"
