"""Humanoid replays as a recorded viser scene (``.viser`` file and a standalone ``.html``).

A viser server runs on 127.0.0.1 with a free port and no browser; its scene serializer
records the scene: static meshes once, then per frame the poses of every geom, with an
``insert_sleep(dt)`` between frames. Each group (method) is laid out side by side along
+x, ``GROUP_SPACING`` apart, with a floor grid and a label. Per group there is one batched
mesh per humanoid geom whose instances are the group's humanoids (reference and
neighbours), coloured per instance. viser quaternions are wxyz, like MuJoCo's.

The ``.viser`` format (viser 1.1): 8 bytes inner size, then a zstd stream of [8 bytes
msgpack length][msgpack {durationSeconds, messages, viserVersion, binaryBufferLengths}]
[aligned binary buffers]; :func:`read_viser` decodes it.
"""

from __future__ import annotations

import base64
import contextlib
import io
from pathlib import Path

import numpy as np

from viz.rerun_humanoid import DEFAULT_ENV, FLOOR_HALF, HumanoidKinematics
from probe import io as pio

GROUP_SPACING = 2 * FLOOR_HALF + 1.0  # m between group origins along +x


def capsule_mesh(radius: float, half_length: float, n_lon: int = 12, n_lat: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a capsule centred at the origin along z (MuJoCo's convention); a
    sphere when ``half_length`` is 0."""
    rings = []
    for i in range(n_lat + 1):  # top hemisphere, pole to equator
        a = np.pi / 2 * (1 - i / n_lat)
        rings.append((np.cos(a) * radius, np.sin(a) * radius + half_length))
    for i in range(n_lat + 1):  # bottom hemisphere, equator to pole
        a = -np.pi / 2 * i / n_lat
        rings.append((np.cos(a) * radius, np.sin(a) * radius - half_length))
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    verts = np.array([(r * np.cos(p), r * np.sin(p), z) for r, z in rings for p in lon], np.float32)
    faces = []
    for i in range(len(rings) - 1):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [(a, c, b), (b, c, d)]
    return verts, np.array(faces, np.uint32)


def scene_html(scene_bytes: bytes, dark_mode: bool = False) -> str:
    """A standalone HTML page playing a serialized scene (what viser's ``as_html`` builds,
    from bytes already serialized: the serializer can only serialize once)."""
    import viser

    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    html = client.read_text()
    b64 = base64.b64encode(scene_bytes).decode("ascii")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{b64}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};</script>")
    head_end = html.index("</head>")
    return html[:head_end] + inject + html[head_end:]


def write_viser(viser_path: str | Path, html_path: str | Path | None, groups: list[dict], dt: float, *,
                env_name: str = DEFAULT_ENV) -> dict:
    """Record the groups' humanoids into a ``.viser`` file (and an ``.html`` page); returns facts
    (frames, duration, bytes)."""
    import viser

    kin = HumanoidKinematics(env_name)
    with contextlib.redirect_stdout(io.StringIO()):  # the server's banner: nobody opens it
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        ser = server.get_scene_serializer()
        scene = server.scene
        scene.set_up_direction("+z")
        meshes = [capsule_mesh(float(r), float(h)) for r, h in zip(kin.radius, kin.half_length)]
        handles, poses = [], []
        frames = 0
        for gi, group in enumerate(groups):
            origin = np.array([gi * GROUP_SPACING, 0.0, 0.0])
            g = group["name"]
            scene.add_grid(f"/{g}/floor", width=2 * FLOOR_HALF, height=2 * FLOOR_HALF, position=tuple(origin))
            scene.add_label(f"/{g}/title", group.get("title", g), position=tuple(origin + [0, FLOOR_HALF, 0.05]))
            hs = group["humanoids"]
            per = [kin.poses(h["qpos"]) for h in hs]
            T = max(len(h["qpos"]) for h in hs)
            frames = max(frames, T)
            # (T, H, G, 3/4): shorter replays hold their last pose.
            pos = np.stack([np.concatenate([p, np.repeat(p[-1:], T - len(p), 0)]) for p, _ in per], 1) + origin
            quat = np.stack([np.concatenate([q, np.repeat(q[-1:], T - len(q), 0)]) for _, q in per], 1)
            colors = np.array([h["color"][:3] for h in hs], np.uint8)
            for j, (verts, faces) in enumerate(meshes):
                handle = scene.add_batched_meshes_simple(
                    f"/{g}/geom{j:02d}_{kin.names[j]}", verts, faces,
                    batched_wxyzs=quat[0, :, j], batched_positions=pos[0, :, j], batched_colors=colors,
                    lod="off", cast_shadow=False, receive_shadow=False)
                handles.append(handle)
                poses.append((pos[:, :, j], quat[:, :, j]))
        for t in range(1, frames):
            ser.insert_sleep(dt)
            for handle, (p, q) in zip(handles, poses):
                tt = min(t, len(p) - 1)
                handle.batched_positions = p[tt]
                handle.batched_wxyzs = q[tt]
        ser.insert_sleep(dt)
        payload = ser.serialize()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    pio.write_bytes_atomic(viser_path, payload)
    if html_path is not None:
        pio.write_bytes_atomic(html_path, scene_html(payload).encode())
    return {"path": str(viser_path), "frames": int(frames), "duration_s": frames * dt, "bytes": len(payload)}


def read_viser(path: str | Path) -> dict:
    """Decode a ``.viser`` file: the msgpack header dict (``durationSeconds``, ``messages`` as
    [time, message] pairs, ...) plus ``buffers`` (list of memoryviews)."""
    import msgspec
    import zstandard

    raw = Path(path).read_bytes()
    inner_size = int.from_bytes(raw[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=inner_size)
    n = int.from_bytes(inner[:8], "little")
    header = msgspec.msgpack.decode(inner[8:8 + n])
    header["inner_size"] = inner_size
    return header


def frame_times(header: dict, prop: str = "batched_positions") -> list[float]:
    """Distinct times at which some node's ``prop`` is set (one per frame after the first)."""
    times = set()
    for t, msg in header["messages"]:
        if isinstance(msg, dict) and msg.get("type") == "SceneNodeUpdateMessage" and prop in (msg.get("updates") or {}):
            times.add(round(float(t), 6))
    return sorted(times)
