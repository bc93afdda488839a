"""Readers of the replay recordings, for the tests only: a ``.viser`` file decoded, a node's
property over time, its frame times (moved out of viz/viser_scene.py, which only writes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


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
    buffers, offset = [], 8 + n
    for length in header.get("binaryBufferLengths", ()):
        offset += (8 - offset % 8) % 8  # each buffer is 8-byte aligned
        buffers.append(memoryview(inner)[offset:offset + length])
        offset += length
    header["buffers"] = buffers
    return header


def node_property(header: dict, name: str, prop: str = "batched_positions", width: int = 3) -> list[np.ndarray]:
    """Every value a node's array property takes in a decoded ``.viser`` file, in time order:
    the value it was created with, then each update (arrays of shape (instances, width))."""
    def decode(value):
        return np.frombuffer(header["buffers"][value["__binary_index"]], np.dtype(value["dtype"])).reshape(-1, width)

    out = []
    for _t, msg in header["messages"]:
        if not isinstance(msg, dict) or msg.get("name") != name:
            continue
        value = (msg.get("props") or {}).get(prop) if msg.get("type") != "SceneNodeUpdateMessage" \
            else (msg.get("updates") or {}).get(prop)
        if isinstance(value, dict) and "__binary_index" in value:
            out.append(decode(value))
    return out


def frame_times(header: dict, prop: str = "batched_positions") -> list[float]:
    """Distinct times at which some node's ``prop`` is set (one per frame after the first)."""
    times = set()
    for t, msg in header["messages"]:
        if isinstance(msg, dict) and msg.get("type") == "SceneNodeUpdateMessage" and prop in (msg.get("updates") or {}):
            times.add(round(float(t), 6))
    return sorted(times)
