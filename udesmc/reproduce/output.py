"""Writing reports: atomic files, Markdown tables, figures, JSON-safe values."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from udesmc.errors import out_folder as check_out_dir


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


def _atomic_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class ReportWriter:
    """Collects the files of one report and writes them only when all are ready.

    Nothing is written until :meth:`commit`, so an error while computing leaves
    no half-written report on disk.
    """

    def __init__(self, out):
        self.out = check_out_dir(out)
        self._files: dict[str, bytes] = {}

    def json(self, name: str, obj) -> None:
        self._files[name] = (json.dumps(jsonable(obj), indent=2, allow_nan=False) + "\n").encode()

    def text(self, name: str, text: str) -> None:
        self._files[name] = text.encode()

    def figure(self, name: str, fig) -> None:
        import io

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        self._files[name] = buf.getvalue()
        import matplotlib.pyplot as plt

        plt.close(fig)

    def commit(self) -> list[Path]:
        check_out_dir(self.out)
        written = []
        for name, data in self._files.items():
            path = self.out / name
            _atomic_bytes(path, data)
            written.append(path)
        return written


def figure(nrows: int, ncols: int = 1, **kw):
    """A matplotlib figure with the non-interactive Agg backend."""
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
    """A GitHub Markdown table."""
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        out.append("| " + " | ".join(c if isinstance(c, str) else fmt(c) for c in r) + " |")
    return "\n".join(out)


def short_json(value, limit: int = 160) -> str:
    """``value`` as compact JSON, cut to ``limit`` characters (for table cells)."""
    text = json.dumps(jsonable(value))
    return text if len(text) < limit else text[: limit - 3] + "..."
