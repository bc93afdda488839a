"""Probe rules on hand-built trajectories and mazes; cluster metrics on embeddings with known answers;
maze geometry on hand-built maps."""

from __future__ import annotations

import numpy as np
import pytest

from probe.analysis.umap import metrics as probe_metrics
from probe.analysis.umap import probe_sets
from probe.analysis.umap.probe_sets import CLEARANCE_FRAC, DIRECTION_VECTORS, PATH_STEP_FRAC
from probe.core.errors import ProbeError
from probe.data.segments import SegmentIndex
from probe.envs.maze import Maze, maze_cells

# An open 10x10 room (walls on the border) plus one wall cell at (3, 3); unit 2, cell (1, 1) at xy (0, 0).
OPEN = np.ones((12, 12), dtype=int)
OPEN[1:-1, 1:-1] = 0
OPEN[3, 3] = 1
ROOM = Maze(OPEN, unit=2.0, offset_x=2.0, offset_y=2.0)


def compact(trajectories: list[np.ndarray]) -> dict:
    """OGBench compact-format dict of hand-built (x, y) trajectories (valids 0 on each last state)."""
    obs = np.concatenate(trajectories).astype(np.float32)
    valids = np.concatenate([np.r_[np.ones(len(t) - 1), 0.0] for t in trajectories])
    return {"observations": obs, "actions": np.zeros((len(obs), 2), np.float32), "valids": valids,
            "terminals": 1.0 - valids}


def line(start, heading_deg, speed, steps) -> np.ndarray:
    """A straight trajectory from ``start`` at ``speed`` per step along ``heading_deg`` (0 = east, 90 = north)."""
    h = np.deg2rad(heading_deg)
    return np.asarray(start) + speed * np.arange(steps)[:, None] * np.array([np.cos(h), np.sin(h)])


def test_maze_matches_real_env():
    """The vectorised xy_to_ij and the free-cell test agree with OGBench's pointmaze-medium env."""
    import gymnasium
    import ogbench.locomaze  # noqa: F401

    env = gymnasium.make("pointmaze-medium-v0")
    u = env.unwrapped
    maze = Maze.from_env("pointmaze-medium-v0")
    assert maze.unit == u._maze_unit
    xy = np.random.default_rng(0).uniform(-4, 28, size=(300, 2))
    i, j = maze.xy_to_ij(xy)
    assert [(int(a), int(b)) for a, b in zip(i, j)] == [u.xy_to_ij(p) for p in xy]
    for p, free in zip(xy[:50], maze.is_free(xy[:50])):
        a, b = u.xy_to_ij(p)
        inside = 0 <= a < u.maze_map.shape[0] and 0 <= b < u.maze_map.shape[1]
        assert free == (inside and u.maze_map[a, b] == 0)
    env.close()


def test_path_free_blocks_walls_and_keeps_clearance():
    """A path into a wall cell or out of the map fails; a path grazing a wall within the clearance fails."""
    assert not ROOM.is_free(np.array([[4.0, 4.0]]))[0]  # the wall cell (3, 3) spans x, y in [3, 5]
    starts = np.array([[0.0, 4.0], [0.0, 6.0], [0.0, 5.1], [0.0, 5.5], [16.0, 0.0]])
    ok = ROOM.path_free(starts, np.array([8.0, 0.0]), PATH_STEP_FRAC, CLEARANCE_FRAC)
    # through the wall; a row above it; 0.1 above the wall's top edge (5.0) < clearance 0.2; 0.5 above; off the map
    assert ok.tolist() == [False, True, False, True, False]
    free = ROOM.path_free(np.array([[0.0, 0.0]]), np.array([0.0, 0.0]), PATH_STEP_FRAC, CLEARANCE_FRAC)
    assert free.tolist() == [True]


def test_direction_of_angles():
    """Directions within 15° are labelled; 20° off and diagonals are rejected; N = +y, E = +x."""
    headings = [90, 0, 270, 180, 10, -14, 100, 20, 45, 135]
    delta = np.stack([[np.cos(np.deg2rad(h)), np.sin(np.deg2rad(h))] for h in headings])
    assert probe_sets.direction_of(delta).tolist() == [0, 1, 2, 3, 1, 1, 0, -1, -1, -1]
    assert probe_sets.direction_of(np.zeros((1, 2))).tolist() == [-1]


