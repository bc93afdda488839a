"""The inputs an analysis embeds, and the inputs files ``probe inputs`` writes for the embeddings route.

:class:`Pairs` is one part of an analysis' inputs (one probe set of ``probe umap``) and
:class:`Segments` every segment (s_t, s_{t+k}) of a dataset (``probe neighbours``); each knows the
sha256 of the inputs file that holds the same rows (:meth:`digest`), which an embeddings file
must name (:mod:`probe.analysis.encoders.embeddings_file`).

An inputs file is an npz of stored (uncompressed) members with fixed zip timestamps, written in
row chunks (:func:`write_inputs`), so that the same inputs always give the same bytes and so the
same sha256: the analysis recomputes it by writing the file again into a temporary directory.
Members: ``s`` and ``g`` (float32 [N, obs_dim], or for a visual dataset its frames as they are
stored, uint8 [N, 64, 64, 3]: never converted to float) and per-row facts (``probe umap``: ``probe``,
``label``, ``segment``, ``start_xy``; ``probe neighbours``: ``segment``, ``dataset_index``), plus
name lists (``probe_names``, ``label_names``).
"""

from __future__ import annotations

import hashlib
import io
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from probe.analysis.umap.probe_sets import DIRECTIONS
from probe.core import io as pio
from probe.data.observations import is_image_array

CHUNK_ROWS = 1 << 16  # rows gathered and written at a time (a 2M-step humanoid file never sits in memory twice)
CHUNK_BYTES = 32 << 20  # and at most this many bytes a chunk: 2,730 frames of 64 x 64 x 3
ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # every member's timestamp: the bytes depend on the inputs only


@dataclass
class Pairs:
    """Rows ``offset .. offset + len(s)`` of an analysis' inputs (``total`` rows in all), and the sha256 of their
    inputs file on demand (``digest``)."""

    s: np.ndarray
    g: np.ndarray
    offset: int
    total: int
    digest: Callable[[], str]

    def __len__(self) -> int:
        return len(self.s)


@dataclass
class Segments:
    """Every segment of ``index`` over ``data`` (its ``observations``), the dataset's sha256 (the caches' key) and
    the sha256 of the inputs file of the same rows on demand (``digest``)."""

    data: dict
    index: object  # probe.data.segments.SegmentIndex
    dataset_sha256: str
    digest: Callable[[], str]
    goals: np.ndarray = field(init=False)

    def __post_init__(self):
        self.goals = np.asarray(self.index.goal_indices(self.index.starts, self.index.k), np.int64)

    @property
    def observations(self) -> np.ndarray:
        """The dataset's observations (steps, obs_dim)."""
        return self.data["observations"]

    def __len__(self) -> int:
        return len(self.index.starts)


def once(compute: Callable[[], str]) -> Callable[[], str]:
    """``compute`` called at most once (a digest is costly: it writes the inputs file again)."""
    memo: list[str] = []

    def digest() -> str:
        if not memo:
            memo.append(compute())
        return memo[0]

    return digest


