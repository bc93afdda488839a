"""The one reader of ``.npy`` headers: every npz member and every ``.npy`` file probe reads is parsed here first.

numpy's own reader evaluates the header with ``ast.literal_eval``, which recurses once per operator: a header
holding ``'x': 1+1+...`` three thousand times, or ``---...1``, raises RecursionError or MemoryError before any
check runs. This parser reads the header without recursion, in one pass over a bounded number of bytes, and
accepts only what numpy writes: a flat dict of exactly ``descr`` (a dtype string), ``fortran_order`` (True or
False) and ``shape`` (a tuple of integers; a negative size is the caller's to refuse). Anything else (an
expression, a nested value, a structured dtype's list, another key) is a one-line ProbeError. A header it
accepts is a plain literal, so numpy's loader, which parses it again, reads the same values.
"""

from __future__ import annotations

import re
from typing import BinaryIO

import numpy as np

from probe.core.errors import ProbeError

MAGIC = b"\x93NUMPY"
MAX_HEADER_BYTES = 10_000  # numpy's own limit (``max_header_size``); np.save writes fewer than 200 for probe's arrays
MAX_DIMS = 32  # numpy's NPY_MAXDIMS is 32 (64 from numpy 2)
MAX_DIGITS = 20  # a dimension of more digits exceeds every size a file can hold
_TOKEN = re.compile(r"\s*(?:(?P<str>'[^'\\]*'|\"[^\"\\]*\")|(?P<int>-?\d+)L?|(?P<bool>True|False)|(?P<punct>[{}(),:])"
                    r"|(?P<bad>\S))")
_KEYS = ("descr", "fortran_order", "shape")


def read_npy_header(f: BinaryIO, where: str) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """``(shape, fortran_order, dtype, header bytes)`` of the ``.npy`` stream ``f`` at its start; the stream is left
    after the header. ProbeError naming ``where`` for anything numpy's ``np.save`` would not have written."""
    magic = f.read(8)
    if len(magic) < 8 or magic[:6] != MAGIC:
        raise ProbeError(f"{where} is not a .npy array (raw bytes); probe reads arrays")
    version = (magic[6], magic[7])
    if version not in ((1, 0), (2, 0), (3, 0)):
        raise ProbeError(f"{where}: unknown .npy format version {version[0]}.{version[1]}; corrupt or crafted file")
    width = 2 if version == (1, 0) else 4
    raw_len = f.read(width)
    if len(raw_len) < width:
        raise ProbeError(f"{where}: its .npy header is cut short; truncated file?")
    length = int.from_bytes(raw_len, "little")
    if length > MAX_HEADER_BYTES:
        raise ProbeError(f"{where}: its .npy header claims {length} bytes (np.save writes at most "
                         f"{MAX_HEADER_BYTES}); corrupt or crafted file")
    raw = f.read(length)
    if len(raw) < length:
        raise ProbeError(f"{where}: its .npy header is cut short; truncated file?")
    try:
        text = raw.decode("utf-8" if version == (3, 0) else "latin-1")
    except UnicodeDecodeError:
        raise ProbeError(f"{where}: its .npy header is not text; corrupt or crafted file") from None
    fields = parse_header(text, where)
    shape, fortran, dtype = fields["shape"], fields["fortran_order"], _dtype(fields["descr"], where)
    return shape, fortran, dtype, 8 + width + length


def parse_header(text: str, where: str) -> dict:
    """The fields of one ``.npy`` header's text: ``{"descr": str, "fortran_order": bool, "shape": tuple}``, read
    in one pass without recursion; ProbeError for anything but that flat literal dict."""
    tokens = _tokens(text, where)
    fields: dict = {}
    i = _expect(tokens, 0, "{", where)
    while tokens[i] != ("punct", "}"):
        token, key = tokens[i]
        if token != "str" or key[1:-1] not in _KEYS or key[1:-1] in fields:
            raise _malformed(where, f"unexpected {key[:20]!r} where a key ({', '.join(_KEYS)}) was due")
        i = _expect(tokens, i + 1, ":", where)
        fields[key[1:-1]], i = _value(tokens, i, key[1:-1], where)
        if tokens[i] == ("punct", ","):
            i += 1
        elif tokens[i] != ("punct", "}"):
            raise _malformed(where, f"unexpected {tokens[i][1][:20]!r} after {key}")
    if i != len(tokens) - 2 or sorted(fields) != sorted(_KEYS):  # "}" then the end marker
        raise _malformed(where, f"expected exactly the keys {', '.join(_KEYS)}")
    return fields


def _tokens(text: str, where: str) -> list[tuple[str, str]]:
    """The tokens of a header's text, then an end marker; ProbeError at the first character no header holds."""
    tokens = []
    for match in _TOKEN.finditer(text.rstrip()):
        token = match.lastgroup
        if token == "bad":
            raise _malformed(where, f"unexpected {match.group(token)!r} (only a literal dict of descr, "
                                    "fortran_order and shape is read)")
        tokens.append((token, match.group(token)))
    return tokens + [("end", "")]


def _expect(tokens: list, i: int, punct: str, where: str) -> int:
    if tokens[i] != ("punct", punct):
        raise _malformed(where, f"expected {punct!r}, found {tokens[i][1][:20]!r}")
    return i + 1


def _value(tokens: list, i: int, key: str, where: str):
    """The value of ``key`` starting at token ``i``, and the index after it."""
    token, text = tokens[i]
    if key == "descr":
        if token != "str":
            raise _malformed(where, "descr must be a dtype string (structured dtypes are not read)")
        return text[1:-1], i + 1
    if key == "fortran_order":
        if token != "bool":
            raise _malformed(where, f"fortran_order must be True or False, found {text[:20]!r}")
        return text == "True", i + 1
    i = _expect(tokens, i, "(", where)
    dims: list[int] = []
    while tokens[i] != ("punct", ")"):
        token, text = tokens[i]
        if token != "int" or len(text.lstrip("-")) > MAX_DIGITS or len(dims) >= MAX_DIMS:
            raise _malformed(where, f"shape must be a tuple of at most {MAX_DIMS} sizes, found {text[:20]!r}")
        dims.append(int(text))
        i += 1
        if tokens[i] == ("punct", ","):
            i += 1
        elif tokens[i] != ("punct", ")"):
            raise _malformed(where, f"unexpected {tokens[i][1][:20]!r} in shape")
    return tuple(dims), i + 1


def _dtype(descr: str, where: str) -> np.dtype:
    try:
        return np.dtype(descr)
    except (TypeError, ValueError, SyntaxError, RecursionError, MemoryError):
        raise ProbeError(f"{where}: its .npy header names no dtype numpy knows ({descr[:40]!r}); corrupt or "
                         "crafted file") from None


def _malformed(where: str, why: str) -> ProbeError:
    return ProbeError(f"{where}: malformed .npy header: {why}; corrupt or crafted file")
