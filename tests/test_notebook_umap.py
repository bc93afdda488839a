"""notebooks/umap.ipynb runs top to bottom (on the tiny runs) and is committed without outputs."""

from __future__ import annotations

from pathlib import Path

from notebook_utils import assert_stripped, execute

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "umap.ipynb"


def test_notebook_is_stripped():
    """No outputs or execution counts in the file as committed."""
    assert_stripped(NOTEBOOK)


def test_notebook_runs_top_to_bottom(tiny_pointmaze, tiny_runs, tmp_path, monkeypatch):
    """Execute every cell with nbclient in a fresh kernel of this interpreter."""
    monkeypatch.setenv("PROBE_UMAP_DATASET", str(tiny_pointmaze))
    monkeypatch.setenv("PROBE_UMAP_RUNS", str(tiny_runs))
    monkeypatch.setenv("PROBE_UMAP_PER_DIRECTION", "30")
    monkeypatch.setenv("PROBE_UMAP_NOTEBOOK_OUT", str(tmp_path / "out"))
    text, images = execute(NOTEBOOK, monkeypatch)
    assert "silhouette_embedding" in text and "highest silhouette_embedding" in text
    # section 5: this run's separation metrics, then study U1's committed result read by the library's rule
    assert "kmeans_ari" in text and "hdbscan_ari" in text
    assert "U1 verdict: CONTRADICTED" in text and "carl minus it:" in text
    # the secondary arms: each committed result read by the same rule, or a plain "not run yet"
    import json

    from probe.analysis.umap import seeds as umap_seeds

    for label, folder, reference in (("co-trained", "u1-umap-cotrained", "hiql+carl"),
                                     ("batch 1024", "u1-umap-carl-b1024", "carl-b1024")):
        path = NOTEBOOK.parents[1] / "studies" / folder / "metrics.json"
        if not path.exists() and (path.parent / "partial" / "metrics.json").exists():
            path = path.parent / "partial" / "metrics.json"
        if path.exists():
            result = json.loads(path.read_text())
            v = umap_seeds.study_verdict(result["summary"]["dataset"], result["paired"]["dataset"], reference)
            expected = v["verdict"].upper() if v else "none (an ablation or a seed is missing)"
            assert f"U1 {label} verdict: {expected}" in text and f"{reference} minus it:" in text
        else:
            assert f"U1 {label}: not run yet" in text
    assert (tmp_path / "out" / "umap.png").exists()
    assert len(images) >= 2  # the probe map and the UMAP figure
