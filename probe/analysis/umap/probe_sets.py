"""Cardinal-direction probe sets for pointmaze (the state-goal pairs of `probe umap`).

Paper Q3 ("Ablating CARL's Design") builds "state-goal pairs corresponding to motion in
cardinal directions" and shows their UMAP by eye. This module makes the two probe sets
(the dataset probe and the fixed probe); :mod:`probe.analysis.umap.metrics` puts numbers on
them. Every rule and threshold below was fixed before any method was compared with it; they
are written into
``metrics.json`` through :func:`rules`.

Conventions: positions are the first two observation coordinates (pointmaze's
observation is exactly (x, y); antmaze's starts with qpos, whose first two are (x, y)), or given
per dataset row (``positions``: a visual maze's frames hold no coordinates, its qpos[:, :2] does);
north is +y, east is +x. Maze cells as :mod:`probe.envs.maze`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from probe.core.errors import ProbeError
from probe.envs.maze import Maze

DIRECTIONS = ("N", "E", "S", "W")
DIRECTION_VECTORS = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]])
DIRECTION_COLORS = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40))  # N, E, S, W (tab10)
PROBES = ("dataset", "fixed")

# --- probe rules (fixed before looking at any method) --------------------------------
MAX_ANGLE_DEG = 15.0  # dataset probe: displacement within 15° of a cardinal direction
MIN_LENGTH_FRAC = 0.5  # dataset probe: |d| >= 0.5 x the median |s_{t+k} - s_t| of all full windows
PATH_STEP_FRAC = 0.05  # fixed probe: the straight path is checked every 0.05 maze cells
CLEARANCE_FRAC = 0.1  # fixed probe: ... and 0.1 maze cells to each side of it
FIXED_CANDIDATE_CAP = 200_000  # fixed probe: starts drawn (seeded) from at most this many dataset states


# Where positions are read (metrics.json "positions"), with the words of the rule: a state maze's observations
# start with (x, y); a visual maze's frames hold no coordinates, and its qpos[:, :2] is the agent's (x, y)
POSITION_RULES = {"observations[:, :2]": "first two observation coordinates (x, y)",
                  "qpos[:, :2]": "qpos[:, :2], the agent's (x, y) (OGBench locomaze's get_xy)"}


def rules(positions: str = "observations[:, :2]") -> dict:
    """The probe rules, as written into ``metrics.json`` (before the metric rules); ``positions``: where the
    positions are read (a key of :data:`POSITION_RULES`)."""
    return {
        "directions": {d: v.tolist() for d, v in zip(DIRECTIONS, DIRECTION_VECTORS)},
        "position": f"{POSITION_RULES[positions]}; N = +y, E = +x",
        "dataset_probe": {
            "pair": "(s_t, s_{t+k}), k of the runs, only full windows (t + k within the trajectory)",
            "max_angle_deg": MAX_ANGLE_DEG,
            "min_length": f"{MIN_LENGTH_FRAC} x median |s_(t+k) - s_t| over all full windows",
            "min_length_frac_of_median": MIN_LENGTH_FRAC,
        },
        "fixed_probe": {
            "pair": "(s, s + L u): s a dataset state, u a cardinal unit vector",
            "length": "L = median length of the dataset probe's displacements",
            "free_path": f"points every {PATH_STEP_FRAC} cells along s -> s + L u, and {CLEARANCE_FRAC} cells to "
                         "each side, all in free maze cells (the real env's maze_map)",
            "path_step_cells": PATH_STEP_FRAC,
            "clearance_cells": CLEARANCE_FRAC,
            "candidate_cap": FIXED_CANDIDATE_CAP,
        },
        "balance": "the same number of pairs per direction (the smallest direction's count if short); "
                   "within a direction, start cells are taken round-robin in a seeded random order, a random "
                   "candidate of each cell per round, so pairs spread over the whole maze",
    }


@dataclasses.dataclass
class ProbeSet:
    """State-goal pairs labelled by cardinal direction (0..3 = N, E, S, W)."""

    name: str
    s: np.ndarray  # (n, obs_dim) states
    g: np.ndarray  # (n, obs_dim) goals
    labels: np.ndarray  # (n,) direction ids
    start_index: np.ndarray  # (n,) dataset index of the start state
    goal_index: np.ndarray  # (n,) dataset index of the goal state, -1 for constructed goals
    info: dict  # thresholds used and counts
    positions: tuple[np.ndarray, np.ndarray] | None = None  # (start, goal) (n, 2) each; None: s[:, :2], g[:, :2]

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def start_xy(self) -> np.ndarray:
        """Start positions (n, 2)."""
        return self.s[:, :2] if self.positions is None else self.positions[0]

    @property
    def goal_xy(self) -> np.ndarray:
        """Goal positions (n, 2)."""
        return self.g[:, :2] if self.positions is None else self.positions[1]

    @property
    def displacement(self) -> np.ndarray:
        """Goal minus start position (n, 2)."""
        return self.goal_xy - self.start_xy


def direction_of(delta: np.ndarray, max_angle_deg: float = MAX_ANGLE_DEG) -> np.ndarray:
    """Cardinal direction id of each displacement (n, 2), or -1 when no direction is within the angle."""
    delta = np.asarray(delta, dtype=np.float64).reshape(-1, 2)
    length = np.linalg.norm(delta, axis=1)
    cos = (delta @ DIRECTION_VECTORS.T) / np.maximum(length, 1e-12)[:, None]
    best = cos.argmax(axis=1)
    ok = (cos.max(axis=1) >= np.cos(np.deg2rad(max_angle_deg))) & (length > 0)
    return np.where(ok, best, -1)


def spread_sample(candidates: np.ndarray, cells: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``n`` candidates, spread over cells: round-robin over cells in a random order.

    Round r takes one random not-yet-taken candidate of every cell (cells in a seeded
    random order); rounds repeat until ``n`` are taken. Returns candidate values.
    """
    candidates = np.asarray(candidates)
    if len(candidates) <= n:
        return candidates[rng.permutation(len(candidates))]
    perm = rng.permutation(len(candidates))
    cand, cell = candidates[perm], np.asarray(cells)[perm]
    uniq, inverse = np.unique(cell, return_inverse=True)
    cell_rank = rng.permutation(len(uniq))[inverse]  # random order of the cells
    order = np.argsort(inverse, kind="stable")
    within = np.empty(len(cand), dtype=np.int64)  # rank of each candidate inside its cell
    sorted_cells = inverse[order]
    first = np.searchsorted(sorted_cells, sorted_cells, side="left")
    within[order] = np.arange(len(cand)) - first
    chosen = np.lexsort((cell_rank, within))[:n]
    return cand[chosen]


