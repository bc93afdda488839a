"""``probe view FILE``: serve one recording probe wrote on 127.0.0.1, for a browser on this machine
or through an SSH tunnel.

The file is served with ``Access-Control-Allow-Origin: *`` (rerun's web viewer fetches it from
another port). For an ``.rrd``, rerun-sdk's own web viewer is served too, from the ``rerun``
binary (``rerun --serve-web``: its assets ship inside the binary, so nothing is fetched from the
network), and the URL printed opens it on the file (``?url=``). An ``.html`` (viser's
self-contained page) opens as it is; a ``.viser`` is served for viser's client (``?playbackPath=``).
Everything binds 127.0.0.1 only. It serves until Ctrl-C, SIGTERM or SIGHUP (or ``seconds``); the
rerun child dies with probe, even when probe is SIGKILLed (:func:`die_with_parent`).
"""

from __future__ import annotations

import contextlib
import http.server
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.parse
from pathlib import Path

from probe.core.errors import ProbeError
from probe.core.io import READ_CAPS, check_regular, open_bounded

HOST = "127.0.0.1"
RRD_MAGIC = b"RRF2"  # the first bytes of every .rrd rerun-sdk 0.41 writes
KINDS = {".rrd": "application/octet-stream", ".html": "text/html; charset=utf-8",
         ".viser": "application/octet-stream"}


def check_recording(path: str | Path) -> Path:
    """``path`` as a servable recording: an existing regular ``.rrd`` (starting with rerun's magic
    bytes), ``.html`` or ``.viser`` file; anything else is a ProbeError in one line."""
    path = Path(path)
    if not path.exists():
        raise ProbeError(f"{path}: no such file")
    if path.suffix not in KINDS:
        raise ProbeError(f"{path}: not a recording probe writes (.rrd, .html or .viser)")
    check_regular(path)
    with open_bounded(path, READ_CAPS["recording"]) as f:
        if path.suffix == ".rrd" and f.read(len(RRD_MAGIC)) != RRD_MAGIC:
            raise ProbeError(f"{path}: not a rerun recording (no {RRD_MAGIC.decode()} header)")
    return path


class _OneFile(http.server.BaseHTTPRequestHandler):
    """GET/HEAD of the one file at ``/<its name>`` (404 for any other path), with CORS for every origin."""

    path_served: Path

    def _send(self, body: bool) -> None:
        name = urllib.parse.unquote(urllib.parse.urlsplit(self.path).path).lstrip("/")
        if name != self.path_served.name:
            self.send_error(404)
            return
        with open_bounded(self.path_served, READ_CAPS["recording"]) as f:
            size = os.fstat(f.fileno()).st_size
            self.send_response(200)
            self.send_header("Content-Type", KINDS[self.path_served.suffix])
            self.send_header("Content-Length", str(size))
            self.send_header("Access-Control-Allow-Origin", "*")
            self.end_headers()
            if body:
                shutil.copyfileobj(f, self.wfile, 1 << 20)

    def do_GET(self):  # noqa: N802 (http.server's name)
        """Send the file."""
        self._send(True)

    def do_HEAD(self):  # noqa: N802
        """Send the file's headers."""
        self._send(False)

    def do_OPTIONS(self):  # noqa: N802
        """Answer a CORS preflight."""
        self.send_response(204)
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Access-Control-Allow-Methods", "GET, HEAD, OPTIONS")
        self.send_header("Access-Control-Allow-Headers", "*")
        self.end_headers()

    def log_message(self, *args):  # quiet: the command prints the URL, not every request
        pass


def file_server(path: str | Path, port: int = 0) -> http.server.ThreadingHTTPServer:
    """An HTTP server on 127.0.0.1:``port`` (0: a free one) serving the recording ``path`` at
    ``/<name>`` with ``Access-Control-Allow-Origin: *``; not started (call ``serve_forever``). A
    taken port is a ProbeError."""
    path = check_recording(path).resolve()
    handler = type("OneFile", (_OneFile,), {"path_served": path})
    try:
        return http.server.ThreadingHTTPServer((HOST, port), handler)
    except OSError as exc:
        raise ProbeError(f"cannot serve on {HOST}:{port}: {exc.strerror}") from None


def viewer_url(path: Path, port: int, viewer_port: int | None) -> str:
    """The URL to open: rerun's web viewer on the served .rrd, else the served file itself."""
    file_url = f"http://{HOST}:{port}/{urllib.parse.quote(path.name)}"
    if path.suffix == ".rrd" and viewer_port:
        return f"http://{HOST}:{viewer_port}/?url={urllib.parse.quote(file_url, safe='')}"
    return file_url


