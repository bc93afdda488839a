"""File I/O shared by every layer: atomic writes (temp file, then rename), JSON, sha256.

Nothing here knows about datasets or runs; :mod:`probe.data.datasets`, :mod:`probe.training.runs` and
:mod:`viz` write through these helpers so that a crash never leaves a half-written file.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import secrets
import tempfile
from pathlib import Path

import numpy as np

from probe.core.errors import ProbeError

# Write failures that are the user's situation (full disk, read-only mount, no permission), not a bug.
_USER_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOTDIR, errno.EISDIR,
                errno.ENOENT, errno.EEXIST)


def atomic_write(path: str | Path, write) -> None:
    """Call ``write(tmp_path)`` on a temp file beside ``path``, then rename it into place.

    The temp file is removed on any error (KeyboardInterrupt included), so a failed write
    leaves ``path`` as it was. A full disk, a read-only or missing place raises ProbeError.
    """
    path = Path(path)
    # the name is chosen before the file exists, so that an interrupt at any point can remove it
    tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # the usual permissions (umask)
        write(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.errno in _USER_ERRNOS:
            raise ProbeError(f"cannot write {path}: {exc.strerror or exc} ({path} is kept as it was)") from None
        raise


def check_writable_dir(path: str | Path, what: str = "--out") -> Path:
    """``path`` when it is, or can be made, a writable directory: a file, a missing parent that is
    not a directory, a read-only or full place gives a ProbeError naming ``what``. Nothing is
    created but a probe file, removed at once, in ``path`` or its nearest existing parent."""
    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise ProbeError(f"{what} {path} is not a directory (a file is there)")
    probe_dir = path
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if not probe_dir.is_dir():
        raise ProbeError(f"{what} {path} cannot be made: {probe_dir} is not a directory")
    try:
        fd, tmp = tempfile.mkstemp(dir=probe_dir, prefix=".probe-write-check.", suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise ProbeError(f"{what} {path} is not writable: {exc.strerror or exc} in {probe_dir}") from None
    return path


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
