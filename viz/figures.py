"""Matplotlib figures of the workbench (no display needed: the Agg backend)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


SHORT = {"silhouette_embedding": "sil emb", "silhouette_umap": "umap", "knn_accuracy": "kNN", "far_agreement": "far"}


def metric_text(key: str, value, primary: str | None = None, saturated: float | None = None) -> str:
    """``sil emb* 0.41`` / ``kNN 1.00 (sat)``: a metric's short name, ``*`` when it is the
    primary one, its value, and ``(sat)`` at or above the ``saturated`` threshold."""
    missing = value is None or (isinstance(value, float) and np.isnan(value))
    sat = not missing and saturated is not None and value >= saturated
    return (f"{SHORT.get(key, key)}{'*' if key == primary else ''} {'-' if missing else f'{value:.2f}'}"
            + (" (sat)" if sat else ""))


def panel_title(method: str, probe: str, metrics: dict | None, primary: str | None = None,
                saturated: float | None = None) -> str:
    """``method · probe`` and, when given, its metrics on two lines (:func:`metric_text`)."""
    if not metrics:
        return f"{method} · {probe}"
    txt = lambda key: metric_text(key, metrics.get(key), primary, saturated)  # noqa: E731
    return (f"{method} · {probe}\n{txt('silhouette_embedding')}  {txt('silhouette_umap')}\n"
            f"{txt('knn_accuracy')}  {txt('far_agreement')}")


def umap_figure(panels: dict, methods: list[str], probes: list[str], path: str | Path,
                directions: tuple[str, ...], colors: tuple[tuple[int, int, int], ...], suptitle: str = "",
                caption: str = "", primary: str | None = None, saturated: float | None = None) -> int:
    """Write a grid of UMAP scatter plots: a row per probe, a column per method.

    ``panels[(probe, method)]`` holds ``xy`` (n, 2), ``labels`` (n,) direction ids and
    ``metrics`` (shown in the panel title, ``primary`` starred, values at or above
    ``saturated`` marked). Points are coloured by direction with a shared legend;
    ``caption`` is wrapped under it. Returns the number of panels drawn.
    """
    import textwrap

    from matplotlib.figure import Figure  # no pyplot: works under any backend, or none
    from matplotlib.lines import Line2D

    rows, cols = len(probes), len(methods)
    fig = Figure(figsize=(3.2 * cols, 3.5 * rows))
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
    wrapped = textwrap.fill(caption, width=int(28 * cols)) if caption else ""
    n_lines = wrapped.count("\n") + 1 if wrapped else 0
    bottom = (0.06 + 0.03 * n_lines) / max(rows, 1) * 1.4
    fig.legend(handles=handles, loc="lower center", ncol=len(directions), frameon=False, title="direction of motion",
               bbox_to_anchor=(0.5, bottom - 0.07 / max(rows, 1) * 1.4))
    if wrapped:
        fig.text(0.5, 0.005, wrapped, ha="center", va="bottom", fontsize=7)
    if suptitle:
        fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout(rect=(0, bottom, 1, 0.95 if suptitle else 1))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(path)
    return drawn
