"""Command line: ``udesmc <command> ...``.

Each command is a thin entry point: it parses arguments and calls one
function of an experiments runner, which returns the paths it wrote.  A
:class:`~udesmc.errors.ConfigError` (bad input) becomes one line on stderr
and exit code 2; a diverging simulation becomes one line and exit code 3; an
exception inside a user's controller (:class:`~udesmc.errors.ControllerCodeError`)
shows that code's traceback, then one line, and exit code 4; an output file that cannot be
written (:class:`~udesmc.errors.OutputError`: a full disk, an I/O error, a write that does
not finish) is one line naming the file and the error, and exit code 5. SIGINT and
SIGTERM end a command with one line (what it kept) and exit code 130 or 143:
the handler raises :class:`~udesmc.errors.Interrupted`, so every ``finally`` on
the way out runs (the output folder's lock and partial files are removed).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import time
from pathlib import Path

from udesmc import runtime

__all__ = ["REPRODUCIBLE", "build_parser", "interrupts_as_exceptions", "main"]

# artifact name -> "module:function" of its runner; called as fn(out=..., quick=...)
REPRODUCIBLE = {"section5": "udesmc.reproduce.section5:reproduce", "section6": "udesmc.reproduce.section6:reproduce"}


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors in one line with exit code 2."""

    def error(self, message):  # noqa: D102 - argparse hook
        self.exit(2, f"{self.prog}: error: {message}\n")


def _call(target: str, out=None, **kwargs):
    """Call the runner ``module:function`` with ``kwargs`` and return what it returns.

    With ``out``, the output folder is locked before the runner's module is imported (a second
    writer to the folder stops at once; the runner's own lock of the same folder then nests).
    """
    module, _, name = target.partition(":")
    if out is None:
        _quiet_mujoco()
        return getattr(importlib.import_module(module), name)(**kwargs)
    from udesmc.reports import OutputFolder

    with OutputFolder(out):
        _quiet_mujoco()
        return getattr(importlib.import_module(module), name)(out=out, **kwargs)


def _reproduce(args) -> int:
    from udesmc.scale.executors import check_workers

    check_workers(args.workers)  # as udesmc sweep: 1 <= n <= 4 x the CPU count
    written = _call(REPRODUCIBLE[args.artifact], out=args.out, quick=args.quick, workers=args.workers)
    for path in written:
        print(path)
    return 0


def _validate_model(args) -> int:
    if args.data is not None:
        print(
            _call(
                "udesmc.identify.runner:data_baseline",
                data=args.data,
                config_file=args.config,
                units=args.units,
                columns=args.columns,
            )
        )
        return 0
    for path in _call("udesmc.reproduce.validation:validate_model", out=args.out, config_file=args.config):
        print(path)
    return 0


def _chatter(args) -> int:
    from udesmc.scale.executors import check_workers

    check_workers(args.workers)  # as udesmc sweep: 1 <= n <= 4 x the CPU count
    parts = ("fronts",) if args.fronts else ("study", "fronts")
    for path in _call(
        "udesmc.chatter.study:run_chatter",
        out=args.out,
        quick=args.quick,
        workers=args.workers,
        controllers=args.controller or (),
        parts=parts,
    ):
        print(path)
    return 0


def _run(args) -> int:
    _, text = _call(
        "udesmc.testbed.run:run",
        config_file=args.config,
        assignments=args.set or [],
        out=args.out,
        spawn=args.spawn,
        connect=args.connect,
    )
    print(text)
    return 0


def _montecarlo(args) -> int:
    from udesmc.scale.sampling import check_sampling

    check_sampling(args.n, args.seed, args.sampling)  # refused before the study's imports (scipy.stats, MuJoCo)
    for path in _call(
        "udesmc.scale.montecarlo:montecarlo",
        n=args.n,
        seed=args.seed,
        controllers=args.controller or ("proposed", "sat"),
        out=args.out,
        config_file=args.config,
        assignments=args.set or [],
        sampling=args.sampling,
        batch_size=args.batch_size,
        keep_trajectories=args.keep_trajectories,
        tracking_rms_max_rad=args.spec_rms,
        saturation_fraction_max=args.spec_saturation,
    ):
        print(path)
    return 0


