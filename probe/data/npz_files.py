"""Hardened reading of npz files: the one reader of an npz's entries and the checks it runs before anything loads.

:func:`npz_entries` is the one reader of an npz's entries. It resolves each key probe reads (``READ_KEYS``) to
the zip entry numpy's loader would open (``observations`` before ``observations.npy``; both, or a name twice, is
refused as ambiguous), reads only those members' headers, without allocating, and ignores every other member
(never read). It refuses anything but a regular file (a FIFO would block), a text or ``.npy`` file under an
``.npz`` name, a member that is raw bytes rather than an array, pickled, complex or non-numeric members, a header
claiming absurd sizes, declared data bytes other than the member's stored size (a deflated member holds at most
``DEFLATE_MAX_RATIO`` times its compressed size), and arrays that do not fit in the available memory. Dtype
policy: observations, actions, qpos and qvel must be float32 or float64 in the machine's byte order; bool,
integer, float16 or byte-swapped arrays are refused, not converted (a converted uint8 image or a float16 state
would train silently on something else than the file says). The one exception is a 4-D uint8 ``observations``
member, an image dataset's frames, which :mod:`probe.data.frames.checks` then checks against the family (uint8
``(steps, 64, 64, 3)`` for a visual family only); frames are memory-mapped, not loaded
(:mod:`probe.data.frames.mapped`), so they do not count against the available memory. :func:`read_checked` then
reads the checked members
(:mod:`probe.data.datasets` checks widths, terminals and values on top).
"""

from __future__ import annotations

import io
import os
import resource
import stat
import zipfile
from pathlib import Path

import numpy as np
import psutil

from probe.core.errors import ProbeError
from probe.core.zips import check_member_names
from probe.data.frames.checks import is_frame_header
from probe.data.npy_header import read_npy_header

REQUIRED_KEYS = ("observations", "actions", "terminals")
MAX_ROWS = 10**9  # a header claiming more rows is refused before anything is allocated
VALUE_KEYS = ("observations", "actions", "qpos", "qvel")
# The members probe reads: OGBench's loader reads button_states too when it is there. Any other member is ignored.
READ_KEYS = REQUIRED_KEYS + ("qpos", "qvel", "button_states")
# Deflate codes a 258-byte match in at least 2 bits, so no deflate stream inflates beyond 1032:1; a member
# whose size claims more is corrupt or crafted. Other zip compressions (bzip2, lzma) have no such bound.
DEFLATE_MAX_RATIO = 1032
MEMORY_FACTOR = 2  # a member in memory twice: the raw array and OGBench's float32 copy or compact arrays
FRAMES_KEY = "observations"  # the member that may hold frames (memory-mapped: not counted against the memory)


