"""Output faults and interruptions of `udesmc run`: a full file system, an I/O error, a write or an
encoding that does not finish, SIGINT and SIGTERM at every stage of a run.

Each case ends the command by itself (or on the signal) with one line on stderr and its exit code
(5 for an output fault: ``udesmc.errors.OutputError``; 130 / 143 for SIGINT / SIGTERM), and leaves
the output folder as it was: no ``*.partial``, no lock, a folder the command created removed again.

The faults are real where the machine allows it (a 64 kB tmpfs mounted by the test when it runs
as root and ``mount`` works) and injected at the one seam otherwise: ``udesmc.files._write_piece``
(every byte of every output file passes through it) and ``rerun.RecordingStream.flush`` (the end
of the recording's encoding into memory). A process started by the test runs the console script's own code
(``udesmc.cli.main``) through a small driver that applies the injection and writes a marker file
when the stage is reached (the handshake, polled with a deadline: no fixed sleep, no CPU-time guess); the
deadlines below are on the process after that moment, never a speed criterion. The two tests of a stage that
stalls until the product's own limit (a write: ``files.STALL_S``, 5 s; an encoding: ``rrd.ENCODE_DEADLINE_S``,
4 s) run their child with that limit set to :data:`SHORT_LIMIT_S` (both are read when the write or the encoding
starts), assert that the message names the limit used, and check the defaults against the issue's 10 s
separately: the same code path, without a worker sitting out seconds.

Each such process is a fork of one "zygote" process per module and test process (:data:`ZYGOTE`), which has
imported what every run imports (numpy, SciPy's signal package, MuJoCo, numba, udesmc's simulation: measured
2.1 CPU-s of the 3.4 (numpy path) or 4.3 (compiled loop) of a fresh `udesmc run --set run.t_final=0.1 --set
plant.engine=analytic`) and nothing that starts a thread (Rerun and pyarrow do; the child imports them, as the
command does). The child runs the driver and ends as the command does, through the interpreter's own exit
(atexit handlers, threads that are not daemons joined: one that never ends makes the test fail, as it would
with a fresh process), with its own stdout and stderr; the zygote waits for it and reports its exit code (or
signal). The runs take the analytic engine (no MuJoCo model to build) on the numpy path, as the whole default
test session does (``UDESMC_JIT=0``, tests/conftest.py); the cases of the stages after the simulation set it
whatever the session's setting.
"""

from __future__ import annotations

import errno
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from udesmc import cli, files
from udesmc.reports import LOCK_NAME

#: the process must end within this long after its fault (the issue's limit)
AFTER_FAULT_S = 10.0
#: how long the process may take to reach the stage under test (imports and a short run, loaded machine)
TO_STAGE_S = 120.0

#: the driver: `python -c DRIVER MARKER STAGE[=SECONDS] [udesmc arguments]`; SECONDS (stages "writing" and
#: "encoding") replaces the product's limit that the stage sits out, so that a test waits for it a short time
DRIVER = textwrap.dedent(
    """
    import errno, os, sys, threading
    marker, (stage, _, seconds), argv = sys.argv[1], sys.argv[2].partition("="), sys.argv[3:]

    def mark(what):
        with open(marker + ".tmp", "w") as fh:
            fh.write(what)
        os.replace(marker + ".tmp", marker)

    def block():
        threading.Event().wait()  # never returns (the write or read that does not finish)

    from udesmc import files
    real_piece = files._write_piece
    if stage == "watch":  # the real write; mark the first OSError it raises (the fault)
        def piece(fd, view):
            try:
                return real_piece(fd, view)
            except OSError as exc:
                mark(f"fault {exc.errno}")
                raise
        files._write_piece = piece
    elif stage == "enospc":
        def piece(fd, view):
            mark("fault")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        files._write_piece = piece
    elif stage == "writing":
        def piece(fd, view):
            mark("writing")
            block()
        files._write_piece = piece
        if seconds:  # "writing=S": the stall limit S instead of files.STALL_S (read when write_new is called)
            files.STALL_S = float(seconds)
    elif stage == "encoding":
        import rerun
        def flush(self, *args, **kwargs):
            mark("encoding")
            block()
        rerun.RecordingStream.flush = flush
        if seconds:  # "encoding=S": the encoding's deadline S instead of rrd.ENCODE_DEADLINE_S (read at the call)
            from udesmc.recording import rrd
            rrd.ENCODE_DEADLINE_S = float(seconds)
    elif stage == "simulating":
        from udesmc.testbed import run
        real_call = run._Progress.__call__
        def call(self, fraction):
            if 0 < fraction < 1 and not os.path.exists(marker):
                mark("simulating")
            return real_call(self, fraction)
        run._Progress.__call__ = call
    from udesmc.cli import main
    sys.exit(main(argv))
    """
)

