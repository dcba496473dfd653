"""``udesmc sweep``: executors, results as they arrive, retry, resume.

A failure means finished work is repeated on resume, a failed task is not
retried (or retried without bound), or the Dask executor path is broken.
"""

import json
import textwrap
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from udesmc import jit
from udesmc.cli import main
from udesmc.scale import sweep as sw
from udesmc.testbed import config as cfgmod

SWEEP = """
[sweep]
set = ["run.t_final=0.1"]
mode = "grid"
[fields]
"controller.law" = ["proposed", "sat"]
"controller.tau" = [0.01, 0.001]
"""


@pytest.fixture
def sweep_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SWEEP)
    return path


def _lines(out):
    return [json.loads(line) for line in (out / sw.RESULTS).read_text().splitlines()]


def test_grid_and_random_points(tmp_path):
    base, points, retries = sw.load_sweep(_write(tmp_path, SWEEP))
    assert len(points) == 4 and retries == sw.RETRIES and base.run.t_final == 0.1
    rnd = _write(
        tmp_path,
        """
[sweep]
mode = "random"
samples = 5
seed = 3
[fields]
"controller.k" = { low = 2.0, high = 8.0 }
"plant.uncertainty.link_inertia" = [0.8, 1.2]
""",
    )
    _, pts, _ = sw.load_sweep(rnd)
    assert len(pts) == 5 and all(2.0 <= p["controller.k"] <= 8.0 for p in pts)
    assert {p["plant.uncertainty.link_inertia"] for p in pts} <= {0.8, 1.2}
    assert pts == sw.load_sweep(rnd)[1]  # seeded


def _write(tmp_path, text, name="x.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_local_end_to_end_and_resume(sweep_file, tmp_path, monkeypatch):
    # the pools' forked workers take the numpy path (the same numbers): the claim is the sweep's bookkeeping,
    # and each of the four fresh workers would load the compiled loop first (about 0.7 CPU-s each)
    monkeypatch.setenv(jit.ENV_SWITCH, "0")
    base, points, _ = sw.load_sweep(sweep_file)
    out = tmp_path / "out"
    with ProcessPoolExecutor(max_workers=2) as pool:
        first = sw.run_sweep(base, points, out, pool, max_tasks=3)  # interrupted after 3 tasks
    assert first["submitted"] == 3 and first["ok"] == 3
    with (out / sw.RESULTS).open("a") as fh:
        fh.write('{"id": "cut by a kill')  # a half-written line from the interruption
    with ProcessPoolExecutor(max_workers=2) as pool:
        second = sw.run_sweep(base, points, out, pool)
    assert second["skipped"] == 3 and second["submitted"] == 1 and second["ok"] == 1
    lines = (out / sw.RESULTS).read_text().splitlines()
    assert lines[3] == '{"id": "cut by a kill'  # the cut line stays alone on its line
    recs = [json.loads(x) for i, x in enumerate(lines) if i != 3]
    assert sorted(r["id"] for r in recs) == sorted(sw.point_id(p, base) for p in points)  # each point exactly once
    assert all(r["status"] == "ok" and r["metrics"]["tracking_rms"]["x1"] > 0 for r in recs)


def test_points_that_differ_in_per_run_values_share_a_batch(sweep_file):
    """law x tau: tau is a per-run value, the law is not; one batch per law, split by the workers, and a
    batch's metrics are those of its points run alone."""
    base, points, _ = sw.load_sweep(sweep_file)
    todo = [(sw.point_id(p, base), p) for p in points]
    one = sw.batches(base, todo, workers=1)
    assert [[p["controller.law"] for _, p in b] for b in one] == [["proposed", "proposed"], ["sat", "sat"]]
    assert [len(b) for b in sw.batches(base, todo, workers=2)] == [1, 1, 1, 1]
    batch = sw.run_points(base, [p for _, p in one[1]])
    for (_, p), rec in zip(one[1], batch, strict=True):
        alone = sw.run_point(base, p)
        assert rec["status"] == alone["status"] == "ok"
        assert rec["metrics"]["tracking_rms"]["x1"] == pytest.approx(alone["metrics"]["tracking_rms"]["x1"], rel=1e-12)


def test_a_diverging_point_is_isolated_in_its_batch(tmp_path, monkeypatch):
    """One point of a batch diverges: the batch is split and that point alone is recorded as diverged."""
    from udesmc import errors
    from udesmc.scale import online

    real = online.run_online

    def fake(configs, **kw):
        if any(c.controller.k > 100 for c in configs):
            raise errors.SimulationDiverged(0.05, np.zeros(4))
        return real(configs, **kw)

    monkeypatch.setattr(online, "run_online", fake)
    path = _write(
        tmp_path,
        """
[sweep]
set = ["run.t_final=0.1"]
[fields]
"controller.k" = [5.0, 1e3, 3.0]
""",
    )
    base, points, _ = sw.load_sweep(path)
    assert len(sw.batches(base, [(sw.point_id(p, base), p) for p in points], workers=1)) == 1
    assert [r["status"] for r in sw.run_points(base, points)] == ["ok", "diverged", "ok"]


class Flaky:
    """Fails the first ``fail`` attempts of every point (thread-safe counter)."""

    def __init__(self, fail):
        self.fail, self.calls, self.lock = fail, {}, threading.Lock()

    def __call__(self, base, point):
        key = sw.point_id(point)
        with self.lock:
            self.calls[key] = self.calls.get(key, 0) + 1
            n = self.calls[key]
        if n <= self.fail:
            raise ConnectionError(f"worker lost (attempt {n})")
        return {"status": "ok", "metrics": {"value": point["controller.tau"]}, "seconds": 0.0}


def test_changed_base_config_is_not_taken_as_finished(sweep_file, tmp_path):
    """Resume must not reuse results computed on another base config: the ids include the base."""
    base, points, _ = sw.load_sweep(sweep_file)
    other = cfgmod.apply_overrides(base, [f"run.t_final={base.run.t_final * 2}"])
    assert {sw.point_id(p, base) for p in points}.isdisjoint({sw.point_id(p, other) for p in points})


def test_retry_bounded_then_resume_retries_failed(sweep_file, tmp_path):
    base, points, _ = sw.load_sweep(sweep_file)
    out = tmp_path / "out"
    with ThreadPoolExecutor(2) as pool:
        counts = sw.run_sweep(base, points, out, pool, retries=2, task=Flaky(fail=2))
    assert counts["ok"] == 4 and all(r["attempts"] == 3 for r in _lines(out))
    out2 = tmp_path / "out2"
    flaky = Flaky(fail=5)
    with ThreadPoolExecutor(2) as pool:
        counts = sw.run_sweep(base, points, out2, pool, retries=1, task=flaky)
    assert counts["failed"] == 4 and all(n == 2 for n in flaky.calls.values())  # bounded: 1 + 1 retry
    assert all(r["status"] == "failed" and "worker lost" in r["error"] for r in _lines(out2))
    with ThreadPoolExecutor(2) as pool:  # failed points are tried again on resume; ok ones are not
        counts = sw.run_sweep(base, points, out2, pool, retries=0, task=Flaky(fail=0))
    assert counts["ok"] == 4 and counts["skipped"] == 0
    with ThreadPoolExecutor(2) as pool:
        counts = sw.run_sweep(base, points, out2, pool, task=Flaky(fail=0))
    assert counts["submitted"] == 0 and counts["skipped"] == 4


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip(
        "distributed", reason="dask[distributed] not installed (pip install 'udesmc[dask]')"
    )
    # one worker process on loopback: tasks and results cross a real TCP connection and pickling; its runs take
    # the numpy path (the same numbers, without loading numba and the compiled loop in the worker)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        env={jit.ENV_SWITCH: "0"},
    ) as cluster:
        yield cluster


