"""File I/O shared by every layer: atomic writes (temp file, then rename), JSON, sha256, and the one
safe opener of user files (:func:`open_regular`, :func:`read_bytes_bounded`).

Nothing here knows about datasets or runs; :mod:`probe.data.datasets`, :mod:`probe.training.runs` and
:mod:`viz` write through these helpers so that a crash never leaves a half-written file. A file in a run
directory is read only when it is a regular file (no symlink, FIFO, device or directory) no bigger than its
:data:`READ_CAPS` entry, and an atomic write refuses a destination that is a symlink or not a regular file.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import stat
import tempfile
from pathlib import Path
from typing import BinaryIO

import numpy as np

from probe.core.errors import ProbeError

# Write failures that are the user's situation (full disk, quota, a file size limit, read-only mount, no
# permission), not a bug.
_USER_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOTDIR,
                errno.EISDIR, errno.ENOENT, errno.EEXIST)
# The most bytes probe reads from one file of each kind (the one table of read caps): a bigger file is refused
# before it is read, so that a runaway or hostile file cannot fill memory. It sits here, not beside the value caps
# of probe.config.limits, because core is below config and every layer reads through these helpers.
READ_CAPS = {"json": 64 << 20, "metrics": 1 << 30, "checkpoint": 16 << 30, "array": 32 << 30, "recording": 4 << 30}
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


OUT_ADVICE = "remove it or use another --out"  # what to do about an output place that is not a regular file


def _refuse_irregular(path: Path, mode: int, advice: str = OUT_ADVICE) -> None:
    """ProbeError unless ``mode`` (of an lstat or fstat) is a regular file's; ``advice`` ends the message."""
    if stat.S_ISLNK(mode):
        raise ProbeError(f"{path} is a symlink; probe reads and writes only regular files there (remove it)")
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a file")
        raise ProbeError(f"{path} is {kind}, not a regular file; {advice}")


