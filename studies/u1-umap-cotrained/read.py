"""The co-trained arm's reading of its committed metrics.json by U1's rule, hiql+carl the reference
(``studies/u1-umap-seeds/read.py``); prints what ``reading.txt`` holds.

    .venv/bin/python studies/u1-umap-cotrained/read.py [METRICS.json]
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE = "hiql+carl"


def u1_reader():
    """U1's ``read.py`` as a module (loaded from its path: the study folders are not packages)."""
    spec = importlib.util.spec_from_file_location("study_u1_umap_seeds_read", HERE.parent / "u1-umap-seeds" / "read.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def reading(metrics: dict) -> str:
    """U1's reading of ``metrics`` with :data:`REFERENCE`."""
    return u1_reader().reading(metrics, REFERENCE)


def main(argv: list[str]) -> int:
    """Print the reading of ``argv[0]`` (default: the committed metrics.json)."""
    path = Path(argv[0]) if argv else HERE / "metrics.json"
    sys.stdout.write(reading(json.loads(path.read_text())))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
