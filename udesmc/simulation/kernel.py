"""The closed loop's one per-sample step, run by Python or compiled as one block (numba).

Sample k of every closed loop of the project is two kernels, in this order:

* :func:`observe`: read the true state x_k, measure it (y_k), advance the
  reference model (r_k, z_m,k);
* :func:`act`: the command u_k = control(t_k, y_k) and the controller's
  signals, then (but at the run's last sample) the command of ``d`` samples
  earlier from the delay ring, held over the control period while the plant
  advances with the disturbance at the instants it asks for.

:func:`run_block` runs them over a stretch of half-samples (observe of k is
half-sample 2k, act of k is 2k + 1) into the block buffers of
:class:`udesmc.simulation.core.LoopCore`: the numpy loop runs it as Python, the
compiled loop runs it compiled, and the Gymnasium envs run it one env step
(act of k, observe of k + 1) at a time. There is no second copy.

The parts enter as *role states* (:mod:`udesmc.jit`): the plant's ``read`` and
``advance``, the sensors' ``measure``, the reference model's ``model_step``
and the controller's ``control(st, t, y, decay, r, u_out, signals_out)``.
A component provides a kernel with ``kernel()`` (its kernel state, or None)
and ``kernel_inputs(times)`` (what its kernel needs from Python for a block:
sensor noise from its generator, reference values, the modified surface's
decay, computed with the same numpy calls as its Python method makes per
sample). A part without a kernel takes part through its methods
(:class:`PlantMethods`, :class:`SensorMethods`, :class:`ModelMethods`,
:class:`ControllerMethods`); such a run is not compiled. A controller's kernel
state may be a namedtuple that holds other kernel states (an estimator's and a
law's), whose ``control`` kernel calls theirs.
"""

from __future__ import annotations

import warnings

import numpy as np

from udesmc import jit
from udesmc.sensors import NoSensors

__all__ = ["CompiledBody", "NoModel", "advance", "control", "measure", "model_step", "read", "run_block"]

read = jit.role("read", 1)
advance = jit.role("advance", 2)
measure = jit.role("measure", 2)
model_step = jit.role("model_step", 3)
control = jit.role("control", 6)


@jit.kernel
def observe(plant, sensors, model, x, y, noise, mref, z, r):
    """Begin a sample: the true state into ``x``, the measurement into ``y``, the reference model's z_m and r."""
    read(plant, x)
    y[...] = measure(sensors, x, noise)
    model_step(model, mref, z, r)


@jit.kernel
def act(k, t, last, plant, ctrl, y, decay, cref, u, sig, pending, dq):
    """Finish sample k: u_k into ``u`` (signals into ``sig``), then the plant's control period.

    Unless ``last``, u_{k-d} from the ring ``pending`` (d + 1 rows) is held while the plant advances
    one period with the disturbance ``dq``.
    """
    control(ctrl, t, y, decay, cref, u, sig)
    if not last:
        ring = pending.shape[0]
        applied = u
        if ring > 1:
            pending[k % ring] = u
            applied = pending[(k + 1) % ring]
        advance(plant, applied, dq)


def run_block(
    s0,
    s1,
    kb,
    samples,
    h,
    plant,
    sensors,
    model,
    ctrl,
    xb,
    yb,
    ub,
    zb,
    rb,
    sb,
    pending,
    dq,
    noise,
    mref,
    decay,
    cref,
    n,
):
    """Half-samples s0 .. s1 - 1 (observe k = 2k, act k = 2k + 1) of the block whose first sample is kb.

    Buffers (row j = k - kb): xb, yb (B, N, n), ub, rb (B, N), zb (B, N, nm), sb (B, S, N), or from
    Python lists of their rows (a list's row costs a fraction of numpy's indexing); block inputs dq
    (B, N, Q), noise (B, draws, N, 2), mref, decay, cref (B, N); ``pending`` the delay ring.
    ``n[0]`` counts the half-samples run (the tests' proof of which body ran).
    """
    for s in range(s0, s1):
        k = s // 2
        j = k - kb
        if s % 2 == 0:
            observe(plant, sensors, model, xb[j], yb[j], noise[j], mref[j], zb[j], rb[j])
        else:
            act(k, k * h, k + 1 == samples, plant, ctrl, yb[j], decay[j], cref[j], ub[j], sb[j], pending, dq[j])
    n[0] += s1 - s0


# ----------------------------------------------------------------------------- parts without a kernel
def _plant_read(st, out):
    st.obj.state(out)


def _plant_advance(st, u, disturbance):
    st.obj.advance(u, disturbance)


def _sensors_measure(st, x, noise):
    return st.obj.measure(x)


def _model_step(st, t, z_out, r_out):
    model = st.obj
    z_out[:] = model.step(float(t[0]))
    r_out[:] = model.r