def _balance(per_dir: list[np.ndarray], per_direction: int) -> tuple[int, list[str]]:
    counts = [len(c) for c in per_dir]
    n = min(per_direction, *counts)
    warnings = []
    if n < per_direction:
        short = ", ".join(f"{d} {c}" for d, c in zip(DIRECTIONS, counts) if c < per_direction)
        warnings.append(f"only {n} pairs per direction (asked {per_direction}; candidates: {short})")
    if n == 0:
        found = ", ".join(f"{d} {c}" for d, c in zip(DIRECTIONS, counts))
        raise ProbeError(f"no candidate pairs for some direction ({found})")
    return n, warnings


def dataset_probe(obs: np.ndarray, starts: np.ndarray, end_of: np.ndarray, k: int, maze: Maze,
                  per_direction: int, rng: np.random.Generator, positions: np.ndarray | None = None) -> ProbeSet:
    """Real k-step pairs (s_t, s_{t+k}) moving along a cardinal direction.

    ``starts`` are segment starts and ``end_of[t]`` the inclusive end of t's trajectory
    (:class:`probe.data.segments.SegmentIndex`). Only full windows count (t + k <= end). A
    pair is kept when its displacement is within :data:`MAX_ANGLE_DEG` of a direction and at
    least :data:`MIN_LENGTH_FRAC` times the median displacement length of all full windows.
    ``positions`` (N, 2): the (x, y) of every dataset row (None: ``obs[:, :2]``), for observations that are
    not coordinates (frames [N, 64, 64, 3], of which only the chosen pairs' rows are read).
    """
    max_angle_deg, min_length_frac = MAX_ANGLE_DEG, MIN_LENGTH_FRAC
    xy = np.asarray(obs)[:, :2] if positions is None else np.asarray(positions)
    starts = np.asarray(starts, dtype=np.int64)
    full = starts[starts + k <= np.asarray(end_of)[starts]]
    if len(full) == 0:
        raise ProbeError(f"no full {k}-step window in the dataset")
    delta = xy[full + k].astype(np.float64) - xy[full].astype(np.float64)
    length = np.linalg.norm(delta, axis=1)
    median_all = float(np.median(length))
    min_length = min_length_frac * median_all
    direction = direction_of(delta, max_angle_deg)
    keep = (direction >= 0) & (length >= min_length)
    cells = maze.cell_id(xy[full])
    per_dir = [full[keep & (direction == d)] for d in range(4)]
    n, warnings = _balance(per_dir, per_direction)
    chosen, labels = [], []
    for d in range(4):
        cell_of = cells[keep & (direction == d)]
        pick = spread_sample(per_dir[d], cell_of, n, rng)
        chosen.append(pick)
        labels.append(np.full(len(pick), d))
    t = np.concatenate(chosen)
    lab = np.concatenate(labels)
    info = {"k": int(k), "candidates_per_direction": dict(zip(DIRECTIONS, map(int, map(len, per_dir)))),
            "per_direction": int(n), "median_length_all_windows": median_all, "min_length": float(min_length),
            "max_angle_deg": float(max_angle_deg), "full_windows": int(len(full)), "warnings": warnings}
    pair_xy = None if positions is None else (xy[t].astype(np.float64), xy[t + k].astype(np.float64))
    probe = ProbeSet("dataset", np.array(obs[t]), np.array(obs[t + k]), lab, t, t + k, info, pair_xy)
    info["median_length"] = float(np.median(np.linalg.norm(probe.displacement, axis=1)))
    info["start_cells"] = int(len(np.unique(maze.cell_id(probe.start_xy))))
    return probe


