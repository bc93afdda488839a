"""``probe view FILE.rrd`` ends its rerun web viewer with itself: on SIGTERM (exit 143), on Ctrl-C
(exit 0) and on SIGKILL (the kernel kills the child), both ports stop listening within seconds."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from viz.serve import free_port


def _small_rrd(path: Path) -> Path:
    """A real recording: three points logged by rerun-sdk."""
    import numpy as np
    import rerun as rr

    rec = rr.RecordingStream("probe_view_lifetime")
    rec.save(str(path))
    rec.log("points", rr.Points3D(np.zeros((3, 3))))
    rec.flush()
    return path


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait(condition, seconds: float) -> float | None:
    """Seconds until ``condition()`` holds, or None after ``seconds``."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if condition():
            return time.monotonic() - t0
        time.sleep(0.1)
    return None


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.Error:
        return False


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGKILL, -9), (signal.SIGINT, 0)])
def test_the_rerun_viewer_stops_with_probe_view(tmp_path, sig, code):
    rrd = _small_rrd(tmp_path / "small.rrd")
    port, viewer = free_port(), free_port()
    proc = subprocess.Popen([sys.executable, "-m", "probe", "view", str(rrd), "--port", str(port),
                             "--viewer-port", str(viewer)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    children: list[psutil.Process] = []
    try:
        assert _wait(lambda: _listening(port) and _listening(viewer), 60) is not None, "probe view never served"
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children and any("rerun" in c.name() for c in children)
        os.kill(proc.pid, sig)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == code, err
        assert "Traceback" not in err
        closed = _wait(lambda: not _listening(port) and not _listening(viewer), 5)
        assert closed is not None, f"still listening 5 s after {sig.name}"
        assert _wait(lambda: not any(_alive(c) for c in children), 5) is not None
    finally:  # whatever failed, nothing this test started keeps running
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
        for child in children:
            try:
                child.kill()
            except psutil.Error:
                pass