SHORT = ["--set", "run.t_final=0.1", "--set", "plant.engine=analytic"]
LONG = ["--set", "run.t_final=60", "--set", "plant.engine=analytic"]

#: the zygote: `python -c ZYGOTE DRIVER`; it imports what every run imports, says "ready THREADS", then for
#: each request line [cwd, stdout file, stderr file, environment, driver arguments] forks a child that runs
#: the driver (whose sys.exit ends the child as the command ends), says "pid PID", waits for the child and
#: says "exit CODE" (Popen's returncode: negative for a signal)
ZYGOTE = textwrap.dedent(
    """
    import json, os, sys
    driver, reply = sys.argv[1], os.fdopen(os.dup(1), "w", buffering=1)
    import udesmc.cli, udesmc.files, udesmc.reports, udesmc.testbed.run, udesmc.testbed.scenario, numba
    reply.write(f"ready {len(os.listdir('/proc/self/task'))}\\n")
    for line in sys.stdin:
        cwd, out, err, env, argv = json.loads(line)
        pid = os.fork()
        if pid == 0:
            reply.close()
            os.chdir(cwd)
            os.environ.update(env)
            for fd, path, flags in ((0, os.devnull, os.O_RDONLY), (1, out, os.O_WRONLY | os.O_CREAT | os.O_EXCL),
                                    (2, err, os.O_WRONLY | os.O_CREAT | os.O_EXCL)):
                new = os.open(path, flags, 0o644)
                os.dup2(new, fd)
                os.close(new)
            sys.argv = ["-c", *argv]
            exec(compile(driver, "<driver>", "exec"), {"__name__": "__main__"})  # ends with sys.exit
            sys.exit(0)
        reply.write(f"pid {pid}\\n")
        reply.write(f"exit {os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1])}\\n")
    """
)


class _Zygote:
    """The zygote process (:data:`ZYGOTE`) and the line reader of its replies (a pipe read without buffering,
    so that ``select`` sees every reply that has not been read)."""

    def __init__(self):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", ZYGOTE, DRIVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0
        )
        self._buffer = b""
        ready = self.line(TO_STAGE_S)
        assert ready == "ready 1", f"the zygote is not ready with one thread (fork would be unsafe): {ready}"

    def line(self, timeout: float) -> str | None:
        """The next reply line, or None when none comes within ``timeout`` seconds."""
        end = time.monotonic() + timeout
        fd = self.proc.stdout.fileno()
        while b"\n" not in self._buffer:
            if not select.select([fd], [], [], max(0.0, end - time.monotonic()))[0]:
                return None
            chunk = os.read(fd, 4096)
            assert chunk, f"the zygote ended (exit {self.proc.wait()})"
            self._buffer += chunk
        line, self._buffer = self._buffer.split(b"\n", 1)
        return line.decode()

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


class _Forked:
    """A child of the zygote, with the part of Popen's interface that the tests use."""

    def __init__(self, zygote: _Zygote, cwd: Path, env: dict, argv: list[str]):
        self._zygote, self._out, self._err = zygote, cwd / "child.stdout", cwd / "child.stderr"
        self.returncode: int | None = None
        request = [str(cwd), str(self._out), str(self._err), env, argv]
        zygote.proc.stdin.write((json.dumps(request) + "\n").encode())
        reply = zygote.line(TO_STAGE_S)
        assert reply is not None and reply.startswith("pid "), reply
        self.pid = int(reply.removeprefix("pid "))

    def _ended(self, timeout: float) -> bool:
        if self.returncode is None:
            reply = self._zygote.line(timeout)
            if reply is None:
                return False
            assert reply.startswith("exit "), reply
            self.returncode = int(reply.removeprefix("exit "))
        return True

    def poll(self) -> int | None:
        self._ended(0.0)
        return self.returncode

    def communicate(self, timeout: float = TO_STAGE_S) -> tuple[str, str]:
        if not self._ended(timeout):
            raise subprocess.TimeoutExpired(f"udesmc child {self.pid}", timeout)
        return self._out.read_text(), self._err.read_text()

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


@pytest.fixture(scope="module")
def zygote():
    process = _Zygote()
    yield process
    process.close()


