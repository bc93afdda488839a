"""Writing .rrd files atomically: every recording probe saves goes through :func:`atomic_recording`."""

from __future__ import annotations

import contextlib
from pathlib import Path


@contextlib.contextmanager
def atomic_recording(path: str | Path, application_id: str, recording_id: str | None = None):
    """A rerun ``RecordingStream`` saving to a temp file beside ``path``.

    When the block ends, the stream is flushed and the temp file renamed onto ``path``;
    if the block raises, the temp file is removed and an existing ``path`` is untouched.
    No viewer is started.
    """
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    rec.save(str(tmp))
    try:
        yield rec
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    rec.flush()
    rec.disconnect()
    tmp.replace(path)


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
