"""Screenshot of a recording in Rerun's web viewer, driven in headless Chromium.

Usage (from the repository, with the venv active and ``apt-get install -y chromium``)::

    python docs/recording_screenshot.py RUN.rrd OUT.png [--wait 40]

It starts ``rerun --serve-web --bind 127.0.0.1 --port 9876 --web-viewer-port 9090 RUN.rrd``,
then Chromium headless with a fresh profile and its DevTools port, opens
``http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy&renderer=webgl``
at 1600 x 1000, waits until two screenshots ``--settle`` seconds apart are the same (the
data are loaded and drawn, at most ``--wait`` seconds), writes the PNG (256-colour palette)
and stops both processes. It talks to DevTools with the ``websockets`` package (installed with the
project's dependencies). A documentation tool, not part of the package.
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from websockets.sync.client import connect

VIEWER = "http://127.0.0.1:{web}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc}%2Fproxy&renderer=webgl"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--window-size=1600,1000",
    "--hide-scrollbars",
]


def _wait_http(url: str, timeout: float) -> bytes:
    end = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                return r.read()
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.3)


class DevTools:
    """The smallest DevTools client: send a command, wait for its answer."""

    def __init__(self, ws_url: str):
        self.ws = connect(ws_url, max_size=None, open_timeout=10).__enter__()
        self.n = 0

    def __call__(self, method: str, **params):
        """Send the DevTools command ``method`` with ``params`` and return its result (raise on its error)."""
        self.n += 1
        self.ws.send(json.dumps({"id": self.n, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=60))
            if msg.get("id") == self.n:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})


def _save_small(png: bytes, out: Path) -> None:
    """Write the PNG with a palette of 256 colours (a UI has few; a third of the size)."""
    import io

    from PIL import Image  # Pillow comes with rerun-sdk

    Image.open(io.BytesIO(png)).convert("RGB").quantize(256).save(out, optimize=True)


def screenshot(
    rrd: Path, out: Path, wait: float, settle: float, grpc: int = 9876, web: int = 9090, devtools: int = 9222
) -> None:
    """Screenshot ``rrd`` in Rerun's web viewer into the PNG ``out`` (the module docstring says how)."""
    procs = []
    profile = tempfile.mkdtemp(prefix="rerun-shot-")
    try:
        procs.append(
            subprocess.Popen(
                [
                    "rerun",
                    "--serve-web",
                    "--bind",
                    "127.0.0.1",
                    "--port",
                    str(grpc),
                    "--web-viewer-port",
                    str(web),
                    str(rrd),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        _wait_http(f"http://127.0.0.1:{web}/", 30)
        procs.append(
            subprocess.Popen(
                [
                    "chromium",
                    *CHROMIUM_FLAGS,
                    f"--user-data-dir={profile}",
                    f"--remote-debugging-port={devtools}",
                    "about:blank",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
            )
        )
        _wait_http(f"http://127.0.0.1:{devtools}/json/version", 30)
        pages = [t for t in json.loads(_wait_http(f"http://127.0.0.1:{devtools}/json/list", 10)) if t["type"] == "page"]
        dt = DevTools(pages[0]["webSocketDebuggerUrl"])
        dt("Emulation.setDeviceMetricsOverride", width=1600, height=1000, deviceScaleFactor=1, mobile=False)
        dt("Page.enable")
        dt("Page.navigate", url=VIEWER.format(web=web, grpc=grpc))
        start, last = time.monotonic(), None
        time.sleep(settle)
        while True:
            png = base64.b64decode(dt("Page.captureScreenshot", format="png")["data"])
            digest = hashlib.sha256(png).hexdigest()
            if digest == last or time.monotonic() - start > wait:
                break
            last = digest
            time.sleep(settle)
        _save_small(png, out)
        print(f"{out}: {out.stat().st_size} bytes after {time.monotonic() - start:.1f} s")
    finally:
        for p in reversed(procs):  # each in a session of its own: stop the whole group (rerun's wrapper + binary)
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
        shutil.rmtree(profile, ignore_errors=True)


def main() -> None:
    """Take the screenshot that the command line asks for."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--wait", type=float, default=60.0, help="at most this long for the view to settle, s")
    parser.add_argument("--settle", type=float, default=8.0, help="seconds between two equal screenshots")
    parser.add_argument(
        "--ports",
        type=int,
        nargs=3,
        default=(9876, 9090, 9222),
        metavar=("GRPC", "WEB", "DEVTOOLS"),
        help="the viewer's gRPC, the web viewer's and Chromium's DevTools ports",
    )
    args = parser.parse_args()
    screenshot(args.rrd, args.png, args.wait, args.settle, *args.ports)


if __name__ == "__main__":
    main()
