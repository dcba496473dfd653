"""The compiled loop's mj_step by C address: verified MuJoCo releases only, and in one module.

MuJoCo documents neither ``MjModel._address`` / ``MjData._address`` nor the library's file in the
package folder; udesmc.plants.mujoco_address relies on them, on the releases it was verified on. A
failure of the first test means the installed MuJoCo is not one of them: its message says what to
verify before adding it. Meanwhile every run takes MuJoCo's supported stepping (the same numbers).
"""

from __future__ import annotations

import ast
from pathlib import Path

import mujoco
import numpy as np

import udesmc
from udesmc.plants import mujoco_address
from udesmc.plants.rig import MujocoRig, loop_compiles
from udesmc.testbed.config import TestbedConfig, apply_overrides
from udesmc.testbed.scenario import model_options, run_scenarios, true_parameters


def test_the_installed_mujoco_is_a_release_the_address_scheme_was_verified_on():
    problem = mujoco_address.version_problem()
    assert problem is None, problem


def test_on_an_unknown_mujoco_release_the_loop_steps_from_python_with_the_same_numbers(monkeypatch):
    cfg = TestbedConfig()
    short = apply_overrides(cfg, ["run.t_final=0.05"])
    by_address = run_scenarios([short]).trajectory
    monkeypatch.setattr(mujoco, "__version__", "99.0.0")
    problem = mujoco_address.version_problem()
    assert "MuJoCo 99.0.0 is not one of the releases the mj_step-by-address scheme was verified on" in problem
    assert "VERIFIED_VERSIONS" in problem
    assert not mujoco_address.supported() and not loop_compiles()
    plant = MujocoRig([true_parameters(cfg)], model_options(cfg), stepping="loop")
    assert plant.kernel() is None  # no address kernel: the run takes the Python path
    from_python = run_scenarios([short]).trajectory
    assert np.array_equal(by_address.x, from_python.x) and np.array_equal(by_address.u, from_python.u)


def test_only_the_address_module_touches_mujocos_c_structs_by_address():
    """``_address`` and the C library's ``mj_step`` (rather than ``mujoco.mj_step``) appear in
    udesmc.plants.mujoco_address alone."""
    root = Path(udesmc.__file__).parent
    users = set()
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Attribute):
                continue
            library_step = node.attr == "mj_step" and not (
                isinstance(node.value, ast.Name) and node.value.id == "mujoco"
            )
            if node.attr == "_address" or library_step:
                users.add(path.relative_to(root).as_posix())
    assert users == {"plants/mujoco_address.py"}, users


def test_the_address_kernels_read_and_step_the_plants_mujoco_steps():
    """The address kernels run from Python (ctypes) give mujoco.mj_step's state."""
    cfg = TestbedConfig()
    plant = MujocoRig([true_parameters(cfg)] * 2, model_options(cfg), stepping="loop")
    data = [mujoco.MjData(m) for m in plant.models]
    assert plant.engine.address is not None
    lay = plant.engine.layout
    plant.reset([0.1, -0.05, 0.0, 0.0])
    for m, d in zip(plant.models, data, strict=True):
        d.qpos[lay.iq : lay.iq + 2] = [0.1, -0.05]
        mujoco.mj_forward(m, d)
    for _ in range(5):
        mujoco_address.advance(plant.engine.address, np.array([1.0, -2.0]), np.full((2, 1), 0.5))
        for m, d, u, tpv in zip(plant.models, data, (1.0, -2.0), lay.tpv, strict=True):
            d.ctrl[lay.act] = u
            d.qfrc_applied[lay.dof] = 0.5 * tpv
            mujoco.mj_step(m, d)
    x = np.zeros((2, 4))
    mujoco_address.read(plant.engine.address, x)
    assert np.array_equal(x[:, :2], np.array([d.qpos[lay.iq : lay.iq + 2] for d in data]))
    assert np.array_equal(x[:, 2:], np.array([d.qvel[lay.iv : lay.iv + 2] for d in data]))
