"""precision@k curves of ``probe neighbours`` (one line per method and label, the label's base
rate dashed), written as a small PNG."""

from __future__ import annotations

from pathlib import Path

from viz.outputs import write_figure


def write_precision_plot(path: str | Path, curves: dict[str, list[float | None]], base_rates: dict[str, float],
                         title: str = "") -> dict:
    """``curves``: ``"<method> <label>"`` -> precision@k for k = 1..top (None where undefined).
    Writes the PNG atomically; returns {"path"}."""
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=100)
    labels = set()
    for name, values in curves.items():
        ks = [k + 1 for k, v in enumerate(values) if v is not None]
        ax.plot(ks, [v for v in values if v is not None], marker=".", ms=3, label=name)
        labels.add(name.split(" ", 1)[1])
    for lab in sorted(labels):
        ax.axhline(base_rates[lab], ls="--", lw=1, color="grey")
        ax.annotate(f"base rate {lab}", (1, base_rates[lab]), fontsize=7, color="grey", va="bottom")
    ax.set_xlabel("k (neighbours of rank <= k, leaked ones excluded)")
    ax.set_ylabel("precision@k (mean over references)")
    ax.set_ylim(0, 1)
    ax.set_title(title, fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return write_figure(fig, path)
