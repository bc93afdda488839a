"""Output directories that hold only what the latest run wrote."""

from __future__ import annotations

from pathlib import Path

from probe.core import io as pio


def prune_outputs(directory: str | Path, known: list[str], kept: list[str]) -> list[Path]:
    """Remove the files named in ``known`` (a command's possible outputs) that the run which
    just finished did not write (``kept``): an earlier run's mp4 beside a ``--no-video`` json,
    for instance. Files of other names are never touched. Returns the removed paths."""
    directory = Path(directory)
    removed = []
    for name in known:
        path = directory / name
        if name not in kept and path.is_file():
            path.unlink()
            removed.append(path)
    return removed


def write_figure(fig, path: str | Path, dpi: float | None = None) -> dict:
    """Save the matplotlib figure ``fig`` as a PNG at ``path`` through the one atomic writer
    (:func:`probe.core.io.atomic_file`: savefig into its open temp file, then a rename), and close it whatever
    happens. Returns ``{"path": ...}``."""
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    import matplotlib.pyplot as plt

    try:
        with pio.atomic_file(path) as f:
            fig.savefig(f, format="png", **({"dpi": dpi} if dpi else {}))
    finally:
        plt.close(fig)
    return {"path": str(path)}
