"""How a job runs, apart from what it computes: the device, torch.compile, progress bars and their row.

One :class:`Runtime` travels from a command to the library function it calls and down to the loop that
trains or embeds, instead of four arguments threaded through every layer. None of its fields changes a
result: a run resumed under another Runtime continues bit-identically on the same device and thread count.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Runtime:
    """Where and how a job runs (never what it computes)."""

    device: str = "cpu"  #: torch device of the models and batches: "cpu", "cuda" or "cuda:N" (resolved already)
    compile: bool = False  #: run the training loss through torch.compile (speed only; not an identity key)
    progress: bool = True  #: show tqdm bars (a plain line per validation when stderr is not a terminal)
    position: int | None = None  #: the bar's row when several jobs share one terminal (None: the next free row)

    def at(self, position: int | None) -> Runtime:
        """This runtime with its progress bar on row ``position``."""
        return dataclasses.replace(self, position=position)

    def quiet(self) -> Runtime:
        """This runtime without progress bars."""
        return dataclasses.replace(self, progress=False)


DEFAULT_RUNTIME = Runtime()  # the library's default: the CPU, no compile, progress bars
