"""Figures of ``probe report``: learning curves with confidence bands and the paired differences."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

from probe.core import io as pio


def learning_curves(rep: dict, path: str | Path, title: str = "") -> Path:
    """Two panels: each arm's mean over seeds with its 95 % t band per evaluation step (left), and the
    paired difference A − B per seed at the final step with its paired t and bootstrap intervals (right).

    Every text is drawn as written: the arm names and the title come from a sweep spec, and matplotlib's mathtext
    would parse a name holding ``$`` (``a$\\undefinedcmd{$`` fails to render), so math parsing and TeX are off."""
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False, "text.usetex": False}):
        return _learning_curves(rep, path, title)


def _learning_curves(rep: dict, path: str | Path, title: str) -> Path:
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    left, right = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    steps = np.array(rep["steps"], dtype=float)
    for arm in rep["arms"]:
        stats = [rep["summary"][arm][str(int(s))] for s in steps]
        mean = np.array([np.nan if s["mean"] is None else s["mean"] for s in stats])
        lo = np.array([np.nan if s["ci"][0] is None else s["ci"][0] for s in stats])
        hi = np.array([np.nan if s["ci"][1] is None else s["ci"][1] for s in stats])
        n = max(s["n"] for s in stats)
        (line,) = left.plot(steps, mean, marker="o", label=f"{arm} (n={n})")
        left.fill_between(steps, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
        if arm in rep.get("paper", {}):
            left.axhline(rep["paper"][arm][0], color=line.get_color(), linestyle=":", linewidth=1)
    left.set_xlabel("training step")
    left.set_ylabel("success (%)")
    left.set_title("mean over seeds; band: 95 % Student t interval\ndotted: the paper's mean at 1M steps", fontsize=9)
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    diff = rep.get("difference")
    if diff and diff["n"]:
        d = np.array(diff["differences"])
        right.scatter(np.zeros_like(d) + np.linspace(-0.15, 0.15, len(d)), d, color="k", s=14, label="seeds")
        for x, key, name in ((0.45, "t_ci", "paired t"), (0.75, "bootstrap_ci", "bootstrap")):
            if diff[key][0] is not None:
                right.errorbar([x], [diff["mean"]], yerr=[[diff["mean"] - diff[key][0]], [diff[key][1] - diff["mean"]]],
                               fmt="o", capsize=5, label=f"{name} 95 % CI")
        right.axhline(0, color="grey", linewidth=1)
        if diff.get("paper_effect") is not None:
            right.axhline(diff["paper_effect"], color="tab:red", linestyle="--", linewidth=1, label="paper's effect")
        right.set_xlim(-0.5, 1.1)
        right.set_xticks([])
        right.set_ylabel(f"{diff['a']} − {diff['b']} (points)")
        right.set_title(f"paired difference at step {diff['step']}\n" + "\n".join(textwrap.wrap(diff["verdict"], 48)),
                        fontsize=8)
        right.legend(fontsize=7)
    else:
        right.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    with pio.atomic_file(path) as f:
        fig.savefig(f, dpi=110, format="png")
    return path