def test_spread_sample_round_robin_over_cells():
    """Every cell gives one candidate per round before any gives a second."""
    cells = np.array([0] * 100 + [1] * 10 + [2] * 1)
    cand = np.arange(len(cells))
    pick = probe_sets.spread_sample(cand, cells, 12, np.random.default_rng(0))
    counts = np.bincount(cells[pick], minlength=3)
    assert len(set(pick.tolist())) == 12
    assert counts[2] == 1 and sorted(counts[:2].tolist()) == [5, 6]
    assert len(probe_sets.spread_sample(cand[:5], cells[:5], 12, np.random.default_rng(0))) == 5


def hand_built_dataset():
    """Straight runs in the room: 8 per cardinal direction over several cells, plus off-rules runs."""
    trajs = []
    for row in range(4):
        y = 1.0 + 4.0 * row
        trajs.append(line((0.5, y + 0.5), 0, 0.2, 60))  # east, along a row
        trajs.append(line((17.5, y + 1.0), 180, 0.2, 60))  # west
    for col in range(4):
        x = 1.0 + 4.0 * col
        trajs.append(line((x + 0.5, 0.5), 90, 0.2, 60))  # north
        trajs.append(line((x + 1.0, 17.5), 270, 0.2, 60))  # south
    trajs.append(line((0.0, 0.0), 45, 0.2, 60))  # diagonal: never in the dataset probe
    trajs.append(line((0.0, 8.0), 20, 0.2, 60))  # 20° off east: rejected
    trajs.append(line((2.0, 9.0), 8, 0.2, 60))  # 8° off east: accepted as E
    trajs.append(line((10.0, 10.0), 90, 0.01, 60))  # crawling north: too short to be motion
    return compact(trajs)


def test_dataset_probe_rules_on_hand_built_segments():
    """Angles, lengths, balance and labels of the dataset probe on known trajectories."""
    data = hand_built_dataset()
    k = 10
    index = SegmentIndex(data, k)
    probe = probe_sets.dataset_probe(data["observations"], index.starts, index.end_of, k, ROOM, 40,
                                 np.random.default_rng(0))
    assert len(probe) == 160 and np.bincount(probe.labels).tolist() == [40] * 4
    d = probe.displacement
    length = np.linalg.norm(d, axis=1)
    cos = (d * DIRECTION_VECTORS[probe.labels]).sum(1) / length
    assert (cos >= np.cos(np.deg2rad(15)) - 1e-6).all()
    assert (length >= probe.info["min_length"] - 1e-6).all()
    assert probe.info["min_length"] == pytest.approx(0.5 * probe.info["median_length_all_windows"])
    # goals are the real s_{t+k} of full windows in the same trajectory
    assert (probe.goal_index == probe.start_index + k).all()
    assert (probe.goal_index <= index.end_of[probe.start_index]).all()
    np.testing.assert_array_equal(probe.g, data["observations"][probe.goal_index])
    # the off-rules trajectories (diagonal, 20° off, crawling: numbers 16, 17, 19) never appear
    traj_of = np.searchsorted(np.flatnonzero(data["valids"] == 0), probe.start_index)
    assert not np.isin(traj_of, [16, 17, 19]).any()
    assert set(np.unique(traj_of).tolist()) <= set(range(16)) | {18}
    assert probe.info["start_cells"] >= 8  # spread over the room, not one corridor


def test_dataset_probe_balances_to_the_shortest_direction():
    """When a direction has fewer candidates than asked, every direction gets that many, with a warning."""
    data = hand_built_dataset()
    index = SegmentIndex(data, 10)
    probe = probe_sets.dataset_probe(data["observations"], index.starts, index.end_of, 10, ROOM, 10_000,
                                 np.random.default_rng(0))
    counts = np.bincount(probe.labels)
    assert len(set(counts.tolist())) == 1 and counts[0] < 10_000
    assert probe.info["warnings"] and "per direction" in probe.info["warnings"][0]