def fixed_probe(obs: np.ndarray, starts: np.ndarray, length: float, maze: Maze, per_direction: int,
                rng: np.random.Generator, candidate_cap: int = FIXED_CANDIDATE_CAP) -> ProbeSet:
    """Dataset starts paired with the goal start + ``length`` along each cardinal direction.

    A pair is kept only where the straight path (with its clearance band) stays in free
    cells (:meth:`probe.envs.maze.Maze.path_free`). The goal is the start observation with its (x, y)
    moved, so pairs differ only by where the same local motion happens.
    """
    if not length > 0:
        raise ProbeError(f"fixed probe length must be positive, got {length}")
    obs = np.asarray(obs)
    starts = np.asarray(starts, dtype=np.int64)
    if len(starts) > candidate_cap:
        starts = np.sort(rng.choice(starts, size=candidate_cap, replace=False))
    xy = obs[starts, :2].astype(np.float64)
    cells = maze.cell_id(xy)
    per_dir, free_masks = [], []
    for d in range(4):
        free = maze.path_free(xy, DIRECTION_VECTORS[d] * length, PATH_STEP_FRAC, CLEARANCE_FRAC)
        free_masks.append(free)
        per_dir.append(starts[free])
    n, warnings = _balance(per_dir, per_direction)
    s_list, g_list, lab, idx = [], [], [], []
    for d in range(4):
        pick = spread_sample(per_dir[d], cells[free_masks[d]], n, rng)
        s = obs[pick].copy()
        g = s.copy()
        g[:, :2] = (s[:, :2].astype(np.float64) + DIRECTION_VECTORS[d] * length).astype(g.dtype)
        s_list.append(s)
        g_list.append(g)
        lab.append(np.full(len(pick), d))
        idx.append(pick)
    t = np.concatenate(idx)
    info = {"length": float(length), "candidates": int(len(starts)),
            "candidates_per_direction": dict(zip(DIRECTIONS, map(int, map(len, per_dir)))),
            "per_direction": int(n), "warnings": warnings}
    probe = ProbeSet("fixed", np.concatenate(s_list), np.concatenate(g_list), np.concatenate(lab), t,
                     np.full(len(t), -1, dtype=np.int64), info)
    info["start_cells"] = int(len(np.unique(maze.cell_id(probe.start_xy))))
    return probe


def build_probes(obs: np.ndarray, starts: np.ndarray, end_of: np.ndarray, k: int, maze: Maze,
                 per_direction: int, seed: int, which: tuple[str, ...] = PROBES) -> dict[str, ProbeSet]:
    """Both probe sets (or those named in ``which``); the fixed probe's L is the dataset probe's median."""
    rng = np.random.default_rng(seed)
    ds = dataset_probe(obs, starts, end_of, k, maze, per_direction, rng)
    out = {"dataset": ds} if "dataset" in which else {}
    if "fixed" in which:
        out["fixed"] = fixed_probe(obs, starts, ds.info["median_length"], maze, per_direction, rng)
    return out
