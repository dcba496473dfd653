"""Imported by pytest before the test modules: the process settings of the commands first
(:mod:`udesmc.runtime`: OpenBLAS on one thread, numba's LLVM level), before numpy loads OpenBLAS.

The suite runs on every core with pytest-xdist (``-n auto --dist loadgroup`` in pyproject.toml;
``-n 0`` runs it in one process). Each test joins a group that one worker runs: the tests of one file
together, so that a module's fixtures are made once, and every test of the shared quick chatter study
(``tests/chatter/conftest.py``) in one group, so that the study runs once; the tests of the files in
``PER_TEST_GROUPS`` each in a group of its own. xdist hands out the groups in collection order
(``--no-loadscope-reorder``: its own order, by number of tests, left the longest files to the end, and one
worker idle while the other finished them), and the collection is sorted longest group first
(:data:`GROUP_SECONDS`), so that the short groups fill in at the end.

Markers (pyproject.toml): ``pytest -q`` leaves out ``slow`` (the claims that need a command's full run),
``notebook`` and ``compiled``; ``pytest -m claims`` runs every README claim, the slow full runs included;
``pytest -m compiled`` the tests of the compiled (numba) path, which `.ci/run` runs after the default run.

The compiled path. In a run whose mark expression leaves out ``compiled`` (the default ``pytest -q``), every
run of the session (and of the commands it starts as child processes) takes the numpy path: ``UDESMC_JIT=0``
unless the shell sets it. A run that selects other markers (``pytest -m claims``, whose slow full runs are the
commands as users run them, or ``pytest -m compiled``) keeps the commands' default, the compiled path. The two
paths give the same numbers (what the ``compiled`` tests show, counting the compiled body's calls), and on a
cold numba cache each compiled variant of the loop costs 20-40 CPU-s of compilation against the 10 % that it
saves the default run's simulations. A test marked ``compiled`` runs with the compiled path on
(``UDESMC_JIT=1``) and waits for another process's compilation rather than taking the numpy path meanwhile
(``UDESMC_JIT_WAIT=1``); it is skipped where numba is not installed.
"""

import importlib.util
import os

from udesmc import runtime

runtime.set_process_environment()  # before numpy is imported (import udesmc itself changes nothing)

import pytest  # noqa: E402

from udesmc import jit  # noqa: E402

#: the group of the tests that use the session's quick chatter study
QUICK_STUDY_GROUP = "quick_study"

#: files whose tests mostly wait on a process of their own (and share at most a cheap module fixture): one group
#: per test, so that xdist spreads them over the workers instead of running them one after the other
PER_TEST_GROUPS = ("tests/test_output_faults.py",)


def pytest_configure(config):
    """MuJoCo's log off in every test process; the default run's runs on the numpy path."""
    from udesmc.rig.builder import quiet_mujoco_log

    quiet_mujoco_log()  # as the commands do: no MUJOCO_LOG.TXT from the tests' own runs (and their forks)
    if "not compiled" in (config.option.markexpr or ""):  # the default run (addopts), or one that says so
        os.environ.setdefault(jit.ENV_SWITCH, "0")


@pytest.fixture(autouse=True)
def _compiled_path(request, monkeypatch):
    """A test marked ``compiled`` runs with the compiled path on and waits for a compilation in progress."""
    if request.node.get_closest_marker("compiled") is None:
        return
    if importlib.util.find_spec("numba") is None:
        pytest.skip("numba is not installed: there is no compiled path (the extra udesmc[fast])")
    monkeypatch.setenv(jit.ENV_SWITCH, "1")
    monkeypatch.setenv(jit.ENV_WAIT, "1")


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


#: seconds of one test worker per group, for the order in which xdist hands the groups out (longest first); a
#: scheduling hint only, which decides nothing about what runs. Per file, from `pytest -q --durations=0` on
#: 2026-12-20, third session (2 workers, 2 cores; the study in one worker process), the quick chatter study with
#: the tests that use it; a group not listed counts 0 and keeps its place in the collection after the listed ones.
GROUP_SECONDS = {
    QUICK_STUDY_GROUP: 60,
    "tests/test_identify.py": 17,
    "tests/test_claims_estimation.py": 15,
    "tests/test_output_faults.py": 15,
    "tests/test_section5.py": 14,
    "tests/test_cli_testbed.py": 11,
    "tests/interop/test_gym_vector.py": 10,
    "tests/interop/test_gym_env.py": 9,
    "tests/test_docs_site.py": 8,
    "tests/test_compare.py": 7,
    "tests/test_bad_input.py": 7,
    "tests/scale/test_sweep.py": 6,
    "tests/test_estimation.py": 6,
    "tests/scale/test_montecarlo.py": 5,
    "tests/model/test_validation.py": 5,
    "tests/scale/test_batched.py": 5,
    "tests/test_readme.py": 5,
    "tests/test_control.py": 4,
    "tests/test_plugins.py": 4,
    "tests/test_public_api.py": 4,
    "tests/chatter/test_chatter_fronts.py": 3,
    "tests/test_section5_scaling.py": 3,
    "tests/test_kernels.py": 3,
    "tests/interop/test_describing_function_crosscheck.py": 3,
}


def _file(item) -> str:
    return item.nodeid.split("::")[0]


def _group(item) -> str:
    return QUICK_STUDY_GROUP if "quick_study" in getattr(item, "fixturenames", ()) else _file(item)


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: -GROUP_SECONDS.get(_group(item), 0))  # stable: collection order within a weight
    for item in items:
        group = _group(item)
        item.add_marker(pytest.mark.xdist_group(item.nodeid if group in PER_TEST_GROUPS else group))
