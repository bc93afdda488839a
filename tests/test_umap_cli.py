"""`probe umap` end to end on the tiny dataset and runs: files, recording read back, warnings, errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from probe.cli import main
from probe.probe_metrics import METRICS
from probe.probe_sets import DIRECTIONS, PROBES
from viz.rerun_umap import entity_path, read_umap_recording

PER_DIRECTION = 50
ALL_METHODS = ["carl", "single-action-carl", "multi-action-idm", "single-action-idm", "random"]


@pytest.fixture(scope="module")
def umap_out(tiny_pointmaze, tiny_runs, tmp_path_factory):
    """One full `probe umap` run (both probes, all methods) on the tiny runs; returns (dest, stdout)."""
    dest = tmp_path_factory.mktemp("umap")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--per-direction",
                   str(PER_DIRECTION), "--dest", str(dest), "--no-progress"])
    assert rc == 0
    return dest, buf.getvalue()


def test_writes_files_and_table(umap_out):
    """umap.png, umap.rrd and metrics.json exist; the table and the paths are printed."""
    dest, stdout = umap_out
    for name in ("umap.png", "umap.rrd", "metrics.json"):
        assert (dest / name).stat().st_size > 0
        assert str(dest / name) in stdout
    for method in ALL_METHODS:
        assert method in stdout
    assert "silhouette_embedding" in stdout


def test_metrics_json(umap_out):
    """Rules and thresholds are recorded; every method has every metric for both probes, in range."""
    dest, _ = umap_out
    m = json.loads((dest / "metrics.json").read_text())
    assert m["rules"]["dataset_probe"]["max_angle_deg"] == 15.0
    assert m["rules"]["metrics"]["knn_k"] == 10
    assert m["k"] == 10
    assert list(m["methods"]) == ALL_METHODS
    for name in PROBES:
        assert m["probes"][name]["n"] == 4 * m["probes"][name]["per_direction"]
    assert m["probes"]["fixed"]["length"] == pytest.approx(m["probes"]["dataset"]["median_length"])
    for method, entry in m["methods"].items():
        assert entry["step"] == (0 if method == "random" else 60)
        for name in PROBES:
            metrics = entry["probes"][name]
            assert set(metrics) == set(METRICS)
            assert 0.0 <= metrics["knn_accuracy"] <= 1.0 and 0.0 <= metrics["far_agreement"] <= 1.0
            assert -1.0 <= metrics["silhouette_embedding"] <= 1.0 and -1.0 <= metrics["silhouette_umap"] <= 1.0


def test_png_has_a_panel_per_method_and_probe(umap_out):
    """The figure is a 2 x 5 grid: its pixel size follows the panel layout of viz.figures."""
    import matplotlib.image

    dest, _ = umap_out
    img = matplotlib.image.imread(dest / "umap.png")
    h, w = img.shape[:2]
    assert (w, h) == (round(3.2 * 5 * 110), round(3.5 * 2 * 110))


def test_rrd_reads_back(umap_out):
    """The recording holds a points entity per method and probe with the right counts and class ids."""
    dest, _ = umap_out
    m = json.loads((dest / "metrics.json").read_text())
    rec = read_umap_recording(dest / "umap.rrd")
    assert "/" in rec and "AnnotationContext:context" in rec["/"]["columns"]
    assert rec["/figure"].get("image")
    for name in PROBES:
        n = m["probes"][name]["n"]
        per = m["probes"][name]["per_direction"]
        for method in ALL_METHODS:
            e = rec["/" + entity_path(name, method)]
            assert e["n_points"] == n
            assert np.bincount(e["class_ids"], minlength=4).tolist() == [per] * 4
            assert len(e["segment"]) == n and len(e["start_x"]) == n
            assert sorted(set(e["direction"])) == sorted(DIRECTIONS)
            # class ids and direction names agree point by point
            assert [DIRECTIONS[c] for c in e["class_ids"]] == e["direction"]


def test_missing_method_warns_with_the_command(tiny_pointmaze, tiny_runs, tmp_path, capsys):
    """With only CARL trained, the others get a warning naming train-ablations; --probe fixed gives 2 panels."""
    runs = tmp_path / "runs"
    src = tiny_runs / "pointmaze-medium-navigate-v0" / "carl"
    shutil.copytree(src, runs / "pointmaze-medium-navigate-v0" / "carl")
    dest = tmp_path / "umap"
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(runs), "--probe", "fixed",
               "--per-direction", "20", "--dest", str(dest), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    for method in ("single-action-carl", "multi-action-idm", "single-action-idm"):
        assert f"warning: no run of {method}" in out
        assert f"probe train-ablations --dataset {tiny_pointmaze} --methods {method} --k 10" in out
    m = json.loads((dest / "metrics.json").read_text())
    assert list(m["methods"]) == ["carl", "random"] and list(m["methods"]["carl"]["probes"]) == ["fixed"]
    assert len(m["warnings"]) == 3
    rec = read_umap_recording(dest / "umap.rrd")
    assert {k for k in rec if k.startswith("/umap/") and "n_points" in rec[k]} == {"/umap/fixed/carl", "/umap/fixed/random"}


def test_no_runs_is_a_clear_error(tiny_pointmaze, tmp_path, capsys):
    """An empty runs directory: exit 2 and one line naming the command to run."""
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tmp_path / "empty"), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "no trained runs" in err and "probe train-ablations" in err


def test_bad_inputs(tiny_pointmaze, tiny_runs, tmp_path, capsys):
    """Unknown method only, bad --per-direction, and a non-maze env are usage errors (exit 2)."""
    base = ["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--no-progress", "--dest", str(tmp_path)]
    assert main(base + ["--methods", "nonesuch"]) == 2
    assert "no runs of nonesuch" in capsys.readouterr().err
    assert main(base + ["--per-direction", "1"]) == 2
    assert "--per-direction" in capsys.readouterr().err
    other = tmp_path / "humanoidmaze-medium-navigate-v0.npz"
    shutil.copy(tiny_pointmaze, other)
    assert main(["umap", "--dataset", str(other), "--out", str(tiny_runs), "--no-progress"]) == 2
    assert "needs a maze env" in capsys.readouterr().err


def test_help_lists_options(capsys):
    """`probe umap --help` documents the options with their defaults."""
    with pytest.raises(SystemExit) as exc:
        main(["umap", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for opt in ("--methods", "--probe", "--per-direction", "--seed", "--out", "--dest", "--run-seed"):
        assert opt in out
    assert "default: 500" in out


def test_accepts_co_trained_agent_runs(tiny_pointmaze, tiny_runs, tmp_path, capsys):
    """A `probe train` run (HIQL+CARL) is embedded with its subgoal representation beside an encoder run."""
    runs = tmp_path / "runs"
    shutil.copytree(tiny_runs / "pointmaze-medium-navigate-v0" / "carl", runs / "pointmaze-medium-navigate-v0" / "carl")
    assert main(["train", "--agent", "hiql+carl", "--dataset", str(tiny_pointmaze), "--steps", "5", "--batch-size", "16",
                 "--out", str(runs), "--no-progress"]) == 0
    base = ["umap", "--dataset", str(tiny_pointmaze), "--out", str(runs), "--probe", "dataset", "--per-direction", "20",
            "--dest", str(tmp_path / "umap"), "--no-progress", "--methods", "carl,hiql+carl,hgcbc"]
    assert main(base) == 2  # the agent's k (25) differs from the encoder run's (10)
    assert "pass --k" in capsys.readouterr().err
    assert main(base + ["--k", "10"]) == 0
    out = capsys.readouterr().out
    assert "probe train --dataset" in out and "--agent hgcbc" in out
    m = json.loads((tmp_path / "umap" / "metrics.json").read_text())
    assert list(m["methods"]) == ["carl", "hiql+carl"] and m["methods"]["hiql+carl"]["step"] == 5
    rec = read_umap_recording(tmp_path / "umap" / "umap.rrd")
    assert rec["/" + entity_path("dataset", "hiql+carl")]["n_points"] == m["probes"]["dataset"]["n"]
