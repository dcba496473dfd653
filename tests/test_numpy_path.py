"""The numpy path's cheaper spellings give the numbers of the plain expressions, bit for bit.

The per-sample kernels write their ufuncs into the state's buffers (``out=``), count the layer test
once (a batch of one read directly), skip branches that no element takes, and the Python loop steps
the MuJoCo rig through its engine's ``DataState`` (``mujoco.mj_step`` on views of each MjData) rather
than through the plant's methods. Each test compares one such path with the plain numpy expression of
the same law or with the path it replaces, with ``np.array_equal`` (no tolerance): a failure means
that the fast path changed a number.
"""

from __future__ import annotations

import numpy as np
import pytest

from udesmc.control import ControllerConfig, SlidingModeController
from udesmc.simulation import kernel
from udesmc.simulation.loop import closed_loop
from udesmc.testbed.config import TestbedConfig, apply_overrides
from udesmc.testbed.scenario import build

A = np.array([[0.0, 1.0], [-2.0, -3.0]])
B = np.array([0.0, 1.0])
S = np.array([4.0, 2.0])  # s b = 2: the products by s b are not products by one
RHO, EPS = 3.0, 0.5
#: states whose s x s b = 2 (4 x1 + 2 x2): inside the layer |.| <= EPS, outside, outside on the other side
INSIDE, OUTSIDE, OUTSIDE_NEG = [0.01, 0.02], [1.0, 0.5], [-0.7, -1.0]
BATCHES = {
    "one inside": [INSIDE],
    "one outside": [OUTSIDE],
    "all inside": [INSIDE, INSIDE, [0.0, 0.03]],
    "none inside": [OUTSIDE, OUTSIDE_NEG],
    "mixed": [INSIDE, OUTSIDE, OUTSIDE_NEG, [0.02, -0.01]],
}


def _steps(law: str, rows, **options):
    """Step a batch controller of ``law`` three times on the rows (each step moves them a little)."""
    x = np.array(rows, dtype=float)
    ctrl = SlidingModeController(ControllerConfig(law=law, rho=RHO, eps=EPS, **options), A, B, S, batch=len(x))
    for k in range(3):
        u = ctrl.step(k * 1e-3, x * (1.0 + 0.1 * k))
        yield ctrl, u


def _expected_switching(law, out, options):
    """u_n of the laws without a UDE, from the product ``out`` by the plain expressions of eq. (6)-(9)."""
    sb = float(S @ B)
    if law == "sign":
        return -RHO * np.sign(out[:, 1] * sb)
    z = out[:, 1] * sb / EPS
    sat = np.minimum(np.maximum(z, -1.0), 1.0)
    reading = options.get("sat_reading", "standard")
    if reading == "standard":
        return -RHO * sat
    if reading == "gain":
        return -(RHO / EPS) * sat
    return np.where(np.abs(z) <= 1.0, -RHO / EPS, -RHO * np.sign(z))


@pytest.mark.parametrize("batch", list(BATCHES))
@pytest.mark.parametrize(
    "law, options", [("sign", {}), ("sat", {}), ("sat", {"sat_reading": "gain"}), ("sat", {"sat_reading": "constant"})]
)
def test_the_switching_laws_command_is_the_plain_expression_of_its_product(law, options, batch):
    """u = u_eq + u_n with u_n the law's printed expression of sigma s b, and the signals the product's columns."""
    for ctrl, u in _steps(law, BATCHES[batch], **options):
        out, sig = ctrl.out, ctrl.signals
        u_n = _expected_switching(law, out, options)
        assert np.array_equal(sig["u_n"], u_n), (law, options, batch)
        assert np.array_equal(u, out[:, 2] + u_n)
        for col, name in enumerate(("sigma", "sigma_star", "u_eq")):
            assert np.array_equal(sig[name], out[:, col]), name
        inside = np.zeros(len(u), dtype=bool) if law == "sign" else np.abs(out[:, 1] * float(S @ B) / EPS) <= 1.0
        assert np.array_equal(sig["branch"], ~inside)


