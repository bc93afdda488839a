"""Ray for ``probe sweep``: start a local instance or attach to a cluster, and shut it down.

Everything here keeps the sweep's working directory out of the trials' imports. Ray puts the
directory the driver's ``ray.init`` runs in on every worker's ``sys.path``, ahead of the installed
packages, so that a folder holding a ``probe/`` (or ``torch/``, ``numpy/``) package would run it in
each worker while the task unpickles. :func:`start_ray` therefore calls ``ray.init`` from a private,
empty directory (:class:`_private_cwd`): that directory is what Ray adds, and a local instance's
raylet and workers run in it. The sweep passes absolute paths to its trials
(:func:`probe.experiments.sweep.run_sweep`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from probe.core.errors import ProbeError

ATTACH_TIMEOUT_S = 5.0
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])  # + an empty SETTINGS


def error_line(exc: BaseException) -> str:
    """``Type: first line`` of an exception (a Ray task error's cause), at most 300 characters."""
    cause = getattr(exc, "cause", None) or exc
    text = str(cause).strip().splitlines()
    return f"{type(cause).__name__}: {text[0] if text else ''}"[:300]


def probe_root() -> Path:
    """The directory holding the running ``probe`` package (a checkout's root)."""
    import probe

    return Path(probe.__file__).resolve().parent.parent


def _pythonpath(environ) -> list[str]:
    return [p for p in environ.get("PYTHONPATH", "").split(os.pathsep) if p]


def shadowed_pythonpath(environ) -> str | None:
    """Why the probe that runs is not the one PYTHONPATH names first, or None.

    ``python -m probe`` puts the working directory ahead of PYTHONPATH on sys.path: run from one
    checkout with PYTHONPATH naming another (a frozen study worktree), it imports the checkout's probe,
    and so do the trials (:func:`_trials_import_this_probe` pins the imported one).
    """
    root = probe_root()
    first = next(iter(_pythonpath(environ)), None)
    if first is None or not (Path(first) / "probe" / "__init__.py").is_file() or Path(first).resolve() == root:
        return None
    return (f"probe runs from {root}, not from {Path(first).resolve()}, which PYTHONPATH names first "
            "(python -m puts the working directory ahead of PYTHONPATH: run from inside that tree)")


def _trials_import_this_probe(environ) -> None:
    """Put the directory holding this ``probe`` package first on the workers' PYTHONPATH, so that a local
    instance's workers import the probe the sweep runs (not another tree's)."""
    root = str(probe_root())
    paths = _pythonpath(environ)
    if paths[:1] != [root]:
        environ["PYTHONPATH"] = os.pathsep.join([root] + [p for p in paths if p != root])


class RaySession:
    """What :func:`start_ray` started, for :func:`stop_ray`: the local instance's reaper (None when
    attached to a cluster) and the private directory ``ray.init`` ran in."""

    def __init__(self, reaper: subprocess.Popen | None, cwd: Path):
        self.reaper, self.cwd = reaper, cwd


class _private_cwd:
    """Run the block in a fresh empty directory (mode 0700) and come back; the directory is kept until
    :func:`stop_ray` removes it (a local instance's raylet and workers run in it), or the reaper does
    when the sweep is killed. A driver attached to a cluster and SIGKILLed leaves it, empty.

    Ray adds ``os.path.abspath(os.curdir)`` at ``ray.init`` to the workers' ``sys.path`` (its
    ``py_driver_sys_path``), in front: from a folder holding a ``probe`` package, every worker
    imported that one while unpickling its task. ``PYTHONSAFEPATH`` does not reach this entry.
    """

    def __enter__(self) -> Path:
        self.back = os.getcwd()
        self.path = Path(tempfile.mkdtemp(prefix="probe-ray-cwd-"))
        os.chdir(self.path)
        return self.path

    def __exit__(self, *exc) -> None:
        os.chdir(self.back)
        if exc[0] is not None:
            shutil.rmtree(self.path, ignore_errors=True)


def start_ray(address: str | None, workers: int | None) -> RaySession:
    """Attach to the Ray cluster at ``address``, or start a local instance with ``workers`` CPUs (default:
    every core), with the sweep's working directory out of the workers' ``sys.path``; :func:`stop_ray`
    ends it."""
    import ray

    with _private_cwd() as cwd:
        if address:
            _attach_ray(address)
            return RaySession(None, cwd)
        # Ray's raylet starts workers at niceness 15, so any other job on the machine starves the trials
        # (seen: a 2-trial study at a tenth of its speed beside nice-10 jobs). Trials run at the priority
        # the sweep was started with; `nice probe sweep ...` still lowers them. The value is an increment
        # on the raylet's own niceness, which is the sweep's (measured: "5" under `nice -n 5` gave trials at 10).
        os.environ.setdefault("RAY_worker_niceness", "0")
        _trials_import_this_probe(os.environ)
        try:
            with _loopback_node():
                ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False,
                         object_store_memory=200 * 1024 * 1024)
        except Exception as exc:  # e.g. "The current node timed out during startup" on an overloaded machine
            raise ProbeError(f"could not start a local Ray instance ({error_line(exc)}); nothing ran: "
                             "rerun when the machine is less loaded, or attach to a cluster with --address") from None
        return RaySession(_start_reaper(cwd), cwd)


