"""What ``probe neighbours`` computes, as one object: :class:`NeighbourOptions` (the command's options and
defaults)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from probe.analysis.neighbours import search as searching
from probe.analysis.neighbours.replay import parse_reference
from probe.analysis.neighbours.search import DEFAULT_BIN, DEFAULT_REFERENCES
from probe.config.limits import in_range
from probe.core.errors import ProbeError


@dataclasses.dataclass(frozen=True)
class NeighbourOptions:
    """The options of :func:`probe.analysis.neighbours.find.find_neighbours`; checked when built (each problem a
    one-line ProbeError), before any dataset is read."""

    reference: str  #: a behaviour name (the segment that fits it best) or index:T (the segment starting at T)
    env: str = "humanoidmaze"  #: env short name or OGBench dataset name (humanoid qpos)
    dataset: str | Path | None = None  #: an OGBench-format .npz instead of the resolved dataset
    methods: tuple[str, ...] | list[str] = ("carl", "random")  #: trained runs, random and oracle, in this order
    top: int = 30  #: neighbours kept across bins (at least 1)
    bin_option: int | str = DEFAULT_BIN  #: segments per bin: an integer of at least 1, or auto
    references: int | None = DEFAULT_REFERENCES  #: references of each label, up to this many bins (None: all)
    seed: int = 0  #: seed of the trained runs to use, and of the random encoder
    out: str | Path = "runs"  #: runs directory (the random encoder's embeddings are cached under it)
    video: bool = True  #: also write the mp4 and its middle frame
    full_windows_only: bool = False  #: match only segments whose k-step window ends inside its trajectory
    fps: float | None = None  #: mp4 frame rate (None: real time, one frame per dataset step)
    dest: str | Path | None = None  #: output directory (None: <out>/<dataset>/neighbours/<reference>[-seed<S>])
    runs: dict[str, str | Path] | None = None  #: {method: run directory} of the trained methods (None: under out)
    encoders: tuple | list | None = None  #: external encoders (EncoderSpec of --encoder NAME=PATH, or an Encoder)
    projector: str | Path | None = None  #: a directory for every method's embeddings in TensorBoard projector format
    state_runs: dict[str, str | Path] | None = None  #: {visual method or encoder: a run trained on the state twin}
    state_dataset: str | Path | None = None  #: the state runs' dataset (None: the visual dataset's state twin)

    def __post_init__(self) -> None:
        if self.fps is not None:
            in_range("fps", self.fps, "--fps")
        known = searching.known_methods()
        unknown = [m for m in self.methods if m not in known]
        if unknown:
            raise ProbeError(f"unknown method {unknown[0]!r}: choose from {', '.join(known)}")
        if len(set(self.methods)) != len(self.methods):
            raise ProbeError(f"--methods lists a method twice: {','.join(self.methods)}")
        if self.top < 1:
            raise ProbeError(f"--top must be at least 1, got {self.top}")
        if self.references is not None and self.references < 1:
            raise ProbeError(f"--references must be at least 1 or all, got {self.references}")
        if self.bin_option != "auto":
            try:
                bin_size = int(self.bin_option)
            except ValueError:
                raise ProbeError(f"--bin must be an integer or auto, got {self.bin_option!r}") from None
            if bin_size < 1:
                raise ProbeError(f"--bin must be at least 1, got {bin_size}")
        parse_reference(self.reference)
        if self.state_dataset is not None and not self.state_runs:
            raise ProbeError("--state-dataset names the dataset of --state-run's runs: give --state-run too")
