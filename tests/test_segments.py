"""Segment index edge cases on hand-built trajectories."""

import numpy as np
import pytest
import torch

from probe.core.errors import ProbeError
from probe.data.segments import SegmentBatcher, SegmentIndex, rows, window_len


def make_data(lengths, obs_dim=1, act_dim=1):
    """Compact-format dataset: trajectories of the given lengths, obs = global step index."""
    n = sum(lengths)
    valids = np.ones(n, np.float32)
    ends = np.cumsum(lengths) - 1
    valids[ends] = 0
    obs = np.arange(n, dtype=np.float32)[:, None].repeat(obs_dim, 1)
    actions = (np.arange(n, dtype=np.float32) + 1000)[:, None].repeat(act_dim, 1)
    return {"observations": obs, "actions": actions, "valids": valids, "terminals": 1 - valids}


def test_starts_exclude_last_state_of_each_trajectory():
    idx = SegmentIndex(make_data([5, 4]), k=2)
    assert idx.starts.tolist() == [0, 1, 2, 3, 5, 6, 7]
    assert idx.end_of.tolist() == [4] * 5 + [8] * 4


def test_truncation_goal_and_action_padding_at_trajectory_end():
    idx = SegmentIndex(make_data([5, 4]), k=3)
    t = np.array([0, 3, 6])
    assert idx.goal_indices(t, 3).tolist() == [3, 4, 8]
    # t=3: actions 3, then padded with the last recorded action (index 3 = end - 1)
    assert idx.action_indices(t).tolist() == [[0, 1, 2], [3, 3, 3], [6, 7, 7]]


def test_stride_and_single_action():
    idx = SegmentIndex(make_data([20]), k=8, stride=4)
    assert idx.window_len == 2
    t = np.array([0, 13, 17])
    assert idx.action_indices(t).tolist() == [[0, 4], [13, 17], [17, 18]]
    assert idx.action_indices(t, single=True).tolist() == [[0], [13], [17]]


def test_k_equal_one():
    data = make_data([3, 2])
    idx = SegmentIndex(data, k=1)
    t = idx.starts
    assert idx.goal_indices(t, 1).tolist() == [1, 2, 4]
    assert idx.action_indices(t).tolist() == [[0], [1], [3]]


def test_interior_goal_offsets_cover_one_to_k():
    idx = SegmentIndex(make_data([200]), k=5)
    rng = np.random.default_rng(0)
    t, g = idx.sample(rng, 5000)
    offsets = g - t
    assert offsets.min() >= 1 and offsets.max() <= 5
    assert set(np.unique(offsets[t < 190])) == {1, 2, 3, 4, 5}
    t, g = idx.sample(rng, 100, interior=False)
    assert np.all(g == np.minimum(t + 5, 199))


def test_batcher_gathers_flattened_windows():
    data = make_data([10], obs_dim=2, act_dim=3)
    idx = SegmentIndex(data, k=4, stride=2)
    batch = SegmentBatcher(data, idx).gather(np.array([7]), np.array([9]))
    assert batch["s"].tolist() == [[7, 7]]
    assert batch["g"].tolist() == [[9, 9]]
    # actions 7 and 9 -> clamped to 8 (last recorded action)
    assert batch["a"].tolist() == [[1007] * 3 + [1008] * 3]


def test_k_longer_than_every_trajectory_is_an_error():
    with pytest.raises(ProbeError, match="longer than every trajectory"):
        SegmentIndex(make_data([5, 4]), k=5)


def test_index_memory_is_linear_in_steps():
    n = 200_000
    idx = SegmentIndex(make_data([1000] * (n // 1000), obs_dim=1), k=100, stride=4)
    total = idx.starts.nbytes + idx.end_of.nbytes + idx._end_t.nbytes
    assert total <= 24 * n  # a few integers per step, never n * k * action_dim windows


@pytest.mark.parametrize(("k", "stride", "expected"), [(1, 1, 1), (10, 1, 10), (25, 1, 25), (100, 4, 25), (8, 4, 2)])
def test_window_len_is_the_index_window(k, stride, expected):
    """window_len(k, stride), what a saved run is rebuilt with, is the index's window length and width."""
    idx = SegmentIndex(make_data([120]), k=k, stride=stride)
    assert window_len(k, stride) == idx.window_len == expected
    assert idx.action_indices(idx.starts[:3]).shape == (3, expected)


def test_sample_goals_draws_what_sample_draws_at_its_starts():
    """sample = uniform starts, then sample_goals: the same RNG stream gives the same goals."""
    idx = SegmentIndex(make_data([40, 7, 30]), k=6)
    for interior in (True, False):
        t, g = idx.sample(np.random.default_rng(3), 500, interior)
        rng = np.random.default_rng(3)
        t2 = idx.starts[rng.integers(0, len(idx.starts), size=500)]
        np.testing.assert_array_equal(t2, t)
        np.testing.assert_array_equal(idx.sample_goals(rng, t2, interior), g)


def test_sample_at_keeps_the_given_starts():
    data = make_data([40, 7, 30], obs_dim=2, act_dim=1)
    batcher = SegmentBatcher(data, SegmentIndex(data, k=6))
    t = np.array([0, 38, 40, 44, 45, 70])  # starts: every state but a trajectory's last
    b = batcher.sample_at(np.random.default_rng(0), t)
    np.testing.assert_array_equal(b["s"][:, 0].numpy(), t)
    off = b["g"][:, 0].numpy() - t
    end = batcher.index.end_of[t]
    assert np.all((off >= 1) & (off <= 6) & (t + off <= end))


def test_rows_gathers_on_the_tensor_device():
    x = torch.arange(10.0)[:, None]
    assert rows(x, np.array([3, 0, 3])).tolist() == [[3.0], [0.0], [3.0]]
    assert rows(x, [1, 2]).tolist() == [[1.0], [2.0]]
