"""An image dataset's frames as a read-only memory map, never read whole into memory.

A 1M-frame visual dataset holds 12.3 GB of uint8 frames; ``np.load`` (and OGBench's loader, which calls it) reads
a member whole. :func:`map_frames` maps the ``observations`` member instead:

- a member stored without compression (``np.savez``, what probe's generators write) is mapped in place, at its
  data's offset in the file: the zip local header's offset, plus the local header's own length (its name and extra
  field, which can differ from the central directory's), plus the ``.npy`` header's;
- a deflated member (``np.savez_compressed``, OGBench's official files) is inflated once, in chunks of
  ``CHUNK_BYTES``, into ``<cache dir>/<sha256 of the file>.npy`` (written through probe.core.io's atomic writer),
  and that file is mapped; later loads of the same file map the cache again.

Pages are read from disk as rows are indexed, and the map is marked for random access (:func:`random_access`), so
only the rows a batch gathers are read and resident.
"""

from __future__ import annotations

import mmap
import shutil
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.npy_header import read_npy_header
from probe.data.npz_files import FRAMES_KEY, entry_for
from probe.data.resolve import data_dir

CHUNK_BYTES = 16 << 20  # inflated at a time: the memory an inflation needs, whatever the frames' size
LOCAL_HEADER = struct.Struct("<4s5H3L2H")  # a zip local file header: signature ... name length, extra length
LOCAL_SIGNATURE = b"PK\x03\x04"
ENCRYPTED = 0x1  # general purpose flag bit 0


def frames_cache_dir() -> Path:
    """Where inflated frames are cached: ``frames-cache`` in probe's data directory (``$PROBE_DATA`` or
    ``~/.cache/probe/data``)."""
    return data_dir() / "frames-cache"


def map_frames(path: str | Path, cache_dir: Path | None = None) -> np.ndarray:
    """The ``observations`` member of the npz ``path`` as a read-only ``np.memmap`` (module docstring): in place
    for a stored member, from an inflated cache in ``cache_dir`` (default :func:`frames_cache_dir`) for a
    deflated one. The caller has checked the entries (:func:`probe.data.npz_files.npz_entries`)."""
    path = Path(path)
    try:
        return _map(path, cache_dir)
    except (zipfile.BadZipFile, EOFError, OSError, zlib.error) as exc:
        raise ProbeError(f"{path}: its frames cannot be read ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:120] if str(exc) else ''}); corrupt or truncated file?") from None


def _map(path: Path, cache_dir: Path | None) -> np.ndarray:
    with zipfile.ZipFile(path) as z:
        info = entry_for(path, z.infolist(), FRAMES_KEY)
        if info is None:
            raise ProbeError(f"{path}: no observations member")
        if info.flag_bits & ENCRYPTED:
            raise ProbeError(f"{path}: {info.filename} is encrypted; probe reads plain npz files")
        if info.compress_type == zipfile.ZIP_STORED:
            return _map_stored(path, info)
        cache = Path(cache_dir or frames_cache_dir()) / f"{pio.sha256_file(path)}.npy"
        if not _cache_matches(cache, z, info, path):
            _inflate(z, info, cache, path)
    return _map_npy(cache, 0, f"frames cache {cache}")


def _map_stored(path: Path, info: zipfile.ZipInfo) -> np.ndarray:
    """The memory map of a stored member: its data start from the local header (not the central directory)."""
    with open(path, "rb") as f:
        f.seek(info.header_offset)
        raw = f.read(LOCAL_HEADER.size)
        if len(raw) < LOCAL_HEADER.size or raw[:4] != LOCAL_SIGNATURE:
            raise ProbeError(f"{path}: {info.filename} has no zip local header at its offset; corrupt file")
        fields = LOCAL_HEADER.unpack(raw)
        start = info.header_offset + LOCAL_HEADER.size + fields[-2] + fields[-1]
    return _map_npy(path, start, f"{path}: entry {info.filename}", info.file_size)


def _map_npy(path: Path, start: int, where: str, member_size: int | None = None) -> np.ndarray:
    """A read-only memmap of the ``.npy`` array that starts at byte ``start`` of ``path``."""
    with open(path, "rb") as f:
        f.seek(start)
        shape, fortran, dtype, header_bytes = read_npy_header(f, where)
    nbytes = dtype.itemsize * int(np.prod(shape, dtype=object))
    if member_size is not None and nbytes != member_size - header_bytes:
        raise ProbeError(f"{where}: its header declares {nbytes} bytes but the member holds "
                         f"{member_size - header_bytes}: corrupt file")
    if start + header_bytes + nbytes > path.stat().st_size:
        raise ProbeError(f"{where}: its data runs past the end of the file; truncated file?")
    frames = np.memmap(path, dtype=dtype, mode="r", offset=start + header_bytes, shape=tuple(shape),
                       order="F" if fortran else "C")
    random_access(frames)
    return frames


def random_access(frames: np.memmap) -> None:
    """Tell the kernel the map is read at random (``MADV_RANDOM``): without it, each page fault of a batch's
    scattered rows reads ahead the disk's read-ahead window (8 MiB on this machine's disk), and a batch of 512
    frames (6 MiB) brought 0.8-0.9 GB of the file into memory (bench/RESULTS.md, "Visual: memory")."""
    mapping = getattr(frames, "_mmap", None)
    if mapping is not None and hasattr(mmap, "MADV_RANDOM"):
        mapping.madvise(mmap.MADV_RANDOM)


def _cache_matches(cache: Path, z: zipfile.ZipFile, info: zipfile.ZipInfo, path: Path) -> bool:
    """Whether ``cache`` exists with the member's size and ``.npy`` header (the cache is the member's bytes)."""
    if not cache.is_file() or cache.stat().st_size != info.file_size:
        return False
    with z.open(info) as member, open(cache, "rb") as f:
        want = read_npy_header(member, f"{path}: entry {info.filename}")
        try:
            return read_npy_header(f, f"frames cache {cache}") == want
        except ProbeError:
            return False


def _inflate(z: zipfile.ZipFile, info: zipfile.ZipInfo, cache: Path, path: Path) -> None:
    """Inflate a deflated member (a ``.npy`` file's bytes) into ``cache``, ``CHUNK_BYTES`` at a time (zipfile
    checks its CRC at the end); ProbeError when the cache's disk lacks the room."""
    where = f"{path}: entry {info.filename}"
    cache.parent.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(cache.parent).free
    if info.file_size > free:
        raise ProbeError(f"{path}: inflating its frames needs {info.file_size / 2**30:.3g} GiB in {cache.parent}, "
                         f"which has {free / 2**30:.3g} GiB free (or save the file with np.savez, uncompressed, "
                         "to map it in place)")
    with z.open(info) as member, pio.atomic_file(cache) as out:
        left = info.file_size
        while left:
            chunk = member.read(min(CHUNK_BYTES, left))
            if not chunk:
                raise ProbeError(f"{where}: inflated to fewer bytes than its size; corrupt file")
            out.write(chunk)
            left -= len(chunk)
        if member.read(1):
            raise ProbeError(f"{where}: inflates beyond its declared size; corrupt file")
