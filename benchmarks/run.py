"""Speed of the testbed, measured side by side in one process: ``python benchmarks/run.py --out bench.json``.

The machine is shared and its load changes from second to second, so every
ratio is taken from timings made back to back in this run (a raw timing, then
the timing it is compared with), ``--repeats`` times (default 3): the key is
the median of the pairs' ratios and ``*_pairs`` lists them all. The process has
the settings of the ``udesmc`` commands (:func:`udesmc.runtime.set_process_environment`,
made before numpy is loaded; ``openblas_num_threads`` in bench.json). Figures (keys
of bench.json):

raw_mujoco_steps_per_s
    ``mj_step`` of the default rig model (Sec. 6 plant, RK4, 0.1 ms) in C: one
    open-loop ``mujoco.rollout`` on the calling thread, no Python per step.
    The limit of one core. (``raw_mujoco_python_loop_steps_per_s``: the same
    steps called one by one from Python.)
single_run_steps_per_s, single_run_to_raw
    The default ``udesmc run`` scenario (N = 1, 1 physics step per control
    period, 10 s = 100000 steps) through :func:`udesmc.simulation.rig.simulate_rig`
    (the loop and the derived signals), as ``udesmc run`` runs it: compiled when
    numba is installed (``compiled_loop``). ``single_run_to_raw``: its steps/s over
    the raw steps/s of the pair. (``single_run_numpy_to_raw``: the same with the
    compiled path switched off, one pair.)
controller_overhead_us_per_step
    The closed loop's time per control step minus the time of the plant's own
    stepping in the same engine (the compiled ``read`` + ``advance`` of the plant's
    kernel at a fixed voltage, or ``plant.state`` + ``plant.advance`` without numba):
    controller, sensors, reference model and the loop's bookkeeping. Median of
    pairs. (``loop_overhead_vs_raw_us_per_step``: the loop minus the raw step;
    ``controller_step_us``: the controller's Python ``step`` alone.)
batched_steps_per_s, batch_size, ratio_batched_to_raw, ratio_rollout_to_raw
    The same scenario on ``BATCH`` plants sampled from the uncertainty set in
    one lockstep batch (``stepping="auto"``: ``mujoco.batch.Batch`` on one
    thread per core, the caller's included), physics steps of all plants per
    second, over the raw steps/s of the pair. ``ratio_rollout_to_raw``: the
    same batch on ``mujoco.rollout`` (a persistent pool of one thread per core
    besides the caller), timed in the same round of pairs.
vector_steps_per_s, vector_to_sync_ratio
    ``gymnasium.make_vec(ENV_ID, num_envs=64, vectorization_mode="vector_entry_point")``
    (the native vector env, ``uncertainty=True``, the env's default 500 Hz: 20
    physics steps per env step): env steps (one env, one control period) per
    second, and the median ratio of back-to-back pairs of wall times (the
    ``SyncVectorEnv`` of the single env, then the native one, 20 steps each).
    ``*_10khz``: the same at 10 kHz (one physics step per env step).
montecarlo_efficiency
    ``udesmc montecarlo --n 64`` (the default 10 s scenario, the controllers
    proposed and sat, its report written to a temporary folder): plant-steps per
    second over (raw steps/s x cores), the raw rate the mean of timings just
    before and just after. (``montecarlo_cpu_efficiency``: raw CPU time per step
    over the CPU time of all processes per plant-step, which the machine's
    other load does not change; ``montecarlo_load_average``: the 1-minute load
    before and after.)
solve_ivp_speedup
    Sec. 5, the sat law of Table 1 (eps = 0.02, 0.2, 2; sinusoidal and
    sawtooth d: the 6 runs of the table) over the printed horizon 4 pi s.
    Reference: the continuous closed loop through ``solve_ivp`` (RK45,
    rtol 1e-8, atol 1e-10), one run after the other. Ours: the 6 runs as one
    batch through :func:`udesmc.simulation.simulate_linear` at the coarsest
    sample time h (equal to the integration step) in ``LADDER`` whose RMS of
    sigma over [2 pi, 4 pi] is within 1 % of the reference for every run.
    The speed-up is the median ratio of back-to-back pairs of wall times
    (reference, ours). (``solve_ivp_speedup_single``:
    one run, N = 1, the eps = 0.02 sinusoidal case, at its own coarsest h.)
rerun_overhead_fraction, rrd_bytes_default_run
    Writing the single run's Rerun recording as ``udesmc run`` writes it (into a new
    file, as the default run's new folder), as a fraction of its simulation time
    (median of ``RERUN_PAIRS`` back-to-back pairs: simulate, then write), and the size
    of that ``run.rrd`` in bytes. (``rerun_overwrite_s``: writing over an existing
    ``run.rrd``, which adds the removal of the old file; ``rerun_import_s``: ``import
    rerun`` in a fresh interpreter, which a ``udesmc run`` pays once on top, outside
    this fraction.)

``--scaling`` instead writes the key ``scaling`` (wall time of a 0.05 s run against
the batch size N = 1 .. 1024 for the batched engine, on the compiled loop, on
``mujoco.batch`` and on ``mujoco.rollout``, with the physics bound N x steps / raw steps/s on one
core and on every core) into the JSON (keeping the other keys of an existing file, so
``--scaling --out bench.json`` after a full run adds it to that run's bench.json) and
the figure ``scaling.png`` next to it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from udesmc import runtime

# the process settings of the `udesmc` commands (udesmc.cli.main makes them first), before numpy is loaded:
# OpenBLAS reads OPENBLAS_NUM_THREADS only then. Without it, OpenBLAS's worker thread spins for tens of ms
# after the simulation's last matrix product and takes a core from Rerun's encoder during the write
# (rerun_overhead_fraction), a cost that `udesmc run` does not have.
runtime.set_process_environment()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import rollout  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

from udesmc import jit  # noqa: E402
from udesmc.control import ControllerConfig, SlidingModeController  # noqa: E402
from udesmc.plants import UncertainLinearPlant  # noqa: E402
from udesmc.reports import package_versions  # noqa: E402
from udesmc.scale.montecarlo import FACTORS, sample_factors  # noqa: E402
from udesmc.signals import Disturbance, DisturbanceBank  # noqa: E402
from udesmc.simulation import kernel, simulate_linear  # noqa: E402
from udesmc.simulation.rig import simulate_parts  # noqa: E402
from udesmc.testbed.config import TestbedConfig, apply_overrides  # noqa: E402
from udesmc.testbed.scenario import build, run_metrics  # noqa: E402

BATCH = 256
BATCH_T = 0.2  # s per plant in the batch (2000 steps x 256 plants)
RAW_STEPS = 20000
#: plants of the Monte Carlo timing (`udesmc montecarlo --n 64`)
MC_N = 64
#: batch sizes and run length of --scaling
SCALING_N = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024)
SCALING_T = 0.05
#: Sec. 5 (experiments/section5.toml): plant, surface, gains
S5 = dict(
    A=np.array([[0.0, 1.0], [-2.0, -3.0]]),
    b=np.array([0.0, 1.0]),
    dA=np.array([[0.0, 0.0], [-1.0, -2.0]]),
    db=np.array([0.0, -0.4]),
    s=np.array([4.0, 1.0]),
    x0=np.array([1.0, 0.0]),
    k=5.0,
    rho=5.0,
)
S5_T = 4 * math.pi
S5_WINDOW = (2 * math.pi, 4 * math.pi)
S5_CASES = [(kind, eps) for kind in ("sinusoidal", "sawtooth") for eps in (0.02, 0.2, 2.0)]
LADDER = (1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3, 1e-2, 2e-2, 5e-2, 1e-1)


def timed(fn, repeats):
    """(median, min, max) wall seconds of fn() over repeats, and the last result."""
    times, result = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times), max(times), result


# --------------------------------------------------------------------------- MuJoCo
def _raw_timer():
    """Return the model, its data and a function timing RAW_STEPS open-loop mj_step calls in C.

    The function runs one ``mujoco.rollout`` on the calling thread.
    """
    plant = build([TestbedConfig()], stepping="loop").plant
    m = plant.models[0]
    d = mujoco.MjData(m)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    s0 = np.zeros(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, s0, spec)
    ctrl = np.zeros((1, RAW_STEPS, m.nu))
    pool = rollout.Rollout(nthread=0)
    out = np.zeros((1, RAW_STEPS, s0.size))

    def raw():
        return pool.rollout([m], [d], s0[None], ctrl, nstep=RAW_STEPS, state=out, skip_checks=True)

    raw()  # the first call pays for the output's pages: warm, as every timing after it
    return m, d, raw


def bench_raw(repeats):
    """Time RAW_STEPS steps of the default rig model in C (rollout) and called one by one from Python."""
    m, d, raw = _raw_timer()
    med, lo, hi, _ = timed(raw, repeats)

    def python_loop():
        for _ in range(RAW_STEPS):
            mujoco.mj_step(m, d)

    pmed, _, _, _ = timed(python_loop, repeats)
    return {
        "raw_mujoco_steps_per_s": RAW_STEPS / med,
        "raw_mujoco_spread_steps_per_s": [RAW_STEPS / hi, RAW_STEPS / lo],
        "raw_mujoco_python_loop_steps_per_s": RAW_STEPS / pmed,
    }


def _plant_only_timer(plant, steps):
    """Return a function timing ``steps`` control periods of the plant alone at 0 V in the engine the loop uses."""
    x, u, d = np.zeros((plant.batch, 4)), np.zeros(plant.batch), np.zeros((plant.batch, 1))
    state = plant.kernel() if jit.available() and hasattr(plant, "kernel") else None
    if state is not None:
        fn = jit.compile(_plant_steps)
        return lambda: (plant.reset(), fn(state, steps, x, u, d))
    return lambda: (plant.reset(), [(plant.state(x), plant.advance(u, d)) for _ in range(steps)])


def _plant_steps(state, steps, x, u, d):
    for _ in range(steps):
        kernel.read(state, x)
        kernel.advance(state, u, d)


def bench_single(repeats):
    """Time the default ``udesmc run`` scenario against raw mj_step in pairs, and its controller alone.

    Returns the figures and ``(config, trajectory, loop)`` for :func:`bench_rerun`.
    """
    cfg = TestbedConfig()
    t_final = cfg.run.t_final
    parts = build([cfg], stepping="loop")
    plant, ctrl, sens = parts.plant, parts.controller, parts.sensors
    K = int(round(t_final / cfg.controller.sample_time))

    def loop():
        return simulate_parts(parts, t_final)

    compiled = kernel.compiled_body(plant, sens, parts.reference_model, ctrl)
    loop()  # compiles or loads the compiled loop, outside the timings
    plant_only = _plant_only_timer(plant, K)
    plant_only()
    _, _, raw = _raw_timer()
    ratios, overheads, vs_raw, times, traj = [], [], [], [], None
    for _ in range(repeats):
        t_raw, _, _, _ = timed(raw, 1)
        t_loop, _, _, traj = timed(loop, 1)
        t_plant, _, _, _ = timed(plant_only, 1)
        times.append(t_loop)
        ratios.append((K / t_loop) / (RAW_STEPS / t_raw))
        overheads.append((t_loop - t_plant) / K * 1e6)
        vs_raw.append((t_loop / K - t_raw / RAW_STEPS) * 1e6)
    with jit.disabled():
        t_raw, _, _, _ = timed(raw, 1)
        t_np, _, _, _ = timed(loop, 1)
    xm = np.zeros((1, 4))

    def controller_only():
        ctrl.reset()
        for k in range(K):
            ctrl.step(k * cfg.controller.sample_time, xm)

    cmed, _, _, _ = timed(controller_only, 1)
    med = statistics.median(times)
    return {
        "single_run_steps_per_s": K / med,
        "single_run_spread_steps_per_s": [K / max(times), K / min(times)],
        "single_run_to_raw": statistics.median(ratios),
        "single_run_to_raw_pairs": ratios,
        "compiled_loop": compiled is not None,
        "single_run_numpy_to_raw": (K / t_np) / (RAW_STEPS / t_raw),
        "controller_overhead_us_per_step": statistics.median(overheads),
        "controller_overhead_us_per_step_pairs": overheads,
        "loop_overhead_vs_raw_us_per_step": statistics.median(vs_raw),
        "controller_step_us": cmed / K * 1e6,
    }, (cfg, traj, loop)


def bench_batched(repeats):
    """Time the lockstep batch on MuJoCo's two supported batched engines, each against raw in the same pairs."""
    base = apply_overrides(TestbedConfig(), [f"run.t_final={BATCH_T}"])
    cfgs = [
        apply_overrides(base, [f"plant.uncertainty.{k}={float(v)!r}" for k, v in zip(FACTORS, f, strict=True)])
        for f in sample_factors(BATCH, seed=0)
    ]
    K = int(round(BATCH_T / base.controller.sample_time))
    _, _, raw = _raw_timer()
    engines = {"auto": build(cfgs), "rollout": build(cfgs, stepping="rollout")}

    def run(parts):
        return simulate_parts(parts, BATCH_T)

    times = {name: [] for name in engines}
    ratios = {name: [] for name in engines}
    for parts in engines.values():
        run(parts)  # thread pools and first-call costs outside the timings
    for _ in range(repeats):
        for name, parts in engines.items():
            t_raw, _, _, _ = timed(raw, 1)
            t_batch, _, _, _ = timed(lambda parts=parts: run(parts), 1)
            times[name].append(t_batch)
            ratios[name].append((BATCH * K / t_batch) / (RAW_STEPS / t_raw))
    med, lo, hi = statistics.median(times["auto"]), min(times["auto"]), max(times["auto"])
    plant = engines["auto"].plant
    info = {
        "batched_steps_per_s": BATCH * K / med,
        "batched_spread_steps_per_s": [BATCH * K / hi, BATCH * K / lo],
        "ratio_batched_to_raw": statistics.median(ratios["auto"]),
        "ratio_batched_to_raw_pairs": ratios["auto"],
        "ratio_rollout_to_raw": statistics.median(ratios["rollout"]),
        "ratio_rollout_to_raw_pairs": ratios["rollout"],
        "batch_size": BATCH,
        "batched_stepping": plant.stepping,
        "batched_threads": plant.threads,
        "rollout_threads": engines["rollout"].plant.threads,
    }
    for parts in engines.values():
        parts.plant.close()
    return info