def check_regular(path: str | Path, advice: str = OUT_ADVICE) -> bool:
    """Whether ``path`` exists (False when nothing is there, a dangling symlink counting as there): a ProbeError
    when it is a symlink or not a regular file (a FIFO, a device such as /dev/zero, a directory), ending in
    ``advice`` (an output's by default; a reader names its own option). Nothing is opened."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise ProbeError(f"cannot read {path}: {exc.strerror or exc}") from None
    _refuse_irregular(Path(path), st.st_mode, advice)
    return True


def open_regular(path: str | Path, flags: int = os.O_RDONLY, mode: int = 0o644) -> int:
    """A file descriptor of ``path`` opened with ``flags``, for a regular file only (ProbeError otherwise).

    lstat first (a symlink or a non-regular file is refused), then open with O_NOFOLLOW and O_NONBLOCK (a symlink
    or FIFO swapped in after the lstat can neither redirect nor block the open), then fstat again.
    """
    path = Path(path)
    check_regular(path)
    try:
        fd = os.open(path, flags | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ProbeError(f"{path} is a symlink; probe reads and writes only regular files there (remove it)") \
                from None
        if exc.errno in _USER_ERRNOS or exc.errno == errno.ENXIO:
            raise ProbeError(f"cannot open {path}: {exc.strerror or exc}") from None
        raise
    try:
        _refuse_irregular(path, os.fstat(fd).st_mode)
    except BaseException:
        os.close(fd)
        raise
    return fd


def open_bounded(path: str | Path, max_bytes: int) -> BinaryIO:
    """A binary reader of the regular file ``path`` (:func:`open_regular`); ProbeError when its size is over
    ``max_bytes``. For readers that take a file (``np.load``, ``torch.load``): no copy of its bytes in memory."""
    fd = open_regular(path)
    size = os.fstat(fd).st_size
    if size > max_bytes:
        os.close(fd)
        raise _too_big(path, size, max_bytes)
    return os.fdopen(fd, "rb")


def read_bytes_bounded(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of the regular file ``path`` (:func:`open_bounded`), at most ``max_bytes`` of them (a file that
    grows while it is read is refused too)."""
    chunks, total = [], 0
    with open_bounded(path, max_bytes) as f:
        while total <= max_bytes:  # in chunks: f.read(max_bytes + 1) would allocate all of the cap at once
            chunk = f.read(min(1 << 24, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    if total > max_bytes:
        raise _too_big(path, total, max_bytes)
    return b"".join(chunks)


def _too_big(path: str | Path, size: int, max_bytes: int) -> ProbeError:
    return ProbeError(f"{path} holds {size} bytes, more than the {max_bytes} probe reads from such a file; "
                      "corrupt or not probe's?")


def read_text_bounded(path: str | Path, max_bytes: int = READ_CAPS["json"]) -> str:
    """The UTF-8 text of the regular file ``path`` (:func:`read_bytes_bounded`); ProbeError when it is not text."""
    data = read_bytes_bounded(path, max_bytes)
    try:
        return data.decode()
    except UnicodeDecodeError as exc:
        raise ProbeError(f"{path} is not UTF-8 text (binary data at byte {exc.start}); corrupt or not probe's? "
                         "Remove it") from None


_NEW_FILE = os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC  # a new name only: never an existing file or link


def _temp_name(path: Path, suffix: str) -> Path:
    """A fresh random hidden name beside ``path`` (chosen before anything exists, so an interrupt can remove it)."""
    return path.parent / f".{path.name}.{secrets.token_hex(6)}{suffix}"


def _write_error(path: Path, exc: BaseException) -> None:
    """Raise a ProbeError for a write failure that is the user's situation (full disk, read-only, no permission)."""
    if isinstance(exc, OSError) and exc.errno in _USER_ERRNOS:
        raise ProbeError(f"cannot write {path}: {exc.strerror or exc} ({path} is kept as it was)") from None


@contextlib.contextmanager
def atomic_file(path: str | Path, suffix: str = ".tmp"):
    """An open binary file (read and write, at offset 0) of a new temp file beside ``path``, renamed onto ``path``
    when the block ends: the writer for every library that takes a file object (``savefig``, ``np.savez``,
    ``torch.save``, ``zipfile``), so that nothing opens the temp file again by name.

    The temp file is created under a fresh random name with O_CREAT | O_EXCL | O_NOFOLLOW, so no file or symlink
    planted beside ``path`` is written through. On any error (KeyboardInterrupt included) it is removed and
    ``path`` is as it was. A full disk, a read-only or missing place, and a ``path`` that is a symlink or not a
    regular file (:func:`check_regular`: a FIFO, a directory) raise ProbeError.
    """
    path = Path(path)
    check_regular(path)  # os.replace would put the file in place of a symlink, FIFO or device: refuse it
    tmp, f = _temp_name(path, suffix), None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        f = os.fdopen(os.open(tmp, os.O_RDWR | _NEW_FILE, 0o666), "w+b")  # the usual permissions (umask)
        yield f
        f.close()
        os.replace(tmp, path)
    except BaseException as exc:
        if f is not None:
            with contextlib.suppress(OSError):
                f.close()
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)  # only ever a name this call created (an O_EXCL failure leaves f None)
        _write_error(path, exc)
        raise


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str = ".tmp"):
    """The path of a new, empty temp file to write by name, renamed onto ``path`` when the block ends: for the
    writers that take only a file name (ffmpeg through imageio, rerun's file sink, ``torch.onnx.export``).

    The temp file lies in a new private directory (mode 0700, a fresh random name beside ``path``), so no other
    user can put a symlink or a FIFO where the writer opens it; its name ends in ``suffix`` (ffmpeg picks the
    container from it). The directory is removed when the block ends, and on any error (KeyboardInterrupt
    included) ``path`` is as it was. The refusals are :func:`atomic_file`'s, and a temp file that is no longer a
    regular file when the writer is done is refused too.
    """
    path = Path(path)
    check_regular(path)
    workdir, made = _temp_name(path, ".tmpdir"), False
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        os.mkdir(workdir, 0o700)
        made = True
        tmp = workdir / f"{path.name}{suffix}"
        os.close(os.open(tmp, os.O_WRONLY | _NEW_FILE, 0o666))
        yield tmp
        check_regular(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        _write_error(path, exc)
        raise
    finally:
        if made:
            shutil.rmtree(workdir, ignore_errors=True)


def atomic_write(path: str | Path, write) -> None:
    """Call ``write(tmp_path)`` (a str) on a temp file beside ``path``, then rename it into place
    (:func:`atomic_path`: the same refusals, and ``path`` as it was after any failure). A writer that takes a
    file object is better served by :func:`atomic_file`."""
    with atomic_path(path) as tmp:
        write(str(tmp))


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

    with atomic_file(path) as f:
        np.savez_compressed(f, **arrays)


def write_json_atomic(path: str | Path, obj) -> None:
    """Write JSON (indented, numpy scalars and paths converted) through a temp file and a rename."""
    write_bytes_atomic(path, (json.dumps(obj, indent=2, default=json_default) + "\n").encode())


def write_bytes_atomic(path: str | Path, payload: bytes) -> None:
    """Write bytes through a temp file and a rename."""
    with atomic_file(path) as f:
        f.write(payload)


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


# The deepest nesting of arrays and objects a JSON file probe reads may hold: probe writes at most a few levels,
# and Python's json recurses once per level (a file of 100,000 "[" would raise RecursionError).
JSON_MAX_DEPTH = 64


def json_too_deep(text: str, limit: int = JSON_MAX_DEPTH) -> bool:
    """Whether the arrays and objects of the JSON ``text`` nest more than ``limit`` deep, counted without recursion
    (brackets inside strings do not count)."""
    if text.count("[") + text.count("{") <= limit:  # it cannot nest deeper than its number of openers
        return False
    depth = 0
    for match in re.finditer(_JSON_TOKENS, text, re.DOTALL):
        token = match.group()
        if token in "[{":
            depth += 1
            if depth > limit:
                return True
        elif token in "]}":
            depth -= 1
    return False


def loads_json_bounded(text: str, where: str, max_depth: int = JSON_MAX_DEPTH):
    """``json.loads(text)`` once its nesting is at most ``max_depth`` deep (the one JSON parser of every file probe
    reads: metadata, configs, metrics, cache keys, a checkpoint's meta record). ProbeError naming ``where`` when it
    nests deeper; text that is not JSON raises ``ValueError`` as json's does, for callers that skip a torn line."""
    if json_too_deep(text, max_depth):
        raise ProbeError(f"{where}: its JSON nests deeper than {max_depth} levels; corrupt or not probe's? Remove it")
    try:
        return json.loads(text)
    except RecursionError:  # not reached after the depth check; kept so that no file can raise it
        raise ProbeError(f"{where}: its JSON nests too deep to read; corrupt or not probe's? Remove it") from None


def read_json_bounded(path: str | Path, max_bytes: int = READ_CAPS["json"], max_depth: int = JSON_MAX_DEPTH):
    """The JSON value of the regular file ``path``: at most ``max_bytes`` read (:func:`read_text_bounded`; a bigger
    or sparse file is refused from its size, unread) and at most ``max_depth`` levels deep
    (:func:`loads_json_bounded`); ProbeError when it is not JSON."""
    try:
        return loads_json_bounded(read_text_bounded(path, max_bytes), str(path), max_depth)
    except ValueError as exc:  # JSONDecodeError, and the int-string conversion limit of a huge number
        raise ProbeError(f"{path}: not valid JSON ({str(exc).splitlines()[0][:120]}); corrupt or not probe's? "
                         "Remove it") from None


# A JSON string (escapes included) or one bracket: what json_too_deep scans.
_JSON_TOKENS = r'"[^"\\]*(?:\\.[^"\\]*)*"|[\[\]{}]'
