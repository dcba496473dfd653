"""Optional compilation of the closed loop's per-sample kernels with numba (the extra ``udesmc[fast]``).

A *kernel* is a plain function of numpy arrays, written once with the part of
numpy that numba compiles too (elementwise arithmetic, ``np.sign``,
``np.minimum``, ``np.where``, comparisons, slicing, 2-D ``@``). Its data come
in a *kernel state*: a namedtuple of arrays and numbers made by :func:`state`,
which the component (plant, sensors, reference model, controller) owns and
updates in place. The component's own methods call the kernel, so the kernel
*is* the numpy path; when numba is installed, :func:`compile` turns a block
function that calls the kernels (:mod:`udesmc.simulation.kernel`) into machine
code, kernels included. Each kernel state class names the kernel of each
*role* (``read``, ``advance``, ``measure``, ...) it provides
(:func:`state`); the compiled block calls a role through :func:`role`, which
numba resolves at compile time from the state's class.

Nothing here imports numba before the compiled path is first used
(:func:`compile`); ``UDESMC_JIT=0`` in the environment (or :func:`disabled`)
keeps every run on the numpy path. Compiled code is cached on disk
(``cache=True``) in :func:`cache_dir`, a folder named after a hash of numba's
version, its optimisation level and the source of every module of the package
with compiled code, so a changed kernel in any module is recompiled (numba
itself checks only the file of the compiled function). One process at a time
compiles into it (:func:`first_use`); a process's first run does not wait for
another's compilation but takes the numpy path (:func:`claim_first_use`).
"""

from __future__ import annotations

import collections
import contextlib
import hashlib
import importlib.util
import os
import sys
import threading
import types as types_module
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

if TYPE_CHECKING:  # numba's own stubs: the options its decorators take (a type, not a runtime name)
    from numba.core.decorators import _JITOptions

__all__ = [
    "ENV_CACHE",
    "ENV_SWITCH",
    "ENV_WAIT",
    "JIT_OPTIONS",
    "OPT_LEVEL",
    "WAIT",
    "available",
    "cache_dir",
    "claim_first_use",
    "compile",
    "disabled",
    "extension",
    "first_use",
    "kernel",
    "mark_loaded",
    "role",
    "state",
]

#: environment switch: "0" keeps every run on the numpy path
ENV_SWITCH = "UDESMC_JIT"
#: environment override of the cache folder's parent
ENV_CACHE = "UDESMC_CACHE_DIR"
#: options of every compiled function: IEEE division (x / 0 = inf, as numpy), no bounds checks
JIT_OPTIONS: _JITOptions = {"error_model": "numpy"}

_KERNELS: list = []  # functions marked with @kernel
_COMPILED_FORMS: dict = {}  # function -> its implementation for numba (when numpy's form does not compile)
_ROLE_TABLES: dict = {}  # role -> {state class: kernel} (what the role's Python stub and numba typer look up)
_STUBS: dict = {}  # role -> dispatch stub
_COMPILED: dict = {}  # function -> numba dispatcher
_LOCK = threading.RLock()


class _JitState(TypedDict, total=False):
    """The module's process-wide state (keys other than ``built`` and ``off`` appear when first set)."""

    built: bool  # every kernel, role and extension registered with numba (:func:`_build`)
    off: int  # depth of :func:`disabled` blocks
    sources: list[Path]  # the package's modules with compiled code (:func:`_kernel_sources`)
    folder: Path  # the writable cache folder of the compiled kernels (:func:`compile`)
    loaded: bool  # this process has run compiled code (:func:`mark_loaded`)


_state: _JitState = {"built": False, "off": 0}


def kernel(fn=None, *, compiled=None):
    """Mark ``fn`` as a kernel: numba compiles it where a compiled function calls it.

    ``compiled``: a second implementation for numba, for a primitive whose best
    numpy form numba does not compile (a stacked matrix product); it must give
    the same numbers (the tests compare both).
    """

    def mark(f):
        _KERNELS.append(f)
        if compiled is not None:
            _COMPILED_FORMS[f] = compiled
        return f

    return mark(fn) if fn is not None else mark


