"""``udesmc run`` and ``udesmc reproduce section6 --quick`` end to end, TOML configs, and the
command line's handling of bad input (exit 2, one line) and divergence (exit 3, one line).

``udesmc run`` end to end uses the venv's own ``udesmc`` executable in a subprocess; ``reproduce
section6 --quick`` and the error cases call :func:`udesmc.cli.main` in-process (the same code path,
seconds faster) and one error case is repeated through the executable to check that no traceback
reaches the terminal.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from udesmc import cli
from udesmc.recording import read_recording_summary
from udesmc.reports import jsonable
from udesmc.testbed import config as cfgmod

EXE = str(Path(sys.executable).with_name("udesmc"))
SHORT = ["run.t_final=0.5", "controller.sample_time=2e-4", "plant.timestep=2e-4"]
RUN_NAMES = [
    "mujoco/proposed/tau=0.01",
    "mujoco/proposed/tau=0.001",
    "mujoco/sat",
    "analytic/proposed/tau=0.01",
    "analytic/proposed/tau=0.001",
    "analytic/sat",
]


def sets(*items):
    out = []
    for item in items:
        out += ["--set", item]
    return out


def udesmc(*args, cwd=None):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=120, cwd=cwd)


# --------------------------------------------------------------------------- udesmc run
def test_udesmc_run_end_to_end_prints_the_rerun_command(tmp_path):
    """`udesmc run --out DIR --set ...` exits 0, writes run.rrd and summary.json, and the
    printed summary contains `rerun DIR/run.rrd`; the recording has every 5th of the 2501
    samples per series (1 kHz of the 5 kHz loop)."""
    out = tmp_path / "run"
    proc = udesmc("run", "--out", str(out), *sets(*SHORT), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert f"rerun {out / 'run.rrd'}" in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == ["run.rrd", "summary.json"]
    counts = read_recording_summary(out / "run.rrd")
    assert counts["tracking/y"] == counts["control/voltage"] == 501
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["run"]["t_final"] == 0.5
    assert "Traceback" not in proc.stderr


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(config: cfgmod.TestbedConfig) -> str:
    """Every key of the config as TOML (the test's own writer: tomllib only reads)."""
    lines = []
    for section, values in config.to_dict().items():
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
        lines.append("")
    return "\n".join(lines)


def test_toml_round_trip_of_a_full_config(tmp_path):
    """A config with non-default values in every section, written as TOML with every key and
    read back with load_toml, is the same config (==)."""
    cfg = cfgmod.apply_overrides(
        cfgmod.TestbedConfig(),
        [
            "plant.engine=analytic",
            "plant.uncertainty.spring_stiffness=1.2",
            "plant.voltage_limit=12.5",
            "sensors.encoder_counts=4096",
            "sensors.velocity=highpass",
            "controller.law=sat",
            "controller.sliding_poles=[-5, -6, -7]",
            "reference.kind=square",
            "disturbance.amplitude=1.5",
            "run.t_final=0.5",
            "run.scene_rate_hz=50",
            "run.record_rate_hz=0",
            "run.deflection_gain=1",
        ],
    )
    path = tmp_path / "full.toml"
    path.write_text(to_toml(cfg))
    assert cfgmod.load_toml(path) == cfg


def test_udesmc_run_with_config_file_records_that_config(tmp_path):
    """`udesmc run --config FILE.toml --set run.t_final=0.5`: summary.json's config is the
    file's config with the override (as JSON), and loading it back gives the same config."""
    path = tmp_path / "scenario.toml"
    path.write_text(
        '[controller]\nlaw = "sat"\ntau = 0.002\nsample_time = 2e-4\n\n'
        "[plant]\ntimestep = 2e-4\nuncertainty = { spring_stiffness = 1.2 }\n\n"
        "[disturbance]\namplitude = 1.0\n"
    )
    out = tmp_path / "out"
    rc = cli.main(["run", "--config", str(path), "--out", str(out), "--set", "run.t_final=0.5"])
    assert rc == 0
    expected = cfgmod.apply_overrides(cfgmod.load_toml(path), ["run.t_final=0.5"])
    assert expected.controller.law == "sat" and expected.plant.uncertainty == {"spring_stiffness": 1.2}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"] == json.loads(json.dumps(jsonable(expected.to_dict())))
    assert cfgmod.from_dict(summary["config"]) == expected


# --------------------------------------------------------------------------- config errors: exit 2
CONFIG_ERRORS = [
    (sets("controller.taux=1"), "controller.tau'"),  # closest key suggested
    (sets('controller.tau="abc"'), "wrong type"),
    (sets("controller.tau=abc"), "wrong type"),
    (sets("controller.sample_time=0.00015"), "plant.timestep"),
    (sets("controler.tau=1"), "did you mean 'controller.tau'"),  # unknown section, close
    (sets("nosuchsection.key=1"), "unknown config key"),
    (["--config", "MISSING.toml"], "MISSING.toml"),
    (sets("controller"), "section.key=value"),
    (sets("plant.uncertainty.spring_stiffness=-1"), "plant.uncertainty.spring_stiffness"),
]


@pytest.mark.parametrize("args, needle", CONFIG_ERRORS, ids=[" ".join(a) for a, _ in CONFIG_ERRORS])
def test_config_errors_exit_2_with_one_line_and_write_nothing(args, needle, tmp_path, capsys):
    """Bad input: exit code 2, exactly one line on stderr (`udesmc: error: ...` naming the key),
    nothing on stdout, and the --out folder is not created."""
    out = tmp_path / "out"
    args = [a.replace("MISSING.toml", str(tmp_path / "missing.toml")) for a in args]
    rc = cli.main(["run", "--out", str(out), *args])
    captured = capsys.readouterr()
    assert rc == 2
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("udesmc: error: ")
    assert needle.replace("MISSING.toml", "missing.toml") in lines[0]
    assert captured.out == ""
    assert not out.exists()


def test_config_error_through_the_executable_has_no_traceback(tmp_path):
    out = tmp_path / "out"
    proc = udesmc("run", "--out", str(out), "--set", "controller.taux=1")
    assert proc.returncode == 2
    assert proc.stderr.splitlines() == [
        "udesmc: error: unknown config key 'controller.taux'; did you mean 'controller.tau'?"
    ]
    assert proc.stdout == ""
    assert not out.exists()


def test_a_bad_setting_stops_before_the_simulation_is_imported(tmp_path):
    """`udesmc run` with a bad --set exits 2 without importing scipy.signal, MuJoCo's rollout or numba:
    the settings are checked before the simulation is loaded (the error comes in about 0.3 s, not 1 s)."""
    code = (
        "import sys; from udesmc import cli; rc = cli.main(['run', '--set', 'sensors.seed=-1', '--out', "
        f"{str(tmp_path / 'out')!r}]); print(rc, *[m in sys.modules for m in "
        "('scipy.signal', 'numba', 'mujoco.rollout', 'udesmc.simulation')])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.stdout.split() == ["2", "False", "False", "False", "False"], (proc.stdout, proc.stderr)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("item", ["controller.law=foo", "controller.k=-1", "controller.tau=0"])
def test_controller_value_errors_name_the_config_key(item, tmp_path, capsys):
    """A bad controller value is exit 2 with one line naming the key as the user wrote it
    (`controller.law`, not the internal `law`)."""
    rc = cli.main(["run", "--out", str(tmp_path / "out"), "--set", item])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1
    assert item.split("=")[0] in err[0], err[0]
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- divergence: exit 3
def test_diverging_run_exits_3_with_one_line_and_no_nan_written(tmp_path, capsys, monkeypatch):
    """k = 1e4 at h = 10 ms without a voltage limit diverges: exit 3, one line naming the time
    and the state, and nothing with NaN or inf is written (the --out folder stays absent or every
    JSON in it is finite)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    out = tmp_path / "out"
    with np.errstate(all="ignore"):
        rc = cli.main(
            [
                "run",
                "--out",
                str(out),
                *sets("controller.k=1e4", "controller.sample_time=0.01", "plant.voltage_limit=0", "run.t_final=2"),
            ]
        )
    captured = capsys.readouterr()
    assert rc == 3
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("udesmc: error: simulation diverged at t = ")
    assert "theta" in lines[0]
    if out.exists():
        for f in out.rglob("*.json"):
            text = f.read_text()
            assert "NaN" not in text and "Infinity" not in text, f


# --------------------------------------------------------------------------- reproduce section6 --quick
@pytest.fixture(scope="module")
def section6(tmp_path_factory):
    """`udesmc reproduce section6 --quick --out DIR`, once for this module (its slowest part): the command line's
    own code (:func:`udesmc.cli.main`) in this process, without a second process's imports, and with one worker
    (``--workers 1``: the same runs in the same order, no pool beside the suite's own workers; the same numbers);
    what it prints on stdout is kept (the executable end to end: `udesmc run` above)."""
    out = tmp_path_factory.mktemp("section6")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        rc = cli.main(["reproduce", "section6", "--quick", "--workers", "1", "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "section6.json").read_text()), printed.getvalue()


def test_section6_writes_its_files(section6):
    out, _, stdout = section6
    names = {p.name for p in out.iterdir()}
    assert {
        "section6.json",
        "section6.md",
        "section6_fig7_tau10ms.png",
        "section6_fig8_tau1ms.png",
        "section6.rrd",
    } <= names
    for name in names:
        assert (out / name).stat().st_size > 0, name
    for png in ("section6_fig7_tau10ms.png", "section6_fig8_tau1ms.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = {Path(line).name for line in stdout.splitlines()}
    assert {"section6.json", "section6.md", "section6.rrd"} <= printed


def test_section6_json_has_the_top_level_keys_six_runs_and_finite_metrics(section6):
    """Top level "assumptions", "runs", "claims"; the six runs (2 plants x (2 taus + sat)), each
    with plant, controller, tau, tracking_rms x1..x4, max_abs_control, saturation_fraction and
    the chatter metrics, all finite; f_ch_hz, by the one definition of every command, is the
    dominant frequency f_dominant_hz where the status rule sees a cycle and null otherwise."""
    _, data, _ = section6
    assert set(data) == {"assumptions", "runs", "claims"}
    assert sorted(data["runs"]) == sorted(RUN_NAMES)
    for name, run in data["runs"].items():
        plant, law = name.split("/")[:2]
        assert run["plant"] == plant and run["controller"] == law
        assert run["tau"] == (None if law == "sat" else float(name.rsplit("=", 1)[1]))
        assert set(run["tracking_rms"]) == {"x1", "x2", "x3", "x4"}
        values = [
            *run["tracking_rms"].values(),
            run["max_abs_control"],
            run["saturation_fraction"],
            *(v for k, v in run["chatter"].items() if k != "f_ch_hz"),
        ]
        assert all(isinstance(v, float) and math.isfinite(v) for v in values), name
        assert {"f_ch_hz", "f_dominant_hz", "tv_rate", "hf_ratio"} <= set(run["chatter"])
        assert run["chatter"]["f_ch_hz"] in (None, run["chatter"]["f_dominant_hz"]), name
        assert 0.0 <= run["saturation_fraction"] <= 1.0


def test_section6_claim_tracking_improves_from_10ms_to_1ms_on_both_plants(section6):
    """Sec. 6 claim "tracking improves from tau = 10 ms to 1 ms": reported true for both
    plants, and true in the numbers (every state's RMS smaller at 1 ms)."""
    _, data, _ = section6
    for plant in ("mujoco", "analytic"):
        assert data["claims"][plant]["improves_with_smaller_tau"] is True
        fine = data["runs"][f"{plant}/proposed/tau=0.001"]["tracking_rms"]
        coarse = data["runs"][f"{plant}/proposed/tau=0.01"]["tracking_rms"]
        assert all(fine[k] < coarse[k] for k in fine), plant


def test_section6_claim_follows_model_is_reported_honestly(section6):
    """The "follows the model" flags agree with the criterion RMS(y - y_m) <= 0.05 |r| applied to
    the runs, and section6.md marks every failing flag as **fails** (quick mode measured:
    holds at 1 ms, fails at 10 ms)."""
    out, data, _ = section6
    md = (out / "section6.md").read_text()
    for plant in ("mujoco", "analytic"):
        for tau, ok in data["claims"][plant]["follows_model"].items():
            rms = data["runs"][f"{plant}/proposed/tau={tau}"]["tracking_rms"]["x1"]
            assert ok == (rms <= 0.05 * 0.5), (plant, tau)
            if not ok:
                assert f"tau = {tau} s: **fails**" in md
        assert data["claims"][plant]["follows_model"]["0.001"] is True


def test_section6_mujoco_and_analytic_runs_agree_without_saturation(section6):
    """The default scenario never saturates (max |u| about 2 V < 10 V), so the only physics gap
    is RK4 against exact ZOH: every tracking RMS and max |u| agree within 1e-6 relative
    (measured about 1e-11)."""
    _, data, _ = section6
    for name in ("proposed/tau=0.01", "proposed/tau=0.001", "sat"):
        mj, an = data["runs"][f"mujoco/{name}"], data["runs"][f"analytic/{name}"]
        assert mj["saturation_fraction"] == 0.0 and mj["max_abs_control"] < 10.0
        for k in ("x1", "x2", "x3", "x4"):
            assert mj["tracking_rms"][k] == pytest.approx(an["tracking_rms"][k], rel=1e-6), (name, k)
        assert mj["max_abs_control"] == pytest.approx(an["max_abs_control"], rel=1e-6)


def test_section6_recording_holds_the_mujoco_runs_side_by_side(section6):
    """section6.rrd has each MuJoCo run's series under its own prefix with the same count."""
    out, _, _ = section6
    counts = read_recording_summary(out / "section6.rrd")
    sigma = {k: v for k, v in counts.items() if k.endswith("sliding/sigma")}
    assert len(sigma) == 3, sorted(counts)
    assert len(set(sigma.values())) == 1 and next(iter(sigma.values())) > 1000


# --------------------------------------------------------------------------- README claims (pytest -m claims)
def _section6_qualitative(data):
    """On both plants, from the runs' raw RMS values (then the report's own flags against them): the plant follows
    the model (RMS(y - y_m) <= 5 % of the 0.5 rad step) at tau = 1 ms but not at 10 ms; every state's RMS is
    smaller at 1 ms. Returns {plant: (improvement over sat at 1 ms, at 10 ms)}."""
    out = {}
    for plant in ("mujoco", "analytic"):
        fine = data["runs"][f"{plant}/proposed/tau=0.001"]["tracking_rms"]
        coarse = data["runs"][f"{plant}/proposed/tau=0.01"]["tracking_rms"]
        sat = data["runs"][f"{plant}/sat"]["tracking_rms"]
        assert fine["x1"] <= 0.05 * 0.5 < coarse["x1"], plant
        assert all(fine[k] < coarse[k] for k in ("x1", "x2", "x3", "x4")), plant
        claims = data["claims"][plant]
        assert claims["follows_model"] == {"0.001": True, "0.01": False} and claims["improves_with_smaller_tau"]
        out[plant] = (1 - fine["x1"] / sat["x1"], 1 - coarse["x1"] / sat["x1"])
        assert claims["improvement_over_sat_x1"] == pytest.approx(out[plant][0], rel=1e-12)
    return out


@pytest.mark.claims
def test_section6_plant_follows_the_model_at_1_ms_not_at_10_ms_and_tracking_improves_on_both_plants(section6):
    """README (Sec. 6), from `udesmc reproduce section6 --quick`: the qualitative claims on the MuJoCo rig and on
    the analytic plant alike; at 1 ms the improvement over sat is beyond the paper's 20-40 % (quick: 81 %)."""
    _, data, _ = section6
    for plant, (at_1ms, _) in _section6_qualitative(data).items():
        assert at_1ms > 0.4, plant


@pytest.mark.slow
@pytest.mark.claims
def test_full_section6_improvement_over_sat_is_80_percent_at_1_ms_and_minus_94_percent_at_10_ms(tmp_path):
    """README (Sec. 6, "in the full run"): the qualitative claims, and RMS(y - y_m) of the proposed law 80 % below
    the sat baseline's at tau = 1 ms, 94 % above it at 10 ms, on both plants (full `udesmc reproduce section6`)."""
    assert cli.main(["reproduce", "section6", "--out", str(tmp_path / "s6")]) == 0
    data = json.loads((tmp_path / "s6" / "section6.json").read_text())
    for plant, (at_1ms, at_10ms) in _section6_qualitative(data).items():
        assert round(100 * at_1ms) == 80 and round(-100 * at_10ms) == 94, (plant, at_1ms, at_10ms)
