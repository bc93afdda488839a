"""Bin search against brute force, bin sizes, centring, references and agreement."""

from __future__ import annotations

import numpy as np
import pytest

from probe.analysis.neighbours import replay, study
from probe.analysis.neighbours import search as nb
from probe.analysis.neighbours.options import NeighbourOptions
from probe.analysis.neighbours.stats import leaked
from probe.core.errors import ProbeError


def brute_force(emb: np.ndarray, ref: int, bin_size: int, top: int) -> list[tuple[int, float]]:
    """The paper's rule, spelled out with loops."""
    ref_vec = emb[ref] / np.linalg.norm(emb[ref])
    best = []
    for start in range(0, len(emb), bin_size):
        if start <= ref < start + bin_size:
            continue
        cand = None
        for i in range(start, min(start + bin_size, len(emb))):
            s = float(emb[i] @ ref_vec / np.linalg.norm(emb[i]))
            if cand is None or s > cand[1]:
                cand = (i, s)
        best.append(cand)
    best.sort(key=lambda c: (-c[1], c[0]))
    return best[:top]


@pytest.mark.parametrize("n,bin_size,ref,top", [
    (1234, 100, 517, 5),  # last bin partial (34 segments)
    (1234, 100, 1220, 5),  # the reference in the partial last bin
    (1000, 100, 3, 20),  # top larger than the other bins: every other bin once
    (57, 7, 56, 3),
])
def test_bin_search_matches_brute_force(n, bin_size, ref, top):
    rng = np.random.default_rng(n + ref)
    emb = rng.normal(size=(n, 16)).astype(np.float32)
    unit = nb.normalise(emb)
    rows, sims = nb.bin_search(nb.cosine_to(unit, ref), ref, bin_size, top)
    want = brute_force(emb, ref, bin_size, top)
    assert [int(r) for r in rows] == [w[0] for w in want]
    np.testing.assert_allclose(sims, [w[1] for w in want], rtol=1e-5, atol=1e-6)
    assert ref // bin_size not in set(int(r) // bin_size for r in rows)
    assert len(rows) == min(top, nb.n_bins(n, bin_size) - 1)


def test_bin_search_picks_the_best_of_each_bin():
    sims = np.zeros(25)
    sims[[3, 12, 13, 24]] = [0.5, 0.9, 0.95, 0.7]
    rows, vals = nb.bin_search(sims, ref_pos=0, bin_size=10, top=5)  # bins 0-9 (ref), 10-19, 20-24
    assert rows.tolist() == [13, 24] and vals.tolist() == [0.95, 0.7]
    for bad in (0, "0", "many"):  # refused once, at the edge, before any search
        with pytest.raises(ProbeError, match="--bin"):
            NeighbourOptions("fall", methods=["carl"], top=5, bin_option=bad, references=None)
    with pytest.raises(ProbeError, match="--top"):
        NeighbourOptions("fall", methods=["carl"], top=0, bin_option=10, references=None)
    assert NeighbourOptions("fall", methods=["carl"], top=5, bin_option="auto", references=None).top == 5


def test_auto_bin_keeps_ten_bins_per_neighbour_and_at_least_k():
    assert nb.auto_bin(2_000_000, 30, 100) == 500  # the paper's setting
    assert nb.auto_bin(60_000, 30, 100) == 200
    assert nb.n_bins(60_000, nb.auto_bin(60_000, 30, 100)) >= 300
    assert nb.auto_bin(5_000, 30, 100) == 100  # never shorter than k
    assert nb.auto_bin(100, 30, 8) == 8


def test_auto_is_the_default_bin_and_equals_the_papers_on_large_data():
    """The default (``auto``) is the paper's 500 wherever the data holds 10 x top bins of 500, smaller only
    where 500 would bias the agreement; the CLI and the library share it, and the log line names the rule."""
    from probe.cli.main import build_parser

    assert nb.DEFAULT_BIN == "auto"
    assert NeighbourOptions("fall").bin_option == nb.DEFAULT_BIN
    args = build_parser().parse_args(["neighbours", "--reference", "fall"])
    assert args.bin == nb.DEFAULT_BIN
    assert nb.resolve_bin(args.bin, nb.PAPER_BIN * nb.MIN_BINS_PER_TOP * 30, 30, 25) == nb.PAPER_BIN
    assert nb.resolve_bin(args.bin, 30000, 30, 25) == 100  # the shipped humanoid sample
    assert "the paper's setting" in nb.bin_rule("auto") and "the default" in nb.bin_rule("auto")
    assert nb.bin_rule("500") == "--bin 500, the paper's setting"
    assert nb.bin_rule(100) == "--bin 100; the paper's is 500"


def test_centring_moves_the_start_to_the_origin():
    rng = np.random.default_rng(0)
    qpos = rng.normal(size=(9, 28))
    c = replay.centre_qpos(qpos)
    np.testing.assert_allclose(c[0, :2], 0.0)
    np.testing.assert_allclose(c[:, :2], qpos[:, :2] - qpos[0, :2])
    np.testing.assert_array_equal(c[:, 2:], qpos[:, 2:])
    assert not np.shares_memory(c, qpos)
    seg = replay.segment_qpos(qpos, 3, 6)
    assert len(seg) == 4 and np.allclose(seg[0, :2], 0) and np.allclose(seg[1, :2], qpos[4, :2] - qpos[3, :2])


def test_references_one_per_bin_and_agreement():
    """One reference per bin that holds a labelled row (its best-fitting row), in row order; with
    more bins than wanted, evenly spaced bins (not the best-fitting ones); None: all."""
    scores = np.array([0.1, 0.9, 0.8, 0.0, 0.3, 0.95, 0.2, 0.0, 0.0, 0.7])
    labelled = scores > 0.15
    refs = nb.pick_references(scores, labelled, 10, bin_size=3)  # bins [0-2], [3-5], [6-8], [9]
    assert refs.tolist() == [1, 5, 6, 9]
    assert nb.pick_references(scores, labelled, None, 3).tolist() == [1, 5, 6, 9]
    assert nb.pick_references(scores, labelled, 2, 3).tolist() == [1, 9]  # first and last of the four bins
    assert nb.pick_references(scores, labelled, 3, 3).tolist() == [1, 6, 9]  # positions 0, 1.5 -> 2, 3 of [1, 5, 6, 9]
    assert nb.pick_references(scores, np.zeros(10, bool), 5, 3).tolist() == []
    # a bin without a labelled row gives no reference, however high its scores
    assert nb.pick_references(scores, labelled & (np.arange(10) >= 3), None, 3).tolist() == [5, 6, 9]
    lab = np.array([[True], [False], [True], [True]])
    assert study.agreement(lab, np.array([0, 1, 2, 3]), 0) == 0.75
    assert study.agreement(lab, np.array([], np.int64), 0) == 0.0


def test_overlaps_with_the_reference_window():
    starts = np.arange(10)
    goals = np.minimum(starts + 3, 9)
    _, over = leaked(starts, goals, np.zeros(10), 5, np.array([0, 1, 2, 8, 9]))
    assert over.tolist() == [False, False, True, True, False]
