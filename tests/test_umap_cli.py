"""`probe umap` end to end on the tiny dataset and runs: files, recording read back, warnings, errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from support.recordings import read_umap_recording

from probe.analysis.umap.metrics import METRICS, SEPARATION_METRICS
from probe.analysis.umap.probe_sets import DIRECTIONS, PROBES
from probe.cli.main import main
from viz.rerun_umap import entity_path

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
            assert set(metrics) == set(METRICS) | set(SEPARATION_METRICS)
            assert 0.0 <= metrics["knn_accuracy"] <= 1.0 and 0.0 <= metrics["far_agreement"] <= 1.0
            assert -0.5 <= metrics["kmeans_ari"] <= 1.0 and 0.0 <= metrics["kmeans_nmi"] <= 1.0
            assert 0.0 <= metrics["far_map"] <= 1.0 and 0.0 <= metrics["knn_purity_umap"] <= 1.0
            assert 0.0 <= metrics["trustworthiness"] <= 1.0 and metrics["hdbscan_clusters"] >= 0
            assert metrics["position_r2"] <= 1.0
            assert -1.0 <= metrics["silhouette_embedding"] <= 1.0 and -1.0 <= metrics["silhouette_umap"] <= 1.0


def test_png_has_a_panel_per_method_and_probe(umap_out):
    """The figure is a 2 x 5 grid: 3.2 in per column, 3.5 in per row of panels, and the title, legend and
    caption below in extra height (at 110 dpi), so that the text never squeezes the panels."""
    import matplotlib.image

    dest, _ = umap_out
    img = matplotlib.image.imread(dest / "umap.png")
    h, w = img.shape[:2]
    assert w == round(3.2 * 5 * 110)
    assert round(3.5 * 2 * 110) + 0.5 * 110 < h < round(3.5 * 2 * 110) + 2.5 * 110, h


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
    drawn = {k for k in rec if k.startswith("/umap/") and "n_points" in rec[k]}
    assert drawn == {"/umap/fixed/carl", "/umap/fixed/random"}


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
    assert "unknown method 'nonesuch'" in capsys.readouterr().err
    assert main(base + ["--per-direction", "1"]) == 2
    assert "--per-direction" in capsys.readouterr().err
    other = tmp_path / "humanoidmaze-medium-navigate-v0.npz"
    shutil.copy(tiny_pointmaze, other)
    assert main(["umap", "--dataset", str(other), "--out", str(tiny_runs), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "needs a maze env" in err or "humanoidmaze expects" in err  # the dataset check may refuse it first


@pytest.mark.parametrize("text", ["", ",,,", " , "])
def test_methods_naming_nothing_is_a_usage_error(tiny_pointmaze, tiny_runs, tmp_path, capsys, text):
    """``--methods ""`` is refused as ``--methods ,,,`` is (exit 2, one line), not read as the default methods;
    nothing is written."""
    dest = tmp_path / "umap"
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--methods", text,
               "--dest", str(dest), "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "--methods" in err and "expected comma-separated method names" in err
    assert not dest.exists()


def test_help_lists_options(capsys):
    """`probe umap --help` documents the options with their defaults."""
    assert main(["umap", "--help"]) == 0
    out = capsys.readouterr().out
    for opt in ("--methods", "--probe", "--per-direction", "--seed", "--out", "--dest", "--run-seed"):
        assert opt in out
    assert "default: 500" in out
    assert "(default: None)" not in out and out.count("(default") == out.count("default")  # said once each


def test_accepts_co_trained_agent_runs(tiny_pointmaze, tiny_runs, tmp_path, capsys):
    """A `probe train` run (HIQL+CARL) is embedded with its subgoal representation beside an encoder run."""
    runs = tmp_path / "runs"
    shutil.copytree(tiny_runs / "pointmaze-medium-navigate-v0" / "carl", runs / "pointmaze-medium-navigate-v0" / "carl")
    assert main(["train", "--agent", "hiql+carl", "--dataset", str(tiny_pointmaze), "--steps", "5",
                 "--batch-size", "16", "--out", str(runs), "--no-progress"]) == 0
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


def test_unknown_method_exits_2_before_anything_is_written(tiny_pointmaze, tiny_runs, umap_out, tmp_path, capsys):
    """``--methods carl,foo``: exit 2 with one line naming the known methods, no training command
    suggested (``train-ablations --methods foo`` would itself be refused), and an earlier run's
    outputs in the destination left exactly as they were."""
    dest = tmp_path / "umap"
    shutil.copytree(umap_out[0], dest)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in dest.iterdir()}
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(tiny_runs), "--methods", "carl,foo",
               "--dest", str(dest), "--no-progress"])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "unknown method 'foo'" in err and "carl" in err
    assert "train-ablations" not in err + captured.out
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in dest.iterdir()} == before


def test_png_and_recording_explain_themselves(umap_out):
    """The recording holds a legend (a labelled point per direction, in the annotation context's
    colours), a text panel with the abbreviations and every metric (the primary starred), and panels
    named method first, then probe; points are drawn y-up like the PNG; metrics.json lists saturated metrics and
    the dataset's size."""
    from support.recordings import read_blueprint, record_batches

    dest, _ = umap_out
    m = json.loads((dest / "metrics.json").read_text())
    assert m["dataset"]["steps"] > 0 and m["saturated"]["threshold"] == 0.99
    for probe, keys in m["saturated"]["metrics"].items():
        for key in keys:
            assert all(entry["probes"][probe][key] >= 0.99 for entry in m["methods"].values())
    rec = read_umap_recording(dest / "umap.rrd")
    assert list(rec["/legend"]["class_ids"]) == list(range(len(DIRECTIONS)))
    texts = [b.column("TextDocument:text").to_pylist()[0][0] for e, n, b in record_batches(dest / "umap.rrd")
             if e == "/about" and "TextDocument:text" in n]
    assert texts and "sil emb" in texts[0] and "primary" in texts[0] and "kNN" in texts[0]
    names = [v["name"] for v in read_blueprint(dest / "umap.rrd").values() if v["kind"] == "view"]
    assert "carl · dataset" in names and not any("ARI" in n for n in names), names  # the metrics: in the text
    assert "ARI\\*" in texts[0]
    assert "legend: direction of motion" in names
    # y is negated in the recording (rerun draws +y down), so the picture matches the PNG
    ys = [b.column("Points2D:positions").to_pylist()[0] for e, n, b in record_batches(dest / "umap.rrd")
          if e == "/" + entity_path("dataset", "carl") and "Points2D:positions" in n][0]
    umap_y = rec["/" + entity_path("dataset", "carl")].get("umap_y")
    assert umap_y is not None and np.allclose([p[1] for p in ys], -np.asarray(umap_y), atol=1e-5)


@pytest.mark.slow
def test_umap_rrd_renders_in_rerun_headless_viewer(umap_out, tmp_path):
    """umap.rrd opens in rerun's own viewer (headless, on Mesa's software Vulkan adapter): the screenshot is a
    real image of the recording's views, not a blank window."""
    import numpy as np
    from PIL import Image

    from viz.rerun_shot import rerun_screenshot

    dest, _out = umap_out
    shot = rerun_screenshot(dest / "umap.rrd", tmp_path / "umap-rerun.png", size=(1000, 700), settle_s=2.0)
    assert shot["views"], shot
    pixels = np.asarray(Image.open(tmp_path / "umap-rerun.png").convert("RGB"), dtype=np.int16)
    assert pixels.shape[0] > 300 and pixels.shape[1] > 400
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50  # points, labels and panels: many colours
