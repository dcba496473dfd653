"""Imported by pytest before the test modules: udesmc first, so that its OpenBLAS setting applies
before numpy loads OpenBLAS (udesmc/__init__.py).

The suite runs on every core with pytest-xdist (``-n auto --dist loadgroup`` in pyproject.toml;
``-n 0`` runs it in one process). Each test joins a group that one worker runs: the tests of one file
together, so that a module's fixtures are made once, and every test of the shared quick chatter study
(``tests/chatter/conftest.py``) in one group, so that the study runs once.
"""

import pytest

import udesmc  # noqa: F401

#: the group of the tests that use the session's quick chatter study
QUICK_STUDY_GROUP = "quick_study"


def pytest_collection_modifyitems(config, items):
    for item in items:
        uses_study = "quick_study" in getattr(item, "fixturenames", ())
        item.add_marker(pytest.mark.xdist_group(QUICK_STUDY_GROUP if uses_study else item.nodeid.split("::")[0]))
