"""Imported by pytest before the test modules: udesmc first, so that its OpenBLAS setting applies
before numpy loads OpenBLAS (udesmc/__init__.py).

The suite runs on every core with pytest-xdist (``-n auto --dist loadgroup`` in pyproject.toml;
``-n 0`` runs it in one process). Each test joins a group that one worker runs: the tests of one file
together, so that a module's fixtures are made once, and every test of the shared quick chatter study
(``tests/chatter/conftest.py``) in one group, so that the study runs once.

Order (xdist hands out the groups in this order): the quick chatter study first (the longest group),
then the files that never run the rig's compiled loop (the Sec. 5 plant, predictions, metrics,
docs), then the rest. On a cold numba cache the first worker's study compiles the loop (about 18 s,
``udesmc.jit.first_use``) while the other worker runs those files instead of waiting for it.
"""

import pytest

import udesmc  # noqa: F401

#: the group of the tests that use the session's quick chatter study
QUICK_STUDY_GROUP = "quick_study"
#: files whose tests do not run the compiled rig loop (only the order depends on this list)
WITHOUT_COMPILED_LOOP = (
    "tests/test_section5.py", "tests/test_section5_scaling.py", "tests/test_sat_readings.py",
    "tests/test_control.py", "tests/test_plant_linear.py", "tests/test_metrics.py",
    "tests/chatter/test_chatter_prediction.py", "tests/chatter/test_chatter_biased.py",
    "tests/chatter/test_chatter_cycle_rule.py", "tests/interop/test_describing_function_crosscheck.py",
    "tests/interop/test_state_space.py", "tests/test_docs_links.py",
)


def _file(item) -> str:
    return item.nodeid.split("::")[0]


def pytest_collection_modifyitems(config, items):
    def rank(item):
        if "quick_study" in getattr(item, "fixturenames", ()):
            return 0
        return 1 if _file(item) in WITHOUT_COMPILED_LOOP else 2

    items.sort(key=rank)  # stable: the collection order within each rank
    for item in items:
        uses_study = "quick_study" in getattr(item, "fixturenames", ())
        item.add_marker(pytest.mark.xdist_group(QUICK_STUDY_GROUP if uses_study else _file(item)))
