"""Bring your own controller: a user's class through run, montecarlo and sweep, and its mistakes.

A failure means a user's class outside the package cannot be run by path, a bad spec or a bad
command is not one line with exit 2, or an exception in the user's code does not show its
traceback with exit 4.
"""

from __future__ import annotations

import json
import sys
import textwrap
import threading
import time
import types
from pathlib import Path

import numpy as np
import pytest

from udesmc import errors
from udesmc.cli import main
from udesmc.control import registry
from udesmc.control.guard import GuardedController
from udesmc.control.protocol import ControllerContext
from udesmc.control.registry import controller_class
from udesmc.scale import sweep as sw
from udesmc.testbed import config as cfgmod
from udesmc.testbed.scenario import run_scenarios

REPO = Path(__file__).resolve().parents[1]

PD = """
import numpy as np

class PD:
    def __init__(self, ctx):
        self.sample_time = ctx.sample_time
        self.reference = ctx.reference
        self.kp = float(ctx.options.get("kp", 4.74))
        self.signals = {}

    def reset(self):
        pass

    def step(self, t, y):
        e = self.reference(t) - y[:, 0]
        self.signals = {"error": e}
        return self.kp * e - 0.213 * y[:, 2] + 0.2 * y[:, 3]
"""

BROKEN = """
import numpy as np

class Base:
    def __init__(self, ctx):
        self.sample_time = ctx.sample_time
        self.batch = ctx.batch
        self.signals = {}
    def reset(self):
        pass
    def step(self, t, y):
        return np.zeros(self.batch)

class Shape(Base):
    def step(self, t, y):
        return np.zeros(self.batch + 1)

class NaN(Base):
    def step(self, t, y):
        return np.full(self.batch, np.nan) if t >= 0.01 else np.zeros(self.batch)

class Raises(Base):
    def step(self, t, y):
        if t >= 0.02:
            return helper(y)
        return np.zeros(self.batch)

class BadInit(Base):
    def __init__(self, ctx):
        raise KeyError("gain")

class NoStep:
    def __init__(self, ctx):
        pass
    def reset(self):
        pass

class BadSignal(Base):
    def step(self, t, y):
        self.signals = {"x": np.zeros((self.batch, 2))}
        return np.zeros(self.batch)

def helper(y):
    return 1.0 / 0.0
"""

SHORT = [
    "--set",
    "run.t_final=0.05",
    "--set",
    "controller.sample_time=0.001",
    "--set",
    "plant.timestep=0.001",
    "--set",
    "plant.engine=analytic",
]


@pytest.fixture
def plugin_dir(tmp_path):
    folder = tmp_path / "plugins"
    folder.mkdir()
    (folder / "pd.py").write_text(PD)
    (folder / "broken.py").write_text(BROKEN)
    return folder