#: envs of the vector-env timing, and env steps per timing
VECTOR_N = 64
VECTOR_STEPS = 20


def bench_vector(repeats, n=VECTOR_N):
    """Time the native vector env against Gymnasium's SyncVectorEnv of the single env, in back-to-back pairs.

    At the env's default control rate (500 Hz: 20 physics steps per env step) and at 10 kHz (one).
    """
    import gymnasium

    import udesmc.gym as ugym

    out = {"vector_num_envs": n}
    for label, rate in (("", ugym.DEFAULT_CONTROL_RATE_HZ), ("_10khz", 10000.0)):
        kwargs = dict(control_rate_hz=rate, uncertainty=True)
        native = gymnasium.make_vec(ugym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
        sync = gymnasium.make_vec(ugym.ENV_ID, num_envs=n, vectorization_mode="sync", **kwargs)
        actions = np.zeros((n, 1))
        for env in (native, sync):
            env.reset(seed=0)
            for _ in range(3):
                env.step(actions)

        def steps(env, actions=actions):
            for _ in range(VECTOR_STEPS):
                env.step(actions)

        pairs, t_native = [], []
        for _ in range(repeats):
            t_s, _, _, _ = timed(lambda sync=sync: steps(sync), 1)
            t_v, _, _, _ = timed(lambda native=native: steps(native), 1)
            pairs.append(t_s / t_v)
            t_native.append(t_v)
            t_sync = t_s
        out[f"vector_steps_per_s{label}"] = n * VECTOR_STEPS / statistics.median(t_native)
        out[f"sync_vector_steps_per_s{label}"] = n * VECTOR_STEPS / t_sync
        out[f"vector_to_sync_ratio{label}"] = statistics.median(pairs)
        out[f"vector_to_sync_ratio{label}_pairs"] = pairs
        out[f"vector_substeps{label}"] = native.unwrapped.substeps
        native.close()
        sync.close()
    return out


#: back-to-back pairs (simulate, write) of rerun_overhead_fraction
RERUN_PAIRS = 7


def bench_rerun(single, repeats):
    """Time the recording's write against the simulation, in back-to-back pairs (simulate, then write)."""
    from udesmc.recording import write_recording
    from udesmc.testbed.run import run_recording

    cfg, traj, loop = single
    rec = run_recording(cfg, traj)  # what `udesmc run` records (run.record_rate_hz, run.scene_rate_hz)
    ratios, writes, sims = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        write_recording(Path(tmp) / "warm" / "run.rrd", [rec])  # Rerun's first stream in this process
        # a 40-60 ms write against a 1 s run: the machine's noise moves single pairs by 20 %, so this
        # ratio takes more pairs than the others (RERUN_PAIRS, at least --repeats)
        for i in range(max(repeats, RERUN_PAIRS)):
            t_sim, _, _, _ = timed(loop, 1)
            # a new file each time, as the default `udesmc run` writes into a new timestamped folder;
            # writing over an existing run.rrd adds the removal of the old file (rerun_overwrite_s)
            t_write, _, _, _ = timed(lambda i=i: write_recording(Path(tmp) / f"run{i}" / "run.rrd", [rec]), 1)
            ratios.append(t_write / t_sim)
            writes.append(t_write)
            sims.append(t_sim)
        path = Path(tmp) / "run0" / "run.rrd"
        size = path.stat().st_size
        over, _, _, _ = timed(lambda: write_recording(path, [rec]), repeats)
    run_metrics(traj, cfg.plant.voltage_limit or None)  # part of a run, not of the recording
    code = "import time; t = time.perf_counter(); import rerun; print(time.perf_counter() - t)"
    imports = [
        float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout)
        for _ in range(repeats)
    ]
    return {
        "rerun_overhead_fraction": statistics.median(ratios),
        "rerun_overhead_fraction_pairs": ratios,
        "rerun_import_s": statistics.median(imports),
        "rerun_write_s": statistics.median(writes),
        "rerun_overwrite_s": over,
        "rerun_simulation_s": statistics.median(sims),
        "rrd_bytes_default_run": size,
    }