def test_fixed_probe_goals_and_free_paths():
    """Goals are start + L u; every path is free (checked densely here); starts next to walls are dropped."""
    data = hand_built_dataset()
    obs = data["observations"]
    index = SegmentIndex(data, 10)
    L = 1.5
    probe = probe_sets.fixed_probe(obs, index.starts, L, ROOM, 30, np.random.default_rng(1))
    assert np.bincount(probe.labels).tolist() == [30] * 4
    np.testing.assert_allclose(probe.displacement, DIRECTION_VECTORS[probe.labels] * L, atol=1e-5)
    np.testing.assert_array_equal(probe.s, obs[probe.start_index])
    assert (probe.goal_index == -1).all()
    frac = np.linspace(0, 1, 200)[None, :, None]
    pts = probe.start_xy[:, None, :] + frac * probe.displacement[:, None, :]
    assert ROOM.is_free(pts).all()
    # a start 0.5 below the wall cell's bottom edge (y = 3) cannot go north by 1.5
    blocked = ROOM.path_free(np.array([[4.0, 2.5]]), DIRECTION_VECTORS[0] * L, PATH_STEP_FRAC, CLEARANCE_FRAC)
    assert blocked.tolist() == [False]
    assert probe.info["start_cells"] >= 8
    with pytest.raises(ProbeError):
        probe_sets.fixed_probe(obs, index.starts, 0.0, ROOM, 30, np.random.default_rng(1))


def test_build_probes_uses_dataset_median_for_fixed_length():
    """The fixed probe's L is the median length of the dataset probe's displacements."""
    data = hand_built_dataset()
    index = SegmentIndex(data, 10)
    sets = probe_sets.build_probes(data["observations"], index.starts, index.end_of, 10, ROOM, 20, seed=3)
    med = np.median(np.linalg.norm(sets["dataset"].displacement, axis=1))
    assert sets["fixed"].info["length"] == pytest.approx(med)
    again = probe_sets.build_probes(data["observations"], index.starts, index.end_of, 10, ROOM, 20, seed=3)
    np.testing.assert_array_equal(again["fixed"].s, sets["fixed"].s)


def clustered(n_per=60, noise=0.01, seed=0):
    """Four perfectly separated direction clusters, starts spread uniformly over a 20x20 area."""
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(4), n_per)
    emb = np.eye(8)[labels] + rng.normal(0, noise, (len(labels), 8))
    xy = rng.uniform(0, 20, (len(labels), 2))
    return emb, labels, xy


def test_metrics_perfect_clusters():
    """Separated classes: kNN 1, far-neighbour agreement 1, silhouettes near 1."""
    emb, labels, xy = clustered()
    plane = DIRECTION_VECTORS[labels] * 10 + np.random.default_rng(1).normal(0, 0.1, (len(labels), 2))
    m = probe_metrics.cluster_metrics(emb, labels, xy, maze_unit=2.0, umap_xy=plane)
    assert m["knn_accuracy"] == 1.0 and m["far_agreement"] == 1.0
    assert m["silhouette_embedding"] > 0.95
    assert m["silhouette_umap"] > 0.95


def test_metrics_random_embeddings_are_at_chance():
    """Random embeddings: accuracies near 0.25, silhouettes near 0."""
    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(4), 150)
    emb = rng.normal(size=(600, 16))
    xy = rng.uniform(0, 20, (600, 2))
    m = probe_metrics.cluster_metrics(emb, labels, xy, maze_unit=2.0, umap_xy=rng.normal(size=(600, 2)))
    assert abs(m["knn_accuracy"] - 0.25) < 0.08 and abs(m["far_agreement"] - 0.25) < 0.08
    assert abs(m["silhouette_embedding"]) < 0.05 and abs(m["silhouette_umap"]) < 0.05


def test_far_agreement_removes_locality():
    """An embedding of position alone, with one label per region: kNN is perfect, far agreement is 0."""
    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0], [30.0, 30.0]])
    labels = np.repeat(np.arange(4), 50)
    xy = centres[labels] + rng.uniform(-0.3, 0.3, (200, 2))
    emb = np.concatenate([xy + 100.0, np.ones((200, 1))], axis=1)  # position plus a constant: cosine ~ locality
    assert probe_metrics.knn_vote_accuracy(emb, labels) == 1.0
    far = probe_metrics.knn_vote_accuracy(emb, labels, allowed=probe_metrics.far_mask(xy, 2.0))
    assert far == 0.0


