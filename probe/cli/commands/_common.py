"""Options and output helpers shared by sub-commands.

The range-checked argparse types (every numeric, seed and output-directory option) live in
:mod:`probe.cli.option_types`; they are re-exported here for the commands.
"""

from __future__ import annotations

import argparse

from probe.cli.option_types import (  # noqa: F401  (the commands import these from here)
    MAX_COUNT,
    MAX_SEED,
    OneLineParser,
    bin_size,
    capped,
    device,
    int_at_least,
    int_list,
    nonneg_float,
    nonneg_int,
    port,
    positive_float,
    positive_int,
    seed,
    seed_list,
    writable_dir,
)
from probe.core.errors import ProbeError

RUN_SECONDS_LEGEND = ("wall_s: the run's training time over all its sessions (its training steps); this_run_s: this "
                      "command's time for it, with loading, model set-up, validation and checkpoints (so larger "
                      "than wall_s on a first run, smaller on a resumed one; with --vectorize, all seeds together)")


def add_data_options(p: argparse.ArgumentParser, default_env: str = "pointmaze") -> None:
    """``--env`` and ``--dataset``."""
    p.add_argument("--env", default=default_env,
                   help="env short name (pointmaze, antmaze, humanoidmaze) or an OGBench dataset name")
    p.add_argument("--dataset", default=None, metavar="PATH",
                   help="an OGBench-format .npz to use instead of the resolved one (its -val.npz beside it)")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--out``, ``--device``, ``--no-progress``."""
    p.add_argument("--out", default="runs", metavar="DIR", type=writable_dir, help="runs directory")
    p.add_argument("--device", default="auto", type=device, metavar="{auto,cpu,cuda}",
                   help="torch device: auto is cuda when CUDA is present, else cpu")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def parse_list(text: str, what: str) -> list[str]:
    """Comma-separated list, whitespace stripped, empty items dropped."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise ProbeError(f"empty {what} list")
    return items


def print_table(rows: list[dict], columns: list[str], legend: str | None = None) -> None:
    """A plain fixed-width table on stdout, then its one-line ``legend`` (what each column holds, in its units).

    Floats print with 4 decimals, None as ``-``. Every command's table passes a legend (tests/test_cli_tables.py);
    None (no legend line) is for the studies' readers, whose tables their own text explains.
    """
    fmt = lambda v: f"{v:.4f}" if isinstance(v, float) else ("-" if v is None else str(v))  # noqa: E731
    cells = [[fmt(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) if cells else len(c) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))
    if legend is not None:
        print(f"columns: {legend}")
