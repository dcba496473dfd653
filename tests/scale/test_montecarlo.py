"""``udesmc montecarlo``: sampling, batching, report, errors.

A failure means the uncertainty set is not sampled as documented, batches
mix up plants, or the report misstates the distribution or the specification.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

from udesmc import errors
from udesmc.cli import main
from udesmc.scale import montecarlo as mc
from udesmc.testbed.config import TestbedConfig as Config  # not "Test*": pytest would try to collect it
from udesmc.testbed.config import apply_overrides
from udesmc.testbed.scenario import run_scenarios

SHORT = ["run.t_final=0.2"]


def test_latin_hypercube_is_stratified_and_seeded():
    n = 16
    f = mc.sample_factors(n, seed=5)
    assert f.shape == (n, len(mc.FACTORS))
    assert np.all((f >= 1 - mc.UNCERTAINTY) & (f <= 1 + mc.UNCERTAINTY))
    # one sample in each of the n equal strata of [0.6, 1.4], per factor
    strata = np.floor((f - (1 - mc.UNCERTAINTY)) / (2 * mc.UNCERTAINTY) * n).astype(int)
    for j in range(f.shape[1]):
        assert sorted(strata[:, j]) == list(range(n))
    np.testing.assert_array_equal(f, mc.sample_factors(n, seed=5))
    assert not np.array_equal(f, mc.sample_factors(n, seed=6))


def test_batch_size_follows_the_workers_and_the_memory_cap():
    short = apply_overrides(Config(), SHORT)
    assert mc.batch_size_for(short) == mc.BATCH_SIZE
    assert mc.batch_size_for(short, n=64, workers=2) == 32  # every worker gets a batch
    assert mc.batch_size_for(short, 8, n=64, workers=2) == 8  # the requested size is the most
    long = Config()  # 10 s at 0.1 ms: 100001 samples
    expected = mc.MEMORY_BUDGET_BYTES // (mc.BYTES_PER_PLANT_SAMPLE * 100001)
    assert mc.batch_size_for(long, keep_trajectories=True) == expected < mc.BATCH_SIZE
    # online metrics keep the voltage and sigma of the window only: memory does not cap a batch of 64
    assert mc.batch_size_for(long, keep_trajectories=False) == mc.BATCH_SIZE


def test_end_to_end_small(tmp_path):
    out = tmp_path / "mc"
    assert (
        main(
            [
                "montecarlo",
                "--n",
                "4",
                "--seed",
                "2",
                "--controller",
                "proposed",
                "--controller",
                "sat",
                "--batch-size",
                "3",
                "--out",
                str(out),
                *sum((["--set", s] for s in SHORT), []),
            ]
        )
        == 0
    )
    res = json.loads((out / "montecarlo.json").read_text())
    expected = mc.batch_size_for(apply_overrides(Config(), SHORT), 3, n=4, workers=mc.workers_for())
    assert res["n"] == 4 and res["batch_size"] == expected and set(res["controllers"]) == {"proposed", "sat"}
    assert res["specification"] == {"tracking_rms_max_rad": 0.025, "saturation_fraction_max": 0.05}
    for c in res["controllers"].values():
        assert len(c["runs"]) == 4
        rms = [r["metrics"]["tracking_rms"]["x1"] for r in c["runs"]]
        assert c["summary"]["tracking_rms_x1"]["max"] == pytest.approx(max(rms), rel=1e-12)
        assert c["worst_plant"]["index"] == int(np.argmax(rms))
        met = [
            r <= 0.025 and run["metrics"]["saturation_fraction"] <= 0.05 for r, run in zip(rms, c["runs"], strict=True)
        ]
        assert c["fraction_meeting_spec"] == pytest.approx(np.mean(met))
    # the batches equal a single run of the worst plant (no mixing across the batch axis)
    c = res["controllers"]["sat"]
    worst = c["worst_plant"]
    cfg = apply_overrides(Config(), [*SHORT, 'controller.law="sat"'])
    cfg = mc._plant_config(cfg, "sat", [worst["factors"][k] for k in mc.FACTORS], mc.FACTORS)
    single = run_scenarios([cfg]).metrics[0]
    assert single["tracking_rms"]["x1"] == pytest.approx(worst["metrics"]["tracking_rms"]["x1"], rel=1e-10)
    for name in ("montecarlo.md", *(f"hist_{k}.png" for k in mc.HISTOGRAMS)):
        assert (out / name).stat().st_size > 0
    assert not (out / "traces.npz").exists()  # metrics only unless asked


def test_diverging_plant_is_isolated(monkeypatch):
    real = mc.online.run_online

    def fake(configs, **kw):
        if any(c.plant.uncertainty["link_inertia"] > 1.2 for c in configs):
            raise errors.SimulationDiverged(0.1, np.zeros(4))
        return real(configs, **kw)

    monkeypatch.setattr(mc.online, "run_online", fake)
    res = mc.run_montecarlo(4, seed=1, controllers=("sat",), base=apply_overrides(Config(), SHORT), workers=1)
    c = res["controllers"]["sat"]
    bad = [p["link_inertia"] > 1.2 for p in res["plants"]]
    assert c["diverged"] == sum(bad) >= 1
    assert [r["metrics"] is None for r in c["runs"]] == bad
    assert c["fraction_meeting_spec"] <= 1 - np.mean(bad)
    assert res["plants"][c["worst_plant"]["index"]]["link_inertia"] > 1.2


def test_online_metrics_equal_the_full_trajectory_path():
    """The metrics a batch computes online (no trajectory kept) are those of run_metrics on the full
    trajectory of the same batch: counts, maxima and the window's spectra the same numbers, the
    sums of squares added in the same order (rtol 1e-12 covers the per-block lumped uncertainty)."""
    base = apply_overrides(
        Config(), ["run.t_final=0.4", "sensors.encoder_counts=4096", "plant.computation_delay_samples=2"]
    )
    online = mc.run_montecarlo(3, seed=4, controllers=("proposed", "sat"), base=base, batch_size=3, workers=1)
    full = mc.run_montecarlo(
        3, seed=4, controllers=("proposed", "sat"), base=base, batch_size=3, workers=1, keep_trajectories=True
    )
    assert online["batch_size"] == full["batch_size"] == 3

    def flat(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from flat(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v

    for law in ("proposed", "sat"):
        for a, b in zip(online["controllers"][law]["runs"], full["controllers"][law]["runs"], strict=True):
            fa, fb = dict(flat(a["metrics"])), dict(flat(b["metrics"]))
            assert fa.keys() == fb.keys()
            for key in fa:
                if fa[key] is None or fb[key] is None:
                    assert fa[key] is fb[key], key
                else:
                    assert fa[key] == pytest.approx(fb[key], rel=1e-12, abs=1e-300), (law, key)
            assert a["meets_spec"] == b["meets_spec"]


def test_workers_give_the_numbers_of_one_process():
    base = apply_overrides(Config(), SHORT)
    one = mc.run_montecarlo(4, seed=3, controllers=("sat",), base=base, workers=1)
    two = mc.run_montecarlo(4, seed=3, controllers=("sat",), base=base, workers=2)
    assert one["batch_size"] == 4 and two["batch_size"] == 2 and two["workers"] == 2
    rms = lambda r: [x["metrics"]["tracking_rms"]["x1"] for x in r["controllers"]["sat"]["runs"]]  # noqa: E731
    np.testing.assert_allclose(rms(one), rms(two), rtol=1e-12)


@pytest.mark.parametrize(
    "args",
    [["--n", "0"], ["--controller", "pid"], ["--sampling", "sobol"], ["--spec-rms", "-1"], ["--batch-size", "0"]],
)
def test_bad_input_exit_2(args, tmp_path, capsys):
    assert main(["montecarlo", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("udesmc: error:")


def test_keep_trajectories(tmp_path):
    out = tmp_path / "mc"
    assert (
        main(
            [
                "montecarlo",
                "--n",
                "2",
                "--controller",
                "sat",
                "--keep-trajectories",
                "--out",
                str(out),
                "--set",
                "run.t_final=0.1",
            ]
        )
        == 0
    )
    with np.load(out / "traces.npz") as z:
        assert {"sat/0/y", "sat/1/y_m", "sat/1/voltage", "sat/0/sigma", "sat/0/t"} <= set(z.files)
        assert z["sat/0/y"].shape == ((1001 - 1) // mc.TRACE_STRIDE + 1,)  # every TRACE_STRIDE-th of 1001 samples


@pytest.mark.claims
def test_n_over_the_limit_is_refused_before_any_plant_is_sampled(tmp_path, capsys, monkeypatch):
    """--n = MAX_PLANTS + 1 (the documented limit, 100 000): exit 2, one line naming the value and the limit,
    and neither the sampling nor a run starts (both replaced by functions that fail)."""

    def starts(*args, **kwargs):
        raise AssertionError("work started before --n was checked")

    monkeypatch.setattr(mc.qmc, "LatinHypercube", starts)
    monkeypatch.setattr(mc, "run_montecarlo", starts)
    assert mc.MAX_PLANTS == 100_000
    assert main(["montecarlo", "--n", "100001", "--out", str(tmp_path / "x")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        "udesmc: error: --n = 100001 is not allowed; allowed: an integer 1 <= n <= 100000"
    ]
    assert not (tmp_path / "x").exists()


def test_n_over_the_limit_is_refused_before_the_study_or_scipy_stats_is_imported(tmp_path):
    """In a fresh process: exit 2 with the one line, and neither udesmc.scale.montecarlo nor scipy.stats loaded."""
    code = (
        "import sys; from udesmc import cli; "
        f"rc = cli.main(['montecarlo', '--n', str(10**12), '--out', {str(tmp_path / 'x')!r}]); "
        "print(rc, 'udesmc.scale.montecarlo' in sys.modules, 'scipy.stats' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["2", "False", "False"]
    assert done.stderr.splitlines() == [
        "udesmc: error: --n = 1000000000000 is not allowed; allowed: an integer 1 <= n <= 100000"
    ]
    assert not (tmp_path / "x").exists()