def test_knn_tie_break_goes_to_nearest():
    """With a 1-1 tie among two neighbours, the class of the nearer one wins."""
    emb = np.array([[1.0, 0.0], [1.0, 0.05], [1.0, -0.2], [-1.0, 0.0]])
    labels = np.array([0, 0, 1, 1])
    # query 0's two nearest: 1 (class 0, nearer) and 2 (class 1): a tie, won by class 0 -> correct
    # (the other queries vote as they may; check query 0 alone through a mask that only allows it)
    allowed = np.zeros((4, 4), dtype=bool)
    allowed[0, 1:3] = True
    assert probe_metrics.knn_vote_accuracy(emb[:], labels, k=2, allowed=allowed) == 1.0
    allowed = np.zeros((4, 4), dtype=bool)
    allowed[2, [0, 1]] = True  # query 2 (class 1) sees only class-0 points -> wrong
    assert probe_metrics.knn_vote_accuracy(emb, labels, k=2, allowed=allowed) == 0.0


def test_angle_and_length_thresholds_are_the_recorded_ones():
    """The dataset probe applies the recorded 15° and 0.5 x median, not other values: 14.9° in, 15.1° out,
    and a pair at 0.49 of the median dropped while 0.51 is kept (hand-built two-length dataset)."""
    rules = probe_sets.rules()
    assert rules["dataset_probe"]["max_angle_deg"] == 15.0
    assert rules["dataset_probe"]["min_length_frac_of_median"] == 0.5
    delta = np.array([[np.cos(np.deg2rad(a)), np.sin(np.deg2rad(a))] for a in (14.9, 15.1, 90 - 14.9, 90 + 15.1)])
    assert probe_sets.direction_of(delta).tolist() == [1, -1, 0, -1]
    # east runs moving 1.0 per window (the median) and one at 0.49, one at 0.51 of it: k = 1
    trajs = [line((1.0, 1.0 + 0.2 * r), 0, 1.0, 2) for r in range(5)]
    trajs += [line((1.0, 3.0), 0, 0.49, 2), line((1.0, 3.5), 0, 0.51, 2)]
    trajs += [line((x, 1.0), 90, 1.0, 2) for x in (5.0, 6.0)] + [line((x, 9.0), 270, 1.0, 2) for x in (5.0, 6.0)]
    trajs += [line((9.0, y), 180, 1.0, 2) for y in (5.0, 6.0)]
    data = compact(trajs)
    index = SegmentIndex(data, 1)
    probe = probe_sets.dataset_probe(data["observations"], index.starts, index.end_of, 1, ROOM, 100,
                                     np.random.default_rng(0))
    assert probe.info["median_length_all_windows"] == pytest.approx(1.0)
    assert probe.info["min_length"] == pytest.approx(0.5)
    assert probe.info["candidates_per_direction"] == {"N": 2, "E": 6, "S": 2, "W": 2}  # 5 x 1.0 and the 0.51 one


def test_silhouette_hand_computed():
    """Two classes on a line, {0, 1} and {10, 11}: per-point (b - a) / b = 9.5/10.5, 8.5/9.5, 8.5/9.5, 9.5/10.5."""
    x = np.array([[0.0], [1.0], [10.0], [11.0]])
    want = (2 * 9.5 / 10.5 + 2 * 8.5 / 9.5) / 4
    assert probe_metrics.silhouette(x, np.array([0, 0, 1, 1]), "euclidean") == pytest.approx(want)
    assert np.isnan(probe_metrics.silhouette(x, np.zeros(4, int), "euclidean"))  # one class: undefined


