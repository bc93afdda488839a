"""``--encoder NAME=PATH``: the name checked, the file's kind decided by its content, the encoder built.

Kinds, by content (the suffix is not trusted): a zip whose members sit in one root folder with
``archive_format`` is a ``torch.export`` program (:mod:`.pt2_file`); a zip of ``.npy`` members an
embeddings file (:mod:`.embeddings_file`); a zip holding ``data.pkl`` is a ``torch.save`` pickle
(a pickled ``nn.Module``), refused; a file that starts as a pickle is refused; anything else must
parse as an ONNX protobuf (:mod:`.onnx_file`). No file is ever unpickled and no user module imported.
"""

from __future__ import annotations

import hashlib
import io
import re
import zipfile
from pathlib import Path

from probe.analysis.encoders.base import Encoder
from probe.core import io as pio
from probe.core.errors import ProbeError

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
KINDS = "an ONNX model, a torch.export .pt2 program or an npz embeddings file"


def parse_spec(text: str) -> tuple[str, str]:
    """``NAME=PATH`` as (name, path); ProbeError for a missing ``=``, a bad name or an empty path."""
    name, sep, path = text.partition("=")
    if not sep or not path.strip():
        raise ProbeError(f"--encoder {text!r}: expected NAME=PATH, e.g. mine=phi.onnx")
    if not NAME.match(name):
        raise ProbeError(f"--encoder {text!r}: the name must be 1-64 letters, digits or _.+- (starting with a "
                         "letter or digit)")
    return name, path


def detect(path: Path, payload: bytes) -> str:
    """``onnx``, ``pt2`` or ``embeddings`` by the content of ``payload``; ProbeError for anything else."""
    if payload[:4] == b"PK\x03\x04":
        try:
            names = zipfile.ZipFile(io.BytesIO(payload)).namelist()
        except zipfile.BadZipFile:
            raise ProbeError(f"{path}: a damaged zip archive, not {KINDS}") from None
        if any(n.endswith("/data.pkl") or n == "data.pkl" for n in names):
            raise ProbeError(f"{path}: a torch.save pickle (e.g. a pickled nn.Module), which probe never loads; "
                             "export φ with torch.export.save or to ONNX")
        if any(n.count("/") == 1 and n.endswith("/archive_format") for n in names):
            return "pt2"
        if names and all(n.endswith(".npy") for n in names):
            return "embeddings"
        raise ProbeError(f"{path}: a zip archive that is neither a torch.export program nor an npz; expected {KINDS}")
    if payload[:1] == b"\x80" or payload[:2] in (b"(d", b"(l", b"}q", b"]q"):
        raise ProbeError(f"{path}: a Python pickle, which probe never loads; expected {KINDS}")
    if payload[:6] == b"\x93NUMPY":
        raise ProbeError(f"{path}: a single .npy array; an embeddings file is an npz (np.savez) with embeddings "
                         "and inputs_sha256")
    return "onnx"


def load_encoder(name: str, path: str | Path, device: str = "cpu") -> Encoder:
    """The encoder ``name`` from the file ``path`` (its kind by :func:`detect`); ProbeError for a missing file, a
    file of no known kind or a malformed one."""
    from probe.analysis.encoders.embeddings_file import EmbeddingsEncoder
    from probe.analysis.encoders.onnx_file import OnnxEncoder
    from probe.analysis.encoders.pt2_file import Pt2Encoder

    path = Path(path).expanduser()
    if not pio.check_regular(path):
        raise ProbeError(f"--encoder {name}={path}: no such file")
    payload = pio.read_bytes_bounded(path, pio.READ_CAPS["checkpoint"])
    sha = hashlib.sha256(payload).hexdigest()
    kind = detect(path, payload)
    if kind == "embeddings":
        return EmbeddingsEncoder(name, path, sha, payload)  # the arrays of the bytes hashed: one read
    if kind == "pt2":
        return Pt2Encoder(name, path, payload, sha, device)
    return OnnxEncoder(name, path, payload, sha, device)


def load_encoders(specs: list[str] | None, taken: list[str], device: str = "cpu") -> list[Encoder]:
    """Encoders of ``--encoder NAME=PATH`` options, checked before any is loaded: each name unique and none of
    ``taken`` (the method names of the command)."""
    parsed = [parse_spec(text) for text in specs or []]
    names = [n for n, _p in parsed]
    for n in names:
        if n in taken:
            raise ProbeError(f"--encoder {n}=...: {n!r} is a method name; give the encoder another name")
        if names.count(n) > 1:
            raise ProbeError(f"--encoder {n}=... is given twice; every encoder needs its own name")
    return [load_encoder(n, p, device) for n, p in parsed]
