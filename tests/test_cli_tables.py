"""Every printed table explains itself: a one-line legend of its columns, and no figure without one (issue #29)."""

import numpy as np

from probe.analysis.umap import captions as umap_captions
from probe.analysis.umap import tables as umap_tables
from probe.cli.commands._common import print_table
from probe.cli.main import main
from probe.training.launch import loss_legend


def test_print_table_ends_with_its_legend(capsys):
    print_table([{"a": 1, "b": 0.5, "c": None}], ["a", "b", "c"], legend="a: one; b: half; c: none")
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["a", "b", "c"] and lines[2].split() == ["1", "0.5000", "-"]
    assert lines[-1] == "columns: a: one; b: half; c: none" and len(lines) == 4


def test_loss_legend_names_only_the_kinds_in_the_table():
    carl = loss_legend(["InfoNCE"], 256)
    assert "InfoNCE" in carl and "ln 256 = 5.55" in carl and "IDM" not in carl and "compare" not in carl
    idm = loss_legend(["MSE (mean)"], 256)
    assert "IDM" in idm and "InfoNCE" not in idm
    both = loss_legend(["InfoNCE", "MSE (mean)"], 256)
    assert "InfoNCE" in both and "IDM" in both and "do not compare" in both


def test_umap_header_and_counts_read_as_words():
    assert umap_captions.seed_span(0, 1) == "seed 0" and umap_captions.seed_span(3, 5) == "seeds 3-7"
    assert umap_tables._mean_sd("hdbscan_clusters", {"mean": 15.0, "sd": None}) == "15"
    assert umap_tables._mean_sd("hdbscan_clusters", {"mean": 15.5, "sd": 0.7071}) == "15.5 ± 0.7"
    assert umap_tables._mean_sd("kmeans_ari", {"mean": 0.25, "sd": None}) == "0.250"


def test_umap_drawn_cell_row_holds_every_metric():
    """The first table's k-means and HDBSCAN columns come from the drawn cell, as the summary's do."""
    from probe.analysis.umap.metrics import METRICS, SEPARATION_METRICS

    cell = {key: 0.5 for key in METRICS + SEPARATION_METRICS} | {"hdbscan_clusters": 4}
    result = {"probes": {"fixed": None}, "panels": {("fixed", "carl"): {"metrics": cell}}}
    (row,) = umap_tables.table_rows({"carl": (None, {"step": 7})}, result)
    assert row == {"method": "carl", "probe": "fixed", "step": 7, **cell}


def test_train_ablations_table_for_carl_alone(tiny_pointmaze, tmp_path, capsys):
    rc = main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--steps", "2",
               "--batch-size", "16", "--k", "10", "--out", str(tmp_path / "runs"), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    header = next(line for line in out.splitlines() if line.startswith("method"))
    assert header.split() == ["method", "seed", "loss_kind", "step", "train_loss", "val_loss", "wall_s",
                              "this_run_s"]
    legend = next(line for line in out.splitlines() if line.startswith("columns: "))
    assert "ln 16" in legend and "this_run_s" in legend and "wall_s" in legend
    assert "IDM" not in out  # only CARL was trained
    row = out.splitlines()[out.splitlines().index(header) + 2].split()
    assert row[:3] == ["carl", "0", "InfoNCE"] and np.isfinite(float(row[4]))


def test_every_command_table_passes_a_legend():
    """Each print_table call in probe/cli/commands/ gives ``legend=`` (the studies' readers may leave it out)."""
    import ast
    from pathlib import Path

    import probe.cli.commands as commands

    calls = []
    for path in sorted(Path(commands.__path__[0]).glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print_table":
                calls.append((path.name, node.lineno, any(k.arg == "legend" for k in node.keywords)))
    assert len(calls) >= 9
    assert [c for c in calls if not c[2]] == []
