"""Bad input, interruptions and concurrent writers: one line on stderr, the right exit code, and the
output folder left as it was.

Every bad-input case runs the command line's own code, :func:`udesmc.cli.main`, in this process
with the file descriptors captured (``capfd``: a C library's print would show too) into an
``--out`` folder that existed before and holds a file of the user's: exit code 2 (3 for a
divergence), exactly one line on stderr starting ``udesmc: error:`` and naming the parameter,
no traceback, nothing on stdout, and the folder holding only that file afterwards (no report,
no ``*.partial``, no lock). A process start costs about 1 s on this machine, so only what needs
a real process runs the ``udesmc`` console script: one bad input (the entry point itself),
two concurrent sweeps into one folder, SIGINT to a sweep's process group (as Ctrl-C sends it)
and SIGKILL of a sweep (its workers must die, its lock must be taken over, a stale partial file
removed by the next command). SIGINT and SIGTERM during every stage of ``udesmc run`` and the
output faults are in ``tests/test_output_faults.py``. Waiting for another process is polling
for what it does (a lock file, its workers, a result line) with a generous deadline.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from udesmc import cli, errors
from udesmc.reports import LOCK_NAME, OutputFolder, is_partial

EXE = str(Path(sys.executable).with_name("udesmc"))
SHORT = ["--set", "run.t_final=0.05"]


def sets(*items):
    return [x for item in items for x in ("--set", item)]


@pytest.fixture
def files(tmp_path):
    """The bad files of the cases, and a folder of the user's with one file in it."""
    f = tmp_path / "files"
    f.mkdir()
    (f / "notutf8.toml").write_bytes(b"[run]\nt_final = 0.5\n# caf\xe9 \xff\n")
    (f / "unc_list.toml").write_text("[plant.uncertainty]\nlink_inertia = [1.4]\n")
    (f / "nested.toml").write_text("[run]\nt_final = " + "[" * 100_000 + "]" * 100_000 + "\n")
    (f / "adir.toml").mkdir()
    sweeps = {
        "sw_set_list_int": '[sweep]\nset = [1]\n[fields]\n"controller.tau" = [0.01]\n',
        "sw_sweep_1": 'sweep = 1\n[fields]\n"controller.tau" = [0.01]\n',
        "sw_base_list": '[sweep]\nbase = ["a"]\n[fields]\n"controller.tau" = [0.01]\n',
        "sw_fields_list": "fields = [1, 2]\n",
        "sw_set_string": '[sweep]\nset = "run.t_final=0.5"\n[fields]\n"controller.tau" = [0.01]\n',
        "sw_ok": '[sweep]\nset = ["run.t_final=0.05"]\n[fields]\n"controller.tau" = [0.01]\n',
    }
    for name, text in sweeps.items():
        (f / f"{name}.toml").write_text(text)
    (f / "sw_notutf8.toml").write_bytes(b'[sweep]\n# \xff\n[fields]\n"controller.tau" = [0.01]\n')
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "keep.txt").write_text("the user's")
    return f, existing


