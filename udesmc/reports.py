"""Shared report I/O: all-or-nothing report folders, JSON-safe values, Markdown, figures.

Every command that writes files (``udesmc run``, the ``reproduce`` runners,
``validate-model``, ``chatter``, ``montecarlo``, ``sweep``, the benchmarks) goes
through this module, so that a failure never leaves a half-written report:
:class:`ReportWriter` holds every file in memory until :meth:`ReportWriter.commit`,
which writes each one to a hidden ``*.partial`` file and renames them all into place
(with SIGINT and SIGTERM held back for the renames). Every write goes through
:func:`udesmc.files.write_new`: a full file system, an I/O error or a stalled write is one
:class:`~udesmc.errors.OutputError` naming the file (exit code 5), and the partial files go. :class:`OutputFolder` is
what every command does with its ``--out`` before any work: it checks and creates
the folder, takes its lock file (``.udesmc.lock``: one writer per folder), removes
stale hidden partial files of a killed process, and on the way out removes the
lock, its own partial files and the folders it created if they stayed empty.

It also loads the declarative experiment definitions shipped as
:mod:`udesmc.experiments` (:func:`load_definition`) and records the package
versions of a run (:func:`package_versions`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import functools
import inspect
import io
import json
import math
import os
import platform
import re
import signal
import threading
import tomllib
import uuid
from importlib import metadata, resources
from pathlib import Path

import numpy as np

from udesmc import errors, files
from udesmc.errors import out_folder as check_out_dir

__all__ = [
    "LOCK_NAME",
    "OutputFolder",
    "ReportWriter",
    "atomic_write",
    "available_definitions",
    "check_out_dir",
    "deferred_signals",
    "figure",
    "fmt",
    "is_partial",
    "jsonable",
    "load_definition",
    "locked_output",
    "md_table",
    "package_versions",
    "short_json",
]

#: packages whose versions every report records
VERSIONED_PACKAGES = ("udesmc", "mujoco", "numpy", "scipy", "rerun-sdk")


def jsonable(value):
    """Convert numpy scalars/arrays (recursively) to plain Python for json."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


#: the lock file of an output folder (holds the writer's PID)
LOCK_NAME = ".udesmc.lock"


#: the hidden temporary files of this package: ``.NAME.<8-12 random characters>.partial``
#: (``tempfile.mkstemp``'s 8, or 12 hex digits of a uuid)
_PARTIAL = re.compile(r"^\..+\.[a-z0-9_]{8,12}\.partial$")


def is_partial(name: str) -> bool:
    """Whether ``name`` is a hidden temporary file of this package (``.NAME.<random>.partial``)."""
    return bool(_PARTIAL.match(name))


def _partial_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.partial")


@contextlib.contextmanager
def deferred_signals():
    """Hold SIGINT and SIGTERM back while the block runs (delivered when it ends).

    For the few renames that put a finished report in place: an interruption then comes
    before or after them, never between two files of one report. Outside the main thread
    (where Python delivers signals) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a hidden ``.NAME.*.partial`` file and a rename (a one-member report)."""
    writer = ReportWriter(Path(path).parent)
    writer.bytes(Path(path).name, data)
    writer.commit()


