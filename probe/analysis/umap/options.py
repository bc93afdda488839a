"""What ``probe umap`` computes, as one object: :class:`UmapOptions` (the command's options and defaults)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from probe.core.errors import ProbeError


@dataclasses.dataclass(frozen=True)
class UmapOptions:
    """The options of :func:`probe.analysis.umap.run.run_umap` (and of ``probe inputs umap``); ranges checked when
    built, each as a one-line ProbeError."""

    env: str = "pointmaze"  #: env short name or OGBench dataset name (a maze with positions: x, y in obs or qpos)
    dataset: str | Path | None = None  #: an OGBench-format .npz instead of the resolved dataset
    out: str | Path = "runs"  #: runs directory the trained methods are found in
    methods: tuple[str, ...] | list[str] | None = None  #: methods to embed (None: trained four, others found, random)
    probe: str | None = None  #: probe set(s): dataset, fixed or both (None: both; the dataset probe on a visual maze)
    per_direction: int = 500  #: probe pairs per cardinal direction (at least 2)
    seed: int = 0  #: seed of the probe sampling and the first UMAP/k-means seed
    run_seed: int | None = None  #: one training seed of the runs (None: every seed found, or run_seeds)
    run_seeds: tuple[int, ...] | list[int] | None = None  #: training seeds to aggregate over (None: every seed found)
    umap_seeds: int = 1  #: UMAP/k-means seeds per embedding, seed onwards (at least 1)
    reference: str | None = None  #: the method the paired differences start from (None: carl, else the first trained)
    k: int | None = None  #: probe horizon (None: the runs' k, which must agree)
    dest: str | Path | None = None  #: output directory (None: <out>/<dataset>/umap)
    encoders: tuple | list | None = None  #: external encoders (EncoderSpec of --encoder NAME=PATH), probed as methods
    projector: str | Path | None = None  #: a directory for the drawn cell's embeddings in TensorBoard projector format

    def __post_init__(self) -> None:
        if self.probe not in (None, "dataset", "fixed", "both"):
            raise ProbeError(f"--probe must be dataset, fixed or both, got {self.probe!r}")
        if self.per_direction < 2:
            raise ProbeError(f"--per-direction must be at least 2, got {self.per_direction}")
        if self.umap_seeds < 1:
            raise ProbeError(f"--umap-seeds must be at least 1, got {self.umap_seeds}")
        if self.run_seed is not None and self.run_seeds:
            raise ProbeError("give --run-seed or --run-seeds, not both")

    @property
    def seeds(self) -> list[int] | None:
        """The training seeds asked for (None: every seed found)."""
        return [self.run_seed] if self.run_seed is not None else (list(self.run_seeds) if self.run_seeds else None)