def bench_montecarlo(n=MC_N):
    """``udesmc montecarlo --n n`` (default controllers and scenario), raw timed just before and after."""
    from udesmc.scale.montecarlo import montecarlo

    cores = os.cpu_count() or 1
    _, _, raw = _raw_timer()
    load0 = os.getloadavg()[0]
    c0 = time.process_time()
    t_raw0, _, _, _ = timed(raw, 1)
    raw_cpu = (time.process_time() - c0) / RAW_STEPS
    cfg = TestbedConfig()
    steps = 2 * n * int(round(cfg.run.t_final / cfg.controller.sample_time))  # proposed and sat
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s0 = resource.getrusage(resource.RUSAGE_SELF)
    with tempfile.TemporaryDirectory() as tmp:
        t_mc, _, _, _ = timed(lambda: montecarlo(n=n, out=Path(tmp) / "mc"), 1)
        with open(Path(tmp) / "mc" / "montecarlo.json") as fh:
            res = json.load(fh)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    s1 = resource.getrusage(resource.RUSAGE_SELF)
    t_raw1, _, _, _ = timed(raw, 1)
    cpu = sum(getattr(b, f) - getattr(a, f) for a, b in ((r0, r1), (s0, s1)) for f in ("ru_utime", "ru_stime"))
    raw_rate = RAW_STEPS / ((t_raw0 + t_raw1) / 2)
    return {
        "montecarlo_efficiency": (steps / t_mc) / (raw_rate * cores),
        "montecarlo_s": t_mc,
        "montecarlo_plant_steps_per_s": steps / t_mc,
        "montecarlo_plant_steps": steps,
        "montecarlo_raw_steps_per_s": [RAW_STEPS / t_raw0, RAW_STEPS / t_raw1],
        "montecarlo_cpu_efficiency": raw_cpu * steps / cpu,
        "montecarlo_cpu_s": cpu,
        "montecarlo_batch_size": res["batch_size"],
        "montecarlo_workers": res.get("workers"),
        "montecarlo_load_average": [load0, os.getloadavg()[0]],
        "cores": cores,
    }


