"""R1's reading of a rooms summary by its rule (``rule.py``): the table ``probe rooms`` prints, then one
verdict line per pair.

    .venv/bin/python studies/r1-rooms/read.py [rooms-summary.json]    (default: the committed rooms-summary-both.json)
"""

from __future__ import annotations

import io
import json
import runpy
import sys
from contextlib import redirect_stdout
from pathlib import Path
from types import SimpleNamespace

from probe.config.defaults import PAPER_BUDGET, ROOMS
from probe.stats import verdicts as verdicts_words

HERE = Path(__file__).resolve().parent
# The paper gives no separate budget for its rooms: its table's (states) is the one set against R1's.
BUDGET = verdicts_words.budget_label(ROOMS["steps"], ROOMS["batch_size"], PAPER_BUDGET["steps"],
                                     PAPER_BUDGET["batch_size"]) + " (the paper's table; none given for its rooms)"


def load_rule() -> SimpleNamespace:
    """This study's ``rule.py``, run from its path (the study folders are not packages): its names as attributes."""
    return SimpleNamespace(**runpy.run_path(str(HERE / "rule.py")))


def verdicts(summary: dict) -> dict[str, str]:
    """``{"<arm> vs <base>": reading}`` of ``summary`` by R1's rule."""
    return load_rule().study_verdicts(summary)


def reading(summary: dict) -> str:
    """The table of ``summary`` (:func:`probe.analysis.rooms.study.summary_rows`) and the verdict lines."""
    from probe.analysis.rooms.study import summary_rows
    from probe.cli.commands._common import print_table

    rows = summary_rows(summary, len(summary["held_out_rooms"]))
    table = io.StringIO()
    with redirect_stdout(table):
        print_table(rows, list(dict.fromkeys(k for r in rows for k in r)))
    lines = [f"R1 verdict {pair}: {verdicts_words.with_budget(text, BUDGET)}"
             for pair, text in verdicts(summary).items()]
    return table.getvalue() + "\n" + "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed rooms-summary-both.json)."""
    path = Path(argv[0]) if argv else HERE / "rooms-summary-both.json"
    sys.stdout.write(reading(json.loads(path.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
