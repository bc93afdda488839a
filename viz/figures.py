"""Matplotlib figures of the workbench (no display needed: the Agg backend)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from probe.core import io as pio

SHORT = {"kmeans_ari": "ARI", "hdbscan_ari": "HDB ARI", "silhouette_embedding": "sil emb", "silhouette_umap": "umap",
         "knn_accuracy": "kNN", "far_agreement": "far"}  # also the column order of the recording's metrics table
PANEL_METRICS = (("kmeans_ari", "hdbscan_ari"), ("silhouette_embedding", "silhouette_umap"))  # two title lines


def fixed(value: float, digits: int = 2) -> str:
    """``value`` to ``digits`` decimals, a negative that rounds to zero printed as ``0.00``, not ``-0.00``."""
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0 else text


def metric_text(key: str, value, primary: str | None = None, saturated: float | None = None) -> str:
    """``sil emb* 0.41`` / ``kNN 1.00 (sat)``: a metric's short name, ``*`` when it is the
    primary one, its value, and ``(sat)`` at or above the ``saturated`` threshold."""
    missing = value is None or (isinstance(value, float) and np.isnan(value))
    sat = not missing and saturated is not None and value >= saturated
    return (f"{SHORT.get(key, key)}{'*' if key == primary else ''} {'-' if missing else fixed(value)}"
            + (" (sat)" if sat else ""))


def panel_title(method: str, probe: str, metrics: dict | None, primary: str | None = None,
                saturated: float | None = None) -> str:
    """``method · probe`` and, when given, the :data:`PANEL_METRICS` on two lines (:func:`metric_text`).

    kNN accuracy and far agreement are not drawn: they saturate for every encoder (metrics.json keeps them)."""
    if not metrics:
        return f"{method} · {probe}"
    txt = lambda key: metric_text(key, metrics.get(key), primary, saturated)  # noqa: E731
    return "\n".join([f"{method} · {probe}"] + ["  ".join(txt(k) for k in line) for line in PANEL_METRICS])


def umap_figure(panels: dict, methods: list[str], probes: list[str], path: str | Path,
                directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...], suptitle: str = "",
                caption: str = "", primary: str | None = None, saturated: float | None = None) -> int:
    """Write a grid of UMAP scatter plots: a row per probe, a column per method.

    ``panels[(probe, method)]`` holds ``xy`` (n, 2), ``labels`` (n,) direction ids and
    ``metrics`` (shown in the panel title, ``primary`` starred, values at or above
    ``saturated`` marked). Points are coloured by direction with a shared legend;
    ``caption`` is wrapped under it. Written atomically (:func:`probe.core.io.atomic_file`: a ``path`` that is a
    symlink, a FIFO or a directory is a ProbeError, and left as it is). Returns the number of panels drawn.
    """
    # matplotlib (~0.3 s) only when a figure is drawn: rerun_umap imports this module for its names
    from matplotlib.figure import Figure  # no pyplot: works under any backend, or none
    from matplotlib.lines import Line2D

    rows, cols = len(probes), len(methods)
    # The layout in inches, so that a long caption or a short row of panels never squeezes the panels.
    width = max(3.2 * cols, 8.0)
    wrapped = "\n".join(textwrap.fill(part, width=int(17 * width)) for part in caption.split("\n")) if caption else ""
    caption_h = 0.13 * (wrapped.count("\n") + 1) + 0.05 if wrapped else 0.0
    title = textwrap.fill(suptitle, width=int(12 * width)) if suptitle else ""  # about 12 characters an inch at 10 pt
    legend_h, title_h = 0.55, (0.1 + 0.2 * (title.count("\n") + 1) if title else 0.1)
    height = 3.5 * rows + caption_h + legend_h + title_h
    fig = Figure(figsize=(width, height))
    axes = fig.subplots(rows, cols, squeeze=False)
    rgb = np.asarray(colors, dtype=np.float64) / 255.0
    drawn = 0
    for r, probe in enumerate(probes):
        for c, method in enumerate(methods):
            ax = axes[r][c]
            panel = panels.get((probe, method))
            ax.set_xticks([])
            ax.set_yticks([])
            if panel is None:
                ax.set_title(f"{method} · {probe}\n(missing)", fontsize=8)
                ax.axis("off")
                continue
            xy, labels = np.asarray(panel["xy"]), np.asarray(panel["labels"])
            order = np.random.default_rng(0).permutation(len(xy))  # no colour drawn last on top of all
            ax.scatter(xy[order, 0], xy[order, 1], c=rgb[labels[order]], s=3, linewidths=0, alpha=0.8)
            ax.set_title(panel_title(method, probe, panel.get("metrics"), primary, saturated), fontsize=8)
            drawn += 1
    handles = [Line2D([], [], marker="o", linestyle="", color=rgb[i], label=d) for i, d in enumerate(directions)]
    fig.legend(handles=handles, loc="lower center", ncol=len(directions), frameon=False, title="direction of motion",
               bbox_to_anchor=(0.5, caption_h / height))
    if wrapped:
        fig.text(0.5, 0.02 / height, wrapped, ha="center", va="bottom", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10, y=1 - 0.05 / height, va="top")
    fig.tight_layout(rect=(0, (caption_h + legend_h) / height, 1, 1))  # tight_layout makes room for the suptitle
    with pio.atomic_file(path) as f:  # savefig into the open temp file: nothing opens a name of the folder
        fig.savefig(f, dpi=110, format="png")
    return drawn
