"""The encoder interface: embed (s, g) batches to [N, d] float32, with name, widths and provenance.

:class:`Encoder` is what every analysis calls. :meth:`Encoder.embed_pairs` embeds the pairs an
analysis hands it (:class:`probe.analysis.encoders.inputs.Pairs`, e.g. one probe set of ``probe
umap``), :meth:`Encoder.embed_segments` every segment (s_t, s_{t+k}) of a dataset (``probe
neighbours``). A subclass implements :meth:`Encoder.forward` (one batch), or overrides those two
(the run directory's cache, the embeddings file's rows). Every output is checked
(:func:`check_output`): 2-D, one row per input, its width, finite; a bad one is a ProbeError of
one line naming the encoder and its file.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from probe.core.errors import ProbeError

PAIR_BATCH = 4096  # probe pairs per forward pass (probe umap)
SEGMENT_BATCH = 8192  # segments per forward pass (probe neighbours)


class Encoder:
    """φ(s, g) from one source: ``name``, ``in_dim`` (obs_dim of s and of g), ``out_dim`` (d; None until
    known), ``provenance`` ({kind, path, sha256}) and ``config`` (the run's config for probe's own runs;
    ``{"step": None}`` for a file)."""

    kind = "encoder"
    hand_made = False  #: a hand-made feature map (the oracle), timed as a whole rather than by its embed call

    def __init__(self, name: str, in_dim: int | None, out_dim: int | None, provenance: dict,
                 config: dict | None = None):
        self.name, self.in_dim, self.out_dim = name, in_dim, out_dim
        self.provenance = dict(provenance)
        self.config = dict(config) if config is not None else {"step": None}

    def __iter__(self):
        """Unpacks as ``(encoder, config)``: the pair the studies' ``{method: (model, cfg)}`` maps held."""
        return iter((self, self.config))

    @property
    def external(self) -> bool:
        """Whether the encoder comes from a file (``--encoder``), not from probe's runs."""
        return self.provenance.get("kind") in ("onnx", "pt2", "embeddings")

    def describe(self) -> str:
        """``'NAME' (KIND PATH)``: how errors name the encoder."""
        where = self.provenance.get("path")
        return f"encoder {self.name!r}" + (f" ({self.provenance.get('kind')} {where})" if where else "")

    def check_width(self, obs_dim: int, what: str) -> None:
        """ProbeError when the encoder's input width is not ``obs_dim`` (the env's observation width)."""
        if self.in_dim is not None and int(self.in_dim) != int(obs_dim):
            raise ProbeError(f"{self.describe()} takes s and g of width {self.in_dim}, but the observations of "
                             f"{what} have width {obs_dim}")

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch: [n, d] for float32 [n, obs_dim] ``s`` and ``g`` (a subclass's own)."""
        raise NotImplementedError

    def embed(self, s: np.ndarray, g: np.ndarray, batch_size: int = PAIR_BATCH, device: str = "cpu") -> np.ndarray:
        """[N, d] float32 of ``s`` and ``g`` ([N, obs_dim] each), in batches of ``batch_size``, every batch checked."""
        s, g = np.asarray(s, np.float32), np.asarray(g, np.float32)
        out = None
        for a in range(0, len(s), batch_size):
            b = min(a + batch_size, len(s))
            z = check_output(self.forward(s[a:b], g[a:b], device), b - a, self)
            if out is None:
                out = np.empty((len(s), z.shape[1]), np.float32)
            out[a:b] = z
        return out if out is not None else np.zeros((0, self.out_dim or 0), np.float32)

    def embed_pairs(self, pairs, device: str = "cpu") -> np.ndarray:
        """[len(pairs), d] float32 for :class:`probe.analysis.encoders.inputs.Pairs` (one part of an inputs file)."""
        return self.embed(pairs.s, pairs.g, PAIR_BATCH, device)

    def embed_segments(self, segments, progress: bool = True, device: str = "cpu") -> tuple[np.ndarray, dict, object]:
        """(embeddings, info, segment index) of every segment of
        :class:`probe.analysis.encoders.inputs.Segments`: (s_t, s_{t+k}) gathered per batch."""
        index, obs = segments.index, segments.observations
        starts, goals = index.starts, segments.goals
        t0 = time.perf_counter()
        out = None
        with tqdm(total=len(starts), desc=f"embed {self.name}", unit="seg", unit_scale=True, disable=not progress,
                  dynamic_ncols=True) as bar:
            for a in range(0, len(starts), SEGMENT_BATCH):
                b = min(a + SEGMENT_BATCH, len(starts))
                z = check_output(self.forward(np.asarray(obs[starts[a:b]], np.float32),
                                              np.asarray(obs[goals[a:b]], np.float32), device), b - a, self)
                if out is None:
                    out = np.empty((len(starts), z.shape[1]), np.float32)
                out[a:b] = z
                bar.update(b - a)
        seconds = time.perf_counter() - t0
        emb = out if out is not None else np.zeros((0, self.out_dim or 0), np.float32)
        return emb, self.info(index.k, seconds, len(starts)), index

    def info(self, k: int, seconds: float, rows: int) -> dict:
        """The run facts an analysis records for an external encoder (method, k, provenance, timing)."""
        return {"method": self.name, "k": int(k), "step": None, "cached": False, "seconds": round(seconds, 3),
                "segments_per_s": round(rows / max(seconds, 1e-9), 1), "encoder": dict(self.provenance),
                "run_dir": None}


def check_output(z, rows: int, encoder: Encoder) -> np.ndarray:
    """``z`` as float32 [rows, d] when it is a 2-D array of finite real numbers with ``rows`` rows (and the
    encoder's width, once known; the first batch sets it); ProbeError naming the encoder otherwise."""
    z = np.asarray(z)
    if z.ndim != 2:
        raise ProbeError(f"{encoder.describe()} returned an output of rank {z.ndim} (shape {z.shape}); expected "
                         f"[N, d]")
    if not (np.issubdtype(z.dtype, np.floating) or np.issubdtype(z.dtype, np.integer)):
        raise ProbeError(f"{encoder.describe()} returned {z.dtype} values; expected real numbers")
    if z.shape[0] != rows:
        raise ProbeError(f"{encoder.describe()} returned {z.shape[0]} rows for {rows} inputs")
    if encoder.out_dim is not None and z.shape[1] != encoder.out_dim:
        raise ProbeError(f"{encoder.describe()} returned width {z.shape[1]}, expected {encoder.out_dim}")
    if z.shape[1] < 1:
        raise ProbeError(f"{encoder.describe()} returned an empty embedding (width 0)")
    z = z.astype(np.float32, copy=False)
    if not np.isfinite(z).all():
        bad = int(np.flatnonzero(~np.isfinite(z).all(axis=1))[0])
        raise ProbeError(f"{encoder.describe()} returned NaN or inf (first at input row {bad} of a batch)")
    encoder.out_dim = int(z.shape[1])
    return z


def file_provenance(kind: str, path: str | Path, sha256: str) -> dict:
    """The provenance of an encoder read from a file."""
    return {"kind": kind, "path": str(path), "sha256": sha256}
