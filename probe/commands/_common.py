"""Options and output helpers shared by sub-commands.

Every numeric option of every command is checked here, once, by an argparse ``type``
with a range (:func:`positive_int`, :func:`nonneg_int`, :func:`seed`, :func:`seed_list`,
:func:`positive_float`, :func:`nonneg_float`, :func:`int_at_least`, :func:`bin_size`, ``port``):
a bad value exits 2 with one line before any work starts. Output directories are checked
for writability the same way (:func:`writable_dir`).
"""

from __future__ import annotations

import argparse
import math

MAX_SEED = 2**31 - 1  # seeds reach numpy, torch and the envs (val batches draw with seed + 10,000)
MAX_COUNT = 10**12  # a step, batch or episode count beyond this is a typo


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit 2), like ProbeError's."""

    def error(self, message: str):
        """Print ``<prog>: error: <message>`` as one line and exit 2 (no usage block)."""
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def _number(text: str, kind):
    what = "an integer" if kind is int else "a number"
    try:
        value = kind(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if kind is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def int_at_least(minimum: int, maximum: int = MAX_COUNT):
    """An argparse type: an integer in [minimum, maximum]."""
    def parse(text: str) -> int:
        value = _number(text, int)
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"expected an integer in [{minimum}, {maximum}], got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)
seed = int_at_least(0, MAX_SEED)
port = int_at_least(1, 65535)


def seed_list(text: str) -> list[int]:
    """An argparse type: comma-separated seeds, each in [0, MAX_SEED]."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated seeds, got {text!r}")
    return [seed(x) for x in items]


def int_list(text: str) -> list[int]:
    """An argparse type: comma-separated non-negative integers (task ids)."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    return [nonneg_int(x) for x in items]


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    value = _number(text, float)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {value}")
    return value


def nonneg_float(text: str) -> float:
    """An argparse type: a finite number >= 0."""
    value = _number(text, float)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {value}")
    return value


def bin_size(text: str) -> str:
    """An argparse type for ``--bin``: ``auto`` or a positive integer (kept as text)."""
    if text.strip() == "auto":
        return "auto"
    return str(positive_int(text))


def writable_dir(text: str) -> str:
    """An argparse type for output directories: one that is, or can be made, writable."""
    from probe.errors import ProbeError
    from probe.io import check_writable_dir

    try:
        check_writable_dir(text, "directory")
    except ProbeError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_data_options(p: argparse.ArgumentParser, default_env: str = "pointmaze") -> None:
    """``--env`` and ``--dataset``."""
    p.add_argument("--env", default=default_env,
                   help="env short name (pointmaze, antmaze, humanoidmaze) or an OGBench dataset name")
    p.add_argument("--dataset", default=None, metavar="PATH",
                   help="an OGBench-format .npz to use instead of the resolved one (its -val.npz beside it)")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--out``, ``--device``, ``--no-progress``."""
    p.add_argument("--out", default="runs", metavar="DIR", type=writable_dir, help="runs directory")
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"], help="torch device")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def parse_list(text: str, what: str) -> list[str]:
    """Comma-separated list, whitespace stripped, empty items dropped."""
    items = [x.strip() for x in text.split(",") if x.strip()]
    if not items:
        from probe.errors import ProbeError

        raise ProbeError(f"empty {what} list")
    return items


def print_table(rows: list[dict], columns: list[str]) -> None:
    """A plain fixed-width table on stdout."""
    fmt = lambda v: f"{v:.4f}" if isinstance(v, float) else ("-" if v is None else str(v))  # noqa: E731
    cells = [[fmt(r.get(c)) for c in columns] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) if cells else len(c) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    print("  ".join("-" * w for w in widths))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths)))
