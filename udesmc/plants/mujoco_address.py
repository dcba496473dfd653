"""MuJoCo's ``mj_step`` called by C address from the compiled loop: the one module that does it.

Why it exists: a compiled closed loop of one plant (``udesmc run``, a
Monte Carlo worker's batch) spends 6 us per physics step in ``mj_step`` and
must not leave machine code between two of them. MuJoCo's supported batched
stepper (:class:`mujoco.batch.Batch`) and ``mujoco.rollout`` are Python calls;
from Python each control period costs a few microseconds more, which halves the
speed of a single run (docs/assumptions.md [perf]). So the compiled kernels
below call the C function ``mj_step`` of the library the ``mujoco`` package
loaded, with each MjModel's and MjData's C address, and read and write qpos,
qvel, ctrl and qfrc_applied by address: the same function on the same data as
``mujoco.mj_step``, hence the same numbers.

What it relies on that MuJoCo does not document for Python, all here:

* the shared library's file in the package folder (``libmujoco*.so``,
  ``mujoco*.dll``, ``libmujoco*.dylib``) exporting ``mj_step``;
* ``MjModel._address`` and ``MjData._address``: the addresses of the C
  structs ``mjModel`` and ``mjData``;
* that the numpy arrays ``MjData.qpos`` etc. are views of the struct's own
  buffers, which never move while the MjData lives.

It is used only on the MuJoCo releases in :data:`VERIFIED_VERSIONS`
(:func:`supported`); on any other release the rig plant steps from Python
(:class:`mujoco.batch.Batch` or ``mujoco.mj_step``), which gives the same
numbers more slowly, and ``tests/test_mujoco_address.py`` fails with a
message that says what to verify before adding the release.

The compiled forms of :func:`get`, :func:`put` and :func:`c_call` (a load, a
store and an indirect call) are built through :func:`udesmc.jit.extension`,
which hands numba and llvmlite to :func:`_lower` when numba compiles them: this
module imports neither.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from typing import TYPE_CHECKING, NamedTuple

import mujoco
import numpy as np

from udesmc import jit

__all__ = [
    "VERIFIED_VERSIONS",
    "AddressState",
    "addresses",
    "advance",
    "c_call",
    "compiled_state",
    "get",
    "library_paths",
    "mj_step_address",
    "put",
    "python_state",
    "read",
    "supported",
    "version_problem",
]

#: MuJoCo releases on which the address scheme was verified (tests/test_mujoco_address.py and
#: tests/test_kernels.py: the compiled loop equals the Python loop to the bit)
VERIFIED_VERSIONS = ("4.2.0",)


def library_paths() -> list[str]:
    """Return the candidate files of MuJoCo's shared library: the package folder's, then the system's."""
    folder = os.path.dirname(mujoco.__file__)
    names = sorted(
        f
        for f in os.listdir(folder)
        if f.startswith(("libmujoco", "mujoco")) and (".so" in f or f.endswith((".dylib", ".dll")))
    )
    return [os.path.join(folder, f) for f in names] + list(filter(None, [ctypes.util.find_library("mujoco")]))


def mj_step_address() -> int | None:
    """Return the address of ``mj_step`` in the library the ``mujoco`` package loaded (None if not found)."""
    for path in library_paths():
        try:
            return ctypes.cast(ctypes.CDLL(path).mj_step, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
    return None


_MJ_STEP = mj_step_address()


def version_problem() -> str | None:
    """Say why the address scheme is not used with the installed MuJoCo (None when it is)."""
    if mujoco.__version__ not in VERIFIED_VERSIONS:
        return (
            f"MuJoCo {mujoco.__version__} is not one of the releases the mj_step-by-address scheme was verified on "
            f"({', '.join(VERIFIED_VERSIONS)}); verify that MjModel._address and MjData._address are the C "
            "structs' addresses, that the library in the package folder exports mj_step, and that "
            "tests/test_kernels.py passes, then add the release to udesmc.plants.mujoco_address.VERIFIED_VERSIONS"
        )
    if _MJ_STEP is None:
        return f"no MuJoCo library exporting mj_step among {library_paths()}"
    return None


def supported() -> bool:
    """Tell whether the compiled loop may call ``mj_step`` by address (a verified release, the library found)."""
    return version_problem() is None


# ----------------------------------------------------------------------------- primitives
def c_call(fptr: int, a: int, b: int) -> None:
    """Call the C function ``void f(void *, void *)`` at address ``fptr`` (ctypes here; a direct call compiled)."""
    fn = _CFUNCS.get(fptr)
    if fn is None:
        fn = _CFUNCS[fptr] = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(fptr)
    fn(int(a), int(b))


_CFUNCS: dict = {}


def get(views, i: int, k: int) -> float:
    """Read element k of array i of ``views``.

    ``views`` is a list of float64 arrays here; compiled, an int64 array of their data addresses
    (:func:`addresses`), read without a Python object per array.
    """
    return views[i][k]


def put(views, i: int, k: int, value: float) -> None:
    """Set element k of array i of ``views`` (see :func:`get`)."""
    views[i][k] = value


def addresses(arrays) -> np.ndarray:
    """Return the data addresses of C-contiguous float64 arrays, the compiled form of a list for :func:`get`."""
    for a in arrays:
        if a.dtype != np.float64 or not a.flags.c_contiguous:
            raise ValueError("mujoco_address.addresses takes C-contiguous float64 arrays")
    return np.array([a.ctypes.data for a in arrays], dtype=np.int64)


@jit.extension
def _lower(numba_api) -> None:
    """Register the compiled forms of :func:`c_call`, :func:`get` and :func:`put` (when numba first compiles)."""
    ir, types = numba_api.ir, numba_api.types
    intrinsic, overload = numba_api.intrinsic, numba_api.overload

    @intrinsic
    def _call_pointer(typingctx, fptr, a, b):
        sig = types.void(types.intp, types.intp, types.intp)

        def codegen(context, builder, signature, args):
            fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.IntType(64)])
            fn = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(fn, [args[1], args[2]])
            return context.get_dummy_value()

        return sig, codegen

    @intrinsic
    def _load(typingctx, addr):
        def codegen(context, builder, signature, args):
            return builder.load(builder.inttoptr(args[0], ir.DoubleType().as_pointer()))

        return types.float64(types.intp), codegen

    @intrinsic
    def _store(typingctx, addr, value):
        def codegen(context, builder, signature, args):
            builder.store(args[1], builder.inttoptr(args[0], ir.DoubleType().as_pointer()))
            return context.get_dummy_value()

        return types.void(types.intp, types.float64), codegen

    options = numba_api.jit_options
    overload(c_call, jit_options=options)(lambda fptr, a, b: lambda fptr, a, b: _call_pointer(fptr, a, b))
    overload(get, jit_options=options)(lambda views, i, k: lambda views, i, k: _load(views[i] + 8 * k))
    overload(put, jit_options=options)(
        lambda views, i, k, value: lambda views, i, k, value: _store(views[i] + 8 * k, float(value))
    )


