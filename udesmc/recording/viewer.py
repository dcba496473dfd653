"""Finding or starting a Rerun viewer for a live stream; no Rerun import.

:func:`reachable` checks that something listens at a viewer's gRPC URL (a TCP connect,
so that a missing viewer is one clear line and not minutes of the SDK's retries);
:func:`start_viewer` starts the native viewer of the installed ``rerun`` executable,
detached and quiet, and waits until it listens, or says in one line why it did not
(on a machine without a display the viewer exits at once).
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

from udesmc.errors import ConfigError

__all__ = ["ViewerUnavailable", "reachable", "start_viewer", "DEFAULT_VIEWER_URL"]

#: the local viewer's gRPC address (``rerun`` listens there by default)
DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"


class ViewerUnavailable(RuntimeError):
    """No Rerun viewer could be reached or started; the message is one line."""


def reachable(url: str, timeout: float) -> None:
    """Check that something accepts TCP connections at ``url``'s host and port.

    Return if it does, else raise :class:`ViewerUnavailable` (ConfigError for a URL that is
    not ``rerun+http://HOST:PORT/proxy``).
    """
    parsed = urllib.parse.urlparse(url)
    if parsed.scheme not in ("rerun", "rerun+http", "rerun+https") or not parsed.hostname:
        raise ConfigError(f"--connect {url!r} is not allowed; allowed: a URL rerun+http://HOST:PORT/proxy")
    try:
        with socket.create_connection((parsed.hostname, parsed.port or 9876), timeout=timeout):
            pass
    except OSError as exc:
        raise ViewerUnavailable(f"no Rerun viewer at {url} ({exc.strerror or exc})") from None


def start_viewer(port: int, timeout: float = 20.0, grace: float = 1.0) -> None:
    """Start the native Rerun viewer listening on ``port`` and wait until it is up.

    The viewer runs in a session of its own with its output discarded, so it stays open
    after the run. It counts as up when the port accepts connections and the process is
    still alive ``grace`` seconds later (a viewer without a display binds the port and
    then exits).
    """
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).is_file():
        raise ViewerUnavailable("could not start a Rerun viewer: no rerun executable (pip install rerun-sdk)")
    proc = subprocess.Popen(
        [exe, "--port", str(port), "--expect-data-soon"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env=dict(os.environ, RERUN_APP_ONLY="true"),
    )
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    end = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            raise ViewerUnavailable(
                f"could not start a Rerun viewer: it exited with code {proc.returncode} (no display?)"
            )
        try:
            reachable(url, 0.5)
            time.sleep(grace)
            if proc.poll() is None:
                return
        except ViewerUnavailable:
            if time.monotonic() > end:
                raise ViewerUnavailable(
                    f"could not start a Rerun viewer: nothing listens on port {port} after {timeout:g} s"
                ) from None
            time.sleep(0.2)
