"""The compiled closed loop (numba) gives the numbers of the numpy path; without numba the loop falls back.

Every component's per-sample logic is one kernel function (:mod:`udesmc.jit`):
the components' methods run it with numpy, the compiled loop runs it compiled
(:mod:`udesmc.simulation.kernel`). A failure of an equality test means the two
disagree: a numpy construct that numba computes differently (a rounding, a
different BLAS call) or a kernel that the compiled path calls with other data
than the method does. Short runs (0.2 s, 2000 samples) of every law, option,
sensor option and delay; the tolerance is the 1e-12 of the brief, and the two
paths are in fact equal to the bit here.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from udesmc import jit
from udesmc.control.model_following import ModelFollowingController
from udesmc.control.smc import SAT_READINGS, ControllerConfig
from udesmc.plants import mujoco_address
from udesmc.simulation import kernel
from udesmc.simulation.loop import closed_loop
from udesmc.testbed.config import TestbedConfig as Config  # not "Test*": pytest would try to collect it
from udesmc.testbed.config import apply_overrides
from udesmc.testbed.scenario import build, run_scenarios

numba = pytest.importorskip("numba", reason="the compiled path needs the extra udesmc[fast]")

SHORT = ["run.t_final=0.2"]


TOL = 1e-12


def _samples(configs):
    cfg = configs[0]
    return int(round(cfg.run.t_final / cfg.controller.sample_time)) + 1


def _both(configs):
    """(numpy path, compiled path) of the configs; asserts that the compiled body ran every
    half-sample of the compiled run and none of the numpy run (its call counter)."""
    parts = build(configs)
    assert kernel.compiled_body(parts.plant, parts.sensors, parts.reference_model, parts.controller) is not None, (
        "the compiled path is not taken"
    )
    compiled0, python0 = kernel.runs()
    with jit.disabled():
        numpy_path = run_scenarios(configs).trajectory
    compiled1, python1 = kernel.runs()
    assert compiled1 == compiled0, "the numpy path ran the compiled body"
    assert python1 - python0 == 2 * _samples(configs), "the numpy path did not run the per-sample step"
    compiled_path = run_scenarios(configs).trajectory
    compiled2, python2 = kernel.runs()
    assert compiled2 - compiled1 == 2 * _samples(configs), "closed_loop did not run the compiled body"
    assert python2 == python1, "the compiled run took the numpy path for some samples"
    return numpy_path, compiled_path


CASES = {
    "proposed": [],
    "sat": ['controller.law="sat"'],
    "sign": ['controller.law="sign"'],
    "ude1": ['controller.law="ude1"'],
    "ude2": ['controller.law="ude2"'],
    "gate_sigma_reset": ['controller.gate_variable="sigma"', 'controller.integrator_policy="reset"'],
    "bumpless": ['controller.integrator_policy="bumpless"', "controller.eps=0.002"],
    "integrate_order2": ['controller.integrator_policy="integrate"', "controller.ude_order=2"],
    "encoder_noise": ["sensors.encoder_counts=4096", "sensors.noise_std_rad=1e-4"],
    "highpass_encoder": ['sensors.velocity="highpass"', "sensors.encoder_counts=4096"],
    "highpass_noise": ['sensors.velocity="highpass"', "sensors.noise_std_rad=1e-4"],
    "delay3": ["plant.computation_delay_samples=3"],
    "sign_delay_highpass": [
        'controller.law="sign"',
        "plant.computation_delay_samples=1",
        'sensors.velocity="highpass"',
    ],
    "substeps2": ["plant.timestep=5e-5"],
}


@pytest.mark.compiled
@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_compiled_loop_equals_the_numpy_path(case, assert_same_trajectory):
    a, b = _both([apply_overrides(Config(), SHORT + CASES[case])])
    assert_same_trajectory(a, b)


@pytest.mark.compiled
def test_compiled_loop_equals_the_numpy_path_for_a_batch_with_per_run_values(assert_same_trajectory):
    """Per-run k, tau and policy make one product matrix per element (the stacked product)."""
    base = apply_overrides(Config(), SHORT)
    cfgs = [
        apply_overrides(
            base,
            [
                f"controller.k={k}",
                f"controller.tau={tau}",
                f"controller.alpha={al}",
                f"plant.uncertainty.link_inertia={li}",
                f'controller.integrator_policy="{pol}"',
            ],
        )
        for k, tau, al, li, pol in [
            (5.0, 1e-3, 5.0, 1.4, "freeze"),
            (3.0, 2e-3, 2.0, 1.2, "reset"),
            (8.0, 5e-4, 5.0, 0.9, "bumpless"),
        ]
    ]
    assert build(cfgs).controller.engine.smc._M.shape[0] == 3
    assert_same_trajectory(*_both(cfgs))


@pytest.mark.compiled
@pytest.mark.parametrize("reading", SAT_READINGS)
def test_compiled_loop_equals_the_numpy_path_for_every_sat_reading(reading, assert_same_trajectory):
    cfg = apply_overrides(Config(), SHORT)
    parts = build([cfg])
    d = parts.design
    law = ControllerConfig(law="sat", sat_reading=reading, k=5.0, rho=5.0, eps=5e-3 * d.sb * d.sb, sample_time=1e-4)
    ctrl = ModelFollowingController(law, d.A, d.B, d.s, d.T, d.A_m, d.B_m, parts.reference_model.reference, batch=1)

    def run():
        return closed_loop(
            parts.plant,
            ctrl,
            cfg.run.t_final,
            sensors=parts.sensors,
            disturbance=parts.disturbance,
            reference_model=parts.reference_model,
        )

    assert kernel.compiled_body(parts.plant, parts.sensors, parts.reference_model, ctrl) is not None
    with jit.disabled():
        a = run()
    before = kernel.runs()[0]
    b = run()
    assert kernel.runs()[0] - before == 2 * _samples([cfg]), "closed_loop did not run the compiled body"
    assert_same_trajectory(a, b)


def test_a_component_without_kernel_takes_the_numpy_path():
    cfg = apply_overrides(Config(), SHORT)
    parts = build([cfg], stepping="rollout")  # mujoco.rollout is called from Python
    assert parts.plant.kernel() is None
    assert kernel.compiled_body(parts.plant, parts.sensors, parts.reference_model, parts.controller) is None
    parts.plant.close()
    rho_fn = ControllerConfig(law="sign", rho=lambda x, t: 5.0, sample_time=1e-4)
    d = build([cfg]).design
    ctrl = ModelFollowingController(rho_fn, d.A, d.B, d.s, d.T, d.A_m, d.B_m, lambda t: 0.5)
    assert ctrl.kernel() is None  # rho(x, t) is Python code


@pytest.mark.compiled
def test_the_loop_falls_back_to_the_numpy_path_when_numba_is_switched_off(monkeypatch, assert_same_trajectory):
    cfg = apply_overrides(Config(), SHORT)
    compiled = run_scenarios([cfg]).trajectory
    monkeypatch.setenv(jit.ENV_SWITCH, "0")
    assert not jit.available()
    parts = build([cfg])
    assert kernel.compiled_body(parts.plant, parts.sensors, parts.reference_model, parts.controller) is None
    before = kernel.runs()[0]
    assert_same_trajectory(compiled, run_scenarios([cfg]).trajectory)
    assert kernel.runs()[0] == before, "the compiled body ran with numba switched off"


def test_without_numba_installed_a_run_uses_the_numpy_path(tmp_path):
    """In a process where ``import numba`` fails, nothing imports it and the run gives the same numbers."""
    script = f"""