def test_dask_local_cluster(dask_cluster, sweep_file, tmp_path):
    import distributed

    base, points, _ = sw.load_sweep(sweep_file)
    with distributed.Client(dask_cluster) as client:
        counts = sw.run_sweep(base, points[:2], tmp_path / "out", client.get_executor())
    assert counts["ok"] == 2
    assert {r["point"]["controller.tau"] for r in _lines(tmp_path / "out")} == {0.01, 0.001}


def test_dask_scheduler_address_from_cli(dask_cluster, sweep_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert (
        main(
            [
                "sweep",
                str(sweep_file),
                "--executor",
                "dask",
                "--scheduler",
                dask_cluster.scheduler_address,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "ok 4" in capsys.readouterr().out
    assert len(_lines(out)) == 4


@pytest.mark.parametrize(
    "text, needle",
    [
        ('[fields]\n"controller.bogus" = [1]\n', "controller.bogus"),
        ('[fields]\n"controller.tau" = []\n', "fields.controller.tau"),
        ('[sweep]\nmode = "latin"\n[fields]\n"controller.tau" = [0.01]\n', "sweep.mode"),
        ('[fields]\n"controller.tau" = [-1.0]\n', "tau"),
        ('[fields]\n"controller.k" = { low = 1.0, high = 2.0 }\n', "fields.controller.k"),
        ("not toml [", "not valid TOML"),
    ],
)
def test_bad_sweep_file_exit_2(tmp_path, capsys, text, needle):
    path = _write(tmp_path, text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not (tmp_path / "o").exists()  # checked before any work


def test_cli_errors_exit_2(sweep_file, tmp_path, capsys):
    assert main(["sweep", str(tmp_path / "missing.toml")]) == 2
    assert main(["sweep", str(sweep_file), "--executor", "ray", "--out", str(tmp_path / "o")]) == 2
    assert main(["sweep", str(sweep_file), "--workers", "0", "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.count("\n") == 3


PLUGINS = """
import numpy as np

class PD:
    def __init__(self, ctx):
        self.sample_time, self.reference, self.signals = ctx.sample_time, ctx.reference, {}
    def reset(self):
        pass
    def step(self, t, y):
        return 4.74 * (self.reference(t) - y[:, 0]) - 0.213 * y[:, 2] + 0.2 * y[:, 3]

class Raises(PD):
    def step(self, t, y):
        return 1.0 / 0.0
"""


def test_dask_workers_run_a_plugin_at_its_absolute_path(dask_cluster, tmp_path):
    """The LocalCluster's worker process loads the user's file from the path in the point and returns
    the run; a user's exception comes back with its traceback text in the record."""
    import distributed

    plugin_dir = tmp_path / "plugins"
    plugin_dir.mkdir()
    (plugin_dir / "pd.py").write_text(PLUGINS)
    (plugin_dir / "s.toml").write_text(
        textwrap.dedent("""
        [sweep]
        set = ["run.t_final=0.1", "plant.engine=\\"analytic\\"", "controller.sample_time=0.001", "plant.timestep=0.001"]
        retries = 0
        [fields]
        "controller.law" = ["pd.py:PD", "pd.py:Raises"]
    """)
    )
    base, points, retries = sw.load_sweep(plugin_dir / "s.toml")
    with distributed.Client(dask_cluster) as client:
        counts = sw.run_sweep(base, points, tmp_path / "out", client.get_executor(), retries)
    assert counts["ok"] == 1 and counts["failed"] == 1
    recs = {
        r["point"]["controller.law"].rsplit("/", 1)[1]: r
        for r in map(json.loads, (tmp_path / "out" / sw.RESULTS).read_text().splitlines())
    }
    assert recs["pd.py:PD"]["status"] == "ok"
    assert "ControllerCodeError" in recs["pd.py:Raises"]["error"]
    assert "return 1.0 / 0.0" in recs["pd.py:Raises"]["traceback"]


# ---------------------------------------------------------------- large inputs refused before work
def _grid_file(tmp_path, fields: int, values: int):
    lines = ["[sweep]", 'set = ["run.t_final=0.05"]', "[fields]"]
    keys = ["controller.tau", "controller.rho", "controller.k", "controller.alpha", "disturbance.amplitude"]
    keys += ["reference.amplitude", "plant.uncertainty.link_inertia", "plant.uncertainty.spring_stiffness"]
    for key in keys[:fields]:
        lines.append(f'"{key}" = [' + ", ".join(f"{0.1 + 0.01 * i:.2f}" for i in range(values)) + "]")
    return _write(tmp_path, "\n".join(lines) + "\n")


@pytest.mark.claims
def test_a_sweep_of_10_to_the_8_points_is_refused_from_its_shape_before_any_point_is_built(
    tmp_path, capsys, monkeypatch
):
    """8 fields of 10 values: exit 2 with one line naming the 10^8 points and the limit, and no point is ever
    enumerated or built (itertools.product and apply_point are replaced by functions that fail)."""
    from udesmc.scale import sweep_file

    def enumerates(*args, **kwargs):
        raise AssertionError("the sweep was expanded before its size was checked")

    monkeypatch.setattr(sweep_file.itertools, "product", enumerates)
    monkeypatch.setattr(sweep_file, "apply_point", enumerates)
    path = _grid_file(tmp_path, 8, 10)
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == [
        "udesmc: error: [fields] = a grid of 10 x 10 x 10 x 10 x 10 x 10 x 10 x 10 = 100000000 points is not "
        f"allowed; allowed: at most {sweep_file.MAX_POINTS} points (udesmc.scale.sweep_file.MAX_POINTS; split "
        'the sweep, or use mode = "random")'
    ]
    assert sweep_file.MAX_POINTS == 10**6 and not (tmp_path / "o").exists()


def test_a_random_sweep_over_the_limit_is_refused_and_one_at_the_limit_is_counted_not_expanded(tmp_path, capsys):
    from udesmc.scale import sweep_file

    path = _write(tmp_path, '[sweep]\nmode = "random"\nsamples = 1000001\n[fields]\n"controller.tau" = [0.01]\n')
    assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "udesmc: error: sweep.samples = 1000001 is not allowed; allowed: an integer 1 <= n <= 1000000 "
        "(udesmc.scale.sweep_file.MAX_POINTS)"
    ]
    # the count comes from the shape: 10^6 grid points are within the limit and counted without a product
    assert sweep_file.check_point_count("grid", {"a": [0] * 1000, "b": [0] * 1000}, None) == 10**6


def test_the_refusal_of_a_huge_sweep_comes_before_the_simulation_is_imported(tmp_path):
    """In a fresh process: exit 2 with the simulation and scipy.stats (the Monte Carlo sampler, 1.4 s of
    imports) never imported: the check reads the file's shape only. A deadline on the process, not a speed
    criterion."""
    import subprocess
    import sys

    path = _grid_file(tmp_path, 8, 10)
    code = (
        "import sys; from udesmc import cli; rc = cli.main(['sweep', "
        f"{str(path)!r}, '--out', {str(tmp_path / 'o')!r}]); "
        "print(rc, *[m in sys.modules for m in ('scipy.stats', 'udesmc.simulation', 'udesmc.scale.montecarlo')])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.split() == ["2", "False", "False", "False"], (proc.stdout, proc.stderr)
    assert "100000000 points" in proc.stderr and proc.stderr.count("\n") == 1