def test_plugin_in_a_temporary_folder_runs_through_run_and_montecarlo(plugin_dir, tmp_path, monkeypatch):
    """`udesmc run --set controller.law=$TMP/pd.py:PD --set run.t_final=2` exits 0 with run.rrd and
    summary.json (which holds the step metrics); so does `udesmc montecarlo --controller $TMP/pd.py:PD
    --n 4 --set run.t_final=1` (the command line's own entry point, in this process)."""
    monkeypatch.chdir(tmp_path)
    spec = f"{plugin_dir / 'pd.py'}:PD"
    out = tmp_path / "run"
    assert main(["run", "--set", f"controller.law={spec}", "--set", "run.t_final=2", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["run.rrd", "summary.json"]
    m = json.loads((out / "summary.json").read_text())["metrics"]
    assert set(m["step"]) == {"rise_time_s", "settling_time_s", "overshoot", "peak_abs_alpha"}
    assert m["status"] == "stable" and m["step"]["rise_time_s"] > 0
    mc = tmp_path / "mc"
    assert main(["montecarlo", "--controller", spec, "--n", "4", "--set", "run.t_final=1", "--out", str(mc)]) == 0
    res = json.loads((mc / "montecarlo.json").read_text())
    assert list(res["controllers"]) == [spec] and res["controllers"][spec]["diverged"] == 0


def test_relative_plugin_path_is_found_from_the_working_directory(plugin_dir, capsys, monkeypatch):
    """A relative `file.py:Class` is resolved against the working directory; the example PD of the README
    runs from the repository root."""
    monkeypatch.chdir(plugin_dir.parent)
    assert main(["run", "--set", "controller.law=plugins/pd.py:PD", *SHORT, "--out", "r"]) == 0
    monkeypatch.chdir(REPO)
    cfg = cfgmod.apply_overrides(
        cfgmod.TestbedConfig(),
        [
            "controller.law=experiments/controllers/pd.py:PD",
            "plant.engine=analytic",
            "run.t_final=1.0",
            "controller.sample_time=0.001",
            "plant.timestep=0.001",
        ],
    )
    res = run_scenarios([cfg])
    y = res.trajectory.x[0, :, 0] + res.trajectory.x[0, :, 1]
    assert set(res.trajectory.signals) == {"error"} and np.abs(y).max() < 1.0 and 0.2 < y[-1] < 1.0


@pytest.mark.parametrize(
    "spec, needle",
    [
        ("{d}/broken.py:Missing", "has no class 'Missing'"),
        ("{d}/nothere.py:PD", "no file"),
        ("{d}/broken.py:NoStep", "has no step method"),
        ("no_such_module_xyz:Ctl", "no module 'no_such_module_xyz'"),
        ("{d}/broken.py:Shape", "returned shape (2,); allowed: (1,)"),
        ("{d}/broken.py:NaN", "returned nan for run 0"),
        ("{d}/broken.py:BadSignal", "signals['x']"),
    ],
)
def test_bad_plugin_spec_or_command_is_one_line_with_exit_2(plugin_dir, tmp_path, capsys, spec, needle):
    assert (
        main(["run", "--set", f"controller.law={spec.format(d=plugin_dir)}", *SHORT, "--out", str(tmp_path / "o")]) == 2
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err and err.startswith("udesmc: error: ")
    assert not (tmp_path / "o").exists()


def test_bad_command_message_names_the_controller_and_the_time(plugin_dir, tmp_path, capsys):
    spec = f"{plugin_dir}/broken.py:NaN"
    assert main(["run", "--set", f"controller.law={spec}", *SHORT, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert spec in err and "t = 0.01 s" in err


def test_exception_in_the_user_step_shows_its_traceback_and_exits_4(plugin_dir, tmp_path, capsys):
    """Exit 4, the user's file, line and exception on stderr, then one udesmc line saying where and when
    it happened; nothing written."""
    assert (
        main(["run", "--set", f"controller.law={plugin_dir}/broken.py:Raises", *SHORT, "--out", str(tmp_path / "o")])
        == 4
    )
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "broken.py" in err
    assert "return 1.0 / 0.0" in err and "ZeroDivisionError" in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("udesmc: error: controller") and "step at t = 0.02 s" in last
    assert not (tmp_path / "o").exists()


def test_exception_in_the_user_init_exits_4_with_its_traceback(plugin_dir, tmp_path, capsys):
    assert (
        main(["run", "--set", f"controller.law={plugin_dir}/broken.py:BadInit", *SHORT, "--out", str(tmp_path / "o")])
        == 4
    )
    err = capsys.readouterr().err
    assert 'raise KeyError("gain")' in err and "in __init__" in err.splitlines()[-1]


def test_exception_at_import_of_the_user_module_exits_4(tmp_path, capsys):
    (tmp_path / "bad.py").write_text("import math\nx = math.sqrt(-1)\nclass C: pass\n")
    assert main(["run", "--set", f"controller.law={tmp_path}/bad.py:C", *SHORT, "--out", str(tmp_path / "o")]) == 4
    err = capsys.readouterr().err
    assert "math.sqrt(-1)" in err and "ValueError" in err and "in import" in err.splitlines()[-1]


def test_non_finite_command_from_a_non_finite_measurement_is_divergence_not_the_controller():
    """The guard blames the plant (SimulationDiverged) when the measurement itself is not finite."""

    class Echo:
        def __init__(self, ctx):
            self.sample_time, self.signals = ctx.sample_time, {}

        def reset(self):
            pass

        def step(self, t, y):
            return y[:, 0] * 2

    ctx = ControllerContext(
        batch=1, sample_time=1e-3, nominal=None, A=np.zeros((4, 4)), B=np.zeros(4), reference=lambda t: np.zeros(1)
    )
    guard = GuardedController("x.py:Echo", Echo, ctx)
    with pytest.raises(errors.SimulationDiverged):
        guard.step(0.5, np.array([[np.inf, 0.0, 0.0, 0.0]]))
    with pytest.raises(errors.ControllerOutputError, match=r"t = 0.5 s"):
        with np.errstate(over="ignore"):
            guard.step(0.5, np.array([[1e308, 0.0, 0.0, 0.0]]))  # 2e308 overflows to inf from a finite y


def test_sweep_fields_set_a_plugin_law_and_its_options(plugin_dir, tmp_path):
    """`controller.law` (a path relative to the sweep file) and `controller.options.kp` are sweep fields;
    each point carries the absolute path, and the options reach the class (different kp, different runs)."""
    (plugin_dir / "s.toml").write_text(
        textwrap.dedent("""
        [sweep]
        set = ["run.t_final=0.2", "plant.engine=\\"analytic\\"", "controller.sample_time=0.001", "plant.timestep=0.001"]
        [fields]
        "controller.law" = ["pd.py:PD"]
        "controller.options.kp" = [2.0, 8.0]
    """)
    )
    base, points, _ = sw.load_sweep(plugin_dir / "s.toml")
    assert {p["controller.law"] for p in points} == {f"{plugin_dir / 'pd.py'}:PD"}
    cfgs = [sw.apply_point(base, p) for p in points]
    assert [c.controller.options["kp"] for c in cfgs] == [2.0, 8.0]
    r1, r2 = (sw.run_point(base, p) for p in points)
    assert r1["status"] == r2["status"] == "ok"
    assert r1["metrics"]["max_abs_control"] * 3.9 < r2["metrics"]["max_abs_control"]  # u(0) = kp r


def test_sweep_with_a_missing_plugin_class_is_one_line_before_any_work(plugin_dir, tmp_path, capsys):
    (plugin_dir / "s.toml").write_text('[fields]\n"controller.law" = ["pd.py:Nope"]\n')
    assert main(["sweep", str(plugin_dir / "s.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Nope" in err and not (tmp_path / "o").exists()


SLOW_IMPORT = """
import plugin_gate

class First:
    def reset(self):
        pass
    def step(self, t, y):
        return 0.0

plugin_gate.started.set()
plugin_gate.proceed.wait(timeout=plugin_gate.pause)

class Second(First):
    pass
"""


def test_a_thread_asking_for_a_plugin_file_another_thread_is_importing_gets_the_whole_module(tmp_path, monkeypatch):
    """Two threads of one process (a thread pool's, a Dask worker's two threads running two points of one sweep)
    load the same file: the second waits for the first's import instead of taking the half-run module, whose
    later classes do not exist yet ("pd.py has no class 'Raises'" from tests/scale/test_sweep.py, once). The
    first thread's import stops after class First until the second thread, asking for class Second, is seen
    waiting for the loader's lock (registry._LOAD_LOCK, observed) or has returned (a loader that does not wait:
    then it took the half-run module); the second gets Second."""
    gate = types.SimpleNamespace(started=threading.Event(), proceed=threading.Event(), pause=60.0)
    waiting = threading.Event()

    class ObservedLock:
        """The loader's re-entrant lock, which says when a thread has to wait for it."""

        def __init__(self):
            self._lock = threading.RLock()

        def __enter__(self):
            if not self._lock.acquire(blocking=False):
                waiting.set()
                self._lock.acquire()
            return self

        def __exit__(self, *exc):
            self._lock.release()

    monkeypatch.setattr(registry, "_LOAD_LOCK", ObservedLock())
    monkeypatch.setitem(sys.modules, "plugin_gate", gate)
    path = tmp_path / "slow_import.py"
    path.write_text(SLOW_IMPORT)
    first, second = {}, {}

    def load(into, name):
        try:
            into["cls"] = controller_class(f"{path}:{name}")
        except errors.ConfigError as exc:
            into["error"] = exc

    thread = threading.Thread(target=load, args=(first, "First"))
    thread.start()
    other = threading.Thread(target=load, args=(second, "Second"))
    try:
        assert gate.started.wait(timeout=60), "the first thread's import did not start"
        other.start()  # while the first thread's import is paused
        end = time.monotonic() + 60
        while not waiting.wait(0.01) and other.is_alive():
            assert time.monotonic() < end, "the second thread neither waited for the import nor returned"
    finally:
        gate.proceed.set()
        thread.join()
        if other.ident is not None:
            other.join()
    assert "error" not in second, second["error"]
    second = second["cls"]
    assert second.__name__ == "Second" and issubclass(second, first["cls"])