@pytest.fixture
def start(zygote):
    """``start(tmp_path, stage, *udesmc arguments, limit_s=None) -> (process, marker)``; ``limit_s`` is the
    stage's limit in the child (:data:`DRIVER`); a child still running at the end is killed."""
    children = []

    def start_(tmp_path, stage: str, *args: str, limit_s: float | None = None):
        marker = tmp_path / f"marker-{stage}"
        env = {} if stage == "simulating" else {"UDESMC_JIT": "0"}
        spec = stage if limit_s is None else f"{stage}={limit_s!r}"
        children.append(_Forked(zygote, tmp_path, env, [str(marker), spec, *args]))
        return children[-1], marker

    yield start_
    for child in children:
        if child.poll() is None:
            child.kill()
            child.communicate()


def _wait_for_marker(proc, marker: Path) -> str:
    """Poll for the driver's marker (generous deadline); the process must still be running."""
    end = time.monotonic() + TO_STAGE_S
    while not marker.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended (exit {proc.returncode}) before its stage: {err}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"the command did not reach its stage within {TO_STAGE_S} s")
        time.sleep(0.05)
    return marker.read_text()


def _finish(proc, within: float):
    """The process's exit code and stderr lines; it must end within ``within`` seconds."""
    try:
        out, err = proc.communicate(timeout=within)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"the command did not end within {within} s of its fault or signal")
    return proc.returncode, err.splitlines(), out


def _existing(tmp_path) -> Path:
    folder = tmp_path / "existing"
    folder.mkdir()
    (folder / "earlier.txt").write_text("the user's")
    return folder


def _as_it_was(folder: Path) -> None:
    assert sorted(p.name for p in folder.iterdir()) == ["earlier.txt"]
    assert (folder / "earlier.txt").read_text() == "the user's"


def _can_mount_tmpfs(where: Path) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    where.mkdir()
    probe = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(where)], capture_output=True)
    return probe.returncode == 0


# --------------------------------------------------------------------------- a full file system
@pytest.mark.claims
def test_a_full_file_system_ends_the_run_within_10_s_with_exit_5_one_line_and_nothing_left(tmp_path, start):
    """`udesmc run --out MNT/out` on a 64 kB tmpfs (a real full disk; a 0.1 s run's run.rrd is 360 kB), or,
    where the test cannot mount one, with every write raising ENOSPC: exit 5 within 10 s of the first
    ENOSPC, the one line names run.rrd and the error, and the folder the command created is gone."""
    mnt = tmp_path / "mnt"
    mounted = _can_mount_tmpfs(mnt)
    if not mounted:
        mnt.mkdir(exist_ok=True)
    try:
        out = mnt / "out"
        proc, marker = start(tmp_path, "watch" if mounted else "enospc", "run", *SHORT, "--out", str(out))
        fault = _wait_for_marker(proc, marker)
        rc, err, stdout = _finish(proc, AFTER_FAULT_S)
        assert fault.startswith("fault"), fault
        if mounted:
            assert fault == f"fault {errno.ENOSPC}"
        assert rc == 5 and err == [
            f"udesmc: error: cannot write '{out / 'run.rrd'}': No space left on device (ENOSPC); nothing written"
        ], err
        assert stdout == "" and sorted(p.name for p in mnt.iterdir()) == []
    finally:
        if mounted:
            subprocess.run(["umount", str(mnt)], check=True)


def test_an_io_error_while_writing_is_exit_5_naming_the_file_and_keeps_the_folder(tmp_path, monkeypatch, capfd):
    """EIO from the disk while summary.json or run.rrd is written (in this process, the same code):
    exit 5, one line naming the file and EIO, the existing folder as it was."""
    folder = _existing(tmp_path)

    def failing(fd, view):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(files, "_write_piece", failing)
    rc = cli.main(["run", *SHORT, "--out", str(folder)])
    captured = capfd.readouterr()
    assert rc == 5 and captured.err.splitlines() == [
        f"udesmc: error: cannot write '{folder / 'run.rrd'}': Input/output error (EIO); nothing written"
    ], captured.err
    assert captured.out == ""
    _as_it_was(folder)


#: the limit a child sits out in the two tests of a stalled stage (the product's defaults are checked against
#: AFTER_FAULT_S separately): the same code path as the default's, without waiting seconds for it
SHORT_LIMIT_S = 0.5


