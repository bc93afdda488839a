"""Aggregation of `probe umap` over training and UMAP seeds: hand computations and one multi-seed run
(U1's decision rule on planted inputs: tests/test_study_rules.py)."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from probe.analysis.umap import seeds as umap_seeds
from probe.cli.main import main
from probe.stats.verdicts import reference_reading


def test_summarize_and_paired_by_hand():
    """Two training seeds x two UMAP seeds. A: seed 0 cells 0.2, 0.4 (mean 0.3), seed 1 cells 0.6, 0.8 (0.7):
    mean 0.5, sd |0.7 - 0.3| / √2, sd over the four cells 0.2582; B: seed means 0.1, 0.3. A − B per seed:
    0.2, 0.4, mean 0.3, t(0.975, 1) = 12.706 x 0.1 half-width -> [-0.971, 1.571]: not shown."""
    a = {0: {0: {"m": 0.2}, 1: {"m": 0.4}}, 1: {0: {"m": 0.6}, 1: {"m": 0.8}}}
    b = {0: {0: {"m": 0.1}, 1: {"m": 0.1}}, 1: {0: {"m": 0.3}, 1: {"m": 0.3}}}
    sa, sb = umap_seeds.summarize(a, ("m",)), umap_seeds.summarize(b, ("m",))
    assert sa["m"]["per_seed"] == pytest.approx({"0": 0.3, "1": 0.7})
    assert sa["m"]["mean"] == pytest.approx(0.5) and sa["m"]["sd"] == pytest.approx(0.4 / math.sqrt(2))
    assert sa["m"]["sd_cells"] == pytest.approx(np.std([0.2, 0.4, 0.6, 0.8], ddof=1))
    assert sa["m"]["n_seeds"] == 2 and sa["m"]["n_cells"] == 4
    d = umap_seeds.paired(sa, sb, ("m",))["m"]
    assert d["diffs"] == pytest.approx({"0": 0.2, "1": 0.4}) and d["mean"] == pytest.approx(0.3) and d["n"] == 2
    assert d["ci95"] == pytest.approx([0.3 - 12.706204736 * 0.1, 0.3 + 12.706204736 * 0.1])
    assert reference_reading(d["ci95"]) == "not shown"
    assert umap_seeds.mean_sd_text(sa["m"]) == "0.500 ± 0.283" and umap_seeds.diff_text(d) == "+0.300 [-0.971, +1.571]"
    # a seed only one method has is left out of the paired difference
    sc = umap_seeds.summarize({0: {0: {"m": 0.0}}}, ("m",))
    assert umap_seeds.paired(sa, sc, ("m",))["m"]["diffs"] == pytest.approx({"0": 0.3})


@pytest.fixture(scope="module")
def two_seed_runs(tiny_pointmaze, tiny_runs, tmp_path_factory):
    """CARL and single-action IDM at seeds 0 (the tiny runs) and 1 (trained here), and CARL's seed 0 again
    as the arm carl-b1024 (any arm directory is a method)."""
    from conftest import TINY_BATCH, TINY_STEPS

    runs = tmp_path_factory.mktemp("runs2")
    data = "pointmaze-medium-navigate-v0"
    for method in ("carl", "single-action-idm"):
        shutil.copytree(tiny_runs / data / method / "seed0", runs / data / method / "seed0")
    assert main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl,single-action-idm",
                 "--seeds", "1", "--steps", str(TINY_STEPS), "--batch-size", str(TINY_BATCH), "--k", "10",
                 "--out", str(runs), "--no-progress"]) == 0
    shutil.copytree(runs / data / "carl" / "seed0", runs / data / "carl-b1024" / "seed0")
    return runs


@pytest.mark.slow
def test_aggregates_every_seed_found(tiny_pointmaze, two_seed_runs, tmp_path, capsys):
    """Seeds 0 and 1 are found; each cell is in metrics.json; the summary is the mean of the per-seed
    means of the UMAP seeds (recomputed here from the cells), the paired difference per seed too."""
    dest = tmp_path / "umap"
    rc = main(["umap", "--dataset", str(tiny_pointmaze), "--out", str(two_seed_runs), "--probe", "dataset",
               "--per-direction", "20", "--umap-seeds", "2", "--methods", "carl,single-action-idm,random",
               "--dest", str(dest), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0 and "mean ± sd over training seeds" in out
    m = json.loads((dest / "metrics.json").read_text())
    seeds = m["seeds"]
    assert seeds["run_seeds"] == [0, 1] and seeds["umap_seeds"] == [0, 1] and seeds["reference"] == "carl"
    for method in ("carl", "single-action-idm", "random"):
        cells = m["methods"][method]["cells"]["dataset"]
        assert set(cells) == {"0", "1"} and all(set(c) == {"0", "1"} for c in cells.values())
        per_seed = {s: np.mean([c[u]["kmeans_ari"] for u in c]) for s, c in cells.items()}
        entry = m["summary"]["dataset"][method]["kmeans_ari"]
        assert entry["per_seed"] == pytest.approx(per_seed)
        assert entry["mean"] == pytest.approx(np.mean(list(per_seed.values())))
        assert entry["sd"] == pytest.approx(np.std(list(per_seed.values()), ddof=1))
        # metrics that no seed changes are the same in both UMAP cells
        assert all(c["0"]["far_map"] == c["1"]["far_map"] for c in cells.values())
    carl = m["summary"]["dataset"]["carl"]["kmeans_ari"]["per_seed"]
    rnd = m["summary"]["dataset"]["random"]["kmeans_ari"]["per_seed"]
    d = m["paired"]["dataset"]["random"]["kmeans_ari"]
    assert d["diffs"] == pytest.approx({s: carl[s] - rnd[s] for s in carl}) and d["n"] == 2
    assert d["verdict"] in ("reference better", "other better", "not shown")
    # the library computes no study verdict: U1's rule is studies/u1-umap-seeds/rule.py
    assert "study_verdict" not in m and "U1 verdict" not in out
    # the random encoder differs between training seeds (seeded by them)
    assert m["methods"]["random"]["cells"]["dataset"]["0"]["0"] != m["methods"]["random"]["cells"]["dataset"]["1"]["0"]


@pytest.mark.slow
def test_one_seed_and_an_arm_as_reference(tiny_pointmaze, two_seed_runs, tmp_path, capsys):
    """--run-seeds 1 uses seed 1 only; the arm carl-b1024 (seed 0 only) can be picked and be the reference;
    a reference that is not among the methods, and --run-seed with --run-seeds, are one-line errors."""
    base = ["umap", "--dataset", str(tiny_pointmaze), "--out", str(two_seed_runs), "--probe", "dataset",
            "--per-direction", "20", "--no-progress"]
    assert main(base + ["--run-seeds", "1", "--methods", "carl,random", "--dest", str(tmp_path / "a")]) == 0
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["seeds"]["run_seeds"] == [1] and m["methods"]["carl"]["run_dir"].endswith("carl/seed1")
    assert main(base + ["--methods", "carl-b1024,carl,random", "--reference", "carl-b1024", "--dest",
                        str(tmp_path / "b")]) == 0
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert m["seeds"]["reference"] == "carl-b1024" and set(m["paired"]["dataset"]) == {"carl", "random"}
    # carl-b1024 is a copy of carl seed 0: their paired difference at seed 0 is exactly 0
    assert m["paired"]["dataset"]["carl"]["kmeans_ari"]["diffs"] == {"0": 0.0}
    capsys.readouterr()
    assert main(base + ["--reference", "nonesuch", "--dest", str(tmp_path / "c")]) == 2
    assert "--reference 'nonesuch'" in capsys.readouterr().err
    assert main(base + ["--run-seed", "0", "--run-seeds", "0,1", "--dest", str(tmp_path / "d")]) == 2
    assert "not both" in capsys.readouterr().err
    assert not (tmp_path / "c").exists() and not (tmp_path / "d").exists()
