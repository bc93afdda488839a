"""The encoder interface: embed (s, g) batches to [N, d] float32, with name, input layout, widths and provenance.

:class:`Encoder` is what every analysis calls. :meth:`Encoder.embed_pairs` embeds the pairs an
analysis hands it (:class:`probe.analysis.encoders.inputs.Pairs`, e.g. one probe set of ``probe
umap``), :meth:`Encoder.embed_segments` every segment (s_t, s_{t+k}) of a dataset (``probe
neighbours``). A subclass implements :meth:`Encoder.forward` (one batch), or overrides those two
(the run directory's cache, the embeddings file's rows). Every output is checked
(:func:`check_output`): 2-D, one row per input, its width, finite; a bad one is a ProbeError of
one line naming the encoder and its file. An image encoder (``image``: inputs uint8 [N, 64, 64, 3],
:mod:`probe.analysis.encoders.layout`) gets uint8 batches of :data:`IMAGE_BATCH` pairs, gathered per
batch: a whole image array is never converted to float.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from probe.analysis.encoders import layout
from probe.analysis.encoders.layout import IMAGE_BATCH
from probe.core.errors import ProbeError

PAIR_BATCH = 4096  # probe pairs per forward pass (probe umap)
SEGMENT_BATCH = 8192  # segments per forward pass (probe neighbours)


class Encoder:
    """φ(s, g) from one source: ``name``, ``in_dim`` (obs_dim of s and of g; None for images), ``out_dim`` (d; None
    until known), ``provenance`` ({kind, path, sha256}), ``config`` (the run's config for probe's own runs;
    ``{"step": None}`` for a file) and ``image``: whether s and g are images uint8 [N, 64, 64, 3] (False: states
    float32 [N, obs_dim]; None: unknown, an embeddings file)."""

    kind = "encoder"
    image: bool | None = None  #: files and probe's runs say; an encoder of the caller's own is handed data as stored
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

    def check_observations(self, observations, what: str) -> None:
        """ProbeError when the encoder cannot embed the dataset ``what``'s ``observations`` (the array, or its npz
        header's ``(shape, dtype)``): its layout, images of another size, states of another width
        (:func:`probe.analysis.encoders.layout.check_observations`)."""
        layout.check_observations(self, observations, what)

    def batch_size(self, states: int) -> int:
        """Pairs per forward pass: ``states`` for a state encoder, :data:`IMAGE_BATCH` for an image encoder."""
        return IMAGE_BATCH if self.image else states

    def as_batch(self, x) -> np.ndarray:
        """One batch of s or g as :meth:`forward` takes it (uint8 images, else float32)."""
        return layout.as_batch(x, self.image, self.describe())

    def check_width(self, obs_dim: int, what: str) -> None:
        """ProbeError when the encoder's input width is not ``obs_dim`` (a state dataset's observation width), or when
        it is an image encoder (:meth:`check_observations` checks a visual dataset's layout itself)."""
        if self.image:
            raise ProbeError(f"{self.describe()} is an image encoder (s, g {layout.IMAGE_CONTRACT}), but {what} has "
                             f"state observations of width {obs_dim}; use its visual dataset or a state encoder")
        if self.in_dim is not None and int(self.in_dim) != int(obs_dim):
            raise ProbeError(f"{self.describe()} takes s and g of width {self.in_dim}, but the observations of "
                             f"{what} have width {obs_dim}")

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch: [n, d] for float32 [n, obs_dim] ``s`` and ``g`` (a subclass's own)."""
        raise NotImplementedError

    def embed(self, s: np.ndarray, g: np.ndarray, batch_size: int = PAIR_BATCH, device: str = "cpu") -> np.ndarray:
        """[N, d] float32 of ``s`` and ``g`` ([N, obs_dim] each, or images [N, 64, 64, 3]), in batches of
        ``batch_size`` (:data:`IMAGE_BATCH` at most for images), each converted and checked on its own."""
        batch_size = min(batch_size, self.batch_size(batch_size))
        out = None
        for a in range(0, len(s), batch_size):
            b = min(a + batch_size, len(s))
            z = check_output(self.forward(self.as_batch(s[a:b]), self.as_batch(g[a:b]), device), b - a, self)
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
        step = self.batch_size(SEGMENT_BATCH)
        t0 = time.perf_counter()
        out = None
        with tqdm(total=len(starts), desc=f"embed {self.name}", unit="seg", unit_scale=True, disable=not progress,
                  dynamic_ncols=True) as bar:
            for a in range(0, len(starts), step):
                b = min(a + step, len(starts))
                z = check_output(self.forward(self.as_batch(obs[starts[a:b]]), self.as_batch(obs[goals[a:b]]),
                                              device), b - a, self)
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