def state(name: str, fields: str, **roles):
    """Return a namedtuple class for a kernel state, with the kernel of each role it provides."""
    # a class made at run time from its caller's name and fields: mypy types only literal namedtuples
    module = sys._getframe(1).f_globals.get("__name__")
    cls = collections.namedtuple(name, fields, module=module)  # type: ignore[misc]
    for role_name, fn in roles.items():
        _ROLE_TABLES.setdefault(role_name, {})[cls] = fn
    return cls


def role(name: str, nargs: int):
    """Return the function a compiled block calls for role ``name``.

    ``stub(state, a0, .., a{nargs-1})`` runs the kernel that ``type(state)`` names for the role.
    """
    if name not in _STUBS:
        args = ", ".join(f"a{i}" for i in range(nargs))
        # the namespace of exec (the stub is defined into it): the role's own table, one lookup per call
        ns: dict[str, Any] = {"_TABLE": _ROLE_TABLES.setdefault(name, {})}
        exec(f"def role_{name}(st, {args}):\n    return _TABLE[type(st)](st, {args})\n", ns)
        stub = ns[f"role_{name}"]
        stub.nargs = nargs
        _STUBS[name] = stub
    return _STUBS[name]


def extension(builder):
    """Register ``builder(numba_api)``, called once when numba first compiles (:func:`compile`).

    ``numba_api`` holds ``numba.types``, ``numba.extending.intrinsic`` and ``overload``, llvmlite's ``ir``
    and :data:`JIT_OPTIONS` (``jit_options``): compiled forms that need numba's own API (an intrinsic),
    made by a module that does not import numba.
    """
    _EXTENSIONS.append(builder)
    return builder


_EXTENSIONS: list = []


def available() -> bool:
    """Return True when numba is importable and the compiled path is not switched off."""
    if _state["off"] or os.environ.get(ENV_SWITCH, "1") == "0":
        return False
    return importlib.util.find_spec("numba") is not None


@contextlib.contextmanager
def disabled():
    """Within this block every run takes the numpy path (as without numba)."""
    with _LOCK:
        _state["off"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _state["off"] -= 1


#: LLVM optimisation level of the compiled loop unless ``NUMBA_OPT`` is set (``udesmc/__init__.py``
#: sets the default, so that it holds wherever udesmc is imported before numba): -O1 compiles the
#: rig's block in about 18 s against 23-25 s at numba's default -O3, and runs it as fast (its time is
#: in mj_step); without fast-math every level keeps IEEE semantics, so the numbers are the same
OPT_LEVEL = "1"
#: what marks a module of the package that holds compiled code (its source joins the cache hash)
_KERNEL_MARKS = ("jit.kernel", "jit.state(", "jit.compile(", "jit.role(")


def _numba():
    """Import numba with ``NUMBA_OPT`` defaulting to :data:`OPT_LEVEL` and return the module.

    numba reads ``NUMBA_OPT`` on import; when numba is already imported, its own setting stays, and the
    cache hash records it.
    """
    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_OPT", OPT_LEVEL)
    import numba

    return numba


def _kernel_sources(fn=None) -> list[Path]:
    """Return the files whose source names the cache folder.

    The package's modules that hold compiled code, this one included, found by their source (the same
    list in every process, whatever it has imported), plus the files of kernels defined elsewhere (a
    test's) and the file of ``fn``, the function to compile, when it is defined elsewhere. The files of
    other compiled functions do not enter: a compiled function calls kernels, never another compiled
    function, so they do not change its code, and with them a test's function would land in a folder
    that depends on what the process compiled before (compiled again in every test session).
    """
    if "sources" not in _state:
        root = Path(__file__).parent
        _state["sources"] = [Path(__file__)] + sorted(
            f
            for f in root.rglob("*.py")
            if f != Path(__file__)
            and any(mark in f.read_text(encoding="utf-8", errors="replace") for mark in _KERNEL_MARKS)
        )
    files = set(_state["sources"])
    for func in [*_KERNELS, *([fn] if fn is not None else [])]:  # kernels of other packages (a test's), fn
        path = getattr(sys.modules.get(func.__module__), "__file__", None)
        if path:
            files.add(Path(path))
    return sorted(files)


def cache_dir(fn=None) -> Path:
    """Return the folder of the compiled kernels (of ``fn``, when given).

    ``$UDESMC_CACHE_DIR`` (default ``$XDG_CACHE_HOME/udesmc`` or ``~/.cache/udesmc``) / ``numba-<hash>``,
    the hash over numba's version, its optimisation level and the source of every module with compiled
    code (:func:`_kernel_sources`, with ``fn``'s file when ``fn``, the function to compile, is given).
    """
    numba = _numba()

    digest = hashlib.sha256(numba.__version__.encode())
    digest.update(str(numba.config.OPT).encode())
    for path in _kernel_sources(fn):
        digest.update(str(path.name).encode())
        digest.update(path.read_bytes())
    root = os.environ.get(ENV_CACHE) or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "udesmc"
    )
    return Path(root) / f"numba-{digest.hexdigest()[:16]}"