def check_regular_file(path: Path, what: str = "dataset") -> None:
    """ProbeError unless ``path`` is a regular file (stat first: opening a FIFO or a device could block)."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise ProbeError(f"{what} {path} cannot be read: {exc.strerror or exc}") from None
    if stat.S_ISDIR(mode):
        raise ProbeError(f"{path} is a directory, not an npz file" if what == "dataset"
                         else f"{what} {path} is a directory, not a file")
    if not stat.S_ISREG(mode):
        raise ProbeError(f"{what} {path} is not a regular file (a FIFO, socket or device); probe reads files only")


def npz_headers(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """``{member: (shape, dtype)}`` of the members probe reads, from :func:`npz_entries` (nothing allocated),
    with the required keys present and equal row counts."""
    path = Path(path)
    headers = npz_entries(path)[0]
    missing = [k for k in REQUIRED_KEYS if k not in headers]
    if missing:
        raise ProbeError(f"{path}: missing keys {missing} (an OGBench file has {list(REQUIRED_KEYS)})")

    def rows(key):
        shape = headers[key][0]
        return shape[0] if shape else "no"

    for key in READ_KEYS:
        if key in headers and rows(key) != rows("observations"):
            raise ProbeError(f"{path}: {key} has {rows(key)} rows but observations has {rows('observations')}")
    return headers


def npz_entries(path: str | Path, keys: tuple[str, ...] = READ_KEYS, text_keys: tuple[str, ...] = (),
                data: bytes | None = None) -> tuple[dict[str, tuple[tuple[int, ...], np.dtype]], list[str]]:
    """The one reader of an npz's entries: ``({key: (shape, dtype)} of the members probe reads, [ignored entries])``.

    Each key of ``READ_KEYS`` maps to the entry ``np.load`` opens for it (``key`` itself, else
    ``key.npy``); only those members' headers are read, and each is checked (:func:`_check_member`,
    :func:`_check_stored_size`) and their total against the available memory, before anything is
    allocated. The other entries are listed, never opened. ``keys``: the members to read (another file kind's,
    e.g. an embeddings file's); ``text_keys``: those of them that may be short unicode strings (a sha256);
    ``data``: the file's bytes, already read (then the file is not opened again, and ``path`` names it in errors).
    """
    path = Path(path)
    _check_zip_file(path, data)
    size = len(data) if data is not None else path.stat().st_size
    headers, total = {}, 0
    try:
        with zipfile.ZipFile(path if data is None else io.BytesIO(data)) as z:
            check_member_names(path, z)
            infos = z.infolist()
            chosen = {key: entry_for(path, infos, key) for key in keys}
            for key, info in chosen.items():
                if info is not None:
                    headers[key], nbytes = _member_header(path, z, info, key, size, key in text_keys)
                    total += 0 if key == FRAMES_KEY and is_frame_header(*headers[key]) else nbytes
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, NotImplementedError) as exc:
        raise ProbeError(f"{path}: not a readable npz (truncated or corrupt: {type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''})") from None
    available = available_memory()
    if available is not None and total * MEMORY_FACTOR > available:
        raise ProbeError(f"{path}: its arrays need {total * MEMORY_FACTOR / 2**30:.3g} GiB to load, "
                         f"more than the {available / 2**30:.3g} GiB of memory available")
    used = {info.filename for info in chosen.values() if info is not None}
    return headers, [i.filename for i in infos if i.filename not in used]


def entry_for(path: Path, infos: list, key: str):
    """The zip entry ``np.load`` reads for ``key`` (None when absent); ProbeError when two entries could be it."""
    matches = [i for i in infos if i.filename in (key, key + ".npy")]
    if len(matches) > 1:
        raise ProbeError(f"{path}: {len(matches)} entries for {key} ({', '.join(i.filename for i in matches)}): "
                         "ambiguous npz (a duplicate or shadowing entry)")
    return matches[0] if matches else None


def _member_header(path: Path, z: zipfile.ZipFile, info: zipfile.ZipInfo, key: str, archive_size: int,
                   text: bool = False) -> tuple[tuple[tuple[int, ...], np.dtype], int]:
    """``((shape, dtype), data bytes)`` of one member from its header, checked before anything is allocated."""
    _check_compression(path, info, key, archive_size)
    with z.open(info) as member:  # parsed without recursion: numpy's literal_eval of a crafted header recurses
        shape, _, dtype, header_bytes = read_npy_header(member, f"{path}: entry {info.filename}")
    if not (text and np.issubdtype(dtype, np.str_) and dtype.itemsize <= 4 * 256 and int(np.prod(shape)) <= 1):
        _check_member(path, key, shape, dtype)
    nbytes = dtype.itemsize
    for dim in shape:
        nbytes *= dim  # Python ints: no overflow, however large the header's claim
    if nbytes != info.file_size - header_bytes:
        raise ProbeError(f"{path}: {key}'s header declares shape {shape} ({nbytes} bytes of {dtype}) but the member "
                         f"holds {info.file_size - header_bytes} bytes: corrupt or crafted file")
    return (shape, dtype), nbytes


def _check_compression(path: Path, info: zipfile.ZipInfo, key: str, archive_size: int) -> None:
    """ProbeError when a member's sizes in the zip cannot be true of a file of ``archive_size`` bytes."""
    if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
        raise ProbeError(f"{path}: {key} is compressed with zip method {info.compress_type}; probe reads stored "
                         "or deflated members (np.savez, np.savez_compressed)")
    bound = info.compress_size if info.compress_type == zipfile.ZIP_STORED else info.compress_size * DEFLATE_MAX_RATIO
    if info.compress_size > archive_size or info.file_size > bound:
        raise ProbeError(f"{path}: {key} claims {info.file_size} bytes from {info.compress_size} stored in a "
                         f"{archive_size}-byte file: corrupt or crafted zip")


def available_memory() -> int | None:
    """Bytes this process can still allocate, None when unknown: the least of the machine's available memory
    (psutil's ``available``), the headroom of its cgroup (``memory.max`` less ``memory.current``) and of its
    address-space and data limits (``RLIMIT_AS``, ``RLIMIT_DATA``) less what it maps now. A limit of the process
    or its container is what a load runs into (a MemoryError or an OOM kill), not the machine's free pages."""
    try:
        bounds = [psutil.virtual_memory().available]
        mapped = psutil.Process().memory_info()
    except (OSError, psutil.Error):
        return None
    for limit, used in ((resource.RLIMIT_AS, mapped.vms), (resource.RLIMIT_DATA, getattr(mapped, "data", mapped.vms))):
        soft = resource.getrlimit(limit)[0]
        if soft != resource.RLIM_INFINITY:
            bounds.append(max(0, soft - used))
    headroom = _cgroup_headroom()
    if headroom is not None:
        bounds.append(headroom)
    return min(bounds)


# (limit, usage, stat) files of the memory cgroup as a container sees its own: v2, then v1.
_CGROUP_FILES = (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current", "/sys/fs/cgroup/memory.stat"),
                 ("/sys/fs/cgroup/memory/memory.limit_in_bytes", "/sys/fs/cgroup/memory/memory.usage_in_bytes",
                  "/sys/fs/cgroup/memory/memory.stat"))


def _cgroup_headroom() -> int | None:
    """The memory cgroup's limit less its usage (v2 or v1), None when it sets no limit or there is none. The usage
    leaves out the inactive page cache, which the kernel reclaims before it kills (as ``docker stats`` counts)."""
    for limit_file, usage_file, stat_file in _CGROUP_FILES:
        try:
            limit = Path(limit_file).read_text().strip()
            if limit == "max" or int(limit) >= 1 << 60:  # v1 writes "no limit" as a huge number
                return None
            usage = int(Path(usage_file).read_text().strip())
            fields = dict(line.split()[:2] for line in Path(stat_file).read_text().splitlines() if " " in line)
            cache = int(fields.get("inactive_file", fields.get("total_inactive_file", 0)))
            return max(0, int(limit) - max(0, usage - cache))
        except (OSError, ValueError):
            continue
    return None


def _check_zip_file(path: Path, data: bytes | None = None) -> None:
    """ProbeError unless ``path`` is an existing regular file (or ``data``, its bytes) that starts as a zip archive."""
    if data is None:
        if not path.exists():
            raise ProbeError(f"dataset file not found: {path}")
        check_regular_file(path, "dataset")
        with open(path, "rb") as f:
            magic = f.read(6)
    else:
        magic = data[:6]
    if magic == b"\x93NUMPY":
        raise ProbeError(f"{path}: not an npz file (a single .npy array under an .npz name; save with np.savez)")
    if not magic.startswith(b"PK"):
        raise ProbeError(f"{path}: not an npz file (no zip archive)")


def _check_member(path: Path, key: str, shape: tuple[int, ...], dtype: np.dtype) -> None:
    """ProbeError for a member probe reads that is pickled, not real numbers, outside the dtype policy
    (module docstring), or whose header claims too many rows or a negative size."""
    if dtype.hasobject:
        raise ProbeError(f"{path}: {key} contains pickled (object) data, which probe never loads")
    if np.issubdtype(dtype, np.complexfloating):
        raise ProbeError(f"{path}: {key} has complex dtype {dtype}; expected real numbers")
    if dtype.kind not in "biuf" or dtype.subdtype is not None:
        raise ProbeError(f"{path}: {key} has non-numeric dtype {dtype}")
    if not dtype.isnative:
        raise ProbeError(f"{path}: {key} has byte-swapped dtype {dtype.str}; probe reads the machine's byte order "
                         f"(save it with arr.astype(arr.dtype.newbyteorder('=')))")
    frames = key == FRAMES_KEY and dtype == np.uint8 and len(shape) == 4  # probe.data.frames.checks judges frames
    if key in VALUE_KEYS and not frames and not (np.issubdtype(dtype, np.floating) and dtype.itemsize in (4, 8)):
        raise ProbeError(f"{path}: {key} has dtype {dtype}; probe reads float32 or float64 {key} "
                         "(convert them, e.g. arr.astype(np.float32))"
                         + ("; or uint8 frames (steps, 64, 64, 3) for a visual family" * (key == FRAMES_KEY)))
    if any(dim < 0 for dim in shape):
        raise ProbeError(f"{path}: {key}'s header claims a negative size {shape}; corrupt file?")
    if shape and shape[0] > MAX_ROWS:
        raise ProbeError(f"{path}: {key}'s header claims {shape[0]} rows (more than {MAX_ROWS}); corrupt file?")


def read_checked(path: Path, keys, data: bytes | None = None) -> dict:
    """The members ``keys`` of an npz whose entries :func:`npz_entries` has checked (np.load reads them lazily,
    by the same entry names), from ``data`` when given (the file's bytes, already read)."""
    try:
        with np.load(path if data is None else io.BytesIO(data), allow_pickle=False) as raw:
            return {key: raw[key] for key in keys}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise ProbeError(f"{path}: not a readable npz ({type(exc).__name__}: {exc})") from None


def read_arrays(path: str | Path, keys: tuple[str, ...], text_keys: tuple[str, ...] = (),
                data: bytes | None = None) -> dict:
    """The members ``keys`` (those present) of an npz that is not a dataset, through the same checks as a
    dataset's (:func:`npz_entries`); ``text_keys`` may be one short unicode string each. ``data``: the file's
    bytes when the caller has read them already (so the arrays are those of the bytes it hashed)."""
    path = Path(path)
    headers, _ignored = npz_entries(path, keys, text_keys, data)
    return read_checked(path, tuple(headers), data)
