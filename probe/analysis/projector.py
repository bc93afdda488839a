"""Embeddings and their per-row metadata in TensorBoard's projector format (:func:`write_projector`).

``write_projector(DIR, {"carl": z1, "random": z2}, {"direction": labels, ...})`` writes into DIR:

- ``projector_config.pbtxt``: a ``ProjectorConfig`` in protobuf text format, one ``embeddings { tensor_name
  tensor_path metadata_path tensor_shape }`` block per method, in the order given, after ``#`` comments that say
  how the rows were chosen;
- ``tensor-<method>.tsv`` per method: one row per embedded row, its float32 values tab-separated, no header, each
  printed with 9 significant digits (``%.9g``), which reads back to the same float32 (``float`` then float32, as
  TensorBoard reads it, or ``np.loadtxt(dtype=np.float32)``);
- ``metadata.tsv``: a header row, then one row per embedded row: ``row`` (the row's index in the arrays given,
  before any subsample) and the caller's columns (direction or behaviour label, segment index, trajectory, ...).

**One metadata.tsv for all methods.** probe embeds the same (s, g) rows with every method (the probe pairs of
``probe umap``, the segments of ``probe neighbours``), so one table describes every method's rows, and every
embedding block names it. The tensors must therefore have the same row count, and row i of every tensor is row
i of metadata.tsv (TensorBoard pairs an embedding's rows with its metadata rows by position). There is no
``method`` column: it would be one constant per file; TensorBoard's embedding menu (the ``tensor_name``) is the
method.

**Size.** TensorBoard's projector page asks for at most 100,000 rows of a tensor and of its metadata
(``num_rows=1e5`` in its frontend, tensorboard 2.21) and shows the *first* 100,000, so by default
(``max_rows=100_000``) a larger set is cut to a uniform subsample of rows without replacement
(``numpy.random.default_rng(seed).choice``), kept in their original order and the same rows for every method;
the config's comments record the seed and the counts, and the ``row`` column names each kept row.
``max_rows=None`` writes every row (a million 100-d rows is ~1 GB of TSV).

**Atomic.** Every input is checked before anything is written. The files are written into a new temp directory
beside DIR, then renamed onto DIR: an interrupted write leaves DIR as it was (a SIGKILL can leave the hidden
``.<DIR>.<random>.projector-tmp`` beside it). DIR may be missing, an empty directory or an earlier projector of
probe's (then it is replaced); a file, a symlink, or a directory holding anything else is refused.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import secrets
import shutil
import stat
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from probe.config.limits import in_range
from probe.core import io as pio
from probe.core.errors import ProbeError

CONFIG_NAME = "projector_config.pbtxt"
METADATA_NAME = "metadata.tsv"
TENSOR_PREFIX = "tensor-"
ROW_COLUMN = "row"
MAX_ROWS = 100_000  # what TensorBoard's projector page loads of one tensor (its frontend's num_rows)
FLOAT_FORMAT = "%.9g"  # 9 significant digits identify a float32 (FLT_DECIMAL_DIG)
# The first line of every config probe writes: how an earlier projector of probe's is told from other files.
MARKER = "# probe projector"
_WRITE_ROWS = 8192  # rows formatted per write: bounded memory for any row count
_TMP_SUFFIX = ".projector-tmp"


def write_projector(dest: str | Path, tensors: Mapping[str, np.ndarray], metadata: Mapping[str, Sequence],
                    max_rows: int | None = MAX_ROWS, seed: int = 0) -> dict:
    """Write ``tensors`` (method -> [N, d] embeddings, the same N for all) and ``metadata`` (column name -> N
    values) into the directory ``dest`` in TensorBoard projector format (see the module docstring); return a
    summary: ``dir``, ``files``, ``rows`` (written), ``total_rows``, ``seed`` and ``methods`` (method -> d).

    ``max_rows`` (default 100,000; None: no cap) keeps a seeded uniform subsample of the rows when there are
    more. ProbeError (one line, nothing written) for no tensors, a tensor that is not a non-empty 2-D real
    array or holds NaN or inf (as float32), tensors of different row counts, a metadata column of another
    length, and a ``dest`` that is a file, a symlink or a directory holding other files.
    """
    dest = Path(dest).expanduser()
    arrays = _checked_tensors(tensors)
    total = next(iter(arrays.values())).shape[0]
    columns = _checked_metadata(metadata, total)
    if max_rows is not None:
        in_range("count", max_rows, "max_rows")
        in_range("seed", seed, "the projector's subsample seed")
    rows = _kept_rows(total, max_rows, seed)
    _check_destination(dest)
    names = _tensor_files(list(arrays))
    config = _config_text(arrays, names, len(rows), total, seed, max_rows)

    def fill(tmp: Path) -> None:
        pio.write_bytes_atomic(tmp / CONFIG_NAME, config.encode())
        _write_metadata(str(tmp / METADATA_NAME), columns, rows)
        for method, z in arrays.items():
            _write_tensor(str(tmp / names[method]), z, rows)

    _replace_dir(dest, fill)
    return {"dir": dest, "files": [dest / CONFIG_NAME, dest / METADATA_NAME] + [dest / names[m] for m in arrays],
            "rows": len(rows), "total_rows": total, "seed": seed, "methods": {m: z.shape[1] for m, z in arrays.items()}}


def _checked_tensors(tensors: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Each tensor as a float32 [N, d] array, every check of :func:`write_projector` on them made."""
    if not tensors:
        raise ProbeError("the projector needs at least one method's embeddings")
    out, rows = {}, None
    for method, z in tensors.items():
        if not isinstance(method, str) or not method:
            raise ProbeError(f"a projector method's name must be a non-empty string, got {method!r}")
        z = np.asarray(z)
        if z.dtype == bool or not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
            raise ProbeError(f"{method}'s embeddings are {z.dtype}, not real numbers")
        if z.ndim != 2 or 0 in z.shape:
            raise ProbeError(f"{method}'s embeddings must be a non-empty [rows, dims] array, got shape {z.shape}")
        with np.errstate(over="ignore"):  # a float64 beyond float32's range becomes inf, refused below
            z = z.astype(np.float32, copy=False)
        bad = ~np.isfinite(z)
        if bad.any():
            row = int(np.argwhere(bad)[0][0])
            raise ProbeError(f"{method}'s embeddings hold {int(bad.sum())} non-finite value(s) as float32 "
                             f"(NaN, inf or beyond float32's range), the first in row {row}")
        if rows is not None and z.shape[0] != rows:
            first = next(iter(out))
            raise ProbeError(f"{method} has {z.shape[0]} rows, {first} has {rows}: every method must embed the same "
                             "rows (they share metadata.tsv)")
        rows = z.shape[0]
        out[method] = z
    return out