@pytest.mark.parametrize("batch", list(BATCHES))
@pytest.mark.parametrize("policy", ["integrate", "freeze", "reset", "bumpless"])
def test_the_proposed_laws_command_is_eq_32_of_its_product_in_every_branch(batch, policy):
    """Inside |sigma* s b| <= eps u_n = -e_hat (the UDE), outside -rho sgn(sigma* s b) (eq. 32), element by element.

    The batches cover every path of the step: one element (read directly), all inside, none inside
    and a mix, under every integrator policy (the restarts at the layer's edge included).
    """
    sb = float(S @ B)
    counts = set()
    for ctrl, u in _steps("proposed", BATCHES[batch], integrator_policy=policy):
        out, sig = ctrl.out, ctrl.signals
        gsb = out[:, 1] * sb
        inside = np.abs(gsb) <= EPS
        u_n = np.where(inside, -out[:, 3], -RHO * np.sign(gsb))
        assert np.array_equal(sig["u_n"], u_n), (batch, policy)
        assert np.array_equal(u, out[:, 2] + u_n)
        assert np.array_equal(sig["e_hat"], out[:, 3])
        assert np.array_equal(sig["branch"], ~inside)
        counts.add("all" if inside.all() else "none" if not inside.any() else "some")
    # the first step is inside everywhere (sigma* = 0 on the modified surface); the later ones take the batch's path
    assert counts == {"all", {"one outside": "none", "none inside": "none", "mixed": "some"}.get(batch, "all")}


def test_the_proposed_laws_integrators_hold_outside_the_layer_under_the_freeze_policy():
    """Under "freeze" an element outside the layer keeps its integrator state; one inside takes xi_next."""
    rows = np.array(BATCHES["mixed"])
    config = ControllerConfig(law="proposed", rho=RHO, eps=EPS, integrator_policy="freeze")
    ctrl = SlidingModeController(config, A, B, S, batch=len(rows))
    ctrl.step(0.0, rows)  # sigma* = 0 at the first step (the modified surface): every element inside
    for k in range(1, 4):
        before = ctrl.xi.copy()
        ctrl.step(k * 1e-3, rows * (1.0 + 0.1 * k))
        inside = ctrl.signals["branch"] == 0.0
        assert inside.any() and not inside.all(), "the batch must be mixed for this test"
        assert np.array_equal(ctrl.xi[~inside], before[~inside])
        assert np.array_equal(ctrl.xi[inside], ctrl.out[inside, 4 : 4 + ctrl.order])
        assert not np.array_equal(ctrl.xi[inside], before[inside])


class _MethodsOnly:
    """A MujocoRig seen through its methods alone (no ``python_kernel``): the loop takes PlantMethods."""

    def __init__(self, rig):
        self._rig = rig

    def __getattr__(self, name):
        if name in ("python_kernel", "kernel"):
            raise AttributeError(name)
        return getattr(self._rig, name)


@pytest.mark.parametrize("overrides", [[], ["plant.timestep=2e-5"]])
def test_the_python_loop_steps_the_rig_through_its_data_state_with_the_numbers_of_its_methods(overrides):
    """The Python loop through the loop engine's DataState equals the loop through state() and advance().

    Two plants of different parameters; one and five physics steps per control period.
    """
    cfg = apply_overrides(TestbedConfig(), ["run.t_final=0.05", *overrides])
    configs = [cfg, apply_overrides(cfg, ["plant.uncertainty.link_inertia=1.2"])]

    def run(wrap):
        parts = build(configs, stepping="loop")
        plant = wrap(parts.plant)
        states = kernel.role_states(plant, parts.sensors, parts.reference_model, parts.controller)[0]
        traj = closed_loop(
            plant,
            parts.controller,
            cfg.run.t_final,
            sensors=parts.sensors,
            disturbance=parts.disturbance,
            reference_model=parts.reference_model,
        )
        return type(states[0]).__name__, traj

    fast_name, fast = run(lambda rig: rig)
    slow_name, slow = run(_MethodsOnly)
    assert (fast_name, slow_name) == ("DataState", "PlantMethods")
    assert np.array_equal(fast.x, slow.x) and np.array_equal(fast.u, slow.u)
    assert fast.signals.keys() == slow.signals.keys()
    for name in fast.signals:
        assert np.array_equal(fast.signals[name], slow.signals[name]), name
