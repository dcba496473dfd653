"""The ``LAW+ESTIMATOR`` rows of ``udesmc compare``: the runs, their predictions and the ablation.

A row name is ``LAW+ESTIMATOR`` (:func:`udesmc.estimation.split_law`): a built-in law or a plugin spec,
then ``eso``, ``kalman`` or ``levant``. Each row runs on the ``[estimators]`` scenarios of
``experiments/compare.toml`` (the paper scenario, the rig's chain at 1 kHz and 500 Hz, and the 1 kHz chain
with the 50 Hz filter) with the estimator at its defaults; the ``[estimators.ablation]`` variants change how
e_hat and the UDE combine and the disturbance model. Every run carries the linear check's prediction
(:func:`udesmc.compare.estimator_check.predict_row`) and whether it agrees with the simulated status.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from udesmc import errors, metrics
from udesmc.control.registry import BUILTIN, controller_class, resolve_path
from udesmc.estimation import ESTIMATORS, split_law
from udesmc.testbed import config as cfgmod

__all__ = ["estimator_items", "estimator_results", "estimator_rows", "estimator_sets", "row_config"]


def estimator_rows(d: dict, controllers=()) -> tuple[dict[str, tuple[str, str]], list[str]]:
    """Return the rows and the other specs.

    Rows: name -> (law to run, estimator) for the definition's rows and the ``LAW+ESTIMATOR`` specs among
    ``controllers``; the other specs (plugins without an estimator) in order.
    """
    rows: dict[str, tuple[str, str]] = {}
    rest = []
    for spec in [*d.get("estimators", {}).get("rows", []), *controllers]:
        law, est = split_law(spec) if isinstance(spec, str) else (spec, "measured")
        if est == "measured":
            if spec in d.get("estimators", {}).get("rows", []):
                raise errors.ConfigError(
                    f"estimators.rows: {spec!r} is not allowed; allowed: LAW+ESTIMATOR, ESTIMATOR one of "
                    + ", ".join(ESTIMATORS[1:])
                )
            rest.append(spec)
            continue
        if law not in BUILTIN:
            if ":" not in law:
                raise errors.ConfigError(
                    f"--controller = {spec!r} is not allowed; allowed: LAW+ESTIMATOR with LAW one of "
                    + ", ".join(BUILTIN)
                    + ", 'package.module:Class' or 'path/to/file.py:Class'"
                )
            law = resolve_path(law)
            controller_class(law)
        rows[spec] = (law, est)
    return rows, rest


def estimator_sets(d: dict, scenario: str) -> list[str]:
    """Return the overrides of an estimator scenario (a ``[scenarios]`` or ``[estimators.extra_scenarios]`` entry)."""
    if scenario in d["scenarios"]:
        return list(d["scenarios"][scenario]["set"])
    extra = d.get("estimators", {}).get("extra_scenarios", {})
    if scenario not in extra:
        raise errors.ConfigError(
            f"estimators.scenarios: {scenario!r} is not allowed; allowed: " + ", ".join([*d["scenarios"], *extra])
        )
    return list(extra[scenario]["set"])


#: one run of ``udesmc compare``: (key, config, status rule, whether the law follows the reference model)
RunItem = tuple[tuple[str, ...], cfgmod.TestbedConfig, metrics.StatusRule, bool]


def row_config(d: dict, scenario: str, law: str, est: str, quick: bool, extra=(), base=None) -> cfgmod.TestbedConfig:
    """Return the config of ``law`` behind ``est`` on an estimator scenario of ``d`` over ``base``.

    The quick overrides come first; ``base`` is the user's base config (``compare --config``), by default
    the Sec. 6 defaults.
    """
    sets = [*(d["quick"]["set"] if quick else []), *estimator_sets(d, scenario), *extra]
    config = cfgmod.apply_overrides(base or cfgmod.TestbedConfig(), sets)
    ctl = config.controller
    return dataclasses.replace(config, controller=dataclasses.replace(ctl, law=law, estimator=est))


def estimator_items(d: dict, rows: dict, quick: bool, rule, base=None) -> list[RunItem]:
    """Return the runs (key, config, rule, follows) of every row on every scenario and of the ablation over ``base``."""
    est = d.get("estimators", {})
    items: list[RunItem] = []
    for name, (law, e) in rows.items():
        follows = bool(getattr(controller_class(law), "follows_reference_model", False))
        for scenario in est.get("scenarios", []):
            cfg = row_config(d, scenario, law, e, quick, base=base)
            items.append((("estimators", name, scenario), cfg, rule, follows))
    ab = est.get("ablation", {})
    for name in ab.get("rows", []):
        law, e = split_law(name)
        if e == "measured":
            raise errors.ConfigError(f"estimators.ablation.rows: {name!r} is not allowed; allowed: LAW+ESTIMATOR")
        follows = bool(getattr(controller_class(law), "follows_reference_model", False))
        for variant, sets in ab.get("variants", {}).items():
            for scenario in ab.get("scenarios", []):
                cfg = row_config(d, scenario, law, e, quick, sets, base)
                items.append((("estimator_ablation", name, variant, scenario), cfg, rule, follows))
    return items


def estimator_results(d: dict, rows: dict, done) -> dict:
    """Return the ``estimators`` part of compare.json (rows, runs, ablation, agreement) from the finished runs."""
    est = d.get("estimators", {})
    extra = est.get("extra_scenarios", {})
    out: dict[str, Any] = {
        "scenarios": {
            s: (
                {"set": d["scenarios"][s]["set"], "source": d["scenarios"][s]["source"]}
                if s in d["scenarios"]
                else extra[s]
            )
            for s in est.get("scenarios", [])
        },
        "rows": {name: {"law": law, "estimator": e} for name, (law, e) in rows.items()},
        "runs": {name: {} for name in rows},
        "ablation": {"variants": est.get("ablation", {}).get("variants", {}), "runs": {}},
    }
    agree, total = 0, 0
    for key, entry, _ in done:
        if key[0] == "estimators":
            out["runs"][key[1]][key[2]] = entry
        elif key[0] == "estimator_ablation":
            out["ablation"]["runs"].setdefault(key[1], {}).setdefault(key[2], {})[key[3]] = entry
        else:
            continue
        if entry.get("agrees") is not None:
            total += 1
            agree += bool(entry["agrees"])
    out["linear_check_agreement"] = {"agree": agree, "runs": total}
    return out