def test_a_write_that_does_not_finish_ends_the_run_within_10_s_with_exit_5(tmp_path, start):
    """The write of run.rrd blocks for ever (a file system that stopped answering): the command gives up
    after files.STALL_S without progress, exit 5, one line, the existing folder as it was. The child runs
    with files.STALL_S = SHORT_LIMIT_S (write_new reads it when it is called) and its message names that
    value; the default files.STALL_S is below the issue's 10 s."""
    folder = _existing(tmp_path)
    proc, marker = start(tmp_path, "writing", "run", *SHORT, "--out", str(folder), limit_s=SHORT_LIMIT_S)
    _wait_for_marker(proc, marker)
    rc, err, _ = _finish(proc, AFTER_FAULT_S)
    assert SHORT_LIMIT_S < files.STALL_S < AFTER_FAULT_S
    assert rc == 5 and err == [
        f"udesmc: error: cannot write '{folder / 'run.rrd'}': the write made no progress for {SHORT_LIMIT_S:g} s "
        "(the file system does not respond); nothing written"
    ], err
    _as_it_was(folder)


def test_an_encoding_of_the_recording_that_does_not_finish_ends_the_run_within_10_s_with_exit_5(tmp_path, start):
    """Rerun's flush of the encoded recording never returns: the command stops at the encoding's deadline
    (udesmc.recording.rrd.ENCODE_DEADLINE_S plus its share per sample), exit 5, one line naming run.rrd.
    The child runs with ENCODE_DEADLINE_S = SHORT_LIMIT_S (encode_recording reads it when it is called); its
    message names the deadline used, SHORT_LIMIT_S plus the share per sample, and the default
    ENCODE_DEADLINE_S plus the same share is below the issue's 10 s."""
    from udesmc.recording import rrd

    folder = _existing(tmp_path)
    proc, marker = start(tmp_path, "encoding", "run", *SHORT, "--out", str(folder), limit_s=SHORT_LIMIT_S)
    _wait_for_marker(proc, marker)
    rc, err, _ = _finish(proc, AFTER_FAULT_S)
    assert rc == 5 and len(err) == 1, err
    head = f"udesmc: error: cannot write '{folder / 'run.rrd'}': encoding the recording did not finish within "
    assert err[0].startswith(head) and err[0].endswith(" s; nothing written"), err
    used_s = float(err[0].removeprefix(head).removesuffix(" s; nothing written"))
    share_s = used_s - SHORT_LIMIT_S
    assert 0 <= share_s < 1 and SHORT_LIMIT_S < rrd.ENCODE_DEADLINE_S
    assert rrd.ENCODE_DEADLINE_S + share_s < AFTER_FAULT_S
    _as_it_was(folder)


# --------------------------------------------------------------------------- SIGINT and SIGTERM at every stage
#: (stage, signal): each stage once, each signal at two stages; the two signals share one handler
#: (udesmc.cli.interrupts_as_exceptions), so what a stage does on the way out is the same for both
SIGNAL_CASES = [
    ("simulating", signal.SIGINT),
    ("simulating", signal.SIGTERM),
    ("encoding", signal.SIGTERM),
    ("writing", signal.SIGINT),
]


@pytest.mark.claims
@pytest.mark.parametrize("stage, sig", SIGNAL_CASES, ids=[f"{s}-{g.name}" for s, g in SIGNAL_CASES])
def test_sigint_and_sigterm_end_the_run_at_every_stage_and_keep_the_folder_as_it_was(stage, sig, tmp_path, start):
    """`udesmc run --out EXISTING` gets the signal while it simulates (a 60 s run, once the loop reports
    progress), while Rerun encodes the recording, or while run.rrd is written (both made to block for
    ever): one line saying what was kept, exit 128 + signal within 10 s, EXISTING and its file as they
    were (no partial file, no lock)."""
    code = 128 + sig
    folder = _existing(tmp_path)
    proc, marker = start(tmp_path, stage, "run", *(LONG if stage == "simulating" else SHORT), "--out", str(folder))
    _wait_for_marker(proc, marker)
    proc.send_signal(sig)
    rc, err, out = _finish(proc, AFTER_FAULT_S)
    assert rc == code and len(err) == 1 and err[0].startswith(f"udesmc: interrupted by {sig.name} "), err
    if stage == "simulating":
        assert " at t = " in err[0] and err[0].endswith(" s of 60 s; nothing written"), err
    else:
        assert err[0].endswith("while writing the recording (t = 0.1 s simulated); nothing written"), err
    assert out == ""
    _as_it_was(folder)
    assert not (folder / LOCK_NAME).exists()
