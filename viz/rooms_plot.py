"""The picture of ``probe rooms``: held-out success per arm against the floors, and success per room.

Left panel: per arm, the held-out success (mean over seeds, 95 % t interval as an error bar, every
seed as a dot) beside the oracle-subgoal success of its low-level actor; the floors (greedy, the
best constant action, random) as horizontal lines, so that a bar at a line is a trivial policy's
score. Right panel: the mean success of every arm in every room (training rooms marked), the
question the paper asks ("does it solve the held-out rooms?") read off one row.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from viz.outputs import write_figure

FLOOR_STYLES = {"greedy": ("tab:red", "-"), "random": ("grey", ":")}  # any other floor: the best constant one


def _floor_lines(floors: dict) -> list[tuple[str, float, str, str]]:
    """(label, mean, colour, style) of greedy, the best constant action and random."""
    lines = []
    for name, (colour, style) in FLOOR_STYLES.items():
        if name in floors and floors[name]["mean"] is not None:
            lines.append((f"floor: {name}", floors[name]["mean"], colour, style))
    constants = {k: v["mean"] for k, v in floors.items() if k.startswith("constant") and v["mean"] is not None}
    if constants:
        best = max(constants, key=constants.get)
        lines.append((f"floor: best {best}", constants[best], "tab:orange", "--"))
    return lines


def per_room_means(per_seed: dict, arms: list[str]) -> tuple[list[int], np.ndarray]:
    """(room ids, arms × rooms array of the mean success over seeds) from the per-seed records."""
    rooms = sorted({r["room"] for rec in per_seed.values() for a in arms if a in rec["arms"]
                    for r in rec["arms"][a]["rooms"]})
    grid = np.full((len(arms), len(rooms)), np.nan)
    for i, arm in enumerate(arms):
        rows = [{r["room"]: r["success"] for r in rec["arms"][arm]["rooms"]} for rec in per_seed.values()
                if arm in rec["arms"]]
        for j, room in enumerate(rooms):
            vals = [row[room] for row in rows if room in row]
            if vals:
                grid[i, j] = float(np.mean(vals))
    return rooms, grid


def write_rooms_figure(path: str | Path, summary: dict, per_seed: dict, train_rooms: list[int],
                       title: str = "") -> dict:
    """Write the two-panel PNG of a ``probe rooms`` summary atomically; returns {"path"}."""
    # matplotlib (~0.3 s) only when the figure is drawn: the report and study modules import this one at start
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arms = list(summary["arms"])
    rooms, grid = per_room_means(per_seed, arms)
    fig, (ax, ax_rooms) = plt.subplots(1, 2, figsize=(11, 0.9 + max(3.2, 0.55 * len(arms) + 1.6)), dpi=100,
                                       gridspec_kw={"width_ratios": [1.15, 1]})
    x = np.arange(len(arms))
    for offset, measure, label, colour in ((-0.18, "held_out_success", "held-out success (full agent)", "tab:blue"),
                                           (0.18, "oracle_held_out_success", "oracle subgoals (low level alone)",
                                            "tab:green")):
        means = np.array([summary["arms"][a][measure]["mean"] for a in arms], dtype=float)
        lo = np.array([(summary["arms"][a][measure]["ci95"] or [m, m])[0] for a, m in zip(arms, means)], dtype=float)
        hi = np.array([(summary["arms"][a][measure]["ci95"] or [m, m])[1] for a, m in zip(arms, means)], dtype=float)
        ax.bar(x + offset, means, width=0.34, color=colour, alpha=0.55, label=label)
        ax.errorbar(x + offset, means, yerr=[means - lo, hi - means], fmt="none", ecolor="black", capsize=3, lw=1)
        for i, a in enumerate(arms):
            vals = list(summary["arms"][a][measure]["per_seed"].values())
            jitter = np.linspace(-0.08, 0.08, len(vals)) if len(vals) > 1 else [0.0]
            ax.scatter(i + offset + np.asarray(jitter), vals, s=9, color="black", zorder=3)
    for label, value, colour, style in _floor_lines(summary["floors"]):
        ax.axhline(value, color=colour, ls=style, lw=1.2, label=f"{label} ({value:.2f})")
    ax.set_xticks(x, arms, rotation=15, fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (mean over held-out rooms and tasks)")
    n = max(summary["arms"][a]["held_out_success"]["n"] for a in arms)
    ax.set_title(f"held-out rooms: mean over {n} seed(s), bars 95 % t interval, dots seeds", fontsize=9)
    ax.legend(fontsize=7, loc="best")

    image = ax_rooms.imshow(grid, vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            if np.isfinite(grid[i, j]):
                ax_rooms.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=8,
                              color="white" if grid[i, j] < 0.6 else "black")
    ax_rooms.set_xticks(range(len(rooms)), [f"{r}{' (train)' if r in train_rooms else ''}" for r in rooms],
                        fontsize=7, rotation=30 if len(rooms) > 8 else 0)
    ax_rooms.set_yticks(range(len(arms)), arms, fontsize=8)
    ax_rooms.set_xlabel("room")
    ax_rooms.set_title("success per room (mean over seeds)", fontsize=9)
    fig.colorbar(image, ax=ax_rooms, fraction=0.04)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return write_figure(fig, path)
