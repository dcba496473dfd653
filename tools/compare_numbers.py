"""Compare every JSON number of two output folders (the refactor check of "keep every number").

Usage::

    python tools/compare_numbers.py BEFORE_DIR AFTER_DIR [--rtol 0]

Every ``*.json`` file under BEFORE_DIR is paired with the file of the same relative path under
AFTER_DIR. Numbers are compared leaf by leaf (dict keys and list positions); a leaf that differs
by more than ``rtol`` (relative), a missing file, a missing or extra key and a type change are
listed. Keys that are expected to differ between two runs of the same code (timings, versions,
paths, the time of day) are skipped: see ``VOLATILE``. Exit code 0 when nothing differs, 1
otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

#: keys whose values differ between two runs of the same code
VOLATILE = {
    "seconds",
    "elapsed_s",
    "wall_s",
    "timings",
    "timing",
    "versions",
    "udesmc_version",
    "started",
    "finished",
    "out",
    "path",
    "paths",
    "created",
    "python",
    "platform",
    "machine",
    "steps_per_s",
    "speed",
}


def _walk(a, b, where: str, rtol: float, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key in VOLATILE or key.endswith(("_s_wall", "_seconds")):
                continue
            if key not in b:
                out.append(f"{where}.{key}: only before")
            elif key not in a:
                out.append(f"{where}.{key}: only after")
            else:
                _walk(a[key], b[key], f"{where}.{key}", rtol, out)
        return
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} -> {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):  # a length change is reported above
            _walk(x, y, f"{where}[{i}]", rtol, out)
        return
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        if a == b or (isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)):
            return
        scale = max(abs(a), abs(b))
        rel = abs(a - b) / scale if scale else 0.0
        if rel > rtol:
            out.append(f"{where}: {a!r} -> {b!r} (relative {rel:.3g})")
        return
    if a != b:
        out.append(f"{where}: {a!r} -> {b!r}")


def compare(before: Path, after: Path, rtol: float = 0.0) -> list[str]:
    """Return the differences between the JSON files of ``before`` and ``after`` (empty: the same numbers)."""
    out: list[str] = []
    files = sorted(p.relative_to(before) for p in before.rglob("*.json"))
    if not files:
        out.append(f"{before}: no JSON files")
    for rel in files:
        other = after / rel
        if not other.is_file():
            out.append(f"{rel}: missing after")
            continue
        _walk(json.loads((before / rel).read_text()), json.loads(other.read_text()), str(rel), rtol, out)
    return out


def main(argv=None) -> int:
    """Print the differences and return 1 if there are any."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--rtol", type=float, default=0.0, help="relative tolerance (default 0: bit for bit)")
    args = parser.parse_args(argv)
    diffs = compare(args.before, args.after, args.rtol)
    for line in diffs:
        print(line)
    print(f"{len(diffs)} differences" if diffs else "every number is the same")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main())
