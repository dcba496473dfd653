"""Copy the reports' figures that docs/reports.md shows into docs/figures/ (committed, unlike the reports).

The reports' figures are generated outputs (``results/`` is git-ignored), so the documentation site shows
copies made by this script from full runs of the commands:

    python tools/docs_figures.py                 # runs the five commands into a temporary folder (~15 min)
    python tools/docs_figures.py --runs DIR      # takes DIR/{section5,section6,validate-model,compare,chatter}

Each figure is stored as a 256-colour PNG (the plots' few colours survive; the files are 2-4x smaller) and
docs/figures/SOURCES.txt records the command, the udesmc version and the commit that made each (run this
script on the tree whose code made the runs).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from PIL import Image

REPO = Path(__file__).resolve().parents[1]
TARGET = REPO / "docs" / "figures"

#: output folder -> (the command that writes it, the figures docs/reports.md shows)
FIGURES = {
    "section5": (
        "udesmc reproduce section5",
        ["section5_fig2_sat.png", "section5_fig3_initial_control.png", "section5_fig5_ude2.png"],
    ),
    "section6": ("udesmc reproduce section6", ["section6_fig7_tau10ms.png", "section6_fig8_tau1ms.png"]),
    "validate-model": ("udesmc validate-model", ["model_validation_springs.png"]),
    "compare": ("udesmc compare", ["compare_steps.png"]),
    "chatter": (
        "udesmc chatter",
        ["chatter_feasibility.png", "fronts_ideal.png", "fronts_encoder_highpass.png", "fronts_realistic_1khz.png"],
    ),
}


def _version() -> str:
    """Return udesmc's version and the commit of the working tree (the code the figures' runs used)."""
    from importlib import metadata

    commit = subprocess.run(
        ["git", "-C", str(REPO), "describe", "--always", "--dirty"], capture_output=True, text=True, check=False
    ).stdout.strip()
    return f"{metadata.version('udesmc')} ({commit or 'no git'})"


def _run_commands(runs: Path) -> None:
    """Run every command of FIGURES into ``runs/<folder>`` (full runs)."""
    for folder, (command, _) in FIGURES.items():
        print(f"{command} --out {runs / folder}", flush=True)
        subprocess.run([*command.split(), "--out", str(runs / folder)], check=True, stdout=subprocess.DEVNULL)


def _store(source: Path, target: Path) -> None:
    """Write ``source`` as a 256-colour PNG at ``target``."""
    with Image.open(source) as image:
        image.convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(target, optimize=True)


def main(argv=None) -> int:
    """Copy the figures; with no ``--runs``, run the commands first."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=Path, help="folder with the commands' outputs (default: run them now)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        runs = args.runs
        if runs is None:
            runs = Path(scratch)
            _run_commands(runs)
        missing = [
            str(runs / d / f) for d, (_, files) in FIGURES.items() for f in files if not (runs / d / f).is_file()
        ]
        if missing:
            print(
                f"docs_figures: --runs {str(runs)!r} lacks {missing[0]}; allowed: a folder with the outputs of "
                f"{', '.join(c for c, _ in FIGURES.values())}",
                file=sys.stderr,
            )
            return 2
        quick = [str(p) for p in sorted(runs.glob("*/*.json")) if json.loads(p.read_text()).get("quick") is True]
        if quick:
            print(
                f"docs_figures: {quick[0]} is from a --quick run; allowed: full runs (the pages say so)",
                file=sys.stderr,
            )
            return 2
        TARGET.mkdir(exist_ok=True)
        sources = []
        for folder, (command, files) in FIGURES.items():
            for name in files:
                _store(runs / folder / name, TARGET / name)
                sources.append(f"{name}\t{command}\tudesmc {_version()}")
        (TARGET / "SOURCES.txt").write_text("figure\tcommand\tversion\n" + "\n".join(sources) + "\n")
    print(f"wrote {len(sources)} figures into {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