def test_knn_vote_hand_computed():
    """Unit vectors at 0°, 10°, 20° (class 0), 15°, 90°, 100° (class 1), k = 3, by hand: the 15° point's three
    nearest (10°, 20°, 0°) are all class 0, so it alone is wrong -> 5/6; the others vote right."""
    angles = np.deg2rad([0.0, 10.0, 20.0, 15.0, 90.0, 100.0])
    emb = np.stack([np.cos(angles), np.sin(angles)], axis=1) * np.array([[1.0], [2.0], [0.5], [3.0], [1.0], [7.0]])
    labels = np.array([0, 0, 0, 1, 1, 1])
    assert probe_metrics.knn_vote_accuracy(emb, labels, k=3) == pytest.approx(5 / 6)  # cosine: lengths do not count


def test_far_mask_hand_computed():
    """Starts (0, 0), (1, 0), (3, 0) with a minimum of 2: only the pairs 2 or more apart, the boundary included."""
    got = probe_metrics.far_mask(np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]]), 2.0)
    assert got.tolist() == [[False, False, True], [False, False, True], [True, True, False]]


def test_cluster_metrics_far_distance_is_one_maze_cell():
    """Far agreement excludes neighbours closer than one maze cell (maze_unit). Class 0 starts at x = -1.5, 0,
    1.5, class 1 at x = 10. Unit 1: every class-0 query keeps its two class-0 neighbours (3/4 right, the
    class-1 point is outvoted). Unit 2: the middle one loses both (1.5 < 2) and is outvoted too (2/4)."""
    emb = np.array([[1.0, 0.0], [1.0, 0.01], [1.0, -0.01], [0.0, 1.0]])
    labels = np.array([0, 0, 0, 1])
    xy = np.array([[0.0, 0.0], [1.5, 0.0], [-1.5, 0.0], [10.0, 0.0]])
    assert probe_metrics.cluster_metrics(emb, labels, xy, maze_unit=1.0)["far_agreement"] == 0.75
    assert probe_metrics.cluster_metrics(emb, labels, xy, maze_unit=2.0)["far_agreement"] == 0.5


def test_maze_cells_hallways_and_vertices():
    """A plus-shaped map: the centre and the arm ends are vertices, the straight arm cells are hallways."""
    m = np.ones((7, 7), dtype=int)
    m[3, 1:6] = 0
    m[1:6, 3] = 0
    free, vertex = maze_cells(m)
    assert len(free) == 9
    assert sorted(vertex) == [(1, 3), (3, 1), (3, 3), (3, 5), (5, 3)]


def test_maze_cell_centres_and_bounds():
    """Cell (i, j) centres at (j·unit - offset_x, i·unit - offset_y); bounds span the map's outer edges."""
    maze = Maze(np.zeros((3, 4), dtype=int), unit=2.0, offset_x=1.0, offset_y=3.0)
    np.testing.assert_allclose(maze.centres([(0, 0), (2, 3)]), [[-1.0, -3.0], [5.0, 1.0]])
    assert maze.bounds == pytest.approx((-2.0, 6.0, -4.0, 2.0))
    i, j = maze.xy_to_ij(maze.centres([(2, 3)]))
    assert (int(i[0]), int(j[0])) == (2, 3)


def test_separation_metrics_on_planted_clusters():
    """The non-saturating cluster metrics against hand-made cases: a perfect and a shuffled clustering."""
    from probe.analysis.umap import metrics as pm

    rng = np.random.default_rng(0)
    labels = np.repeat(np.arange(4), 40)
    centres = np.eye(4) * 10.0
    emb = centres[labels] + rng.normal(0, 0.1, (160, 4))
    ari, nmi = pm.kmeans_agreement(emb, labels)
    assert ari == pytest.approx(1.0) and nmi == pytest.approx(1.0)
    shuffled = rng.permutation(labels)
    ari_s, _ = pm.kmeans_agreement(emb, shuffled)
    assert abs(ari_s) < 0.1  # chance level
    xy = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 30.0], [30.0, 30.0]])[labels] + rng.normal(0, 0.5, (160, 2))
    n_clusters, h_ari = pm.hdbscan_plane(xy, labels)
    assert n_clusters == 4 and h_ari == pytest.approx(1.0)
    assert pm.knn_purity(xy, labels) == pytest.approx(1.0)
    # kNN purity by hand: two interleaved classes on a line, each point's 2 neighbours are the other class
    line = np.arange(6, dtype=float)[:, None] * np.array([[1.0, 0.0]])
    assert pm.knn_purity(line, np.array([0, 1, 0, 1, 0, 1]), k=2) == pytest.approx((0 + 0 + 0 + 0 + 0.5 + 0.5) / 6)
    assert pm.plane_trustworthiness(emb, emb[:, :2] + emb[:, 2:] * 7) > 0.9


