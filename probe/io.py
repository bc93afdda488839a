"""File I/O shared by every layer: atomic writes (temp file, then rename), JSON, sha256.

Nothing here knows about datasets or runs; :mod:`probe.datasets`, :mod:`probe.runs` and
:mod:`viz` write through these helpers so that a crash never leaves a half-written file.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np


def atomic_write(path: str | Path, write) -> None:
    """Call ``write(tmp_path)`` on a temp file beside ``path``, then rename it into place.

    The temp file is removed on any error (KeyboardInterrupt included), so a failed write
    leaves ``path`` as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600 files; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_npz_atomic(path: str | Path, arrays: dict) -> None:
    """Write a compressed npz through a temp file and a rename (never a half-written file)."""

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    atomic_write(Path(path), write)


def write_json_atomic(path: str | Path, obj) -> None:
    """Write JSON (indented, numpy scalars and paths converted) through a temp file and a rename."""
    atomic_write(Path(path), lambda tmp: Path(tmp).write_text(json.dumps(obj, indent=2, default=json_default) + "\n"))


def write_bytes_atomic(path: str | Path, payload: bytes) -> None:
    """Write bytes through a temp file and a rename."""
    atomic_write(Path(path), lambda tmp: Path(tmp).write_bytes(payload))


def json_default(obj):
    """``json.dumps`` ``default=`` hook: numpy scalars and arrays, and paths."""
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")


def jsonable(obj):
    """``obj`` as plain JSON types (tuples become lists, numpy values Python numbers)."""
    return json.loads(json.dumps(obj, default=json_default))


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file, streamed."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