def bench_scaling(out_png, sizes=SCALING_N, t_final=SCALING_T):
    """Wall time against the batch size for the compiled loop and for rollout, with the physics bound."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cores = os.cpu_count() or 1
    _, _, raw = _raw_timer()
    base = apply_overrides(TestbedConfig(), [f"run.t_final={t_final}"])
    K = int(round(t_final / base.controller.sample_time))
    rows = []
    for n in sizes:
        cfgs = [
            apply_overrides(base, [f"plant.uncertainty.{k}={float(v)!r}" for k, v in zip(FACTORS, f, strict=True)])
            for f in sample_factors(n, seed=0)
        ]
        row = {"n": n, "plant_steps": n * K}
        for engine in ("loop", "batch", "rollout"):
            if engine == "loop" and not jit.available():
                continue
            if engine in ("batch", "rollout") and n < 2:
                continue
            parts = build(cfgs, stepping=engine)

            def run(parts=parts):  # called within this iteration; the default binds this iteration's parts
                return simulate_parts(parts, t_final)

            run() if n <= 64 else None  # warm (compiled code, thread pool) outside the timing
            t_raw, _, _, _ = timed(raw, 1)
            t_run, _, _, _ = timed(run, 1)
            parts.plant.close()
            row[f"{engine}_s"] = t_run
            row[f"{engine}_bound_one_core_s"] = n * K * t_raw / RAW_STEPS
        rows.append(row)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ns = np.array([r["n"] for r in rows], dtype=float)
    engines = (
        ("loop", "compiled loop (one process)"),
        ("batch", f"mujoco.batch ({cores} threads)"),
        ("rollout", f"mujoco.rollout ({cores} threads)"),
    )
    for engine, label in engines:
        pts = [(r["n"], r[f"{engine}_s"]) for r in rows if f"{engine}_s" in r]
        if pts:
            ax.loglog(*zip(*pts, strict=True), "o-", label=label)
    bound = np.array([r.get("loop_bound_one_core_s", r.get("rollout_bound_one_core_s")) for r in rows])
    ax.loglog(ns, bound, "k--", lw=1, label="physics bound, one core (raw mj_step)")
    ax.loglog(ns, bound / cores, "k:", lw=1, label=f"physics bound, {cores} cores")
    ax.set_xlabel("plants in the batch N")
    ax.set_ylabel(f"wall time of a {t_final:g} s run ({K} steps), s")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return {"scaling": {"t_final_s": t_final, "steps": K, "cores": cores, "rows": rows, "figure": str(out_png)}}


# --------------------------------------------------------------------------- Sec. 5
def _rms_window(t, sigma):
    w = (t >= S5_WINDOW[0] - 1e-12) & (t <= S5_WINDOW[1] + 1e-12)
    return np.sqrt(np.mean(sigma[..., w] ** 2, axis=-1))


def _reference(kind, eps):
    """Return RMS(sigma) in S5_WINDOW of the continuous sat-law closed loop (eq. 7 + 9), solve_ivp RK45 rtol 1e-8."""
    A, b, s, k, rho = S5["A"], S5["b"], S5["s"], S5["k"], S5["rho"]
    At, bt = A + S5["dA"], b + S5["db"]
    sb = float(s @ b)
    dist = DisturbanceBank([Disturbance(kind, 2.0, 1.0)])

    def rhs(t, x):
        sig = s @ x
        u = -(s @ A @ x + k * sig) / sb - rho * min(1.0, max(-1.0, sig * sb / eps))
        return At @ x + bt * u + b * dist(t)[0]

    t_eval = np.arange(0.0, S5_T + 1e-9, 1e-3)
    sol = solve_ivp(rhs, (0.0, S5_T), S5["x0"], method="RK45", rtol=1e-8, atol=1e-10, t_eval=t_eval)
    return _rms_window(sol.t, s @ sol.y)


def _ours(cases, h):
    cfg = ControllerConfig(law="sat", k=S5["k"], rho=S5["rho"], sample_time=h, eps=np.array([eps for _, eps in cases]))
    ctrl = SlidingModeController(cfg, S5["A"], S5["b"], S5["s"], batch=len(cases))
    plant = UncertainLinearPlant(S5["A"], S5["b"], S5["dA"], S5["db"])
    bank = DisturbanceBank([Disturbance(kind, 2.0, 1.0) for kind, _ in cases])
    traj = simulate_linear(plant, ctrl, bank, S5["x0"], S5_T, h, record=("sigma",))
    return _rms_window(traj.t, traj.signals["sigma"])


def bench_solve_ivp(repeats):
    """Time the Sec. 5 cases through solve_ivp (rtol 1e-8) against this loop at its coarsest accurate sample time.

    The loop's sample time is the coarsest of LADDER that gives RMS(sigma) within 1 % of solve_ivp's.
    """
    ref_med, _, _, ref = timed(lambda: np.array([_reference(kind, eps) for kind, eps in S5_CASES]), 1)
    single_ref = ref_med / len(S5_CASES)  # the runs take similar times; the first case is timed below too
    one_med, _, _, _ = timed(lambda: _reference(*S5_CASES[0]), max(1, repeats // 2))

    def coarsest(cases, target):
        best = None
        for h in LADDER:
            err = np.abs(_ours(cases, h) / target - 1.0)
            if np.all(err <= 0.01):
                best = (h, float(err.max()))
            else:
                break
        return best

    found_all, found_one = coarsest(S5_CASES, ref), coarsest(S5_CASES[:1], ref[:1])
    if found_all is None or found_one is None:
        return {
            "solve_ivp_speedup": None,
            "solve_ivp_s": ref_med,
            "solve_ivp_note": f"no sample time in {LADDER} reaches RMS(sigma) within 1 % of solve_ivp",
        }
    (h_all, err_all), (h_one, err_one) = found_all, found_one
    # pairs (reference, ours) timed back to back, so both see the same load
    pairs, ours_times = [], []
    for _ in range(repeats):
        t_ref, _, _, _ = timed(lambda: [_reference(kind, eps) for kind, eps in S5_CASES], 1)
        t_ours, _, _, _ = timed(lambda: _ours(S5_CASES, h_all), 1)
        pairs.append(t_ref / t_ours)
        ours_times.append(t_ours)
    ours_med = statistics.median(ours_times)
    one_ours, _, _, _ = timed(lambda: _ours(S5_CASES[:1], h_one), repeats)
    return {
        "solve_ivp_speedup": statistics.median(pairs),
        "solve_ivp_speedup_pairs": pairs,
        "solve_ivp_s": ref_med,
        "ours_s": ours_med,
        "ours_sample_time": h_all,
        "ours_rms_sigma_rel_error_max": err_all,
        "solve_ivp_runs": len(S5_CASES),
        "solve_ivp_mean_s_per_run": single_ref,
        "solve_ivp_speedup_single": one_med / one_ours,
        "ours_sample_time_single": h_one,
        "ours_rms_sigma_rel_error_single": err_one,
    }


def bench_identify() -> dict:
    """``identify_seconds``: ``udesmc identify`` (default fit set) on a 5 s, 500 Hz record of the demo's rig."""
    import contextlib
    import io

    from udesmc import cli
    from udesmc.identify import demo

    rec = demo.record(5.0)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "record.csv"
        rows = np.column_stack([rec.t, rec.voltage, rec.theta, rec.alpha])
        np.savetxt(path, rows, delimiter=",", header="t,voltage,theta,alpha", comments="")
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            rc = cli.main(["identify", str(path), "--out", str(Path(folder) / "out")])
        elapsed = time.perf_counter() - t0
    if rc != 0:
        raise RuntimeError(f"udesmc identify failed with exit code {rc}")
    return {"identify_seconds": elapsed}