def _sweep(args) -> int:
    out = args.out if args.out is not None else f"results/sweep-{Path(args.file).stem}"
    path, counts = _call(
        "udesmc.scale.sweep:sweep",
        file=args.file,
        executor=args.executor,
        scheduler=args.scheduler,
        workers=args.workers,
        out=out,
    )
    print(f"{path}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return 0 if counts["failed"] == 0 else 1


def _compare(args) -> int:
    for path in _call(
        "udesmc.compare.runner:compare",
        controllers=args.controller or (),
        quick=args.quick,
        out=args.out,
        workers=args.workers,
        config_file=args.config,
    ):
        print(path)
    return 0


def _identify(args) -> int:
    for path in _call(
        "udesmc.identify.runner:identify",
        out=args.out,
        data=args.data,
        config_file=args.config,
        fit=args.fit or (),
        train=args.train,
        validate=args.validate,
        window=args.window,
        units=args.units,
        columns=args.columns,
        demo=args.demo,
    ):
        print(path)
    return 0


#: ``udesmc identify --help``'s epilog: the default fit set (udesmc.identify.keys.DEFAULT_FIT; a test keeps them equal)
_IDENTIFY_EPILOG = """\
default fit set (without --fit):
  plant.parameters.spring_stiffness, plant.parameters.viscous_damping,
  plant.parameters.servo_inertia, plant.coulomb_friction, plant.parameters.input_gain,
  plant.actuator_delay

The link inertia (plant.parameters.link_inertia) is held at the base config's value, the
catalogue one (from the link's mass and length, m l^2/3, in the quanser set): a record of
positions and voltage cannot tell the torques from the inertias (scaling the inertias, the
stiffness, the input gain, the friction and the total damping together leaves the motion
unchanged). Fit it only with another of these held; the report flags the direction as not
determined otherwise. Other keys:
plant.parameters.NAME (any rig parameter), record.theta_offset, record.alpha_offset,
record.theta_drift, record.alpha_drift (the record's, not written to calibrated.toml).
"""


def build_parser() -> argparse.ArgumentParser:
    """Return the ``udesmc`` command-line parser with all its subcommands and options."""
    parser = _Parser(prog="udesmc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="simulate the rig (Sec. 6 scenario by default) and record it for Rerun")
    run.add_argument("--config", metavar="FILE.toml", help="scenario configuration (TOML)")
    run.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one key, e.g. controller.tau=0.01")
    run.add_argument("--out", help="output folder (default: a new timestamped folder under runs/)")
    view = run.add_mutually_exclusive_group()
    view.add_argument(
        "--spawn",
        action="store_true",
        help="open a Rerun viewer (or join the local one) and stream the run to it as it is simulated",
    )
    view.add_argument(
        "--connect",
        nargs="?",
        const="",
        default=None,
        metavar="ADDR",
        help="stream the run as it is simulated to the Rerun viewer at ADDR (PORT, HOST:PORT or "
        "rerun+http://HOST:PORT/proxy; default: the local viewer, 127.0.0.1:9876)",
    )
    run.set_defaults(handler=_run)

    cha = sub.add_parser(
        "chatter", help="chatter per unmodelled effect: measured, predicted (DF, LPRS), feasibility map"
    )
    cha.add_argument("--out", default="results", help="output folder (default: results)")
    cha.add_argument("--quick", action="store_true", help="shorter runs, fewer effects, for CI")
    cha.add_argument(
        "--fronts",
        action="store_true",
        help="only the trade-off fronts (fronts.json, fronts.md, one figure per effect); without it "
        "the study and the fronts run together",
    )
    cha.add_argument(
        "--controller",
        action="append",
        metavar="SPEC",
        help="add a controller to the study and the fronts: 'package.module:Class' or "
        "'path/to/file.py:Class' (repeatable)",
    )
    cha.add_argument("--workers", type=int, default=2, help="worker processes (default 2; the same numbers)")
    cha.set_defaults(handler=_chatter)

    rep = sub.add_parser("reproduce", help="reproduce one artifact of the paper")
    rep.add_argument("artifact", choices=sorted(REPRODUCIBLE))
    rep.add_argument("--out", default="results", help="output folder (default: results)")
    rep.add_argument("--quick", action="store_true", help="shorter runs, for CI")
    rep.add_argument("--workers", type=int, default=2, help="worker processes (default 2; the same numbers)")
    rep.set_defaults(handler=_reproduce)

    val = sub.add_parser("validate-model", help="check the MuJoCo rig against the paper's linear model")
    val.add_argument("--out", default="results", help="output folder (default: results)")
    val.add_argument(
        "--config", metavar="FILE.toml", help="check the true plant of this config (A, B against eq. 41) instead"
    )
    val.add_argument(
        "--data", metavar="DATA.csv", help="print the config's baseline NRMSE on a record (as udesmc identify)"
    )
    val.add_argument("--units", default="rad", help="with --data: angle unit of the record, rad or deg")
    val.add_argument("--columns", metavar="t=Time,...", help="with --data: map the record's headers")
    val.set_defaults(handler=_validate_model)

    mc = sub.add_parser("montecarlo", help="controllers over plants sampled from the 40 %% uncertainty set")
    mc.add_argument("--n", type=int, default=64, help="number of plants (default 64)")
    mc.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    mc.add_argument(
        "--controller",
        action="append",
        metavar="SPEC",
        help="law to run: a built-in name, 'package.module:Class' or 'path/to/file.py:Class', each also as "
        "LAW+ESTIMATOR behind an estimator (eso, kalman, levant; e.g. proposed+kalman) "
        "(repeatable; default: proposed and sat)",
    )
    mc.add_argument("--out", default="results/montecarlo", help="output folder (default: results/montecarlo)")
    mc.add_argument("--config", metavar="FILE.toml", help="base scenario (default: the Sec. 6 defaults)")
    mc.add_argument("--set", action="append", metavar="KEY=VALUE", help="override one key of the base scenario")
    mc.add_argument("--sampling", default="lhs", help="lhs (Latin hypercube, default) or random")
    mc.add_argument("--batch-size", type=int, default=64, help="plants per lockstep batch (default 64)")
    mc.add_argument("--keep-trajectories", action="store_true", help="also write decimated traces (traces.npz)")
    mc.add_argument("--spec-rms", type=float, default=0.025, help="specification: RMS(y - y_m) limit, rad")
    mc.add_argument(
        "--spec-saturation", type=float, default=0.05, help="specification: largest fraction of samples in saturation"
    )
    mc.set_defaults(handler=_montecarlo)

    sw = sub.add_parser("sweep", help="grid or random sweep over config fields (format: udesmc.scale.sweep)")
    sw.add_argument("file", metavar="FILE.toml")
    sw.add_argument("--executor", default="local", help="local (process pool, default) or dask")
    sw.add_argument("--scheduler", metavar="ADDRESS", help="dask scheduler address (default: a new LocalCluster)")
    sw.add_argument("--workers", type=int, help="worker processes (default: CPU count; dask LocalCluster: 1)")
    sw.add_argument("--out", help="output folder (default: results/sweep-<file stem>)")
    sw.set_defaults(handler=_sweep)

    cmp_ = sub.add_parser(
        "compare",
        help="every built-in controller (and yours) on the paper scenario and the "
        "real-rig sensor chain at 1 kHz and 500 Hz",
    )
    cmp_.add_argument(
        "--controller",
        action="append",
        metavar="SPEC",
        help="add a controller: 'package.module:Class' or 'path/to/file.py:Class', or a LAW+ESTIMATOR row "
        "(e.g. sat+kalman, path/to/file.py:Class+eso; repeatable)",
    )
    cmp_.add_argument("--quick", action="store_true", help="shorter runs, for CI")
    cmp_.add_argument("--out", default="results/compare", help="output folder (default: results/compare)")
    cmp_.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    cmp_.add_argument(
        "--config", metavar="BASE.toml", help="base config the scenarios' settings apply to (e.g. a calibrated.toml)"
    )
    cmp_.set_defaults(handler=_compare)

    ide = sub.add_parser(
        "identify",
        help="calibrate the rig model to a measured record (docs/identification.md)",
        description="Calibrate the rig model of a base config to a measured record (docs/identification.md).",
        epilog=_IDENTIFY_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ide.add_argument(
        "data", nargs="?", metavar="DATA.csv", help="the record: t, voltage, theta, alpha [, theta_dot, alpha_dot]"
    )
    ide.add_argument("--config", metavar="BASE.toml", help="base config (default: the paper set, no uncertainty)")
    ide.add_argument(
        "--fit",
        action="append",
        metavar="KEY[=LOW:HIGH]",
        help="a key to fit, as --set spells it (repeatable; default: the set below)",
    )
    ide.add_argument("--train", metavar="A:B", help="training span, s (default: the first half)")
    ide.add_argument("--validate", metavar="C:D", help="validation span, s (default: the second half)")
    ide.add_argument("--window", type=float, default=1.0, metavar="W", help="window length, s (default 1)")
    ide.add_argument("--units", default="rad", help="angle unit of the record: rad (default) or deg")
    ide.add_argument("--columns", metavar="t=Time,voltage=Vm,...", help="map the record's headers")
    ide.add_argument("--demo", action="store_true", help="identify a synthetic lab record with known parameters")
    ide.add_argument("--out", default="results/identify", help="output folder (default: results/identify)")
    ide.set_defaults(handler=_identify)
    return parser


@contextlib.contextmanager
def interrupts_as_exceptions():
    """SIGINT and SIGTERM raise :class:`~udesmc.errors.Interrupted` in the main thread while the block runs.

    The first signal raises; later ones are ignored until the block has unwound (so that
    the clean-up on the way out is not cut short). The previous handlers are restored.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    signals = (signal.SIGINT, signal.SIGTERM)

    from udesmc.errors import Interrupted

    def handler(signum, frame):
        for s in signals:
            signal.signal(s, signal.SIG_IGN)
        raise Interrupted(signum)

    old = {s: signal.getsignal(s) for s in signals}
    for s in signals:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _quiet_mujoco() -> None:
    from udesmc.rig.builder import quiet_mujoco_log

    quiet_mujoco_log()


def main(argv: list[str] | None = None) -> int:
    """Run the command of ``argv`` (default ``sys.argv[1:]``) and return its exit code.

    The process settings of :mod:`udesmc.runtime` are made first, before numpy is loaded.
    """
    runtime.set_process_environment()
    from udesmc.errors import (
        ConfigError,
        ControllerCodeError,
        Interrupted,
        NonFiniteResult,
        OutputError,
        SimulationDiverged,
    )

    args = build_parser().parse_args(argv)
    t0 = time.monotonic()
    try:
        with interrupts_as_exceptions():
            return args.handler(args)
    except Interrupted as exc:
        name = signal.Signals(exc.signum).name
        detail = exc.detail or f"after {time.monotonic() - t0:.1f} s; nothing written"
        print(f"udesmc: interrupted by {name}{'' if detail.startswith(';') else ' '}{detail}", file=sys.stderr)
        return exc.exit_code
    except BrokenPipeError:  # stdout closed by the reader (`udesmc run | head -1`): the work is done, stay quiet
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that the interpreter's final flush does not fail again
        return 128 + signal.SIGPIPE
    except KeyboardInterrupt:  # a SIGINT before the handler was installed
        print("udesmc: interrupted by SIGINT; nothing written", file=sys.stderr)
        return 130
    except ConfigError as exc:
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 2
    except (SimulationDiverged, NonFiniteResult) as exc:
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 3
    except ControllerCodeError as exc:  # the user's code: its traceback is theirs to read
        print(exc.traceback_text, end="", file=sys.stderr)
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 4
    except OutputError as exc:  # a full disk, an I/O error, a write that did not finish (udesmc.files)
        print(f"udesmc: error: {exc}", file=sys.stderr)
        return 5


if __name__ == "__main__":
    sys.exit(main())