def test_far_map_and_position_leakage_by_hand():
    from probe.analysis.umap import metrics as pm

    # 4 queries, cosine ranks fixed by construction; all pairs allowed
    emb = np.array([[1.0, 0.0], [0.9, 0.1], [0.0, 1.0], [0.1, 0.9]])
    labels = np.array([0, 1, 0, 1])
    allowed = np.ones((4, 4), dtype=bool)
    # unit rows: e1 = (.994, .110), e3 = (.110, .994). Query 0 ranks 1, 3, 2: its one relevant item (2) is
    # third, AP 1/3. Query 1 ranks 0, 3 (cos .220), 2: its relevant item (3) is second, AP 1/2. Queries 2
    # and 3 mirror 0 and 1. Mean AP = (1/3 + 1/2 + 1/3 + 1/2) / 4 = 5/12.
    assert pm.far_map(emb, labels, allowed) == pytest.approx(5 / 12)
    # restricting candidates so that each query sees only its own label: AP 1
    same = labels[:, None] == labels[None, :]
    assert pm.far_map(emb, labels, same) == pytest.approx(1.0)
    # leakage: φ that is the position itself is fully predictive on held-out cells; noise is not
    rng = np.random.default_rng(1)
    xy = rng.uniform(0, 10, (200, 2))
    cells = np.floor(xy).astype(int) @ np.array([1, 100])
    assert pm.position_leakage(np.c_[xy, rng.normal(size=(200, 3))], xy, cells) > 0.99
    assert pm.position_leakage(rng.normal(size=(200, 5)), xy, cells) < 0.1


def test_kmeans_ari_by_hand_on_a_planted_partial_clustering():
    """Four tight groups of 3 points (k-means recovers the groups exactly); the direction labels are the
    groups except that one point of the last group carries label 0. Contingency (label x group):
    [[3,0,0,1],[0,3,0,0],[0,0,3,0],[0,0,0,2]]. Pair counts: Σ C(n_ij, 2) = 3+3+3+0+1 = 10; labels
    row sums 4,3,3,2 -> 6+3+3+1 = 13; groups 3,3,3,3 -> 12; C(12, 2) = 66. Expected = 13·12/66 = 2.3636;
    ARI = (10 − 2.3636) / ((13 + 12)/2 − 2.3636) = 7.6364 / 10.1364 = 0.75336."""
    from probe.analysis.umap import metrics as pm

    centres = np.eye(4) * 5.0
    group = np.repeat(np.arange(4), 3)
    emb = centres[group] + np.random.default_rng(0).normal(0, 0.01, (12, 4))
    labels = group.copy()
    labels[-1] = 0
    ari, nmi = pm.kmeans_agreement(emb, labels)
    expected = 13 * 12 / 66
    assert ari == pytest.approx((10 - expected) / ((13 + 12) / 2 - expected))
    assert 0.0 < nmi < 1.0


def test_embedding_and_seeded_metrics_make_up_cluster_metrics():
    """The split used over UMAP seeds gives exactly the values of cluster_metrics."""
    from probe.analysis.umap import metrics as pm

    emb, labels, xy = clustered(n_per=30)
    plane = DIRECTION_VECTORS[labels] * 10 + np.random.default_rng(1).normal(0, 0.5, (len(labels), 2))
    whole = pm.cluster_metrics(emb, labels, xy, maze_unit=2.0, umap_xy=plane, seed=3)
    parts = dict(pm.embedding_metrics(emb, labels, xy, 2.0), **pm.seeded_metrics(emb, labels, plane, 3))
    assert set(whole) == set(pm.METRICS) | set(pm.SEPARATION_METRICS)
    assert all(whole[k] == parts[k] for k in whole)
