"""An uncompressed npz written member by member, in chunks: ``np.savez``'s bytes without the arrays in memory.

``np.savez`` stores each member uncompressed (``ZIP_STORED``, zip64, the 1980 timestamp zipfile gives a name), so
:mod:`probe.data.frames.mapped` maps it in place; but it takes whole arrays. :func:`write_stored_npz` writes the
same bytes from chunks (an episode's frames at a time), through probe.core.io's atomic writer.
"""

from __future__ import annotations

import zipfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from probe.core import io as pio


def write_stored_npz(path: str | Path, members: dict[str, tuple[tuple[int, ...], np.dtype, Iterable[np.ndarray]]]
                     ) -> None:
    """Write ``{name: (shape, dtype, chunks)}`` as ``np.savez(path, name=np.concatenate(chunks))`` would, one chunk
    in memory at a time; each member's chunks must stack (along rows) to ``shape`` in ``dtype``."""
    with pio.atomic_file(path) as f, zipfile.ZipFile(f, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
        for name, (shape, dtype, chunks) in members.items():
            dtype = np.dtype(dtype)
            header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)}
            rows = 0
            with z.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array_header_1_0(member, header)
                for chunk in chunks:
                    chunk = np.ascontiguousarray(chunk)
                    if chunk.dtype != dtype or chunk.shape[1:] != tuple(shape[1:]):
                        raise ValueError(f"{name}: chunk {chunk.shape} {chunk.dtype} does not stack to {shape} {dtype}")
                    member.write(chunk.tobytes())
                    rows += len(chunk)
            if rows != shape[0]:
                raise ValueError(f"{name}: {rows} rows written, {shape[0]} declared")
