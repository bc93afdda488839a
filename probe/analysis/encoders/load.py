"""``--encoder NAME=PATH``: the name checked, the file's kind decided by its content, the encoder built.

Kinds, by content (the suffix is not trusted): a zip whose members sit in one root folder with
``archive_format`` is a ``torch.export`` program (:mod:`.pt2_file`); a zip of ``.npy`` members an
embeddings file (:mod:`.embeddings_file`); a zip holding ``data.pkl`` is a ``torch.save`` pickle
(a pickled ``nn.Module``), refused; a file that starts as a pickle is refused; anything else must
parse as an ONNX protobuf (:mod:`.onnx_file`). No file is ever unpickled and no user module imported.

A ``.pt2`` is a program that torch runs as it loads it (its guards are ``exec``'d and its shape
expressions evaluated), so no check of its fields makes it safe: it is loaded only when the user
names that file with ``--trust-code`` (:class:`EncoderSpec`'s ``trust_code``). ONNX models and
embeddings files are the safe routes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
import re
import zipfile
from pathlib import Path

from probe.analysis.encoders.base import Encoder
from probe.analysis.encoders.embeddings_file import EmbeddingsEncoder
from probe.analysis.encoders.onnx_file import OnnxEncoder
from probe.analysis.encoders.pt2_file import Pt2Encoder
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.zips import check_member_names

NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}")  # matched whole (fullmatch): no trailing newline
KINDS = "an ONNX model, a torch.export .pt2 program or an npz embeddings file"
ENCODER_CAP = 2 << 30  # protobuf's own limit on one message: no ONNX model (or .pt2 of probe's) is bigger
PT2_CODE = ("a torch.export program is code that torch runs while loading it (its guards are exec'd and its "
            "shape expressions evaluated as Python), and no check of its fields makes it safe")


@dataclasses.dataclass(frozen=True)
class EncoderSpec:
    """One ``--encoder NAME=PATH``, with whether the user trusts that file to run code (``--trust-code PATH``)."""

    name: str  #: the name the encoder is probed under (1-64 letters, digits or _.+-)
    path: str  #: the file: ONNX, torch.export .pt2 or an npz of embeddings
    trust_code: bool = False  #: load a .pt2 (torch executes it); ONNX and embeddings files never need it


def encoder_specs(texts: list[str] | None, trusted: list[str] | None = None) -> list[EncoderSpec]:
    """The :class:`EncoderSpec` of each ``NAME=PATH`` in ``texts``, trusted when its file is one of ``trusted``
    (the same file, by device and inode); ProbeError for a bad spec or a ``trusted`` path that names no encoder."""
    parsed = [parse_spec(text) for text in texts or []]
    ids = {}
    for text in trusted or []:
        try:
            st = os.stat(Path(text).expanduser())
        except OSError as exc:
            raise ProbeError(f"--trust-code {text}: {exc.strerror or exc}") from None
        ids[(st.st_dev, st.st_ino)] = text
    specs, used = [], set()
    for name, path in parsed:
        try:
            st = os.stat(Path(path).expanduser())
            key = (st.st_dev, st.st_ino)
        except OSError:
            key = None
        specs.append(EncoderSpec(name, path, key in ids))
        used.add(key)
    unused = [text for key, text in ids.items() if key not in used]
    if unused:
        raise ProbeError(f"--trust-code {unused[0]} names no --encoder file; give it the path of the .pt2 you trust")
    return specs


def parse_spec(text: str) -> tuple[str, str]:
    """``NAME=PATH`` as (name, path); ProbeError for a missing ``=``, a bad name or an empty path."""
    name, sep, path = text.partition("=")
    if not sep or not path.strip():
        raise ProbeError(f"--encoder {text!r}: expected NAME=PATH, e.g. mine=phi.onnx")
    if not NAME.fullmatch(name):
        raise ProbeError(f"--encoder {text!r}: the name must be 1-64 letters, digits or _.+- (starting with a "
                         "letter or digit)")
    return name, path


def detect(path: Path, payload: bytes) -> str:
    """``onnx``, ``pt2`` or ``embeddings`` by the content of ``payload``; ProbeError for anything else."""
    if payload[:4] == b"PK\x03\x04":
        try:
            with zipfile.ZipFile(io.BytesIO(payload)) as z:
                names = check_member_names(path, z)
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


def load_encoder(name: str, path: str | Path, device: str = "cpu", trust_code: bool = False) -> Encoder:
    """The encoder ``name`` from the file ``path`` (its kind by :func:`detect`); ProbeError for a missing file, a
    file of no known kind or a malformed one, and for a ``.pt2`` unless ``trust_code`` (:data:`PT2_CODE`)."""
    path = Path(path).expanduser()
    if not pio.check_regular(path, advice=f"give --encoder {name} the model or embeddings file itself"):
        raise ProbeError(f"--encoder {name}={path}: no such file")
    payload = pio.read_bytes_bounded(path, ENCODER_CAP)
    sha = hashlib.sha256(payload).hexdigest()
    fmt = detect(path, payload)
    if fmt == "embeddings":
        return EmbeddingsEncoder(name, path, sha, payload)  # the arrays of the bytes hashed: one read
    if fmt == "pt2":
        if not trust_code:
            raise ProbeError(f"--encoder {name}={path}: refused, because {PT2_CODE}; pass --trust-code {path} to "
                             "load it if you trust its source, or export phi to ONNX (probe export --format onnx)")
        return Pt2Encoder(name, path, payload, sha, device)
    return OnnxEncoder(name, path, payload, sha, device)


def load_encoders(specs: list[str | EncoderSpec] | None, taken: list[str], device: str = "cpu") -> list[Encoder]:
    """Encoders of ``--encoder`` options (:class:`EncoderSpec`, or ``NAME=PATH`` text, never trusted to run code),
    checked before any is loaded: each name unique and none of ``taken`` (the method names of the command)."""
    parsed = [spec if isinstance(spec, EncoderSpec) else EncoderSpec(*parse_spec(spec)) for spec in specs or []]
    names = [spec.name for spec in parsed]
    for n in names:
        if n in taken:
            raise ProbeError(f"--encoder {n}=...: {n!r} is a method name; give the encoder another name")
        if names.count(n) > 1:
            raise ProbeError(f"--encoder {n}=... is given twice; every encoder needs its own name")
    return [load_encoder(spec.name, spec.path, device, spec.trust_code) for spec in parsed]
