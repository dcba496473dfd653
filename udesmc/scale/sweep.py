"""Grid and random sweeps over config fields through a ``concurrent.futures.Executor``.

``udesmc sweep FILE.toml [--executor local|dask] [--scheduler ADDRESS] [--workers N] [--out DIR]``

The sweep file, its format and the checks of its points: :mod:`udesmc.scale.sweep_file`.

What the workers need for a user's controller: the executor does not ship the
file. A ``local`` pool's processes read it at that absolute path. Every worker of
a ``dask`` cluster must be able to read the same file at the same absolute path
(a shared file system, or the same checkout at the same place), or import the
``package.module`` of a module spec, with the same udesmc version installed; a
worker that cannot records the point as ``failed`` with the one-line reason
(for example ``no file '/abs/path/pd.py'``).

Points that differ only in values one lockstep batch can hold
(``udesmc.testbed.scenario.PER_RUN``: the controller's numbers and options,
the plant's uncertainty) run together: each task is one batch of such points
(:func:`run_points`), at most ``udesmc.scale.montecarlo.BATCH_SIZE`` and
about ``points / workers`` of them, so that every worker gets work, with the
metrics computed online (:mod:`udesmc.scale.online`). A batch that diverges
is split until the diverging point is alone; a point whose run raises is
run alone again (a retry). Results are appended to ``DIR/results.jsonl`` as they arrive, one JSON object
per line: ``id`` (a hash of the point), ``point``, ``status`` (``"ok"``,
``"diverged"`` or ``"failed"``), ``attempts``, ``metrics`` or ``error`` (and
``traceback`` when a user's controller raised), ``seconds``. A task that
raises is re-submitted up to ``retries`` times; a diverging run is a result,
not a failure. Rerunning the same sweep into the
same DIR skips every point already recorded as ok or diverged (it resumes an
interrupted sweep) and tries the failed ones again.

Executors: ``local`` (default) is a :class:`concurrent.futures.ProcessPoolExecutor`
with ``--workers`` processes (at most ``MAX_WORKERS_PER_CPU`` x the CPU count);
``dask`` is ``distributed.Client.get_executor()`` on the scheduler at
``--scheduler`` or, without one, on a new ``LocalCluster`` of ``--workers``
single-threaded worker processes on 127.0.0.1 without a dashboard (needs the
optional extra ``udesmc[dask]``). Dask moves pickled data between the client and
the cluster, and unpickling runs code: connect only to a scheduler you trust.
``--scheduler`` is checked before any work (a ``tcp://``, ``tls://``, ``ws://`` or
``wss://`` HOST:PORT that answers within ``CONNECT_TIMEOUT_S``).

Only one sweep writes a folder at a time (its lock file, :class:`udesmc.reports.OutputFolder`):
a second one exits at once with the first one's PID. Local workers ignore SIGINT
and die with the main process (:func:`udesmc.parallel.worker_init`); on SIGINT or
SIGTERM the finished points stay in ``results.jsonl`` and the running ones are
stopped (a rerun resumes them).
"""

from __future__ import annotations

import concurrent.futures
import json
import os
import sys
import time
from pathlib import Path

from udesmc import errors
from udesmc.reports import OutputFolder, jsonable
from udesmc.scale.executors import EXECUTORS, check_workers, make_executor
from udesmc.scale.sweep_file import RETRIES, apply_point, load_sweep, point_id
from udesmc.testbed import config as cfgmod

# udesmc.scale.montecarlo, udesmc.scale.online and udesmc.testbed.scenario (scipy.stats, the
# simulation: about 1.4 s) are imported where they are used, so that a bad or too large sweep
# file is refused before they load

__all__ = [
    "FINISHED",
    "RESULTS",
    "batch_key",
    "batches",
    "read_results",
    "run_point",
    "run_points",
    "run_sweep",
    "sweep",
]

RESULTS = "results.jsonl"
FINISHED = ("ok", "diverged")


def run_point(base: cfgmod.TestbedConfig, point: dict) -> dict:
    """One point alone: the metrics of one run at ``point`` (runs in a worker)."""
    return run_points(base, [point])[0]