def _controller_control(st, t, y, decay, r, u_out, sig_out):
    obj = st.obj
    u_out[:] = obj.step(t, y)
    signals = obj.signals
    if st.names[0] is None:  # the first step: the names and types of the controller's signals
        st.names[0] = [(name, np.asarray(v).dtype == bool) for name, v in signals.items()]
        st.names[1] = {name: np.array(v, dtype=float) for name, v in signals.items()}
        return
    for i, (name, _) in enumerate(st.names[0]):
        sig_out[i] = signals[name]


#: a plant through its methods ``state`` and ``advance``
PlantMethods = jit.state("PlantMethods", "obj", read=_plant_read, advance=_plant_advance)
#: sensors through ``measure`` (which draws its own noise)
SensorMethods = jit.state("SensorMethods", "obj", measure=_sensors_measure)
#: a reference model through ``step(t)`` (its per-sample input is the sample time)
ModelMethods = jit.state("ModelMethods", "obj", model_step=_model_step)
#: a controller through ``step(t, y)`` and ``signals``; ``names`` [signal (name, is_bool) list, first values]
ControllerMethods = jit.state("ControllerMethods", "obj names", control=_controller_control)


@jit.kernel
def _no_model(st, r, z_out, r_out):
    pass


#: the kernel state of "no reference model"
NoModel = jit.state("NoModel", "none", model_step=_no_model)


@jit.kernel
def _hold(st, t, y, decay, r, u_out, sig_out):
    u_out[:] = st.u


#: a controller whose command is set from outside before each act (a Gymnasium env's action): ``u`` (N,)
Held = jit.state("Held", "u", control=_hold)

#: half-samples run by the compiled body, and by Python (tests assert which one ran)
COMPILED_RUNS = np.zeros(1, dtype=np.int64)
PYTHON_RUNS = np.zeros(1, dtype=np.int64)


def role_states(plant, sensors, reference_model, controller):
    """Return the role states of a run: (states for Python, states for the compiled body or None).

    Python: the plant through its ``python_kernel()`` state where it has one (the role state its
    methods ``state`` and ``advance`` run), else its methods; the others through their kernel where
    they have one.
    Compiled: every part's kernel state, or None when numba is off or missing or a part has none.
    """
    sens = _kernel_of(sensors)
    model = _kernel_of(reference_model)
    ctrl = _kernel_of(controller) if getattr(controller, "kernel_signals", None) is not None else None
    python = (
        _python_plant(plant),
        NoSensors(None) if sensors is None else sens if sens is not None else SensorMethods(sensors),
        NoModel(None) if reference_model is None else model if model is not None else ModelMethods(reference_model),
        ctrl if ctrl is not None else ControllerMethods(controller, [None, None]),
    )
    if not jit.available() or ctrl is None:
        return python, None
    if (sensors is not None and sens is None) or (reference_model is not None and model is None):
        return python, None
    plant_state = _kernel_of(plant)
    if plant_state is None:
        return python, None
    return python, (plant_state, *python[1:])


def compiled_body(plant, sensors, reference_model, controller):
    """Return the :class:`CompiledBody` of these parts, or None when their run takes the Python path."""
    states = role_states(plant, sensors, reference_model, controller)[1]
    return CompiledBody(states) if states is not None else None


def runs() -> tuple[int, int]:
    """Return the half-samples run so far in this process by the compiled body and by Python."""
    return int(COMPILED_RUNS[0]), int(PYTHON_RUNS[0])


def _python_plant(plant):
    state = _kernel_of(plant, "python_kernel")
    return state if state is not None else PlantMethods(plant)


def _kernel_of(part, method: str = "kernel"):
    kernel = getattr(part, method, None)
    return kernel() if callable(kernel) else None


class CompiledBody:
    """The compiled :func:`run_block` for one run's role states (made by :func:`role_states`)."""

    def __init__(self, states):
        self.states = states
        self.fn = jit.compile(run_block)
        self.warm = False
        self._claim = jit.WAIT  # claim() sets how the first call takes the compile lock

    def claim(self):
        """Return the body ready for its run, or None for the Python path.

        At a process's first compiled run the compile lock is taken now, and while another process
        compiles into the cache the run takes the Python path (the same numbers) instead of waiting
        for it (:func:`udesmc.jit.claim_first_use`).
        """
        self._claim = jit.claim_first_use()
        return self if self._claim is not None else None

    def run(self, *args):
        """:func:`run_block` compiled on ``args`` (its arguments with this body's states in their place)."""
        if self.warm:
            self.fn(*args)
            return
        claim, self._claim = self._claim, jit.WAIT
        try:
            with warnings.catch_warnings():  # numba's notes while it compiles (or loads) the block
                warnings.simplefilter("ignore")
                if claim is jit.WAIT:
                    with jit.first_use():
                        self.fn(*args)
                else:  # the lock taken in claim()
                    self.fn(*args)
        finally:
            if claim is not jit.WAIT:
                claim.close()
        jit.mark_loaded()
        self.warm = True
