"""Decode a hierarchical agent's proposed subgoal representations to maze positions.

The high-level actor proposes z ≈ φ([s; w]) (length-normalised), a representation of
the waypoint w it wants to reach from s, not w itself. The decoding is a nearest
neighbour among candidate waypoints: a fixed, seeded sample of observations from the
run's training dataset (``config.json``'s ``dataset_path``). For a state s_t and its
proposed z_t, every candidate w_j is embedded as φ([s_t; w_j]) and the decoded subgoal
is the candidate of highest cosine similarity with z_t; its position is the candidate's
first two coordinates (the agent's x-y in every OGBench locomaze observation: point,
ant and humanoid). The one mechanism serves every locomaze env, since dataset
observations are full states of that env; a decoded position is always one the dataset
visited, so it lies in a free part of the maze.

Cost: one φ forward pass over the candidates per decoded step, so steps are decoded
every ``every`` steps only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from probe.core.errors import ProbeError
from probe.data import datasets

DEFAULT_CANDIDATES = 2000
DEFAULT_EVERY = 25


def load_waypoints(dataset_path: str | Path | None, n: int = DEFAULT_CANDIDATES, seed: int = 0,
                   obs_dim: int | None = None) -> np.ndarray:
    """A seeded sample of ``n`` observations (rows) of a dataset file: the candidate waypoints.

    Reads the dataset members probe reads, with every check of a training dataset, and keeps the observations.
    Raises :class:`ProbeError` naming the path when the file is missing or has no usable
    observations (or observations of another width than ``obs_dim``).
    """
    if n < 1:
        raise ProbeError(f"--decode-candidates must be at least 1, got {n}")
    if not dataset_path:
        raise ProbeError("the run's config.json has no dataset_path: no observations to decode subgoals with")
    path = Path(dataset_path)
    if not path.exists():
        raise ProbeError(f"dataset for decoding subgoals not found: {path} (the run's config.json dataset_path)")
    # the run's config names the file: it gets every check a dataset gets before anything is read
    obs = np.asarray(datasets.read_members(path)["observations"], dtype=np.float32)
    if obs.ndim != 2 or len(obs) == 0 or obs.shape[1] < 2:
        raise ProbeError(f"{path}: observations of shape {obs.shape}, need (N, >= 2) to decode subgoals")
    if obs_dim is not None and obs.shape[1] != obs_dim:
        raise ProbeError(f"{path}: observations have {obs.shape[1]} dims, the agent {obs_dim}")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(obs), size=min(n, len(obs)), replace=False))
    return obs[idx]


@torch.no_grad()
def decode_subgoals(encoder, states: np.ndarray, subgoals: np.ndarray, waypoints: np.ndarray,
                    every: int = DEFAULT_EVERY) -> dict:
    """Decode the subgoals proposed at steps 0, every, 2·every, … of one episode.

    ``encoder(s, g)`` is the agent's φ (``agent.encoder``); ``states`` (T+1, obs_dim) and
    ``subgoals`` (T, rep_dim) as ``probe.evaluation.evaluate.run_episode`` records them (z_t is proposed
    at ``states[t]``); ``waypoints`` (M, obs_dim) from :func:`load_waypoints`.

    Returns ``steps`` (K,), ``xy`` (K, 2) decoded positions, ``index`` (K,) the chosen
    candidate rows and ``cosine`` (K,) their cosine similarity with z_t.
    """
    if every < 1:
        raise ProbeError(f"--decode-every must be at least 1, got {every}")
    subgoals = np.asarray(subgoals, np.float32)
    steps = np.arange(0, len(subgoals), every)
    w = torch.as_tensor(np.asarray(waypoints, np.float32))
    index = np.empty(len(steps), np.int64)
    cosine = np.empty(len(steps), np.float32)
    for k, t in enumerate(steps):
        s = torch.as_tensor(np.asarray(states[t], np.float32)).expand(len(w), -1)
        reps = encoder(s, w)
        z = torch.as_tensor(subgoals[t])
        cos = (reps @ z) / (torch.linalg.vector_norm(reps, dim=-1) * torch.linalg.vector_norm(z)).clamp_min(1e-12)
        j = int(torch.argmax(cos))
        index[k], cosine[k] = j, float(cos[j])
    xy = np.asarray(waypoints, np.float32)[index, :2] if len(steps) else np.zeros((0, 2), np.float32)
    return {"steps": steps, "xy": xy, "index": index, "cosine": cosine}
