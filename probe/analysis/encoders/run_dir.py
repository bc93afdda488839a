"""Source 1: a probe run directory (train-ablations' encoders, probe train's agents: their φ).

:class:`RunEncoder` wraps :func:`probe.training.runs.load_method`; its segment embeddings are
the run's cached ones (:func:`probe.analysis.embed.run_embeddings`, keyed by the checkpoint).
:class:`ModelEncoder` is the shared part of every encoder that is one of probe's own torch models.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.analysis.encoders.base import PAIR_BATCH, Encoder, check_output
from probe.config import schema


class ModelEncoder(Encoder):
    """An encoder that is a probe model with ``embed(s, g)`` (a :class:`models.Method` or an agent's φ); an image
    encoder when its config has a 3-D ``obs_shape`` (a visual run: frames [64, 64, 3])."""

    def __init__(self, name: str, model, config: dict, provenance: dict):
        image = len(config.get("obs_shape") or ()) == 3
        super().__init__(name, None if image else config.get("obs_dim"), config.get("rep_dim"), provenance, config)
        self.model, self.image = model, image

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """One batch through the model (:func:`probe.analysis.embed.embed_pairs`)."""
        # torch and the models (~0.7 s) only once the encoder is loaded: the encoder kinds import without them
        from probe.analysis.embed import embed_pairs

        return embed_pairs(self.model, s, g, max(len(s), 1), device=device)

    def embed(self, s: np.ndarray, g: np.ndarray, batch_size: int = PAIR_BATCH, device: str = "cpu") -> np.ndarray:
        """[N, d] float32, batched exactly as probe has always embedded its own models."""
        # torch and the models (~0.7 s) only once the encoder is loaded: the encoder kinds import without them
        from probe.analysis.embed import embed_pairs

        batch_size = min(batch_size, self.batch_size(batch_size))  # images: IMAGE_BATCH pairs at a time
        return check_output(embed_pairs(self.model, s, g, batch_size, device=device), len(s), self)


class RunEncoder(ModelEncoder):
    """φ of a trained run (``<out>/<dataset>/<method>/seed<S>``), named by its method (or agent)."""

    kind = "run"

    def __init__(self, run_dir: str | Path, name: str | None = None):
        # torch and the models (~0.7 s) only once the encoder is loaded: the encoder kinds import without them
        from probe.training.runs import load_method

        self.run_dir = Path(run_dir)
        model, cfg = load_method(self.run_dir)
        name = name or schema.run_name(cfg)
        super().__init__(name, model, cfg, {"kind": "run", "path": str(self.run_dir / "checkpoint.pt"),
                                            "sha256": None})

    def embed_segments(self, segments, progress: bool = True, device: str = "cpu") -> tuple[np.ndarray, dict, object]:
        """The run's own k, its cached embeddings (:func:`probe.analysis.embed.run_embeddings`)."""
        # torch and the models (~0.7 s) only once the encoder is loaded: the encoder kinds import without them
        from probe.analysis import embed

        emb, info, index = embed.run_embeddings(self.run_dir, segments.data, segments.dataset_sha256,
                                                progress=progress, device=device)
        return check_output(emb, len(index), self), info, index
