"""U1's rule (``studies/u1-umap-seeds/rule.py``, pre-registered there) for the batch-1024 arm: CARL at batch 1024
against the three ablations at 256, with ``carl-b1024`` in CARL's place as the reference."""

from __future__ import annotations

import importlib.util
from pathlib import Path

REFERENCE = "carl-b1024"


def u1_rule():
    """U1's ``rule.py`` as a module (loaded from its path: the study folders are not packages)."""
    path = Path(__file__).resolve().parents[1] / "u1-umap-seeds" / "rule.py"
    spec = importlib.util.spec_from_file_location("study_u1_umap_seeds_rule", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def study_verdict(summary: dict, paired: dict) -> dict | None:
    """U1's verdict with :data:`REFERENCE` as the reference (None where the rule does not apply)."""
    return u1_rule().study_verdict(summary, paired, REFERENCE)
