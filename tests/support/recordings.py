"""Readers of what probe writes, for the tests only (viz only writes): a ``.viser`` file decoded, a node's
property over time and its frame times; an ``.rrd``'s chunks, blueprint, UMAP points and evaluation
entities; an mp4's frame count and the frames an evaluation episode gives."""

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


def count_frames(path: str | Path) -> int:
    """Number of video frames in a file (decoded, not estimated)."""
    import imageio.v2 as imageio

    reader = imageio.get_reader(str(path))
    try:
        return sum(1 for _ in reader)
    finally:
        reader.close()



def frames_per_episode(length: int, every: int) -> int:
    """Frames an episode of ``length`` steps gives (steps 0, every, …, and the last step)."""
    return len(range(0, length + 1, every)) + (1 if length % every else 0)



def record_batches(path: str | Path):
    """Yield ``(entity_path, column_names, record_batch)`` for every chunk of an .rrd file
    (the readers the tests use to check what a recording holds)."""
    import rerun as rr

    for chunk in rr.chunk.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        yield str(chunk.entity_path), batch.schema.names, batch



CONTAINER_KINDS = {1: "tabs", 2: "horizontal", 3: "vertical", 4: "grid"}  # rerun's ContainerKind values



def read_blueprint(path: str | Path) -> dict[str, dict]:
    """The blueprint of an .rrd file: for each container and view (by blueprint entity path)
    its ``kind`` (tabs, horizontal, vertical, grid, or ``view``), ``name``, ``contents``
    (child paths), ``active_tab`` and, for a view, ``origin``."""
    import rerun as rr

    reader = rr.chunk.RrdReader(str(path))
    out: dict[str, dict] = {}
    first = lambda batch, name: batch.column(name).to_pylist()[-1][0] if name in batch.schema.names else None  # noqa: E731
    for store in reader.blueprints():
        for chunk in reader.stream(store=store):
            ent, batch = str(chunk.entity_path), chunk.to_record_batch()
            names = batch.schema.names
            if "ContainerBlueprint:container_kind" in names:
                contents = batch.column("ContainerBlueprint:contents").to_pylist()[-1] \
                    if "ContainerBlueprint:contents" in names else []
                out[ent] = dict(kind=CONTAINER_KINDS.get(first(batch, "ContainerBlueprint:container_kind"), "?"),
                                name=first(batch, "ContainerBlueprint:display_name"),
                                contents=["/" + c.lstrip("/") for c in contents or []],
                                active_tab=("/" + first(batch, "ContainerBlueprint:active_tab").lstrip("/"))
                                if "ContainerBlueprint:active_tab" in names else None)
            elif "ViewBlueprint:space_origin" in names:
                out[ent] = dict(kind="view", name=first(batch, "ViewBlueprint:display_name"),
                                origin=first(batch, "ViewBlueprint:space_origin"), contents=[], active_tab=None)
    return out



def read_umap_recording(path: str | Path) -> dict[str, dict]:
    """Read an .rrd back: for each entity with points, its point count, class ids and hover columns."""
    out: dict[str, dict] = {}
    for entity, names, batch in record_batches(path):
        entry = out.setdefault(entity, {"columns": set()})
        entry["columns"].update(names)
        if "Points2D:class_ids" in names:
            entry["class_ids"] = np.concatenate([np.asarray(v) for v in batch.column("Points2D:class_ids").to_pylist()])
        if "Points2D:positions" in names:
            entry["n_points"] = sum(len(v) for v in batch.column("Points2D:positions").to_pylist())
        for name in ("segment", "start_x", "start_y", "direction", "umap_y"):
            if name in names:
                entry[name] = [x for v in batch.column(name).to_pylist() for x in v]
        if "EncodedImage:blob" in names:
            entry["image"] = True
    return out



def read_eval_recording(path: str | Path) -> dict[str, dict]:
    """Read an .rrd back: per entity, its ``columns``, and where present ``positions`` (n, 3)
    of Points3D, ``strips`` (list of (m, 3)) of LineStrips3D, ``box_centers`` (n, 3),
    ``steps`` (the ``step`` timeline values) and ``values`` (AnyValues, name -> list)."""
    out: dict[str, dict] = {}
    for entity, names, batch in record_batches(path):
        entry = out.setdefault(entity, {"columns": set()})
        entry["columns"].update(names)
        if "Points3D:positions" in names:
            pts = [np.asarray(v, np.float64).reshape(-1, 3)
                   for v in batch.column("Points3D:positions").to_pylist() if v]
            if pts:
                entry["positions"] = np.concatenate([entry.get("positions", np.zeros((0, 3)))] + pts)
        if "LineStrips3D:strips" in names:
            strips = [np.asarray(s, np.float64).reshape(-1, 3) for v in batch.column("LineStrips3D:strips").to_pylist()
                      if v for s in v]
            entry.setdefault("strips", []).extend(strips)
        if "Boxes3D:centers" in names:
            entry["box_centers"] = np.concatenate([np.asarray(v, np.float64).reshape(-1, 3)
                                                   for v in batch.column("Boxes3D:centers").to_pylist() if v])
        if "step" in names:
            entry.setdefault("steps", []).extend(int(s) for s in batch.column("step").to_pylist())
        for name in names:
            if ":" not in name and name not in ("step", "log_tick", "log_time", "rerun.controls.RowId") \
                    and not name.startswith("rerun"):
                entry.setdefault("values", {})[name] = [x for v in batch.column(name).to_pylist() if v for x in v]
    return out
