"""One `udesmc chatter --quick --workers 1` run through the command line (:func:`udesmc.cli.main`), shared by the
chatter regression and claims tests (about 40-55 CPU-s): the study exactly as shipped (one worker: the same jobs
and numbers, without a pool's start-up beside the suite's own workers; the `--fronts` run of
test_udesmc_chatter_writes_the_study_map_and_fronts_and_with_fronts_only_the_fronts takes the default two workers
and must give this run's points), and the trade-off
fronts on one effect (sensor noise) for the four laws the README compares, so that the command runs end to end
at the cost of its study (the fronts of every effect: the slow full run in test_chatter_claims.py)."""

import copy
import json

import pytest

from udesmc.chatter import catalogue, plan
from udesmc.cli import main

#: the laws and the effect of the fronts in the shared run
FRONTS_LAWS = ("sat", "ude1", "ude2", "proposed")
FRONTS_EFFECT = "noise"


def quick_definition(fronts_laws=FRONTS_LAWS):
    """experiments/chatter.toml with the fronts cut to FRONTS_EFFECT and ``fronts_laws``; the study as shipped."""
    d = copy.deepcopy(catalogue.load_chatter_definition())
    d["fronts"]["effects"] = [FRONTS_EFFECT]
    d["fronts"]["knobs"] = {k: d["fronts"]["knobs"][k] for k in fronts_laws}
    return d


@pytest.fixture(scope="session")
def quick_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("chatter")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan, "load_chatter_definition", quick_definition)
        assert main(["chatter", "--quick", "--workers", "1", "--out", str(out)]) == 0
    result = json.loads((out / "chatter.json").read_text())
    return {
        "out": out,
        "paths": sorted(out.iterdir()),
        "json": result,
        "fronts": json.loads((out / "fronts.json").read_text()),
        "by": {(c["dynamics"], c["controller"]): c for c in result["cases"]},
    }


def _width_brackets_within(cases, tol):
    """Every case's scan: the widest width that still chatters >= (1 - tol) x the predicted critical width,
    the narrowest calm one above it <= (1 + tol) x; returns how many cases had a scan."""
    found = 0
    for c in cases:
        b = (c["prediction"] or {}).get("boundary_layer_removing_cycle")
        if not b:
            continue
        key = "phi" if "predicted_phi" in b else "eps"
        lo, hi = b[f"bisection_bracket_{key}"]
        pred = b[f"predicted_{key}"]
        assert lo is not None and hi is not None, c["dynamics"]
        assert (1 - tol) * pred <= lo < hi <= (1 + tol) * pred, c["dynamics"]
        found += 1
    return found


@pytest.fixture
def width_brackets_within():
    """The check of the layer-width scans (see _width_brackets_within)."""
    return _width_brackets_within


@pytest.fixture(scope="session")
def chatter_definition():
    """:func:`quick_definition`, for tests that run the command with other fronts laws."""
    return quick_definition
