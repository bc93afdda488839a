"""notebooks/neighbours.ipynb runs top to bottom (on the tiny humanoid file) and is committed
without outputs."""

from __future__ import annotations

from pathlib import Path

import pytest
from notebook_utils import assert_stripped, execute
from test_neighbours_data import tiny_humanoid_file, tiny_humanoid_runs

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "neighbours.ipynb"


def test_notebook_is_stripped():
    """No outputs or execution counts in the file as committed."""
    assert_stripped(NOTEBOOK)


@pytest.mark.slow
def test_notebook_runs_top_to_bottom(tmp_path_factory, monkeypatch):
    """Execute every cell with nbclient in a fresh kernel of this interpreter."""
    data = tiny_humanoid_file(tmp_path_factory)
    runs = tiny_humanoid_runs(tmp_path_factory)
    monkeypatch.setenv("PROBE_NEIGHBOURS_DATASET", str(data))
    monkeypatch.setenv("PROBE_NEIGHBOURS_RUNS", str(runs))
    monkeypatch.setenv("PROBE_NEIGHBOURS_REFERENCE", "fall")
    monkeypatch.setenv("PROBE_NEIGHBOURS_TOP", "4")
    monkeypatch.setenv("PROBE_NEIGHBOURS_REFERENCES", "3")
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    text, images = execute(NOTEBOOK, monkeypatch)
    assert "reference fall" in text and "base rate" in text and "mean over" in text
    out_dir = runs / "humanoidmaze-medium-navigate-v0" / "neighbours" / "fall"
    assert (out_dir / "neighbours.json").exists() and (out_dir / "neighbours.mp4").exists()
    assert len(images) >= 2  # base rates and the rendered frame
    # N1's secondary settings: the committed result, or a plain "not run yet"
    n1 = NOTEBOOK.parents[1] / "studies" / "n1-neighbours" / "n1.json"
    if n1.exists():
        import json

        from probe.analysis.neighbours.stats import interval_text

        for setting, r in json.loads(n1.read_text()).items():
            if isinstance(r, dict) and "agreement" in r:
                carl = r["agreement"]["carl"]["pooled"]
                assert f"{setting}: seeds {r['seeds']}" in text
                assert f"carl                 agreement {interval_text(carl, signed=False)}" in text
    else:
        assert "N1 ablations and data size: not run yet" in text
