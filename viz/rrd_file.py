"""Writing .rrd files atomically: every recording probe saves goes through :func:`atomic_recording`."""

from __future__ import annotations

import contextlib
from pathlib import Path

from probe.core.io import atomic_path


@contextlib.contextmanager
def atomic_recording(path: str | Path, application_id: str, recording_id: str | None = None):
    """A rerun ``RecordingStream`` saving to a temp file beside ``path`` (:func:`probe.core.io.atomic_path`).

    When the block ends, the stream is flushed and the temp file renamed onto ``path``;
    if the block raises, the temp file is removed and an existing ``path`` is untouched.
    No viewer is started.
    """
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.save(str(tmp))
        try:
            yield rec
        except BaseException:
            rec.disconnect()
            raise
        rec.flush()
        rec.disconnect()
