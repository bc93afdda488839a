"""Screenshots of a page (a viser ``neighbours.html``) in headless Chromium, without a display.

Chromium 150's ``--headless --screenshot --virtual-time-budget=N`` never returns on a viser page
(its render loop keeps virtual time from running out), and ``--timeout`` shoots before the scene
has loaded. So this starts Chromium with its DevTools port on 127.0.0.1, waits ``wait`` seconds of
wall-clock time (software WebGL needs ~20 s for a neighbours scene on 2 cores) and asks for a PNG
over the DevTools protocol (``Page.captureScreenshot``, through viser's ``websockets``).

    python -m viz.html_shot runs/.../neighbours.html shot.png [--wait 25]
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from probe.core.errors import ProbeError
from probe.core.io import write_bytes_atomic
from viz.serve import free_port, stop

SIZE = (1400, 900)  # the window, in CSS pixels (the docs' screenshots)


def _page_socket(port: int, deadline: float) -> str:
    """The DevTools websocket URL of Chromium's first page on ``port``, once it answers."""
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json", timeout=2) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        time.sleep(0.3)
    raise ProbeError(f"chromium's DevTools port {port} did not answer")


async def _call(ws, call_id: int, method: str, params: dict) -> dict:
    """One DevTools call's result (ProbeError on its error)."""
    await ws.send(json.dumps({"id": call_id, "method": method, "params": params}))
    while True:
        msg = json.loads(await ws.recv())
        if msg.get("id") == call_id:
            if "error" in msg:
                raise ProbeError(f"chromium refused {method}: {msg['error'].get('message')}")
            return msg["result"]


async def _shoot(socket_url: str, size: tuple[int, int], wait: float) -> bytes:
    """Set the page's viewport to ``size`` (headless windows have a minimum width and browser chrome),
    let it render ``wait`` s, and return its PNG."""
    # websockets only for a browser screenshot (tests, docs)
    import websockets

    async with websockets.connect(socket_url, max_size=None) as ws:
        await _call(ws, 1, "Emulation.setDeviceMetricsOverride",
                    {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False})
        await asyncio.sleep(wait)
        return base64.b64decode((await _call(ws, 2, "Page.captureScreenshot", {"format": "png"}))["data"])


def chromium_binary() -> str | None:
    """Chromium's path on PATH (Debian's ``chromium``, elsewhere ``chromium-browser``), or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def html_screenshot(page: str | Path, png: str | Path, wait: float = 25.0, size: tuple[int, int] = SIZE) -> dict:
    """Open ``page`` (a file) in headless Chromium, wait ``wait`` s and save what it paints to ``png``
    (atomically); returns ``{"png": path, "bytes": n}``."""
    page = Path(page)
    if not page.is_file():
        raise ProbeError(f"{page}: no such file")
    binary = chromium_binary()
    if binary is None:
        raise ProbeError("no chromium on PATH (Debian: apt-get install chromium)")
    port = free_port()
    # Chromium's helper processes (renderer, GPU, crash handler) outlive its main one for a moment and keep writing
    # to the profile: they run in a session of their own, all of which is stopped, and a profile file still being
    # written at the end does not fail the screenshot.
    with tempfile.TemporaryDirectory(prefix="probe-chromium-", ignore_cleanup_errors=True) as profile:
        proc = subprocess.Popen([binary, "--headless", "--no-sandbox", "--disable-dev-shm-usage",
                                 "--enable-unsafe-swiftshader", f"--user-data-dir={profile}",
                                 "--remote-debugging-address=127.0.0.1", f"--remote-debugging-port={port}",
                                 f"--window-size={size[0]},{size[1]}", page.resolve().as_uri()],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            data = asyncio.run(_shoot(_page_socket(port, time.monotonic() + 30), size, wait))
        finally:
            stop(proc)
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)  # the helpers left in its session
    write_bytes_atomic(Path(png), data)
    return {"png": str(png), "bytes": len(data)}


def main(argv: list[str] | None = None) -> None:
    """``python -m viz.html_shot PAGE.html OUT.png [--wait S]``."""
    p = argparse.ArgumentParser(prog="python -m viz.html_shot", description=__doc__.split("\n\n")[0])
    p.add_argument("html")
    p.add_argument("png")
    p.add_argument("--wait", type=float, default=25.0, help="seconds to let the page load and render first")
    a = p.parse_args(argv)
    print(html_screenshot(a.html, a.png, wait=a.wait))


if __name__ == "__main__":
    main()