class ReportWriter:
    """Collects the files of one report and writes them only when all are ready.

    Nothing is written until :meth:`commit`, so an error while computing leaves
    no half-written report on disk.

    Parameters
    ----------
    out : str or os.PathLike
        The report folder; checked at construction (it must be, or be creatable
        as, a folder), so a bad ``--out`` fails before any work.
    """

    def __init__(self, out) -> None:
        self.out = check_out_dir(out)
        self._files: dict[str, bytes] = {}

    def json(self, name: str, obj) -> None:
        """Add a JSON member (numpy values converted by :func:`jsonable`)."""
        self._files[name] = (json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n").encode()

    def text(self, name: str, text: str) -> None:
        """Add a UTF-8 text member (Markdown)."""
        self._files[name] = text.encode()

    def bytes(self, name: str, data: bytes) -> None:
        """Add a binary member, written as given (e.g. a Rerun recording's encoded bytes)."""
        self._files[name] = bytes(data)

    def npz(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Add a compressed ``.npz`` member of named arrays (``numpy.savez_compressed``)."""
        buf = io.BytesIO()
        # numpy's stub types **kwds beside allow_pickle: bool, so a str-keyed dict of arrays may not be unpacked
        # there; the keys are the report's array names (none is "allow_pickle")
        np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
        self._files[name] = buf.getvalue()

    def figure(self, name: str, fig) -> None:
        """Add a PNG member from a matplotlib figure (which is closed), cut to the box of ``bbox_inches="tight"``."""
        import matplotlib.pyplot as plt
        from matplotlib.layout_engine import PlaceHolderLayoutEngine

        box, fig.dpi, engine = "tight", 110, fig.get_layout_engine()  # the PNG's dpi (the figure is closed below)
        if engine is None or isinstance(engine, PlaceHolderLayoutEngine):  # tight_layout() leaves one: it runs nothing
            fig.set_layout_engine(None)  # "tight"'s box without the draw it makes first: one draw, the same bytes
            box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(plt.rcParams["savefig.pad_inches"])
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches=box)
        self._files[name] = buf.getvalue()
        plt.close(fig)

    def commit(self) -> list[Path]:
        """Write every member to a hidden partial file, then rename them all into place; return their paths.

        Each member is written by :func:`udesmc.files.write_new`: a full file system, an I/O error
        or a write that makes no progress for ``udesmc.files.STALL_S`` seconds is an
        :class:`~udesmc.errors.OutputError` naming the member. On any failure (or an interruption)
        before the renames, every partial file is removed and no member is written; the renames
        run with SIGINT and SIGTERM held back.
        """
        check_out_dir(self.out)
        staged: list[tuple[Path, Path]] = []
        try:
            for name, data in self._files.items():
                target = self.out / name
                try:
                    target.parent.mkdir(parents=True, exist_ok=True)
                except OSError as exc:
                    raise errors.OutputError(target, exc) from None
                tmp = _partial_path(target)
                staged.append((tmp, target))
                files.write_new(tmp, data, name=target)
            with deferred_signals():
                for tmp, target in staged:
                    try:
                        os.replace(tmp, target)
                    except OSError as exc:
                        raise errors.OutputError(target, exc) from None
        except BaseException:
            for tmp, _ in staged:
                tmp.unlink(missing_ok=True)
            raise
        return [target for _, target in staged]


#: folders (resolved) this process holds the lock of -> nesting depth
_HELD: dict[Path, int] = {}


class OutputFolder:
    """The ``--out`` folder of one command: checked, created, locked and cleaned up.

    Use it as a context manager around the whole command, before any work::

        with OutputFolder(out) as folder:
            ...                      # compute
            writer = ReportWriter(folder.path)
            ...
            writer.commit()

    On entry: the path is checked (:func:`udesmc.errors.out_folder`), the missing folders
    are created (an error here, like a folder that cannot be written, is a
    :class:`~udesmc.errors.ConfigError` naming ``--out``), the lock file ``.udesmc.lock``
    is taken with ``fcntl.flock`` and holds this process's PID, and hidden partial files
    left by a killed process are removed (the lock shows that nobody else writes there).
    A lock held by a live process is a ``ConfigError`` naming its PID; the lock of a
    process that died (even by SIGKILL) is free, and is taken over.

    On exit, on every path (success, error, SIGINT/SIGTERM through
    :class:`~udesmc.errors.Interrupted`): this process's partial files and the lock file
    are removed; after a failure, the folders this object created are removed if they
    are empty. Nothing else is ever removed. Entering the same folder again in the same
    process (a runner called by another) nests without a second lock.

    Parameters
    ----------
    out : str or os.PathLike
    name : str
        How the path is named in messages (default ``--out``).
    """

    def __init__(self, out, name: str = "--out"):
        self.name = name
        self.path = check_out_dir(out, name)
        self.lock_path = self.path / LOCK_NAME
        self.created: list[Path] = []
        self._fd: int | None = None
        self._key: Path | None = None

    def __enter__(self) -> OutputFolder:
        self.acquire()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.release(failed=exc_type is not None)

    def _error(self, what: str, exc: OSError | None = None) -> errors.ConfigError:
        reason = f": {exc.strerror or exc}" if exc is not None else ""
        return errors.ConfigError(f"{self.name} = {str(self.path)!r} {what}{reason}")

    def acquire(self) -> None:
        """Create the folder (and its missing parents), take the lock, remove stale partial files."""
        missing = [p for p in (self.path, *self.path.parents) if not p.exists()]
        try:
            for p in reversed(missing):
                p.mkdir()
                self.created.append(p)
        except FileExistsError:
            pass  # created meanwhile by another process: the lock decides who writes
        except OSError as exc:
            self._remove_created()
            raise self._error("cannot be created", exc) from None
        if not self.path.is_dir():
            self._remove_created()
            raise self._error("is not allowed; allowed: a folder (it is a file)")
        self._key = self.path.resolve()
        if _HELD.get(self._key):
            _HELD[self._key] += 1
            return
        try:
            self._fd = self._lock()
        except BaseException:
            self._remove_created()
            raise
        _HELD[self._key] = 1
        self._remove_partials()

    def _lock(self) -> int:
        for _ in range(5):  # the holder may remove the file between our open and flock: then retry
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise self._error(f"is not writable (its lock file {LOCK_NAME} cannot be created)", exc) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _read_pid(fd)
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    who = f"PID {holder}" if holder is not None else "a PID not yet written"
                    raise errors.ConfigError(
                        f"{self.name} = {str(self.path)!r} is in use by another udesmc process ({who}, lock file "
                        f"{LOCK_NAME}); allowed: a folder no other command is writing to"
                    ) from None
                raise self._error("cannot be locked", exc) from None
            try:
                same = os.fstat(fd).st_ino == os.stat(self.lock_path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            try:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
            except OSError as exc:  # e.g. a full file system: the lock is taken, its PID cannot be written
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)
                with contextlib.suppress(OSError):
                    os.unlink(self.lock_path)
                raise self._error(f"is not writable (its lock file {LOCK_NAME} cannot be written)", exc) from None
            return fd
        raise self._error("cannot be locked (its lock file keeps changing)")

    def _remove_partials(self) -> None:
        try:
            entries = list(os.scandir(self.path))
        except OSError:
            return
        for entry in entries:
            if is_partial(entry.name) and entry.is_file(follow_symlinks=False):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)

    def _remove_created(self) -> None:
        for p in reversed(self.created):  # deepest first; only if empty
            with contextlib.suppress(OSError):
                p.rmdir()
        self.created = []

    def release(self, failed: bool = False) -> None:
        """Remove this process's partial files and the lock; after a failure, the empty folders it created."""
        with deferred_signals():
            if self._key is not None and _HELD.get(self._key, 0) > 1:
                _HELD[self._key] -= 1
                return
            if self._fd is not None:
                self._remove_partials()
                with contextlib.suppress(OSError):
                    os.unlink(self.lock_path)
                os.close(self._fd)
                self._fd = None
                assert self._key is not None  # acquire() sets the key before it takes the lock
                _HELD.pop(self._key, None)
            if failed:
                self._remove_created()


def locked_output(fn):
    """Wrap ``fn`` to run inside :class:`OutputFolder` of its ``out`` argument (default included).

    For a command's entry point: the folder is checked, created and locked before the
    function does any work, and cleaned up on every way out.
    """
    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        with OutputFolder(bound.arguments["out"]):
            return fn(*args, **kwargs)

    return wrapper


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode(errors="replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


def figure(nrows: int, ncols: int = 1, **kw):
    """Return ``plt.subplots(nrows, ncols, **kw)`` (figure, axes) with the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt.subplots(nrows, ncols, **kw)


def fmt(v, digits: int = 4) -> str:
    """Compact number for tables."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(v)
    v = float(v)
    return f"{v:.{digits}g}" if v != 0 else "0"


def md_table(header: list[str], rows: list[list]) -> str:
    """Return a GitHub Markdown table of ``header`` and ``rows`` (numbers formatted by :func:`fmt`)."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in r) + " |")
    return "\n".join(out)


def short_json(value, limit: int = 160) -> str:
    """``value`` as compact JSON, cut to ``limit`` characters (for table cells)."""
    text = json.dumps(jsonable(value))
    return text if len(text) < limit else text[: limit - 3] + "..."


def available_definitions() -> list[str]:
    """Names of the experiment definitions shipped with the package."""
    root = resources.files("udesmc.experiments")
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".toml"))


def load_definition(name: str) -> dict:
    """Return the definition ``experiments/<name>.toml`` as a dict."""
    errors.choice("experiment", name, available_definitions())
    with resources.files("udesmc.experiments").joinpath(f"{name}.toml").open("rb") as fh:
        return tomllib.load(fh)


def package_versions() -> dict[str, str]:
    """Python's and the main packages' versions, for the record of a run."""
    out = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out
