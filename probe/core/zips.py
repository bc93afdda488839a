"""The member-name check of every zip probe reads (npz datasets and embeddings, checkpoints, .pt2 archives).

Python's :mod:`zipfile` cuts a member's name at its first NUL byte (``ZipInfo.filename``), while other
readers (torch's, for a checkpoint or a ``.pt2``) keep the whole name. An archive holding
``a/model.json`` and ``a/model.json\\0`` therefore shows one name to a check written with zipfile and
another file to the library that loads it; an archive with two members of one name lets each reader
pick a different one. Both are refused before any member is read.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

from probe.core.errors import ProbeError


def check_member_names(path: str | Path, archive: zipfile.ZipFile) -> list[str]:
    """The member names of the open ``archive`` (of the file ``path``); ProbeError when a name holds a NUL byte
    or two members share a name (as stored, or once zipfile has cut the names at their NULs)."""
    seen: set[str] = set()
    for info in archive.infolist():
        if "\0" in info.orig_filename:
            raise ProbeError(f"{path}: the zip member {info.orig_filename.split(chr(0))[0]!r} has a NUL byte in "
                             "its name (readers disagree on which file that names); refused")
        if info.filename in seen:
            raise ProbeError(f"{path}: the zip holds two members named {info.filename!r} (readers disagree on "
                             "which one is read); refused")
        seen.add(info.filename)
    return [info.filename for info in archive.infolist()]