def stop_ray(session: RaySession) -> None:
    """Shut Ray down, then end the local instance's reaper and remove the directory ``ray.init`` ran in."""
    import ray

    ray.shutdown()
    if session.reaper is not None:
        session.reaper.kill()
        session.reaper.wait()
    shutil.rmtree(session.cwd, ignore_errors=True)


class _loopback_node:
    """While a local instance starts, its node address is 127.0.0.1, so that the GCS, the raylet, the
    workers and the runtime-env agent listen on loopback only.

    Ray binds its gRPC servers to 127.0.0.1 only when the node address is 127.0.0.1, but it turns a
    given ``_node_ip_address`` of 127.0.0.1 into the machine's external address, unless clusters are
    off (its switch for Windows and macOS, read by ``get_node_ip_address``). The environment
    variable reaches Ray's own processes, the module constant this driver (where ray may be imported).
    """

    def __enter__(self):
        from ray._private import ray_constants

        self._was = ray_constants.ENABLE_RAY_CLUSTER, os.environ.get("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER")
        ray_constants.ENABLE_RAY_CLUSTER = False
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        return self

    def __exit__(self, *exc) -> None:
        from ray._private import ray_constants

        ray_constants.ENABLE_RAY_CLUSTER, env = self._was
        if env is None:
            os.environ.pop("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", None)
        else:
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = env


# Ray's GCS and raylet die with the driver (prctl), but its dashboard and runtime-env agents,
# children of the raylet, outlived a SIGKILLed sweep by about two minutes, one still listening.
# This watcher (its own session, so it outlives the sweep) notes the sweep's descendants every
# half second and kills those still running once the sweep is gone; then it removes the private
# directory the instance ran in (argv[2]).
_REAPER = """
import os, shutil, sys, time
import psutil
sweep, me, seen = psutil.Process(int(sys.argv[1])), os.getpid(), {}
while sweep.is_running() and sweep.status() != psutil.STATUS_ZOMBIE:
    try:
        seen.update((p.pid, p) for p in sweep.children(recursive=True) if p.pid != me)
    except psutil.Error:
        pass
    time.sleep(0.5)
for p in seen.values():
    try:
        p.kill()
    except psutil.Error:
        pass
psutil.wait_procs(list(seen.values()), timeout=10)
shutil.rmtree(sys.argv[2], ignore_errors=True)
"""


def _start_reaper(cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _REAPER, str(os.getpid()), str(cwd)], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _speaks_grpc(host: str, port: int) -> bool:
    """Whether ``host:port`` answers the HTTP/2 preface with a SETTINGS frame, as the head's GCS (gRPC) does;
    False when it answers otherwise or not within ATTACH_TIMEOUT_S; OSError when nothing listens or the connect
    times out. Ray itself retries a port that does not speak gRPC for minutes. A cluster with TLS (RAY_USE_TLS)
    is left to Ray."""
    with socket.create_connection((host, port), timeout=ATTACH_TIMEOUT_S) as s:
        if os.environ.get("RAY_USE_TLS", "0").lower() in ("1", "true"):
            return True
        s.sendall(_HTTP2_PREFACE)
        try:
            header = s.recv(9)
        except TimeoutError:
            return False
        return len(header) >= 4 and header[3] == 4


def _is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine's loopback interface (``localhost``, 127.0.0.0/8, ``::1``)."""
    import ipaddress

    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _attach_ray(address: str) -> None:
    """``ray.init(address=...)``, with a one-line ProbeError within seconds for an address that is not
    ``auto`` or ``host:port``, or that nothing answers at (Ray itself retries for minutes)."""
    import ray

    host = ""
    if address != "auto":
        host, _, port = address.removeprefix("ray://").rpartition(":")
        if not host or not port.isdigit() or not 0 < int(port) < 65536:
            raise ProbeError(f"--address must be 'auto' or HOST:PORT of a Ray cluster's head, got {address!r}")
        try:
            grpc = _speaks_grpc(host.strip("[]"), int(port))
        except OSError as exc:
            raise ProbeError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); "
                             "nothing ran") from None
        if not grpc:
            raise ProbeError(f"--address {address}: something listens there, but not a Ray cluster's head "
                             "(no gRPC); nothing ran") from None
    try:
        # Ray turns a head at 127.0.0.1 into this machine's external address, where a loopback cluster's
        # GCS does not listen (it then retries for minutes): keep loopback as it is.
        with _loopback_node() if _is_loopback(host.strip("[]")) else contextlib.nullcontext():
            ray.init(address=address, log_to_driver=False)
    except Exception as exc:
        raise ProbeError(f"--address {address}: could not attach to a Ray cluster ({error_line(exc)}); "
                         "nothing ran") from None
