"""Command line: ``udesmc <command> ...``.

Each command is a thin entry point: it parses arguments and calls one
function of an experiments runner, which returns the paths it wrote.  A
:class:`~udesmc.errors.ConfigError` (bad input) becomes one line on stderr
and exit code 2; a diverging simulation becomes one line and exit code 3.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from udesmc.errors import ConfigError, SimulationDiverged

# artifact name -> "module:function" of its runner; called as fn(out=..., quick=...)
REPRODUCIBLE = {
    "section5": "udesmc.reproduce.section5:reproduce",
    "section6": "udesmc.reproduce.section6:reproduce",
}


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line with exit code 2."""

    def error(self, message):  # noqa: D102 - argparse hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def _call(target: str, **kwargs):
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)(**kwargs)


def _reproduce(args) -> int:
    written = _call(REPRODUCIBLE[args.artifact], out=args.out, quick=args.quick)
    for path in written:
        print(path)
    return 0


def _validate_model(args) -> int:
    for path in _call("udesmc.rig.validate:validate_model", out=args.out):
        print(path)
    return 0


def _run(args) -> int:
    _, text = _call("udesmc.testbed.run:run", config_file=args.config, assignments=args.set or [],
                    out=args.out, spawn=args.spawn)
    print(text)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="udesmc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="simulate the rig (Sec. 6 scenario by default) and record it for Rerun")
    run.add_argument("--config", metavar="FILE.toml", help="scenario configuration (TOML)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one key, e.g. controller.tau=0.01")
    run.add_argument("--out", help="output folder (default: a new timestamped folder under runs/)")
    run.add_argument("--spawn", action="store_true", help="also open the Rerun viewer")
    run.set_defaults(handler=_run)

    rep = sub.add_parser("reproduce", help="reproduce one artifact of the paper")
    rep.add_argument("artifact", choices=sorted(REPRODUCIBLE))
    rep.add_argument("--out", default="results", help="output folder (default: results)")
    rep.add_argument("--quick", action="store_true", help="shorter runs, for CI")
    rep.set_defaults(handler=_reproduce)

    val = sub.add_parser("validate-model", help="check the MuJoCo rig against the paper's linear model")
    val.add_argument("--out", default="results", help="output folder (default: results)")
    val.set_defaults(handler=_validate_model)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except ConfigError as exc:
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 2
    except SimulationDiverged as exc:
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