def _header(shape: tuple[int, ...], dtype) -> bytes:
    """The .npy header of an array of ``shape`` and ``dtype`` (format 1.0, C order)."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(np.dtype(dtype)),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def _write_npz(f, members: dict[str, tuple[tuple[int, ...], np.dtype, Callable]]) -> None:
    """Stored npz members ``{name: (shape, dtype, chunks)}`` into the open binary file ``f``, ``chunks()`` yielding
    the rows in order."""
    with zipfile.ZipFile(f, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
        for name, (shape, dtype, chunks) in members.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_TIME)
            info.compress_type = zipfile.ZIP_STORED
            info.external_attr = 0o644 << 16
            with z.open(info, "w", force_zip64=True) as m:
                m.write(_header(shape, dtype))
                for chunk in chunks():  # the chunk's own buffer, as bytes: no copy of it
                    m.write(np.ascontiguousarray(chunk, dtype=dtype).reshape(-1).view(np.uint8).data)


def whole(array) -> tuple[tuple[int, ...], np.dtype, Callable]:
    """A member of :func:`write_inputs` held in memory (small: labels, indices, names)."""
    array = np.asarray(array)
    return array.shape, array.dtype, lambda: iter([array])


def chunk_rows(row_shape: tuple[int, ...], dtype) -> int:
    """Rows per chunk of a member whose rows have ``row_shape`` and ``dtype``: :data:`CHUNK_ROWS`, fewer where a
    chunk would pass :data:`CHUNK_BYTES`."""
    row_bytes = int(np.prod(row_shape, dtype=np.int64)) * np.dtype(dtype).itemsize
    return max(1, min(CHUNK_ROWS, CHUNK_BYTES // max(row_bytes, 1)))


def gathered(source: np.ndarray, rows: np.ndarray) -> tuple[tuple[int, ...], np.dtype, Callable]:
    """A member ``source[rows]``, gathered a chunk (:func:`chunk_rows`) at a time: float32 for states, uint8 as
    stored for images (a uint8 source of rank 4)."""
    shape = (len(rows),) + tuple(source.shape[1:])
    dtype = np.dtype(np.uint8) if is_image_array(source) else np.dtype(np.float32)
    step = chunk_rows(shape[1:], dtype)

    def chunks():
        for a in range(0, len(rows), step):
            yield np.asarray(source[rows[a:a + step]], dtype)

    return shape, dtype, chunks


def write_inputs(path: str | Path, members: dict) -> str:
    """Write an inputs file atomically (:func:`probe.core.io.atomic_file`: a ``path`` that is a symlink, a FIFO or
    a directory is a ProbeError, and left as it is); returns its sha256."""
    with pio.atomic_file(path) as f:
        _write_npz(f, members)
        return _sha256_of(f)


def _sha256_of(f) -> str:
    """The hex sha256 of everything in the open binary file ``f``, read from its start."""
    f.flush()
    f.seek(0)
    h = hashlib.sha256()
    for chunk in iter(lambda: f.read(1 << 20), b""):
        h.update(chunk)
    return h.hexdigest()


def stored_layout(path: str | Path, member: str = "s") -> tuple[str, tuple[int, ...]]:
    """(dtype name, shape) of ``member`` of an inputs file, read from its .npy header (its rows are not read)."""
    with zipfile.ZipFile(path) as z, z.open(f"{member}.npy") as f:
        version = np.lib.format.read_magic(f)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read(f)
    return np.dtype(dtype).name, tuple(int(d) for d in shape)


def members_sha256(members: dict) -> str:
    """The sha256 the inputs file of ``members`` has, written into a temporary directory and removed."""
    with tempfile.TemporaryFile(prefix="probe-inputs-") as f:
        _write_npz(f, members)
        return _sha256_of(f)


def umap_members(sets: dict) -> dict:
    """The inputs file of ``probe umap``'s probe sets (``{name: ProbeSet}``, in the order they are embedded)."""
    parts = list(sets.values())
    row = tuple(parts[0].s.shape[1:]) if parts else (0,)
    obs = np.uint8 if parts and is_image_array(parts[0].s) else np.float32  # images stay uint8

    def cat(key: str, dtype, shape: tuple[int, ...] = ()) -> np.ndarray:
        empty = np.zeros((0, *shape), dtype)
        return np.concatenate([np.asarray(getattr(p, key), dtype) for p in parts]) if parts else empty

    s, g = cat("s", obs, row), cat("g", obs, row)
    probe = np.concatenate([np.full(len(p), i, np.int64) for i, p in enumerate(parts)]) if parts else np.zeros(0)
    return {"s": whole(s), "g": whole(g), "probe": whole(probe.astype(np.int64)),
            "probe_names": whole(np.array(list(sets), dtype="U16")),
            "label": whole(cat("labels", np.int64)), "label_names": whole(np.array(DIRECTIONS, dtype="U8")),
            "segment": whole(cat("start_index", np.int64)),
            "start_xy": whole(cat("start_xy", np.float32, (2,)))}


def umap_pairs(sets: dict) -> dict[str, Pairs]:
    """``{probe: Pairs}`` of the probe sets, with the digest of their inputs file (:func:`umap_members`)."""
    digest = once(lambda: members_sha256(umap_members(sets)))
    total = sum(len(p) for p in sets.values())
    out, offset = {}, 0
    for name, p in sets.items():
        out[name] = Pairs(p.s, p.g, offset, total, digest)
        offset += len(p)
    return out


def segment_members(data: dict, index) -> dict:
    """The inputs file of ``probe neighbours``: every segment's (s_t, s_{t+k}), its row and dataset index."""
    starts = np.asarray(index.starts, np.int64)
    goals = np.asarray(index.goal_indices(index.starts, index.k), np.int64)
    obs = data["observations"]
    return {"s": gathered(obs, starts), "g": gathered(obs, goals),
            "segment": whole(np.arange(len(starts), dtype=np.int64)), "dataset_index": whole(starts),
            "k": whole(np.array(int(index.k), np.int64))}


def segments_for(data: dict, index, dataset_sha256: str) -> Segments:
    """:class:`Segments` of ``index`` with the digest of their inputs file (:func:`segment_members`)."""
    return Segments(data, index, dataset_sha256, once(lambda: members_sha256(segment_members(data, index))))

