"""`probe data filter`: the coverage and imbalance rules on hand-made cases, and a real filtered file."""

from __future__ import annotations

import numpy as np
import pytest

from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data import filters as data_filter


def test_chunk_bounds_cut_each_trajectory_into_consecutive_chunks():
    terminals = np.array([0, 0, 0, 0, 1, 0, 0, 1])
    assert data_filter.chunk_bounds(terminals, 2).tolist() == [[0, 2], [2, 4], [4, 5], [5, 7], [7, 8]]
    with pytest.raises(ProbeError, match="chunk"):
        data_filter.chunk_bounds(terminals, 0)


def test_moves_down_is_within_45_degrees_of_minus_y():
    d = np.array([[0.0, -1.0], [0.9, -1.0], [-0.9, -1.0], [1.1, -1.0], [0.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    assert data_filter.moves_down(d).tolist() == [True, True, True, False, False, False, False]


def test_the_45_degree_threshold_is_cos_45_correctly_rounded():
    """sqrt(1/2), not numpy's per-CPU cos: the same float on every CPU, and the one np.cos gave here before."""
    from decimal import Decimal, getcontext

    getcontext().prec = 50
    assert data_filter.COS_DOWN_MAX == float(Decimal(2).sqrt() / 2) == 0.7071067811865476


def _hand_made():
    """Two trajectories of 8 and 6 steps, chunks of 2: left half is x < 0.

    Trajectory A (rows 0-7) walks down on the left (chunks 0, 1), then right on the left
    (chunk 2), then down on the right (chunk 3). Trajectory B (rows 8-13) walks down on the left
    (chunks 4, 5: the last one ends the trajectory, so its displacement runs to its own last row),
    then up on the left (chunk 6).
    """
    xy = np.array([
        [-2, 4], [-2, 3], [-2, 2], [-2, 1], [-2, 0], [-1, 0], [1, 0], [1, -1],  # A
        [-3, 5], [-3, 4], [-3, 3], [-3, 2.5], [-3, 2], [-3, 3],  # B
    ], dtype=np.float32)
    terminals = np.zeros(len(xy), dtype=bool)
    terminals[[7, 13]] = True
    return xy, terminals


def test_imbalance_removes_exactly_the_left_downward_chunks():
    xy, terminals = _hand_made()
    bounds = data_filter.chunk_bounds(terminals, 2)
    assert bounds.tolist() == [[0, 2], [2, 4], [4, 6], [6, 8], [8, 10], [10, 12], [12, 14]]
    # chunk 2 moves right (-2,0)->(1,0); chunk 3 starts at x = 1 (right half); chunk 6 ends the
    # trajectory and moves up from (-3, 2) to (-3, 3).
    assert data_filter.candidate_chunks(xy, terminals, bounds, "imbalance", 0.0).tolist() == [0, 1, 4, 5]
    assert data_filter.candidate_chunks(xy, terminals, bounds, "coverage", 0.0).tolist() == [0, 1, 2, 4, 5, 6]
    keep, counts = data_filter.kept_rows(terminals, xy, "imbalance", 1.0, 0.0, 2, seed=0)
    assert keep.tolist() == [False] * 4 + [True] * 4 + [False] * 4 + [True] * 2
    assert counts == {"chunks": 7, "candidate_chunks": 4, "removed_chunks": 4, "removed_rows": 8,
                      "lone_rows_removed": 0, "rows": 14}
    keep, counts = data_filter.kept_rows(terminals, xy, "imbalance", 0.5, 0.0, 2, seed=0)
    assert counts["removed_chunks"] == 2 and (~keep).sum() == 4
    again, _ = data_filter.kept_rows(terminals, xy, "imbalance", 0.5, 0.0, 2, seed=0)
    assert (again == keep).all()
    with pytest.raises(ProbeError, match=r"\[0, 1\]"):
        data_filter.kept_rows(terminals, xy, "imbalance", 1.5, 0.0, 2, seed=0)


def test_coverage_keeps_the_stated_share_of_the_left_half():
    xy, terminals = _hand_made()
    keep, counts = data_filter.kept_rows(terminals, xy, "coverage", 0.5, 0.0, 2, seed=3)
    assert counts["candidate_chunks"] == 6 and counts["removed_chunks"] == 3
    keep0, counts0 = data_filter.kept_rows(terminals, xy, "coverage", 0.0, 0.0, 2, seed=3)
    # 0 % coverage: only the right half's chunk (rows 6-7) is left
    assert keep0.tolist() == [False] * 6 + [True] * 2 + [False] * 6


def test_a_row_left_alone_between_gaps_goes_too():
    """A 5-step trajectory in chunks of 2 ends in a 1-step chunk: with the chunk before it removed, that
    step would be a one-state trajectory, which no sampler can draw a transition from."""
    xy = np.array([[-1, 5], [-1, 4.5], [-1, 4], [-1, 2], [-1, 1], [-1, 3], [-1, 2], [-1, 1.5]], dtype=np.float32)
    terminals = np.zeros(8, dtype=bool)
    terminals[[4, 7]] = True
    # chunks [0,2) [2,4) [4,5) | [5,7) [7,8): all move down on the left except the tail chunks (own displacement 0)
    keep = np.ones(8, dtype=bool)
    keep[2:4] = False
    assert data_filter.lone_rows(keep, terminals).tolist() == [False] * 4 + [True] + [False] * 3
    keep, counts = data_filter.kept_rows(terminals, xy, "imbalance", 1.0, 0.0, 2, seed=0)
    # every downward chunk goes ([0,2) [2,4) [5,7)), and so do the 1-step tails [4,5) and [7,8) they leave alone
    assert keep.tolist() == [False] * 8
    assert counts["removed_rows"] == 6 and counts["lone_rows_removed"] == 2
    keep = np.ones(8, dtype=bool)
    keep[[1]] = False  # row 0 alone at a trajectory's start, rows 2-4 a trajectory of three
    assert data_filter.lone_rows(keep, terminals).tolist() == [True] + [False] * 7
    assert not data_filter.lone_rows(np.ones(8, dtype=bool), terminals).any()


def test_the_imbalance_file_of_1001_like_episodes_trains(tiny_pointmaze, tmp_path):
    """300-step episodes in chunks of 23 end in 1-step chunks, as OGBench's 1001-step ones do in chunks of 25:
    the filtered file has no one-state trajectory, and HIQL's sampler takes it."""
    from probe.data.goal_sampling import HGCSampler, dataset_bounds
    from probe.training.run_config import build_run_config, resolve_run_dataset

    result = data_filter.filter_dataset(dataset=tiny_pointmaze, kind="imbalance", percent=100, seed=0, chunk=23,
                                        out=tmp_path)
    path = tmp_path / "pointmaze-medium-navigate-v0-imbalance100.npz"
    data = datasets.load_dataset(path)
    starts, ends = dataset_bounds(data)
    assert (ends - starts + 1).min() >= 2
    counts = result["meta"]["counts"]
    assert counts["lone_rows_removed"] == 3  # before the fix, three one-state trajectories (training refused them)
    assert counts["rows_kept"] == counts["rows"] - counts["removed_rows"] - counts["lone_rows_removed"]
    ref, name = resolve_run_dataset(None, str(path), progress=False)
    HGCSampler(data, build_run_config("hiql", ref, name, seed=0))


def test_apply_mask_ends_a_trajectory_at_every_gap():
    xy, terminals = _hand_made()
    keep = np.ones(14, dtype=bool)
    keep[[2, 3, 10, 11]] = False
    out = data_filter.apply_mask({"observations": xy, "qpos": xy * 2, "terminals": terminals.astype(np.uint8)}, keep)
    assert out["terminals"].tolist() == [0, 1, 0, 0, 0, 1, 0, 1, 0, 1]
    assert out["terminals"].dtype == np.uint8
    assert np.array_equal(out["qpos"], xy[keep] * 2) and np.array_equal(out["observations"], xy[keep])


def test_filtered_file_loads_and_trains_as_its_source(tiny_pointmaze, tmp_path):
    from probe.training.run_config import build_run_config, resolve_run_dataset

    result = data_filter.filter_dataset(dataset=tiny_pointmaze, kind="imbalance", percent=100, seed=0, chunk=10,
                                        out=tmp_path)
    path = tmp_path / "pointmaze-medium-navigate-v0-imbalance100.npz"
    assert result["name"] == path.stem and str(path) in result["paths"]
    data = datasets.load_dataset(path)  # OGBench's loader and probe's checks accept it
    meta = result["meta"]
    assert meta["base_name"] == "pointmaze-medium-navigate-v0" and meta["source"] == "filtered"
    assert meta["counts"]["removed_chunks"] == meta["counts"]["candidate_chunks"] > 0
    assert meta["counts"]["rows_kept"] == len(data["observations"])
    # The rows left are exactly the source's rows outside its left-half downward chunks (recomputed here).
    with np.load(tiny_pointmaze, allow_pickle=False) as raw:
        src_xy, src_term = raw["qpos"][:, :2], raw["terminals"]
    bounds = data_filter.chunk_bounds(src_term, 10)
    cand = data_filter.candidate_chunks(src_xy, src_term, bounds, "imbalance", meta["filter"]["x_split"])
    removed = np.zeros(len(src_term), dtype=bool)
    for s, e in bounds[cand]:
        removed[s:e] = True
    with np.load(path, allow_pickle=False) as out, np.load(tiny_pointmaze, allow_pickle=False) as src:
        assert np.array_equal(out["qpos"], src["qpos"][~removed])
        assert np.array_equal(out["actions"], src["actions"][~removed])
    ref, name = resolve_run_dataset(None, str(path), progress=False)
    assert ref.name == path.stem and ref.source == "filtered" and name == "pointmaze-medium-navigate-v0"
    cfg = build_run_config("hiql", ref, name, seed=0)
    assert cfg["env_name"] == "pointmaze-medium-v0" and cfg["dataset"] == path.stem
    # the same filter again is fine; another filter under that name is refused
    data_filter.filter_dataset(dataset=tiny_pointmaze, kind="imbalance", percent=100, seed=0, chunk=10, out=tmp_path)
    with pytest.raises(ProbeError, match="is not this filter"):
        data_filter.filter_dataset(dataset=tiny_pointmaze, kind="imbalance", percent=100, seed=1, chunk=10,
                                   out=tmp_path)
    with pytest.raises(ProbeError, match="whole percent"):
        data_filter.filter_dataset(dataset=tiny_pointmaze, kind="coverage", percent=101, out=tmp_path)
    with pytest.raises(ProbeError, match="unknown filter"):
        data_filter.filter_dataset(dataset=tiny_pointmaze, kind="nope", percent=10, out=tmp_path)


def test_data_filter_command(tiny_pointmaze, tmp_path, capsys):
    from probe.cli.main import main

    assert main(["data", "filter", "--dataset", str(tiny_pointmaze), "--coverage", "50", "--chunk", "10",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "pointmaze-medium-navigate-v0-coverage50" in out and "candidate chunks removed" in out
    assert (tmp_path / "pointmaze-medium-navigate-v0-coverage50.npz").exists()
    assert (tmp_path / "pointmaze-medium-navigate-v0-coverage50-val.npz").exists()
    before = sorted(p.name for p in tmp_path.iterdir())
    for bad in (["--imbalance", "175"], ["--imbalance", "10", "--coverage", "10"], []):
        assert main(["data", "filter", "--dataset", str(tiny_pointmaze), "--out", str(tmp_path), *bad]) == 2
    assert main(["data", "filter", "--dataset", str(tmp_path / "missing.npz"), "--imbalance", "10",
                 "--out", str(tmp_path)]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written by the refused calls


def test_first_trajectories_keeps_whole_trajectories_and_the_source_val(tiny_pointmaze, tmp_path, capsys):
    from probe.cli.main import main

    with np.load(tiny_pointmaze, allow_pickle=False) as raw:
        src = {key: raw[key] for key in raw.files}
    ends = np.flatnonzero(src["terminals"].astype(bool)) + 1
    assert len(ends) >= 3
    result = data_filter.first_trajectories(dataset=tiny_pointmaze, trajectories=2, out=tmp_path)
    path = tmp_path / "pointmaze-medium-navigate-v0-first2.npz"
    assert result["name"] == path.stem and str(path) in result["paths"]
    with np.load(path, allow_pickle=False) as raw:
        got = {key: raw[key] for key in raw.files}
    assert set(got) == set(src)
    for key in src:  # exactly the first two trajectories' rows, terminals included
        assert np.array_equal(got[key], src[key][:ends[1]]), key
    assert (tmp_path / "pointmaze-medium-navigate-v0-first2-val.npz").read_bytes() == \
        datasets.val_path_for(tiny_pointmaze).read_bytes()
    meta = datasets.read_metadata(datasets.metadata_path(path))
    assert meta["filter"] == {"kind": "trajectories", "first": 2} and meta["counts"]["trajectories"] == 2
    assert meta["base_name"] == "pointmaze-medium-navigate-v0"
    before = sorted(p.name for p in tmp_path.iterdir())
    with pytest.raises(ProbeError, match=f"has {len(ends)} trajectories"):
        data_filter.first_trajectories(dataset=tiny_pointmaze, trajectories=len(ends), out=tmp_path)
    assert main(["data", "filter", "--dataset", str(tiny_pointmaze), "--trajectories", "0",
                 "--out", str(tmp_path)]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    # the command writes the same file again (same rule, same source: allowed)
    assert main(["data", "filter", "--dataset", str(tiny_pointmaze), "--trajectories", "2",
                 "--out", str(tmp_path)]) == 0
    assert "the first 2 of" in capsys.readouterr().out