import sys, importlib.abc
class NoNumba(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "numba" or name.startswith("numba."):
            raise ImportError("no numba")
sys.meta_path.insert(0, NoNumba())
import importlib.util
importlib.util.find_spec = (lambda f: (lambda name, *a: None if name.startswith("numba") else f(name, *a)))(
    importlib.util.find_spec)
import numpy as np
from udesmc import jit
from udesmc.testbed.config import TestbedConfig, apply_overrides
from udesmc.testbed.scenario import run_scenarios
assert not jit.available()
traj = run_scenarios([apply_overrides(TestbedConfig(), {SHORT!r})]).trajectory
assert "numba" not in sys.modules
np.save({str(tmp_path / "u.npy")!r}, traj.u)
"""
    subprocess.run([sys.executable, "-c", script], check=True, env={**os.environ, jit.ENV_SWITCH: "1"})
    compiled = run_scenarios([apply_overrides(Config(), SHORT)]).trajectory
    np.testing.assert_allclose(np.load(tmp_path / "u.npy"), compiled.u, rtol=TOL, atol=1e-300)


@pytest.mark.compiled
def test_address_access_reads_and_writes_the_arrays_themselves():
    arrays = [np.arange(3.0), np.arange(3.0) + 10]
    addr = mujoco_address.addresses(arrays)

    def swap(views, out):
        out[0] = mujoco_address.get(views, 1, 2)
        mujoco_address.put(views, 0, 1, -1.0)

    out = np.zeros(1)
    swap(arrays, out)  # numpy: a list of arrays
    assert out[0] == 12.0 and arrays[0][1] == -1.0
    arrays[0][1] = 1.0
    out[0] = 0.0
    compiled = jit.compile(swap)
    compiled(addr, out)  # compiled: their addresses
    assert out[0] == 12.0 and arrays[0][1] == -1.0
    with pytest.raises(ValueError, match="C-contiguous float64"):
        mujoco_address.addresses([np.arange(6.0)[::2]])


def test_the_cache_folder_follows_the_kernel_sources_and_is_the_same_in_every_process(monkeypatch, tmp_path):
    """The cache folder is named after the source of every module with compiled code, found by its
    source rather than by what a process has imported: editing one recompiles, and a process that
    imports nothing but udesmc.jit computes the folder of this one (so they share one cache)."""
    monkeypatch.setenv(jit.ENV_CACHE, str(tmp_path))
    monkeypatch.setattr(
        jit, "_COMPILED", {fn: d for fn, d in jit._COMPILED.items() if fn.__module__.startswith("udesmc.")}
    )
    root = Path(jit.__file__).parent
    names = {p.relative_to(root).as_posix() for p in jit._kernel_sources()}
    assert {
        "jit.py",
        "sensors.py",
        "signals.py",
        "plants/mujoco_address.py",
        "control/smc_kernel.py",
        "simulation/kernel.py",
    } <= names
    before = jit.cache_dir()
    assert before.parent == tmp_path and before.name.startswith("numba-")
    other = subprocess.run(
        [sys.executable, "-c", "from udesmc import jit; print(jit.cache_dir())"],
        capture_output=True,
        text=True,
        timeout=60,
        env=dict(os.environ),
    )
    assert other.stdout.strip() == str(before), other.stderr
    fake = tmp_path / "k.py"
    fake.write_text("x = 1\n")
    monkeypatch.setitem(jit._state, "sources", [*jit._kernel_sources(), fake])
    first = jit.cache_dir()
    fake.write_text("x = 2\n")
    assert first != before and jit.cache_dir() != first


def test_first_use_waits_while_another_process_holds_the_compile_lock():
    """Processes started together on a cold cache compile one after the other: first_use takes an
    exclusive flock on the cache folder's .compile.lock, so it blocks while another holder has it."""
    import fcntl
    import threading
    import time

    from udesmc.control import smc_kernel

    jit.compile(smc_kernel._exp_each)  # sets the cache folder (compiles nothing until called)
    folder = jit._state.get("folder")
    if folder is None:
        pytest.skip("no writable cache folder: first_use takes no lock")
    entered = threading.Event()

    def enter():
        with jit.first_use():
            entered.set()

    lock = folder / ".compile.lock"
    if not Path("/proc/locks").is_file():
        pytest.skip("no /proc/locks: the thread's wait in flock cannot be observed")

    def waiting_in_flock() -> bool:  # /proc/locks lists a blocked request as "N: -> FLOCK ... MAJ:MIN:INODE ..."
        inode = os.stat(lock).st_ino
        rows = Path("/proc/locks").read_text().splitlines()
        return any("->" in row.split() and row.split()[-3].endswith(f":{inode}") for row in rows)

    with open(lock, "a") as other:  # a second open file description: another holder
        fcntl.flock(other, fcntl.LOCK_EX)
        worker = threading.Thread(target=enter)
        worker.start()
        deadline = time.monotonic() + 30  # polling for the thread's blocked flock request (the handshake)
        while not waiting_in_flock():
            assert worker.is_alive() and time.monotonic() < deadline, "the thread never waited for the lock"
            time.sleep(0.01)
        blocked = not entered.is_set()  # it waits in flock: it cannot have entered
        fcntl.flock(other, fcntl.LOCK_UN)
    worker.join(30)
    assert blocked and entered.is_set()


@pytest.mark.compiled
def test_a_first_run_takes_the_numpy_path_while_another_process_compiles(monkeypatch, assert_same_trajectory):
    """A process's first compiled run does not wait for another process's compilation: while the
    compile lock is held elsewhere, claim() gives None and the run takes the numpy path, with the
    numbers of the numpy path; once the lock is free, the compiled path is taken again."""
    import fcntl

    monkeypatch.delenv(jit.ENV_WAIT)
    monkeypatch.setitem(jit._state, "loaded", False)  # as in a fresh process
    configs = [apply_overrides(Config(), SHORT)]
    parts = build(configs)
    body = kernel.compiled_body(parts.plant, parts.sensors, parts.reference_model, parts.controller)
    assert body is not None
    folder = jit._state.get("folder")
    if folder is None:
        pytest.skip("no writable cache folder: no compile lock")
    with open(folder / ".compile.lock", "a") as other:
        fcntl.flock(other, fcntl.LOCK_EX)
        try:
            assert body.claim() is None
            before = kernel.runs()[0]
            meanwhile = run_scenarios(configs).trajectory
            assert kernel.runs()[0] == before, "the run waited for the lock and ran compiled"
        finally:
            fcntl.flock(other, fcntl.LOCK_UN)
    with jit.disabled():
        numpy_path = run_scenarios(configs).trajectory
    assert_same_trajectory(numpy_path, meanwhile)
    claimed = body.claim()
    assert claimed is body
    claimed._claim.close()


@pytest.mark.compiled
def test_the_surface_of_one_element_takes_numpys_dot_product_compiled_too():
    """numpy computes (1, n) @ (n,) as a BLAS dot product and (N, n) @ (n,) as a gemv, numba both as a gemv;
    they round differently in about half of random cases. smc_kernel.surface (sigma(0) of the modified
    surface) makes numpy's call in both, so the compiled value equals the numpy one for every batch size."""
    from udesmc.control import smc_kernel

    def surface(v, n, es, out):
        smc_kernel.surface(v, n, es, out)

    compiled = jit.compile(surface)
    rng = np.random.default_rng(5)
    for n in (1, 3):
        for _ in range(500):
            v, es = rng.normal(size=(n, 10)), rng.normal(size=9)
            want, got = np.zeros(n), np.zeros(n)
            smc_kernel.surface(v, 9, es, want)
            with warnings.catch_warnings():  # numba's note that (N, n)[:, :9] @ (9,) is not contiguous
                warnings.simplefilter("ignore")
                compiled(v, 9, es, got)
            assert np.array_equal(want, got), (n, want - got)


@pytest.mark.compiled
def test_a_kernel_state_holding_two_kernel_states_compiles_and_equals_the_numpy_path(tmp_path):
    """An estimator wrapping a law (the [deploy] design, tests/kernel_composite.py): the controller's kernel
    state is a namedtuple of the estimator's and the law's kernel states, its control kernel calls both.
    numba compiles the nested states, the compiled body runs every half-sample, and the numbers equal the
    Python path's. In a process of its own with its own cache folder: the compiled loop's cache index
    records the types it was compiled for, and a test's type must not enter the index udesmc loads. At LLVM's
    -O0 (NUMBA_OPT=0): its cache is the test's own, so it compiles on every cold cache (CI's), in 2/3 of
    -O1's CPU time (25 s against 37 s, measured side by side), and without fast-math every level keeps IEEE
    semantics: the same numbers (the claim compares the compiled run with the Python path's to the bit)."""
    script = Path(__file__).with_name("kernel_composite.py")
    cache = jit.cache_dir().parent / "tests-composite"
    env = {**os.environ, jit.ENV_CACHE: str(cache), jit.ENV_WAIT: "1", "NUMBA_OPT": "0"}
    out = tmp_path / "composite.npz"
    code = (
        f"import sys; sys.path.insert(0, {str(script.parent)!r}); "
        f"import kernel_composite; kernel_composite.main({str(out)!r})"
    )
    subprocess.run([sys.executable, "-c", code], check=True, env=env, timeout=600)
    got = np.load(out)
    assert int(got["compiled_runs"]) == 2 * 2001, "the compiled body did not run the whole run"
    for name in ("x", "u"):
        assert np.array_equal(got[f"{name}_python"], got[f"{name}_compiled"]), name
    assert np.abs(got["u_python"]).max() > 0