def run_points(base: cfgmod.TestbedConfig, points: list[dict]) -> list:
    """One task: the points (which differ only in per-run values) as one lockstep batch, metrics online.

    Returns one record per point: ``{"status": "ok" or "diverged", "metrics", "seconds"}``; a
    diverging batch is split until the diverging point is alone. When the batch raises, each
    point is run alone (:func:`_attempt`); a single point that raises raises (the sweep retries it).
    """
    from udesmc.rig.builder import quiet_mujoco_log
    from udesmc.scale import montecarlo, online

    quiet_mujoco_log()  # a Dask worker is a fresh process: no MUJOCO_LOG.TXT in its working directory
    t0 = time.perf_counter()
    try:
        metrics = [
            m.to_dict()
            for m in online.run_online([apply_point(base, p) for p in points], stepping=montecarlo.stepping())
        ]
        for m in metrics:
            errors.check_finite_metrics(m)
    except errors.SimulationDiverged as exc:
        if len(points) == 1:
            return [{"status": "diverged", "metrics": {"diverged": str(exc)}, "seconds": time.perf_counter() - t0}]
        half = len(points) // 2
        return run_points(base, points[:half]) + run_points(base, points[half:])
    except Exception:
        if len(points) == 1:
            raise
        return [_attempt(base, p) for p in points]
    seconds = (time.perf_counter() - t0) / len(points)
    return [{"status": "ok", "metrics": jsonable(m), "seconds": seconds} for m in metrics]


def _attempt(base, point) -> dict:
    """Run one point alone and return its record, or {"status": "raised", ...} when its run raises."""
    try:
        return run_points(base, [point])[0]
    except Exception as exc:  # noqa: BLE001 - the sweep retries it and records it
        rec = {"status": "raised", "error": f"{type(exc).__name__}: {exc}"}
        if isinstance(exc, errors.ControllerCodeError):
            rec["traceback"] = exc.traceback_text
        return rec


def batch_key(config: cfgmod.TestbedConfig) -> str:
    """Points with equal keys differ only in per-run values (``PER_RUN``) and can share a batch."""
    from udesmc.testbed.scenario import PER_RUN

    data = config.to_dict()
    for sec, name in PER_RUN:
        data[sec].pop(name, None)
    return json.dumps(data, sort_keys=True, default=str)