def machine() -> dict:
    """Return the machine's platform, processor, cores, Python version and load, for the JSON."""
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
    }
    try:
        info["load_average_1min"] = os.getloadavg()[0]
        with open("/proc/cpuinfo") as fh:
            names = [line.split(":", 1)[1].strip() for line in fh if line.startswith("model name")]
        if names:
            info["cpu_model"] = names[0]
    except OSError:
        pass
    return info


def main(argv=None) -> int:
    """Run the benchmarks, write the JSON to ``--out`` and print the headline figures; return 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench.json")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scaling", action="store_true", help="write the scaling figure and table instead")
    ap.add_argument("--montecarlo-n", type=int, default=MC_N, help=f"plants of the Monte Carlo timing (default {MC_N})")
    args = ap.parse_args(argv)
    os.environ[jit.ENV_WAIT] = "1"  # time the compiled path, even while another process compiles it
    t0 = time.perf_counter()
    res = {
        "machine": machine(),
        "versions": package_versions(),
        "repeats": args.repeats,
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
    }
    if args.scaling:
        res.update(bench_scaling(Path(args.out).with_name("scaling.png")))
        keys = ()
    else:
        res.update(bench_raw(args.repeats))
        single, run = bench_single(args.repeats)
        res.update(single)
        res.update(bench_batched(args.repeats))
        res.update(bench_vector(args.repeats))
        res.update(bench_rerun(run, args.repeats))
        res.update(bench_montecarlo(args.montecarlo_n))
        res.update(bench_solve_ivp(args.repeats))
        res.update(bench_identify())
        keys = (
            "raw_mujoco_steps_per_s",
            "single_run_steps_per_s",
            "single_run_to_raw",
            "controller_overhead_us_per_step",
            "montecarlo_efficiency",
            "montecarlo_cpu_efficiency",
            "batched_steps_per_s",
            "batch_size",
            "ratio_batched_to_raw",
            "ratio_rollout_to_raw",
            "vector_steps_per_s",
            "vector_to_sync_ratio",
            "vector_to_sync_ratio_10khz",
            "solve_ivp_speedup",
            "rerun_overhead_fraction",
            "rrd_bytes_default_run",
            "identify_seconds",
        )
    res["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    res["elapsed_s"] = time.perf_counter() - t0
    out = Path(args.out)
    if args.scaling:  # into the "scaling" key of an existing bench.json, its other keys kept
        scaling = {**res.pop("scaling"), **res}
        try:
            res = json.loads(out.read_text())
            res = res if isinstance(res, dict) else {}
        except (OSError, ValueError):
            res = {}
        res["scaling"] = scaling
    tmp = out.with_name(f".{out.name}.partial")
    tmp.write_text(json.dumps(res, indent=2) + "\n")
    os.replace(tmp, out)
    for k in keys:
        print(f"{k:34s} {res[k]:.4g}" if res[k] is not None else f"{k:34s} -")
    if args.scaling:
        for r in res["scaling"]["rows"]:
            print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