def _checked_metadata(metadata: Mapping[str, Sequence], rows: int) -> dict[str, list[str]]:
    """The metadata columns as escaped strings, the header names included, each checked to have ``rows`` values."""
    if not metadata:
        # TensorBoard reads a one-column file as having no header; a row column alone says nothing anyway
        raise ProbeError("the projector needs at least one metadata column (a label, segment or trajectory)")
    columns = {}
    for name, values in metadata.items():
        if not isinstance(name, str) or not name or name == ROW_COLUMN:
            raise ProbeError(f"a projector metadata column needs a non-empty name other than {ROW_COLUMN!r}, "
                             f"got {name!r}")
        values = list(np.asarray(values).tolist()) if isinstance(values, np.ndarray) else list(values)
        if len(values) != rows:
            raise ProbeError(f"metadata column {name!r} has {len(values)} values for {rows} embedded rows")
        columns[escape_cell(name)] = [escape_cell(str(v)) for v in values]
    return columns


def escape_cell(text: str) -> str:
    """``text`` as one TSV cell: backslash, tab, newline and carriage return written as ``\\\\``, ``\\t``,
    ``\\n`` and ``\\r`` (TensorBoard splits its metadata on tabs and newlines and unescapes nothing)."""
    return text.replace("\\", "\\\\").replace("\t", "\\t").replace("\n", "\\n").replace("\r", "\\r")


def _kept_rows(total: int, max_rows: int | None, seed: int) -> np.ndarray:
    """The indices of the rows written, ascending: all of them, or ``max_rows`` drawn without replacement."""
    if max_rows is None or total <= max_rows:
        return np.arange(total)
    return np.sort(np.random.default_rng(seed).choice(total, size=max_rows, replace=False))


def _tensor_files(methods: list[str]) -> dict[str, str]:
    """Method -> its tensor file's name: ``tensor-<method>.tsv`` with every character but letters, digits, ``.``,
    ``_`` and ``-`` as ``_`` (a name is a file name, never a path), numbered when two names meet."""
    names, seen = {}, set()
    for i, method in enumerate(methods):
        stem = re.sub(r"[^A-Za-z0-9._-]", "_", method)[:200]
        name = f"{TENSOR_PREFIX}{stem}.tsv"
        if name.lower() in seen:
            name = f"{TENSOR_PREFIX}{stem}-{i}.tsv"
        seen.add(name.lower())
        names[method] = name
    return names


def pbtxt_string(text: str) -> str:
    """``text`` as a protobuf text-format string literal: its UTF-8 bytes, printable ASCII as is (quote and
    backslash escaped), every other byte in octal."""
    out = []
    for byte in text.encode():
        char = chr(byte)
        if char in "\"'\\":
            out.append("\\" + char)
        elif 0x20 <= byte < 0x7F:
            out.append(char)
        else:
            out.append(f"\\{byte:03o}")
    return '"' + "".join(out) + '"'