# ----------------------------------------------------------------------------- the plant's kernels
@jit.kernel
def read(st, out):
    """Write the true state [theta, alpha, theta', alpha'] of every plant into ``out`` (N, 4)."""
    iq, iv = st.iq, st.iv
    for i in range(out.shape[0]):
        out[i, 0] = get(st.qpos, i, iq)
        out[i, 1] = get(st.qpos, i, iq + 1)
        out[i, 2] = get(st.qvel, i, iv)
        out[i, 3] = get(st.qvel, i, iv + 1)


@jit.kernel
def advance(st, voltage, disturbance):
    """Advance every plant one control period: ``disturbance.shape[1]`` calls of ``mj_step``.

    The voltage is held (MuJoCo clamps it to ctrlrange), the disturbance torque is on theta.
    """
    act, dof = st.act, st.dof
    for j in range(disturbance.shape[1]):
        for i in range(voltage.shape[0]):
            put(st.ctrl, i, act, voltage[i])
            put(st.qfrc, i, dof, disturbance[i, j] * st.tpv[i])
            c_call(st.fptr, st.models[i], st.datas[i])


if TYPE_CHECKING:

    class AddressState(NamedTuple):
        """The class ``jit.state`` makes below, spelled out for the type checker (same fields, same order)."""

        fptr: int
        models: np.ndarray
        datas: np.ndarray
        qpos: list[np.ndarray] | np.ndarray  # a list of arrays from Python, their addresses (N,) compiled
        qvel: list[np.ndarray] | np.ndarray
        ctrl: list[np.ndarray] | np.ndarray
        qfrc: list[np.ndarray] | np.ndarray
        iq: int
        iv: int
        act: int
        dof: int
        tpv: np.ndarray

else:
    #: kernel state of the rig stepped by address: mj_step's address, each plant's mjModel/mjData addresses and
    #: its qpos, qvel, ctrl, qfrc_applied (lists of arrays from Python, their addresses compiled), the theta/alpha
    #: offsets, the motor and theta dof, torque per volt
    AddressState = jit.state(
        "AddressState", "fptr models datas qpos qvel ctrl qfrc iq iv act dof tpv", read=read, advance=advance
    )


def python_state(models, datas, iq: int, iv: int, act: int, dof: int, torque_per_volt) -> AddressState | None:
    """Return the kernel state for :func:`read` and :func:`advance` run from Python, or None.

    Lists of the MjData arrays, ``mj_step`` by ctypes; None when the scheme is not :func:`supported`.
    """
    if not supported():
        return None
    assert _MJ_STEP is not None  # supported() holds only with mj_step found
    return AddressState(
        _MJ_STEP,
        np.array([m._address for m in models], dtype=np.int64),
        np.array([d._address for d in datas], dtype=np.int64),
        [d.qpos for d in datas],
        [d.qvel for d in datas],
        [d.ctrl for d in datas],
        [d.qfrc_applied for d in datas],
        int(iq),
        int(iv),
        int(act),
        int(dof),
        np.asarray(torque_per_volt, dtype=float),
    )


def compiled_state(state: AddressState) -> AddressState:
    """Return ``state`` with its arrays by address, for the compiled loop (the plant keeps the MjData alive)."""
    return state._replace(
        qpos=addresses(state.qpos), qvel=addresses(state.qvel), ctrl=addresses(state.ctrl), qfrc=addresses(state.qfrc)
    )