def _build() -> None:
    """Register every kernel, compiled form, role and extension with numba (once)."""
    if _state["built"]:
        return
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic, overload, register_jitable

    for fn in _KERNELS:
        if fn in _COMPILED_FORMS:
            impl = _COMPILED_FORMS[fn]
            overload(fn, jit_options=JIT_OPTIONS, strict=False)(lambda *args, _impl=impl: _impl)
        else:
            register_jitable(**JIT_OPTIONS)(fn)

    for name, stub in _STUBS.items():
        _overload_role(overload, name, stub)

    api = types_module.SimpleNamespace(
        types=types, intrinsic=intrinsic, overload=overload, ir=ir, jit_options=JIT_OPTIONS
    )
    for builder in _EXTENSIONS:
        builder(api)

    _state["built"] = True


def _overload_role(overload, name: str, stub) -> None:
    def typer(st, *rest):
        return _ROLE_TABLES[name][st.instance_class]  # the kernel itself: no call layer in between

    overload(stub, jit_options=JIT_OPTIONS, strict=False)(typer)


#: environment switch: "1" makes the first compiled run of a process wait for another process's
#: compilation instead of taking the numpy path meanwhile (the tests of the compiled path set it)
ENV_WAIT = "UDESMC_JIT_WAIT"


@contextlib.contextmanager
def first_use(blocking: bool = True):
    """Hold the compile lock around the first call of a compiled function in a process.

    One process at a time compiles (or loads) into the cache folder (an exclusive ``flock`` on its
    ``.compile.lock``), so that processes started together on a cold cache (pool or test workers)
    compile once; the others load what the first one wrote (about 0.4 s against 17-25 s of
    compilation). Yields True when this process holds the lock (or there is none: no writable cache
    folder, or no ``fcntl``); with ``blocking=False`` it yields False at once while another process
    holds it.
    """
    folder = _state.get("folder")
    try:
        import fcntl

        fh = open(folder / ".compile.lock", "a") if folder is not None else None
    except (ImportError, OSError):
        fh = None
    if fh is None:
        yield True
        return
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


#: :func:`claim_first_use`: take the lock at the first call, waiting for it
WAIT = "wait"


def claim_first_use():
    """Return how a run's first compiled call takes the compile lock.

    The answer is an open :class:`contextlib.ExitStack` already holding it (close it after that
    call), :data:`WAIT` (take it then, waiting for another process's compilation: a process that has
    run compiled code before, or ``UDESMC_JIT_WAIT=1``), or None while another process compiles into
    the cache (the caller takes the numpy path).
    """
    if _state.get("loaded") or os.environ.get(ENV_WAIT) == "1":
        return WAIT
    stack = contextlib.ExitStack()
    if stack.enter_context(first_use(blocking=False)):
        return stack
    stack.close()
    return None


def mark_loaded() -> None:
    """Record that this process has run compiled code (its later first calls wait for the lock)."""
    _state["loaded"] = True


def compile(fn):
    """Return the numba dispatcher of ``fn`` (nopython, cached in :func:`cache_dir`), made on first use."""
    with _LOCK:
        if fn in _COMPILED:
            return _COMPILED[fn]
        numba = _numba()
        _build()
        _COMPILED[fn] = None
        folder = cache_dir(fn)  # its module joins the cache hash
        try:
            folder.mkdir(parents=True, exist_ok=True)
            cache = os.access(folder, os.W_OK)
        except OSError:
            cache = False
        if cache:
            _state["folder"] = folder
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = str(folder) if cache else saved
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                disp = numba.njit(cache=cache, **JIT_OPTIONS)(fn)
        finally:
            numba.config.CACHE_DIR = saved
        _COMPILED[fn] = disp
        return disp