def _config_text(arrays: dict[str, np.ndarray], names: dict[str, str], kept: int, total: int, seed: int,
                 max_rows: int | None) -> str:
    """The ProjectorConfig text: the marker and the subsample's comments, then one embeddings block per method."""
    if kept < total:
        how = (f"# rows: {kept} of {total}, a uniform subsample without replacement "
               f"(numpy.random.default_rng({seed}).choice, max_rows {max_rows}), in their original order")
    else:
        how = f"# rows: all {total}"
    lines = [f"{MARKER} (TensorBoard's ProjectorConfig; open with: tensorboard --logdir <this directory>)", how,
             f"# {METADATA_NAME}: the rows of every embedding; column {ROW_COLUMN!r} is each row's index in the "
             "full set"]
    for method, z in arrays.items():
        lines += ["embeddings {", f"  tensor_name: {pbtxt_string(method)}",
                  f"  tensor_path: {pbtxt_string(names[method])}", f"  metadata_path: {pbtxt_string(METADATA_NAME)}",
                  f"  tensor_shape: {kept}", f"  tensor_shape: {z.shape[1]}", "}"]
    return "\n".join(lines) + "\n"


@contextlib.contextmanager
def _text_file(path: str, encoding: str):
    """A text file (``encoding``, ``\\n`` line ends) over the open temp file of :func:`probe.core.io.atomic_file`,
    renamed onto ``path`` when the block ends."""
    with pio.atomic_file(path) as raw:
        text = io.TextIOWrapper(raw, encoding=encoding, newline="\n")
        yield text
        text.flush()
        text.detach()  # atomic_file closes the file itself


def _write_tensor(path: str, z: np.ndarray, rows: np.ndarray) -> None:
    """The rows ``rows`` of ``z`` as tab-separated ``%.9g`` values, one line each, in chunks of rows."""
    with _text_file(path, "ascii") as f:
        for start in range(0, len(rows), _WRITE_ROWS):
            np.savetxt(f, z[rows[start:start + _WRITE_ROWS]], fmt=FLOAT_FORMAT, delimiter="\t")


def _write_metadata(path: str, columns: dict[str, list[str]], rows: np.ndarray) -> None:
    """The header, then the row index and every column's cell of each kept row."""
    cells = list(columns.values())
    with _text_file(path, "utf-8") as f:
        f.write("\t".join([ROW_COLUMN, *columns]) + "\n")
        for start in range(0, len(rows), _WRITE_ROWS):
            f.write("".join("\t".join([str(r), *(column[r] for column in cells)]) + "\n"
                            for r in rows[start:start + _WRITE_ROWS].tolist()))


def _is_earlier_projector(dest: Path) -> bool:
    """Whether the directory ``dest`` holds only what :func:`write_projector` writes, as regular files, its
    config starting with probe's marker (so replacing it loses nothing of the user's)."""
    for entry in os.scandir(dest):
        own = entry.name in (CONFIG_NAME, METADATA_NAME) or (entry.name.startswith(TENSOR_PREFIX)
                                                              and entry.name.endswith(".tsv"))
        if not own or not entry.is_file(follow_symlinks=False):
            return False
    config = dest / CONFIG_NAME
    if not config.is_file():
        return False
    with open(config, "rb") as f:
        return f.read(len(MARKER)) == MARKER.encode()


def _check_destination(dest: Path) -> None:
    """ProbeError unless ``dest`` is missing, an empty directory or an earlier projector of probe's, and its
    parent is (or can be made) a writable directory."""
    try:
        mode = os.lstat(dest).st_mode
    except FileNotFoundError:
        mode = None
    except OSError as exc:
        raise ProbeError(f"cannot read --projector {dest}: {exc.strerror or exc}") from None
    if mode is not None and stat.S_ISLNK(mode):
        raise ProbeError(f"--projector {dest} is a symlink; give a new or empty directory (it is left as it is)")
    if mode is not None and not stat.S_ISDIR(mode):
        raise ProbeError(f"--projector {dest} is not a directory (a file is there; it is left as it is)")
    if mode is not None and any(os.scandir(dest)) and not _is_earlier_projector(dest):
        raise ProbeError(f"--projector {dest} holds files that are not a projector of probe's; give a new or empty "
                         "directory (nothing there was touched)")
    pio.check_writable_dir(dest.parent, "--projector's parent")


def _replace_dir(dest: Path, fill) -> None:
    """Call ``fill(tmp)`` on a new directory beside ``dest``, then rename it onto ``dest`` (an earlier projector
    there is moved aside first and removed after); on any failure the temp directory is removed and ``dest``
    is as it was."""
    tmp = dest.parent / f".{dest.name}.{secrets.token_hex(6)}{_TMP_SUFFIX}"
    old = dest.parent / f".{dest.name}.{secrets.token_hex(6)}.old{_TMP_SUFFIX}"
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
        fill(tmp)
        if dest.is_dir() and any(os.scandir(dest)):
            os.rename(dest, old)  # rename(2) replaces only an empty directory
        os.rename(tmp, dest)
    except BaseException as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not dest.exists():
            os.rename(old, dest)
        if isinstance(exc, OSError):
            raise ProbeError(f"cannot write --projector {dest}: {exc.strerror or exc} (it is kept as it was)") from None
        raise
    shutil.rmtree(old, ignore_errors=True)
