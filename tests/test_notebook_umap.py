"""notebooks/umap.ipynb runs top to bottom (on the tiny runs) and is committed without outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
from notebook_utils import assert_stripped, execute

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "umap.ipynb"


def test_notebook_is_stripped():
    """No outputs or execution counts in the file as committed."""
    assert_stripped(NOTEBOOK)


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tiny_pointmaze, tiny_runs, tmp_path, monkeypatch):
    """Execute every cell with nbclient in a fresh kernel of this interpreter."""
    monkeypatch.setenv("PROBE_UMAP_DATASET", str(tiny_pointmaze))
    monkeypatch.setenv("PROBE_UMAP_RUNS", str(tiny_runs))
    monkeypatch.setenv("PROBE_UMAP_PER_DIRECTION", "30")
    monkeypatch.setenv("PROBE_UMAP_NOTEBOOK_OUT", str(tmp_path / "out"))
    text, images = execute(NOTEBOOK, monkeypatch)
    assert "silhouette_embedding" in text and "highest silhouette_embedding" in text
    # section 5: this run's separation metrics, then study U1's committed results, each read by its study's reader
    # (what the readers print is checked against the committed readings in tests/test_study_rules.py)
    assert "kmeans_ari" in text and "hdbscan_ari" in text
    studies = NOTEBOOK.parents[1] / "studies"
    assert (studies / "u1-umap-seeds" / "reading.txt").read_text() in text
    for label, folder in (("co-trained", "u1-umap-cotrained"), ("batch 1024", "u1-umap-carl-b1024")):
        path = studies / folder / "metrics.json"
        if not path.exists() and (path.parent / "partial" / "metrics.json").exists():
            path = path.parent / "partial" / "metrics.json"
        if path.exists():
            assert f"U1 {label} (" in text and (path.parent / "reading.txt").read_text() in text
        else:
            assert f"U1 {label}: not run yet" in text
    assert (tmp_path / "out" / "umap.png").exists()
    assert len(images) >= 2  # the probe map and the UMAP figure
