"""The performance-profile figure of ``probe report`` (rliable's score distribution): per arm, the fraction of its
seeds × tasks whose success is above τ, with the pointwise stratified-bootstrap band."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.core import io as pio


def performance_profile(rep: dict, path: str | Path, title: str = "") -> Path:
    """Draw ``rep["aggregates"]["profile"]`` (one step curve and band per arm, its IQM in the legend) into the PNG
    ``path``, written atomically. Every text is drawn as written: arm names come from a sweep spec, and
    matplotlib's mathtext would parse a name holding ``$``, so math parsing and TeX are off."""
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False, "text.usetex": False}):
        return _performance_profile(rep, Path(path), title)


def _performance_profile(rep: dict, path: Path, title: str) -> Path:
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    from matplotlib.figure import Figure

    agg = rep["aggregates"]
    pct = int(100 * agg["confidence"])
    fig = Figure(figsize=(6.4, 4.4))
    ax = fig.subplots()
    for arm, prof in agg["profile"].items():
        tau = np.array(prof["tau"])
        iqm = agg["iqm"].get(arm)
        label = arm if iqm is None else (f"{arm}: IQM {iqm['iqm']:.1f} [{iqm['ci'][0]:.1f}, {iqm['ci'][1]:.1f}], "
                                         f"{iqm['runs']} seeds × {iqm['tasks']} tasks")
        (line,) = ax.step(tau, prof["fraction"], where="post", label=label)
        ax.fill_between(tau, prof["ci_low"], prof["ci_high"], step="post", color=line.get_color(), alpha=0.2,
                        linewidth=0)
    ax.set_xlabel("τ: success threshold (%)")
    ax.set_ylabel("fraction of seeds × tasks with success > τ")
    ax.set_xlim(0, 100)
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(f"performance profile at step {agg['step']}; band: pointwise {pct} % stratified bootstrap "
                 f"({agg['profile_resamples']:,} resamples)", fontsize=8)
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    pio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    return path
