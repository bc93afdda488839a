"""OGBench's visual envs and the GL backend that renders them: made as OGBench makes them, failing in one line.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when it is imported (``egl``: headless through libEGL, Mesa's
llvmpipe on a machine without a GPU; ``osmesa``: Mesa's off-screen software renderer; ``glfw``: a window, which
needs a display). :func:`make_visual_env` makes the env (``gymnasium.make('visual-humanoidmaze-medium-v0')``, which
builds its renderer and renders once) and turns every way that can fail without a working backend into one
ProbeError naming ``MUJOCO_GL`` and the Debian package to install. :func:`gl_renderer` is the renderer's name (e.g.
``llvmpipe (LLVM 15.0.6, 256 bits)``), which a generated dataset records: its frames' bytes are those of that
renderer.
"""

from __future__ import annotations

import os

from probe.core.errors import ProbeError
from probe.envs import ids as envs

# The Debian packages each backend loads (libGL, libEGL or libOSMesa and Mesa's drivers).
BACKEND_PACKAGES = {
    "egl": ("libegl1", "libegl-mesa0"),
    "osmesa": ("libosmesa6",),
    "glfw": ("libglfw3",),  # and a display (DISPLAY)
}


def gl_backend() -> str:
    """``MUJOCO_GL`` as MuJoCo reads it (``glfw``, MuJoCo's default, when unset)."""
    return (os.environ.get("MUJOCO_GL") or "glfw").lower()


def render_advice() -> str:
    """What to install or set for rendering, for the backend ``MUJOCO_GL`` names."""
    backend = gl_backend()
    setting = f"MUJOCO_GL={os.environ['MUJOCO_GL']}" if os.environ.get("MUJOCO_GL") else "MUJOCO_GL unset (glfw)"
    packages = BACKEND_PACKAGES.get(backend)
    if packages:
        advice = f"install the Debian package {' and '.join(packages)} (apt-get install {' '.join(packages)})"
        advice += " and set DISPLAY" if backend == "glfw" else ""
    else:
        advice = f"MUJOCO_GL must be one of {', '.join(BACKEND_PACKAGES)}"
    if backend != "egl":
        advice += f", or render headless with MUJOCO_GL=egl ({' and '.join(BACKEND_PACKAGES['egl'])})"
    return f"{setting}: {advice}"


def make_visual_env(env_id: str, **kwargs):
    """``gymnasium.make(env_id, **kwargs)`` for one of OGBench's visual env ids, its renderer built; ProbeError in
    one line naming ``MUJOCO_GL`` and the package to install when no GL backend works."""
    try:
        env = envs.make_env(env_id, **kwargs)
        env.unwrapped.render()
    except ProbeError:
        raise
    except Exception as exc:  # noqa: BLE001 - a missing GL library surfaces as any of a dozen types (PyOpenGL, MuJoCo)
        message = str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__
        raise ProbeError(f"cannot render {env_id}: no working OpenGL backend ({message}); {render_advice()}") from None
    return env


def gl_renderer() -> str:
    """The ``GL_RENDERER`` string of the current GL context (after :func:`make_visual_env`), e.g. ``llvmpipe (LLVM
    15.0.6, 256 bits)``; ``unknown`` when it cannot be read."""
    try:
        from OpenGL import GL

        name, version = GL.glGetString(GL.GL_RENDERER), GL.glGetString(GL.GL_VERSION)
    except Exception:  # noqa: BLE001 - informative only: the frames are rendered either way
        return "unknown"
    if not name:
        return "unknown"
    return name.decode() + (f"; OpenGL {version.decode()}" if version else "")
