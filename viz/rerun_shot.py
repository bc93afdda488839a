"""Screenshots of a recording in rerun's own viewer, without a display.

rerun-sdk 0.41's viewer runs headless (``rerun --headless``: an offscreen egui harness on wgpu),
and its control API (``rerun.experimental.ViewerClient``) opens a file, moves the time cursor,
swaps the blueprint's active tab and returns a PNG. With no GPU, wgpu needs a software Vulkan
adapter (Mesa's lavapipe, Debian's ``mesa-vulkan-drivers``); its GL path gives no render
context. The viewer binds 127.0.0.1 on a free port and is stopped when the shot is taken.

    python -m viz.rerun_shot runs/.../neighbours.rrd shot.png [--tab "carl: grid"] [--frame 50]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import tempfile
import time
from pathlib import Path

from probe.core.errors import ProbeError
from probe.core.io import write_bytes_atomic
from viz.serve import free_port, rerun_binary, stop

SIZE = (1400, 900)  # logical points of the viewer window (the docs' screenshots)


def select_tab(blueprint: dict, view_prefix: str) -> bool:
    """Make the tab holding the view whose name starts with ``view_prefix`` the active tab of its
    Tabs container in ``blueprint`` (the viewer's JSON form, changed in place); False when none does."""
    views = [ent for ent, arch in blueprint.items()
             if str(arch.get("ViewBlueprint", {}).get("display_name", "")).startswith(view_prefix)]
    if not views:
        return False
    view = views[0].lstrip("/")
    for arch in blueprint.values():
        box = arch.get("ContainerBlueprint", {})
        if box.get("container_kind") == "Tabs" and view in box.get("contents", []):
            box["active_tab"] = view
            return True
    return False


@contextlib.contextmanager
def headless_viewer(size: tuple[int, int] = SIZE, executable: str | None = None):
    """A headless rerun viewer on 127.0.0.1 (a free port), as a connected ``ViewerClient``; stopped on exit."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    from rerun.experimental import ViewerClient

    port = free_port()
    runtime = tempfile.mkdtemp(prefix="probe-rerun-")
    env = dict(os.environ)
    env.setdefault("WGPU_BACKEND", "vulkan")
    env.setdefault("XDG_RUNTIME_DIR", runtime)
    exe = executable or rerun_binary()
    proc = subprocess.Popen([exe, "--headless", "--bind", "127.0.0.1", "--port", str(port), "--window-size",
                             f"{size[0]}x{size[1]}", "--hide-welcome-screen"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        client, deadline = None, time.monotonic() + 30
        while client is None:
            if proc.poll() is not None:
                raise ProbeError(f"rerun --headless exited {proc.returncode}: "
                                 f"{proc.stderr.read().decode(errors='replace').strip().splitlines()[-1:]}")
            try:
                client = ViewerClient.connect(f"rerun+http://127.0.0.1:{port}/proxy")
                client.get_state()
            except Exception:  # not listening yet
                client = None
                if time.monotonic() > deadline:
                    raise ProbeError("the headless rerun viewer did not answer within 30 s") from None
                time.sleep(0.5)
        yield client
    finally:
        stop(proc)


def rerun_screenshot(rrd: str | Path, png: str | Path, *, tab: str | None = None, frame: int | None = None,
                     size: tuple[int, int] = SIZE, settle_s: float = 4.0) -> dict:
    """Open ``rrd`` in a headless rerun viewer of ``size`` points and write what it shows to ``png``:
    the tab of the view whose name starts with ``tab`` (default: the tab the recording opens on), at
    sequence ``frame`` of its timeline, paused (default: where it plays to after loading), once every
    chunk has loaded and ``settle_s`` more seconds have passed. Returns the views the viewer showed."""
    rrd = Path(rrd).resolve()
    if not rrd.is_file():
        raise ProbeError(f"{rrd}: no such recording")
    with headless_viewer(size) as client:
        client.open(str(rrd))
        deadline = time.monotonic() + 120
        while client.get_state().loading and time.monotonic() < deadline:
            time.sleep(0.5)
        if tab is not None:
            bp = client.get_blueprint()
            if not select_tab(bp.blueprint, tab):
                raise ProbeError(f"{rrd}: no view named {tab!r}...")
            client.set_blueprint(bp.blueprint, store_id=bp.store_id)
        if frame is not None:
            client.set_time(sequence=frame, play_state="paused")
        time.sleep(settle_s)
        state = client.get_state()
        write_bytes_atomic(png, client.take_screenshot())
    return {"png": str(png), "views": [v.name for v in state.views if v.visible]}


def main(argv: list[str] | None = None) -> None:
    """``python -m viz.rerun_shot FILE.rrd OUT.png [--tab NAME] [--frame N]``."""
    p = argparse.ArgumentParser(prog="python -m viz.rerun_shot", description=__doc__.split("\n\n")[0])
    p.add_argument("rrd")
    p.add_argument("png")
    p.add_argument("--tab", help="bring forward the tab of the view whose name starts with this")
    p.add_argument("--frame", type=int, help="the frame to show, paused")
    a = p.parse_args(argv)
    print(rerun_screenshot(a.rrd, a.png, tab=a.tab, frame=a.frame))


if __name__ == "__main__":
    main()