RUN = ["run", *SHORT]
#: (id, argv with F for the files folder, text the one line must contain)
CASES = [
    ("seed -1", RUN + sets("sensors.seed=-1"), "sensors.seed = -1"),
    ("seed 5000 digits", RUN + sets("sensors.seed=" + "1" * 5000), "sensors.seed"),
    ("t_final 1e308", ["run", *sets("run.t_final=1e308")], "run.t_final = 1e+308"),
    ("t_final 1e9", ["run", *sets("run.t_final=1e9")], "run.t_final = 1000000000.0"),
    ("sample_time 1e308", RUN + sets("controller.sample_time=1e308"), "controller.sample_time = 1e+308"),
    ("actuator_delay 1e308", RUN + sets("plant.actuator_delay=1e308"), "plant.actuator_delay = 1e+308"),
    (
        "computation delay 1e12",
        RUN + sets("plant.computation_delay_samples=1000000000000"),
        "plant.computation_delay_samples = 1000000000000",
    ),
    ("timestep 1e-300", RUN + sets("plant.timestep=1e-300"), "plant.timestep = 1e-300"),
    ("uncertainty true", RUN + sets("plant.uncertainty.link_inertia=true"), "plant.uncertainty.link_inertia = True"),
    (
        "reference frequency 1e308",
        RUN + sets("reference.kind=sinusoidal", "reference.frequency_rad_s=1e308"),
        "reference.frequency_rad_s = 1e+308",
    ),
    (
        "disturbance frequency 1e308",
        RUN + sets("disturbance.frequency_rad_s=1e308"),
        "disturbance.frequency_rad_s = 1e+308",
    ),
    ("tau 1e-300", RUN + sets("controller.tau=1e-300"), "controller.tau = 1e-300"),
    *[
        (f"analytic + {key}", RUN + sets("plant.engine=analytic", f"plant.{key}={value}"), f"plant.{key} = ")
        for key, value in (
            ("spring", "springs"),
            ("inductance", "true"),
            ("friction", "coulomb"),
            ("friction", "lugre"),
            ("coulomb_friction", "0.02"),
            ("current_limit", "4.2"),
            ("actuator_delay", "0.001"),
            ("integrator", "Euler"),
            ("cogging", "[0.01, 36, 0]"),
        )
    ],
    ("config not UTF-8", RUN + ["--config", "F/notutf8.toml"], "is not UTF-8"),
    ("config uncertainty list", RUN + ["--config", "F/unc_list.toml"], "plant.uncertainty.link_inertia = [1.4]"),
    ("config nested arrays", RUN + ["--config", "F/nested.toml"], "nested too deeply"),
    ("config a folder", RUN + ["--config", "F/adir.toml"], "--config = "),
    ("config missing", RUN + ["--config", "F/missing.toml"], "--config = "),
    ("config empty", RUN + ["--config", ""], "--config = ''"),
    ("out empty", RUN + ["--out", ""], "--out = ''"),
    ("out unwritable", RUN + ["--out", "/proc/self"], "--out = '/proc/self' is not writable"),
    ("out cannot be created", RUN + ["--out", "/proc/self/nothere"], "--out = '/proc/self/nothere' cannot be created"),
    ("out 300 characters", RUN + ["--out", "E/" + "x" * 300], "at most 255 bytes"),
    ("out below a file", RUN + ["--out", "E/keep.txt/sub"], "is a file"),
    *[
        (f"{' '.join(cmd[:2])} out cannot be created", [*cmd, "--out", "/proc/self/nothere"], "cannot be created")
        for cmd in (
            ["reproduce", "section5", "--quick"],
            ["reproduce", "section6", "--quick"],
            ["validate-model"],
            ["chatter", "--quick"],
            ["compare", "--quick"],
            ["montecarlo", "--n", "2"],
            ["sweep", "F/sw_ok.toml"],
        )
    ],
    ("chatter out is a file", ["chatter", "--quick", "--out", "E/keep.txt"], "it is a file"),
    ("montecarlo n 1e12", ["montecarlo", "--n", "1000000000000"], "--n = 1000000000000"),
    ("sweep set [1]", ["sweep", "F/sw_set_list_int.toml"], "sweep.set = [1]"),
    ("sweep sweep = 1", ["sweep", "F/sw_sweep_1.toml"], "sweep = 1"),
    ("sweep base ['a']", ["sweep", "F/sw_base_list.toml"], "sweep.base = ['a']"),
    ("sweep fields [1, 2]", ["sweep", "F/sw_fields_list.toml"], "fields = [1, 2]"),
    ("sweep not UTF-8", ["sweep", "F/sw_notutf8.toml"], "is not UTF-8"),
    ("sweep set a string", ["sweep", "F/sw_set_string.toml"], "sweep.set = 'run.t_final=0.5'"),
    ("sweep workers 100000", ["sweep", "F/sw_ok.toml", "--workers", "100000"], "--workers = 100000"),
    ("compare workers 100000", ["compare", "--quick", "--workers", "100000"], "--workers = 100000"),
    ("chatter workers 0", ["chatter", "--quick", "--workers", "0"], "--workers = 0"),
    ("reproduce workers 100000", ["reproduce", "section6", "--quick", "--workers", "100000"], "--workers = 100000"),
    (
        "sweep scheduler not a url",
        ["sweep", "F/sw_ok.toml", "--executor", "dask", "--scheduler", "not a url"],
        "--scheduler = 'not a url'",
    ),
    (
        "sweep scheduler file url",
        ["sweep", "F/sw_ok.toml", "--executor", "dask", "--scheduler", "file:///etc/passwd"],
        "--scheduler = 'file:///etc/passwd'",
    ),
    (
        "sweep scheduler nothing listening",
        ["sweep", "F/sw_ok.toml", "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"],
        "nothing answers",
    ),
    (
        "sweep scheduler with local executor",
        ["sweep", "F/sw_ok.toml", "--scheduler", "tcp://127.0.0.1:1"],
        "not allowed with --executor local",
    ),
]


