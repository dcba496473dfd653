"""Controller names: the built-in laws, and user classes given as ``module:Class`` or ``file.py:Class``.

``controller.law`` is one of

* a built-in name (``BUILTIN``): the five laws of the paper (``SMC_LAWS``) and the
  baselines (``BASELINES``: Quanser's LQR, super-twisting, the implicit sign law);
* ``"package.module:Class"``: a class importable from the Python path;
* ``"path/to/file.py:Class"``: a class in a Python file, the path relative to
  the working directory or to the config file that names it.

Loading a user class runs the user's code. The class must be constructible as
``Cls(context)`` (:class:`~udesmc.control.protocol.ControllerContext`) and
provide ``reset`` and ``step``; :func:`controller_class` checks that before
any simulation starts.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
import threading
from pathlib import Path

from udesmc import errors
from udesmc.control.laws import LAW_CLASSES, LAWS

__all__ = ["BASELINES", "BUILTIN", "SMC_LAWS", "controller_class", "is_builtin", "plugin_laws", "resolve_path"]

#: the paper's sliding-mode family (they carry the signals of udesmc.control.laws.SIGNALS)
SMC_LAWS = LAWS
#: the baselines, built with the protocol as a user's class would be: name -> "module:Class"
_BASELINE_CLASSES = {
    "lqr": "udesmc.control.lqr:LQR",
    "super_twisting": "udesmc.control.super_twisting:SuperTwisting",
    "implicit_smc": "udesmc.control.implicit_smc:ImplicitSMC",
}
BASELINES = tuple(_BASELINE_CLASSES)
#: the controller registry: every built-in name -> "module:Class" (the tests run over all of them)
BUILTIN = {**{law: f"udesmc.control.model_following:{LAW_CLASSES[law]}" for law in SMC_LAWS}, **_BASELINE_CLASSES}


def is_builtin(spec: str) -> bool:
    """Whether ``spec`` is a built-in controller name (a key of ``BUILTIN``)."""
    return spec in BUILTIN


def _split(spec: str) -> tuple[str, str]:
    target, sep, name = spec.rpartition(":")
    if not sep or not target or not name.isidentifier():
        allowed = ", ".join(BUILTIN)
        raise errors.ConfigError(
            f"controller.law = {spec!r} is not allowed; allowed: {allowed}, "
            "'package.module:Class' or 'path/to/file.py:Class'"
        )
    return target, name


#: guards the plugin modules in sys.modules: a module is there while its code runs (as an import puts it), so
#: a second thread that asked for the same file (a thread pool's or a Dask worker's threads running points of
#: one sweep) would take the half-run module, whose later classes do not exist yet; it waits instead
_LOAD_LOCK = threading.RLock()


def _load_file(path: Path, spec: str):
    with _LOAD_LOCK:
        return _load_file_locked(path, spec)


def _load_file_locked(path: Path, spec: str):
    # a stable module name per file, so that worker processes that load the same file agree
    name = "udesmc_plugin_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    module_spec = importlib.util.spec_from_file_location(name, path)
    if module_spec is None or module_spec.loader is None:
        raise errors.ConfigError(f"controller.law = {spec!r}: {str(path)!r} is not a Python file")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module
    try:
        module_spec.loader.exec_module(module)
    except BaseException as exc:
        del sys.modules[name]
        if isinstance(exc, Exception) and not isinstance(exc, errors.ConfigError):
            raise errors.ControllerCodeError(spec, "import", exc) from exc  # the user's module-level code
        raise
    return module


def resolve_path(spec: str, base_dir: str | Path | None = None) -> str:
    """Return ``spec`` with a ``file.py`` part made absolute.

    The path is taken relative to the working directory, else to ``base_dir``; other specs are
    returned unchanged.
    """
    if is_builtin(spec):
        return spec
    target, name = _split(spec)
    if not target.endswith(".py"):
        return spec
    path = Path(target).expanduser()
    if not path.is_absolute():
        here = Path.cwd() / path
        path = here if here.is_file() or base_dir is None else Path(base_dir) / path
    return f"{path.resolve()}:{name}"


def controller_class(spec: str, base_dir: str | Path | None = None) -> type:
    """Return the class named by ``spec`` (checked: it has ``step`` and ``reset``)."""
    if not isinstance(spec, str) or not spec:
        raise errors.ConfigError(f"controller.law = {spec!r} is not allowed; allowed: a non-empty string")
    if is_builtin(spec):
        module_name, cls_name = BUILTIN[spec].split(":")
        return getattr(importlib.import_module(module_name), cls_name)
    spec = resolve_path(spec, base_dir)
    target, cls_name = _split(spec)
    if target.endswith(".py"):
        path = Path(target)
        if not path.is_file():
            raise errors.ConfigError(f"controller.law = {spec!r}: no file {str(path)!r}; allowed: an existing .py file")
        module = _load_file(path, spec)
    else:
        try:
            module = importlib.import_module(target)
        except ModuleNotFoundError as exc:
            raise errors.ConfigError(
                f"controller.law = {spec!r}: no module {exc.name!r}; allowed: an importable module or a .py file"
            ) from None
        except errors.ConfigError:
            raise
        except Exception as exc:  # noqa: BLE001 - the user's module-level code
            raise errors.ControllerCodeError(spec, "import", exc) from exc
    cls = getattr(module, cls_name, None)
    if not isinstance(cls, type):
        raise errors.ConfigError(f"controller.law = {spec!r}: {target!r} has no class {cls_name!r}")
    missing = [m for m in ("step", "reset") if not callable(getattr(cls, m, None))]
    if missing:
        raise errors.ConfigError(
            f"controller.law = {spec!r}: class {cls_name} has no {' or '.join(missing)} "
            "method; allowed: a class with reset() and step(t, y) (udesmc.control.protocol)"
        )
    return cls


def plugin_laws(specs, builtins_note: str) -> dict[str, str]:
    """Check ``--controller`` plugin specs and return name as given -> the law it runs.

    A file path is made absolute, and each class is loaded and checked. A built-in name, a spec
    without ':' or a repeated spec is a ConfigError; ``builtins_note`` tells in its message where
    the built-in laws run instead.
    """
    out = {}
    for spec in specs or ():
        if not isinstance(spec, str) or ":" not in spec or is_builtin(spec):
            raise errors.ConfigError(
                f"--controller = {spec!r} is not allowed; allowed: 'package.module:Class' or "
                f"'path/to/file.py:Class' ({builtins_note})"
            )
        if spec in out:
            raise errors.ConfigError(f"--controller = {spec!r} is given twice; allowed: distinct specs")
        out[spec] = resolve_path(spec)
        controller_class(out[spec])
    return out