def batches(base: cfgmod.TestbedConfig, todo: list, workers: int) -> list[list]:
    """Group ``todo`` ((id, point) pairs) by :func:`batch_key` and cut each group into batches.

    A batch has about ``len(group) / workers`` points (at most ``BATCH_SIZE``), in the order of the points.
    """
    from udesmc.scale import montecarlo

    groups: dict[str, list] = {}
    for item in todo:
        groups.setdefault(batch_key(apply_point(base, item[1])), []).append(item)
    out = []
    for group in groups.values():
        size = max(1, min(montecarlo.BATCH_SIZE, -(-len(group) // max(1, workers))))
        out += [group[i : i + size] for i in range(0, len(group), size)]
    return out


def read_results(path, skipped: list | None = None) -> dict[str, dict]:
    """Id -> last record of ``results.jsonl``.

    A line that is not JSON (one cut by an interruption) is ignored; a JSON line that is
    not a record with a string ``id`` is skipped, and its line number appended to
    ``skipped`` when given.
    """
    out: dict[str, dict] = {}
    p = Path(path)
    if not p.exists():
        return out
    for number, line in enumerate(p.read_text(errors="replace").splitlines(), 1):
        try:
            rec = json.loads(line)
        except ValueError:
            continue  # a line cut by an interruption
        if isinstance(rec, dict) and isinstance(rec.get("id"), str):
            out[rec["id"]] = rec
        elif skipped is not None:
            skipped.append(number)
    return out


def _warn(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run_sweep(
    base: cfgmod.TestbedConfig,
    points: list[dict],
    out,
    executor: concurrent.futures.Executor,
    retries: int = RETRIES,
    task=None,
    max_tasks: int | None = None,
    warn=_warn,
    workers: int | None = None,
) -> dict:
    """Run the points not yet finished in ``out/results.jsonl``; append results as they arrive.

    By default each task is a batch of points (:func:`batches`, :func:`run_points`; ``workers``
    sizes the batches, default the core count). ``task(base, point) -> {"status", "metrics",
    "seconds"}`` instead runs one point per task. A task that raises (or a point whose run
    raises in its batch) is retried up to ``retries`` times. ``max_tasks`` stops after that many
    points have been submitted (a partial run; rerunning resumes). Returns counts: ``total``,
    ``skipped``, ``ok``, ``diverged``, ``failed``, ``submitted`` (points). Lines of
    ``results.jsonl`` that are JSON but not a record with an ``id`` are skipped with one warning
    line through ``warn``.
    """
    out = errors.out_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS
    skipped: list[int] = []
    done = read_results(path, skipped)
    if skipped:
        shown = ", ".join(map(str, skipped[:5])) + (", ..." if len(skipped) > 5 else "")
        warn(
            f'udesmc sweep: warning: {len(skipped)} line(s) of {path} are not results (no "id"; line {shown}); skipped'
        )
    todo, seen = [], set()
    for pt in points:
        pid = point_id(pt, base)
        if pid in seen:
            continue
        seen.add(pid)
        if done.get(pid, {}).get("status") not in FINISHED:
            todo.append((pid, pt))
    counts = {"total": len(seen), "skipped": len(seen) - len(todo), "ok": 0, "diverged": 0, "failed": 0, "submitted": 0}
    if max_tasks is not None:
        todo = todo[:max_tasks]
    if task is None:
        groups = batches(base, todo, workers or os.cpu_count() or 1)
        submit = lambda items: executor.submit(run_points, base, [pt for _, pt in items])  # noqa: E731
    else:
        groups = [[item] for item in todo]
        submit = lambda items: executor.submit(_one, task, base, items[0][1])  # noqa: E731
    with path.open("a+") as fh:
        fh.seek(0, os.SEEK_END)
        if fh.tell() > 0:
            fh.seek(fh.tell() - 1)
            if fh.read(1) != "\n":
                fh.write("\n")  # end a line cut by an interruption, so the next record stands alone

        def write(rec):
            try:
                fh.write(json.dumps(rec, allow_nan=False) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            except OSError as exc:  # a full disk: the points written so far stay, a rerun resumes
                raise errors.OutputError(path, exc, kept=f"the finished points before it are in {path}") from None

        def finish(pid, pt, attempt, res):
            if res.get("status") == "raised":  # the point's own run raised (in a batch, or after the retries)
                if attempt <= retries:
                    pending[submit([(pid, pt)])] = ([(pid, pt)], attempt + 1)
                    return
                rec = {
                    "id": pid,
                    "point": pt,
                    "status": "failed",
                    "attempts": attempt,
                    **{k: v for k, v in res.items() if k != "status"},
                }
            else:
                rec = {"id": pid, "point": pt, "attempts": attempt, **res}
            counts[rec["status"]] += 1
            write(rec)

        pending = {}
        for items in groups:
            pending[submit(items)] = (items, 1)
            counts["submitted"] += len(items)
        while pending:
            finished, _ = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
            for fut in finished:
                items, attempt = pending.pop(fut)
                try:
                    results = fut.result()
                except Exception as exc:  # noqa: BLE001 - any task failure is retried, then recorded
                    if attempt <= retries:
                        pending[submit(items)] = (items, attempt + 1)
                        continue
                    rec = {"status": "raised", "error": f"{type(exc).__name__}: {exc}"}
                    if isinstance(exc, errors.ControllerCodeError):
                        rec["traceback"] = exc.traceback_text  # the user's code: keep where it failed
                    results = [rec] * len(items)
                for (pid, pt), res in zip(items, results, strict=True):
                    finish(pid, pt, attempt, res)
    return counts


def _one(task, base, point) -> list:
    """Run a per-point task as a batch of one."""
    return [task(base, point)]


def sweep(
    file, executor: str = "local", scheduler: str | None = None, workers: int | None = None, out=None
) -> tuple[Path, dict]:
    """Entry point of ``udesmc sweep``: (results file, counts).

    Checks, in this order and before any run: the options, the output folder's path, the
    sweep file (every point), the scheduler; then takes the output folder's lock.
    """
    errors.choice("--executor", executor, EXECUTORS)
    check_workers(workers)
    if executor == "local" and scheduler is not None:
        raise errors.ConfigError(
            f"--scheduler = {scheduler!r} is not allowed with --executor local; allowed: "
            "--executor dask --scheduler ADDRESS, or no --scheduler"
        )
    out = errors.out_folder(out) if out is not None else Path("results") / f"sweep-{Path(file).stem}"
    base, points, retries = load_sweep(file)
    with OutputFolder(out):
        try:
            with make_executor(executor, workers, scheduler) as pool:
                counts = run_sweep(base, points, out, pool, retries, workers=workers)
        except errors.Interrupted as exc:
            done = read_results(out / RESULTS)
            ids = {point_id(pt, base) for pt in points}
            kept = sum(1 for pid in ids if done.get(pid, {}).get("status") in FINISHED)
            exc.detail = exc.detail or (
                f"; kept {kept} finished points of {len(ids)} in {out / RESULTS} (a rerun resumes the others)"
            )
            raise
    return out / RESULTS, counts
