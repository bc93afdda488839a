"""notebooks/rooms.ipynb runs top to bottom on the committed R1 study and is committed without outputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from notebook_utils import assert_stripped, execute

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOK = ROOT / "notebooks" / "rooms.ipynb"
STUDY = ROOT / "studies" / "r1-rooms"


def test_notebook_is_stripped():
    """No outputs or execution counts in the file as committed."""
    assert_stripped(NOTEBOOK)


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tmp_path, monkeypatch):
    """Every cell runs in a fresh kernel; it prints the floors, the committed table and its verdicts, and draws
    the world map and the summary figure."""
    monkeypatch.setenv("PROBE_ROOMS_NOTEBOOK_OUT", str(tmp_path / "out"))
    text, images = execute(NOTEBOOK, monkeypatch)
    summary = json.loads((STUDY / "rooms-summary-both.json").read_text())
    assert "greedy         held-out success per seed [0.4, 0.4, 0.4, 0.4, 0.4]" in text
    # R1's reading by its reader; the committed summary still holds the verdicts probe rooms wrote then
    for pair, verdict in summary["verdicts"].items():
        assert f"R1 verdict {pair}: {verdict}" in text
    assert "floor: greedy" in text and "hiql+carl-phi - hiql-phi" in text
    assert (tmp_path / "out" / "rooms-summary.png").exists()
    assert len(images) >= 2  # the world map and the summary figure