def die_with_parent(parent: int):
    """A ``preexec_fn`` that has the kernel SIGKILL the child when the process ``parent`` (the one forking)
    ends, however it ends (Linux prctl PR_SET_PDEATHSIG; a no-op elsewhere). Fork before starting threads:
    the child runs this Python code between fork and exec."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None

    def preexec() -> None:
        if libc is None:
            return
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # 1: PR_SET_PDEATHSIG
        if os.getppid() != parent:  # the parent died before the prctl
            os._exit(1)

    return preexec


@contextlib.contextmanager
def rerun_web_viewer(viewer_port: int, grpc_port: int):
    """rerun's web viewer served by the ``rerun`` binary beside this Python on 127.0.0.1 (no browser opened);
    the child is stopped on leaving, and dies with this process (:func:`die_with_parent`)."""
    exe = rerun_binary()
    cmd = [exe, "--serve-web", "--bind", HOST, "--web-viewer-port", str(viewer_port), "--port", str(grpc_port)]
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                preexec_fn=die_with_parent(os.getpid()))
    except OSError as exc:
        raise ProbeError(f"cannot start rerun's web viewer ({exe}): {exc.strerror}") from None
    try:
        time.sleep(1.0)
        if proc.poll() is not None:
            err = proc.stderr.read().decode(errors="replace").strip().splitlines()
            raise ProbeError(f"rerun --serve-web exited {proc.returncode}: {err[-1] if err else ''}")
        yield proc
    finally:
        stop(proc)


class Stopped(Exception):
    """Raised in the main thread by SIGTERM or SIGHUP while a recording is served; ``signum`` names it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _stop_on_signals():
    """While serving in the main thread, SIGTERM and SIGHUP raise :class:`Stopped` (once: a second signal
    during the clean-up is ignored), so that the server and the rerun child are stopped; handlers restored
    on leaving. Elsewhere (a thread) nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        for s in (signal.SIGTERM, signal.SIGHUP):
            signal.signal(s, signal.SIG_IGN)
        raise Stopped(signum)

    before = {s: signal.signal(s, handler) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def serve_recording(path: str | Path, port: int = 8000, viewer_port: int | None = 9090,
                    seconds: float | None = None, log=print) -> dict:
    """Serve the recording ``path`` on 127.0.0.1:``port`` (with CORS) and, for an .rrd with a
    ``viewer_port``, rerun's web viewer on 127.0.0.1:``viewer_port``; ``log`` gets the URL to open
    and the tunnel to use. Serves until Ctrl-C, SIGTERM or SIGHUP (in the main thread), or ``seconds``;
    returns ``{"url", "file_url", "stopped_by"}`` (``stopped_by``: the signal's name, ``Ctrl-C`` or
    ``time``)."""
    path = check_recording(path)
    server = file_server(path, port)
    port = server.server_address[1]
    viewer = viewer_port if path.suffix == ".rrd" else None
    url, file_url = viewer_url(path, port, viewer), viewer_url(path, port, None)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    stopped_by = "time"
    try:
        with _stop_on_signals():
            try:
                # the rerun child is forked before the server thread starts (see die_with_parent)
                with rerun_web_viewer(viewer, free_port()) if viewer else contextlib.nullcontext():
                    thread.start()
                    ports = f"-L {port}:{HOST}:{port}" + (f" -L {viewer}:{HOST}:{viewer}" if viewer else "")
                    log(f"serving {path} on {file_url} (Access-Control-Allow-Origin: *)")
                    log(f"open {url}")
                    log(f"from another machine: ssh -N {ports} user@host, then open the same URL; Ctrl-C stops")
                    _wait(seconds)
            except KeyboardInterrupt:
                stopped_by = "Ctrl-C"
            except Stopped as exc:
                stopped_by = str(exc)
    finally:
        if thread.ident is not None:  # started (a signal may come before it is)
            server.shutdown()
            thread.join(timeout=5)
        server.server_close()
    return {"url": url, "file_url": file_url, "stopped_by": stopped_by}


def _wait(seconds: float | None) -> None:
    end = None if seconds is None else time.monotonic() + seconds
    while end is None or time.monotonic() < end:
        time.sleep(0.2 if end is None else max(0.0, min(0.2, end - time.monotonic())))


def rerun_binary() -> str:
    """The ``rerun`` executable of the installed rerun-sdk (``rerun_cli/rerun``), started directly: the
    console script beside Python runs it as a child, which would outlive a signal sent to the script."""
    import rerun_cli

    exe = Path(rerun_cli.__file__).parent / "rerun"
    return str(exe if exe.exists() else Path(sys.executable).with_name("rerun"))


def check_port_free(port: int, option: str = "--serve") -> None:
    """ProbeError naming ``option`` before any work when ``port`` cannot be bound on 127.0.0.1 (the server checks
    again when it binds: the port may be taken meanwhile)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as viser binds: a closed port's TIME_WAIT is free
        try:
            s.bind((HOST, port))
        except OSError as exc:
            raise ProbeError(f"{option} {port}: port {port} on {HOST} is taken or not allowed "
                             f"({exc.strerror or exc}); pick a free port (nothing ran)") from None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


def stop(proc: subprocess.Popen) -> None:
    """End a viewer process this module started: SIGTERM, then SIGKILL after 10 s."""
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
