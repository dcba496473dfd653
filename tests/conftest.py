"""Imported by pytest before the test modules: the process settings of the commands first
(:mod:`udesmc.runtime`: OpenBLAS on one thread, numba's LLVM level), before numpy loads OpenBLAS.

The suite runs on every core with pytest-xdist (``-n auto --dist loadgroup`` in pyproject.toml;
``-n 0`` runs it in one process). Each test joins a group that one worker runs: the tests of one file
together, so that a module's fixtures are made once, and every test of the shared quick chatter study
(``tests/chatter/conftest.py``) in one group, so that the study runs once; the tests of the files in
``PER_TEST_GROUPS`` each in a group of its own.

``pytest -q`` leaves out the tests marked ``slow`` (pyproject.toml's addopts); ``pytest -m claims`` runs
every README claim, the slow full runs included.

A background process compiles (or loads) the compiled loop from the session's start
(``pytest_configure``); on a cold numba cache (about 18 s) the runs that start meanwhile take the
numpy path, with the same numbers (``udesmc.jit.claim_first_use``), except in the tests of the
compiled path, which wait for it.

Order (xdist hands out the groups in this order): the quick chatter study first (the longest group),
then the files that never run the rig's compiled loop (the Sec. 5 plant, predictions, metrics,
docs), then the rest.
"""

import subprocess
import sys

from udesmc import runtime

runtime.set_process_environment()  # before numpy is imported (import udesmc itself changes nothing)

import pytest  # noqa: E402

from udesmc import jit  # noqa: E402

#: the group of the tests that use the session's quick chatter study
QUICK_STUDY_GROUP = "quick_study"
#: files whose tests do not run the compiled rig loop (only the order depends on this list)
WITHOUT_COMPILED_LOOP = (
    "tests/test_section5.py",
    "tests/test_section5_scaling.py",
    "tests/test_sat_readings.py",
    "tests/test_control.py",
    "tests/test_plant_linear.py",
    "tests/test_metrics.py",
    "tests/chatter/test_chatter_prediction.py",
    "tests/chatter/test_chatter_biased.py",
    "tests/chatter/test_chatter_cycle_rule.py",
    "tests/interop/test_describing_function_crosscheck.py",
    "tests/interop/test_state_space.py",
    "tests/test_docs_links.py",
)


#: files whose tests share no fixture and mostly wait on a process of their own: one group per test, so that
#: xdist spreads them over the workers instead of running them one after the other
PER_TEST_GROUPS = ("tests/test_output_faults.py",)

#: the compiled loop's warm-up, started with the session (see pytest_configure)
_WARM_UP = (
    "from udesmc.scale.montecarlo import warm_up; from udesmc.testbed.config import TestbedConfig; "
    "warm_up(TestbedConfig())"
)
_warming: list = []


def pytest_configure(config):
    """MuJoCo's log off in every test process. In the session's main process (not in an xdist
    worker): compile or load the compiled loop in a background process from the start, so that
    on a cold cache its compilation runs while the workers start and run their first files."""
    from udesmc.rig.builder import quiet_mujoco_log

    quiet_mujoco_log()  # as the commands do: no MUJOCO_LOG.TXT from the tests' own runs (and their forks)
    if hasattr(config, "workerinput") or not jit.available():
        return
    _warming.append(
        subprocess.Popen([sys.executable, "-c", _WARM_UP], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    )


def pytest_unconfigure(config):
    for proc in _warming:
        try:
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    _warming.clear()


#: relative tolerance of two runs of one scenario that must agree: the compiled loop against the numpy path
TRAJECTORY_RTOL = 1e-12


def _assert_same_trajectory(a, b):
    """Trajectory ``b`` equals ``a`` within TRAJECTORY_RTOL: state, command, disturbance, every signal and extra."""
    import numpy as np

    for name in ("x", "u", "disturbance"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=TRAJECTORY_RTOL, atol=1e-300, err_msg=name)
    assert a.signals.keys() == b.signals.keys() and a.extra.keys() == b.extra.keys()
    for name in a.signals:
        np.testing.assert_allclose(b.signals[name], a.signals[name], rtol=TRAJECTORY_RTOL, atol=1e-300, err_msg=name)
    for name in a.extra:
        np.testing.assert_allclose(b.extra[name], a.extra[name], rtol=TRAJECTORY_RTOL, atol=1e-300, err_msg=name)


@pytest.fixture
def assert_same_trajectory():
    """The check that two trajectories of one scenario agree (:func:`_assert_same_trajectory`)."""
    return _assert_same_trajectory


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
        group = QUICK_STUDY_GROUP if uses_study else _file(item)
        item.add_marker(pytest.mark.xdist_group(item.nodeid if group in PER_TEST_GROUPS else group))
