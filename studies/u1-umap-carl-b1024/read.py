"""The batch-1024 arm's reading of its committed metrics.json by U1's rule, carl-b1024 the reference
(``studies/u1-umap-seeds/read.py``); prints what ``reading.txt`` holds (``partial/reading.txt`` while
only the partial measurement, carl-b1024 against carl and random, is committed: no verdict).

    .venv/bin/python studies/u1-umap-carl-b1024/read.py [METRICS.json]
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE = "carl-b1024"


def u1_reader():
    """U1's ``read.py`` as a module (loaded from its path: the study folders are not packages)."""
    spec = importlib.util.spec_from_file_location("study_u1_umap_seeds_read", HERE.parent / "u1-umap-seeds" / "read.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def reading(metrics: dict) -> str:
    """U1's reading of ``metrics`` with :data:`REFERENCE`."""
    return u1_reader().reading(metrics, REFERENCE)


def committed() -> Path:
    """The committed metrics.json: the full arm's when it exists, else the partial measurement's."""
    full = HERE / "metrics.json"
    return full if full.exists() else HERE / "partial" / "metrics.json"


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed metrics.json, else the partial one)."""
    path = Path(argv[0]) if argv else committed()
    sys.stdout.write(reading(json.loads(path.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
