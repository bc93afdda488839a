"""Source 5: an embeddings file, for frameworks that cannot export a model.

The user embeds the rows of an inputs file (``probe inputs umap|neighbours``,
:mod:`probe.analysis.encoders.inputs`) in their own code and saves an npz with ``embeddings``
(float32 [N, d], row i for input row i) and ``inputs_sha256`` (the sha256 of that inputs file, a
string). It is read with ``np.load(allow_pickle=False)`` through the project's npz reader
(:func:`probe.data.datasets.read_arrays`), and used only for the same inputs: an analysis whose
inputs have another row count or another sha256 refuses it in one line.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from probe.analysis.encoders.base import Encoder, check_output, file_provenance
from probe.core.errors import ProbeError
from probe.data.datasets import read_arrays

SHA256 = re.compile(r"^[0-9a-f]{64}$")


class EmbeddingsEncoder(Encoder):
    """The rows of an embeddings file, for the inputs whose sha256 it names."""

    kind = "embeddings"
    image = None  # no layout of its own: the inputs file it names (states or images) decides

    def __init__(self, name: str, path: str | Path, sha256: str, payload: bytes | None = None):
        """``payload``: the file's bytes, whose sha256 is ``sha256`` (read from ``path`` when not given)."""
        path = Path(path)
        arrays = read_arrays(path, ("embeddings", "inputs_sha256"), text_keys=("inputs_sha256",), data=payload)
        if "embeddings" not in arrays or "inputs_sha256" not in arrays:
            missing = "embeddings" if "embeddings" not in arrays else "inputs_sha256"
            raise ProbeError(f"{path}: an embeddings file needs members embeddings ([N, d] float32) and "
                             f"inputs_sha256 (the sha256 of the inputs file); {missing} is missing")
        emb = arrays["embeddings"]
        if emb.dtype != np.float32:
            raise ProbeError(f"{path}: embeddings has dtype {emb.dtype}; expected float32 (emb.astype(np.float32))")
        sha = str(arrays["inputs_sha256"].item() if np.issubdtype(arrays["inputs_sha256"].dtype, np.str_) else "")
        if not SHA256.fullmatch(sha):
            raise ProbeError(f"{path}: inputs_sha256 must be the 64 hex digits of the inputs file's sha256, "
                             f"got {sha[:70]!r}")
        super().__init__(name, None, None, file_provenance("embeddings", path, sha256))
        self.embeddings = check_output(emb, len(emb), self) if emb.ndim == 2 else check_output(emb, 0, self)
        self.inputs_sha256 = sha
        self.provenance["inputs_sha256"] = sha

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """Never: an embeddings file holds rows for its inputs, not a function of (s, g)."""
        raise ProbeError(f"{self.describe()} holds embeddings of an inputs file, not a model: it embeds only the "
                         "inputs it was made for")

    def _rows_for(self, rows: int, digest) -> None:
        """ProbeError unless the analysis' inputs have this file's row count and sha256."""
        if rows != len(self.embeddings):
            raise ProbeError(f"{self.describe()} holds {len(self.embeddings)} rows, but these inputs have {rows}: it "
                             "was made for other inputs (write them with probe inputs and the same options)")
        sha = digest()
        if sha != self.inputs_sha256:
            raise ProbeError(f"{self.describe()} was made for inputs with sha256 {self.inputs_sha256[:12]}..., but "
                             f"these inputs' file has sha256 {sha[:12]}... (write them with probe inputs and the "
                             "same options)")

    def embed_pairs(self, pairs, device: str = "cpu") -> np.ndarray:
        """Its rows ``pairs.offset .. + len(pairs)``, for the inputs it was made for."""
        self._rows_for(pairs.total, pairs.digest)
        return self.embeddings[pairs.offset:pairs.offset + len(pairs)]

    def embed_segments(self, segments, progress: bool = True, device: str = "cpu") -> tuple[np.ndarray, dict, object]:
        """Every row, for the segments it was made for."""
        self._rows_for(len(segments), segments.digest)
        return self.embeddings, self.info(segments.index.k, 0.0, len(self.embeddings)), segments.index
