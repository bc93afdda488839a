"""Source 2: the random encoder, φ at its seeded initialisation with a trained run's architecture.

Its segment embeddings are cached like a run's (:func:`probe.analysis.embed.random_embeddings`,
keyed by the sha256 of its parameters) in ``cache_dir``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.analysis.encoders.base import check_output
from probe.analysis.encoders.run_dir import ModelEncoder


class RandomEncoder(ModelEncoder):
    """The paper's random baseline: ``cfg`` (:func:`probe.analysis.embed.random_config`), widths, ``seed``;
    ``cache_dir``: where its segment embeddings are cached (probe neighbours)."""

    kind = "random"

    def __init__(self, cfg: dict, obs_dim: int, action_dim: int, seed: int = 0, cache_dir: str | Path | None = None):
        # torch and the models (~0.7 s) only once the encoder is built: the encoder kinds import without them
        from probe.training.runs import random_encoder

        model, full = random_encoder(cfg, obs_dim, action_dim, seed)
        super().__init__("random", model, full, {"kind": "random", "path": None, "sha256": None})
        self.family_cfg, self.seed = dict(cfg), int(seed)
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None

    def embed_segments(self, segments, progress: bool = True, device: str = "cpu") -> tuple[np.ndarray, dict, object]:
        """Every segment at the inputs' k, cached in ``cache_dir`` (:func:`probe.analysis.embed.random_embeddings`)."""
        # torch and the models (~0.7 s) only once the encoder is built: the encoder kinds import without them
        from probe.analysis import embed

        emb, info, index = embed.random_embeddings(self.cache_dir, self.family_cfg, segments.data, segments.index.k,
                                                   segments.dataset_sha256, seed=self.seed, progress=progress,
                                                   device=device)
        return check_output(emb, len(index), self), info, index