def _argv(argv, files_dir, existing):
    argv = [a.replace("F/", f"{files_dir}/").replace("E/", f"{existing}/") for a in argv]
    return argv if "--out" in argv else [*argv, "--out", str(existing)]


def _left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else ["<removed>"]


@pytest.mark.parametrize("argv, needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_exit_2_with_one_line_and_leaves_the_folder_as_it_was(argv, needle, files, capfd):
    files_dir, existing = files
    rc = cli.main(_argv(argv, files_dir, existing))
    out, err = capfd.readouterr()
    lines = err.splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert lines[0].startswith("udesmc: error: ") and needle in lines[0], lines[0]
    assert "Traceback" not in err and out == ""
    assert _left(existing) == ["keep.txt"] and (existing / "keep.txt").read_text() == "the user's"
    assert not any(files_dir.glob("*.partial")) and not (files_dir / LOCK_NAME).exists()


DIVERGING = sets("controller.law=sign", "controller.rho=1e12", "plant.voltage_limit=0")


@pytest.mark.parametrize("engine", ["mujoco", "analytic"])
def test_divergence_names_the_first_bad_sample_on_every_engine(engine, files, capfd):
    """The sign law with rho = 1e12 V and no voltage limit: the first bad sample is the command
    1e12 V at t = 0.0001 s (beyond the loop's 1e6 V), with the same state on both engines. The
    analytic plant applies it and its state leaves the 1e6 bound at t = 0.0002 s (magnitude 1e9);
    MuJoCo refuses a control beyond 1e10 and says so (the line names its warning). The state values are pins:
    the message of `udesmc run --set run.t_final=0.05 --set controller.law=sign --set controller.rho=1e12
    --set plant.voltage_limit=0 --set plant.engine=analytic` (and `=mujoco`)."""
    _, existing = files
    rc = cli.main(["run", *DIVERGING, "--set", f"plant.engine={engine}", "--out", str(existing)])
    out, err = capfd.readouterr()
    lines = err.splitlines()
    assert rc == 3 and len(lines) == 1 and "Traceback" not in err, err
    head = (
        "udesmc: error: simulation diverged at t = 0.0001 s: command u = 1e+12 V of plant 0, beyond "
        "|u| < 1e+06 V, at state [theta, alpha, theta_dot, alpha_dot] = [ 6.7667e-10, -6.7667e-10,  1.3531e-05, "
        "-1.3531e-05]; "
    )
    assert lines[0].startswith(head), lines[0]
    tail = lines[0][len(head) :]
    if engine == "analytic":
        assert tail.startswith(
            "the state leaves its bound |x| < 1e+06 at t = 0.0002 s: [ 1.4906e+05, -1.4906e+05,  "
            "2.9806e+09, -2.9806e+09]"
        ), tail
    else:
        assert tail.startswith("the plant did not apply it (MuJoCo: Nan, Inf or huge value in CTRL"), tail
    assert _left(existing) == ["keep.txt"]


def test_a_huge_command_from_a_tiny_tau_is_a_divergence(files, capfd):
    """tau = 1e-100 s: the UDE's gains are finite (1e200) but the command is not plausible:
    exit 3 at the first sample beyond 1e6 V, not a finished run with max |u| = 1e296 V."""
    _, existing = files
    rc = cli.main([*RUN, *sets("controller.tau=1e-100"), "--out", str(existing)])
    err = capfd.readouterr().err
    assert rc == 3 and err.count("\n") == 1 and "beyond |u| < 1e+06 V" in err, err
    assert _left(existing) == ["keep.txt"]


def test_resume_skips_results_lines_without_an_id_with_one_warning(files, capfd):
    files_dir, existing = files
    (existing / "results.jsonl").write_text('{"foo": 1}\n42\n')
    rc = cli.main(["sweep", str(files_dir / "sw_ok.toml"), "--workers", "1", "--out", str(existing)])
    out, err = capfd.readouterr()
    assert rc == 0 and err.splitlines() == [
        f"udesmc sweep: warning: 2 line(s) of {existing / 'results.jsonl'} are "
        'not results (no "id"; line 1, 2); skipped'
    ], err
    assert "ok 1" in out and _left(existing) == ["keep.txt", "results.jsonl"]


def test_unreadable_config_is_one_line(files, capfd, monkeypatch):
    """A config file that cannot be read (the tests run as root, whom chmod 000 does not stop, so the
    read itself is made to fail as it does for another user)."""
    files_dir, existing = files
    path = files_dir / "secret.toml"
    path.write_text("[run]\nt_final = 0.5\n")
    real = Path.read_bytes

    def read_bytes(self):
        if self == path:
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", read_bytes)
    rc = cli.main([*RUN, "--config", str(path), "--out", str(existing)])
    err = capfd.readouterr().err
    assert rc == 2 and err.splitlines() == [f"udesmc: error: --config = '{path}' cannot be read: Permission denied"]
    assert _left(existing) == ["keep.txt"]


def test_non_finite_metric_is_an_error_naming_it():
    errors.check_finite_metrics({"a": 1.0, "b": None, "c": {"d": [0.0, 2.0]}})
    with pytest.raises(errors.NonFiniteResult, match=r"^metric c\.d\[1\] = nan is not a finite number"):
        errors.check_finite_metrics({"a": 1.0, "c": {"d": [0.0, float("nan")]}})


def test_output_folder_removes_stale_partials_and_only_the_folders_it_created(tmp_path):
    """A hidden partial file of a killed writer is removed on entry, a user's file is not; after a
    failure the folders it created are removed, a folder that existed is kept; the lock goes."""
    existing = tmp_path / "existing"
    existing.mkdir()
    stale, mine = existing / ".run.rrd.0123456789ab.partial", existing / ".notes.partial"
    stale.write_text("cut")
    mine.write_text("the user's")
    with OutputFolder(existing) as folder:
        assert (existing / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        assert not stale.exists() and mine.exists()
        with OutputFolder(existing):  # a runner inside the command: nested, the same lock
            pass
        assert (existing / LOCK_NAME).exists() and folder.created == []
    assert _left(existing) == [".notes.partial"] and is_partial(stale.name) and not is_partial(mine.name)
    new = tmp_path / "a" / "b"
    with pytest.raises(RuntimeError), OutputFolder(new):
        assert new.is_dir()
        raise RuntimeError("the run failed")
    assert not (tmp_path / "a").exists()


# --------------------------------------------------------------------------- real processes
def _udesmc(*args, cwd, **kw):
    return subprocess.Popen([EXE, *args], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _wait_until(condition, what: str, timeout: float = 30.0):
    t0 = time.monotonic()
    while not condition():
        assert time.monotonic() - t0 < timeout, f"{what} did not happen within {timeout} s"
        time.sleep(0.05)


def test_console_script_bad_input_is_one_line(tmp_path):
    proc = _udesmc("run", "--set", "sensors.seed=-1", "--out", str(tmp_path / "o"), cwd=tmp_path)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and err.splitlines() == [
        "udesmc: error: sensors.seed = -1 is not allowed; allowed: an integer 0 <= n <= 18446744073709551615"
    ]
    assert out == "" and sorted(p.name for p in tmp_path.iterdir()) == []


# tau is a per-run value, the run's length is not: 3 groups of 8 points, cut into tasks of 4 points on
# 2 workers (udesmc/scale/sweep.py), the group of the first point first. The first group's runs are 0.2 s
# long (a task takes well under a second once the workers have imported the simulation), the other two
# groups' 30 s (tens of seconds a task): the interruption comes once the first task's points are in
# results.jsonl (polled), and 16 or more of the 24 points cannot have finished by then
SWEEP = """
[sweep]
set = ["plant.engine=\\"analytic\\""]
[fields]
"controller.tau" = [0.01, 0.008, 0.005, 0.004, 0.003, 0.002, 0.0015, 0.001]
"run.t_final" = [0.2, 30.0, 31.0]
"""


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(x) for x in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_concurrent_sweeps_interrupt_and_kill(tmp_path, capfd):
    """Two sweeps into one folder: the second exits 2 at once naming the first one's PID. Ctrl-C to
    the first one's process group: one line saying how many finished points it kept, exit 130,
    its workers gone. A sweep killed by SIGKILL: its workers die with it, and the next command
    into the folder (`udesmc run`, in this process: the same code) takes its stale lock over and
    removes its partial file."""
    (tmp_path / "s.toml").write_text(SWEEP)
    out = tmp_path / "out"
    first = _udesmc("sweep", "s.toml", "--workers", "2", "--out", str(out), cwd=tmp_path, start_new_session=True)
    _wait_until((out / LOCK_NAME).exists, "the first sweep's lock")
    second = subprocess.run(  # a deadline on the process, not a speed criterion: it must not wait for the first
        [EXE, "sweep", "s.toml", "--out", str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert second.returncode == 2, second.stderr
    assert second.stderr.splitlines() == [
        f"udesmc: error: --out = '{out}' is in use by another udesmc process "
        f"(PID {first.pid}, lock file {LOCK_NAME}); allowed: a folder no other "
        "command is writing to"
    ]
    _wait_until(lambda: len(_children(first.pid)) >= 2, "two workers")
    workers = _children(first.pid)
    results = out / "results.jsonl"
    _wait_until(lambda: results.exists() and results.read_text().count("\n") >= 1, "a finished point", 120)
    os.killpg(first.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
    _, err = first.communicate(timeout=60)
    assert first.returncode == 130 and len(err.splitlines()) == 1, err
    assert err.startswith("udesmc: interrupted by SIGINT; kept ") and f" finished points of 24 in {out}" in err, err
    _wait_until(lambda: not any(_alive(w) for w in workers), "the workers' exit", timeout=10)
    kept = int(err.split("kept ")[1].split()[0])
    assert 1 <= kept < 24 and len(results.read_text().splitlines()) == kept
    assert sorted(p.name for p in out.iterdir()) == ["results.jsonl"]

    killed = tmp_path / "killed"
    third = _udesmc("sweep", "s.toml", "--workers", "2", "--out", str(killed), cwd=tmp_path)
    _wait_until(lambda: len(_children(third.pid)) >= 2, "two workers")
    workers = _children(third.pid)
    third.kill()
    third.communicate(timeout=30)
    _wait_until(lambda: not any(_alive(w) for w in workers), "the workers' death with the killed sweep", timeout=10)
    assert (killed / LOCK_NAME).read_text() == f"{third.pid}\n"  # a stale lock of a dead PID
    stale = killed / ".summary.json.abcd1234.partial"
    stale.write_text("cut by a kill")
    capfd.readouterr()
    rc = cli.main(["run", *SHORT, "--set", "plant.engine=analytic", "--out", str(killed)])
    assert rc == 0, capfd.readouterr().err
    assert sorted(p.name for p in killed.iterdir()) in (
        ["run.rrd", "summary.json"],
        ["results.jsonl", "run.rrd", "summary.json"],
    )
