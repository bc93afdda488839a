"""OGBench's goal sampling for hierarchical agents (its ``GCDataset``/``HGCDataset``).

OGBench trains HIQL on its *compact* dataset layout (``compact_dataset=True`` in
``impls/utils/env_utils.py``), the layout probe loads too (:func:`probe.data.datasets.load_dataset`):
no ``next_observations``; ``valids`` = 0 on each trajectory's last state s_L, and
``terminals`` = 1 on both s_{L-1} and s_L. So in OGBench and here alike:

- transition starts t: uniform over valid states (every state but each trajectory's last);
- ``final[t]``: the last *valid* state of t's trajectory (s_{L-1}), OGBench's
  ``terminal_locs[searchsorted(terminal_locs, idxs)]`` (the first terminal at or after t);
- random goals: uniform over valid states.

Value goals: the current state with p_cur, else a future state of the trajectory with
p_traj / (1 - p_cur) (geometric offsets ~ Geom(1 - γ), clipped to ``final``) or a random
state. Reward ``0`` if the goal is the current state else ``-1``; mask ``0`` there.
Low-level actor goal: ``min(t + subgoal_steps, final)``. High-level actor goal: a
future state (uniform between t+1 and ``final``) or, with p_random, a random state;
its target ``min(t + subgoal_steps, goal)`` (``min(t + subgoal_steps, final)`` for
random goals).
"""
from __future__ import annotations

import numpy as np
import torch

from probe.core.devices import to_device
from probe.core.errors import ProbeError
from probe.data.datasets import dataset_bounds
from probe.data.observations import gather, obs_tensor
from probe.data.segments import SegmentBatcher, SegmentIndex, rows


class HGCSampler:
    """Index sampler reproducing ``HGCDataset.sample`` on a compact OGBench dataset."""

    def __init__(self, data: dict, cfg: dict):
        for prefix in ("value", "actor"):
            total = sum(cfg[f"{prefix}_p_{w}goal"] for w in ("cur", "traj", "random"))
            if not np.isclose(total, 1.0):
                raise ProbeError(f"{prefix} goal probabilities sum to {total}, not 1")
        self.cfg = cfg
        starts, ends = dataset_bounds(data)
        lengths = ends - starts + 1
        if lengths.min() < 2:
            raise ProbeError("a trajectory has a single state: no transition to sample")
        n = len(data["observations"])
        self.valid = np.flatnonzero(np.asarray(data["valids"]) > 0).astype(np.int64)
        # final[t]: last valid state (s_{L-1}) of t's trajectory, for every index t.
        self.final = np.repeat((ends - 1).astype(np.int64), lengths)
        assert len(self.final) == n

    def random_states(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """Uniform draws over valid states (OGBench's ``get_random_idxs``)."""
        return self.valid[rng.integers(0, len(self.valid), size=size)]

    def uniform_future(self, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
        """OGBench's uniform future goal: round(min(t+1, final)·d + final·(1-d)), d ~ U[0, 1)."""
        final = self.final[t]
        d = rng.random(len(t))
        return np.round(np.minimum(t + 1, final) * d + final * (1 - d)).astype(np.int64)

    def geometric_future(self, rng: np.random.Generator, t: np.ndarray) -> np.ndarray:
        """min(t + Geom(1 - γ), final): offsets in [1, ∞)."""
        offsets = rng.geometric(p=1.0 - self.cfg["discount"], size=len(t))
        return np.minimum(t + offsets, self.final[t])

    def sample_goals(self, rng: np.random.Generator, t: np.ndarray, p_cur: float, p_traj: float,
                     geom: bool) -> np.ndarray:
        """Goals for starts ``t``: current state, future state of the trajectory, or random state."""
        random_goals = self.random_states(rng, len(t))
        future = self.geometric_future(rng, t) if geom else self.uniform_future(rng, t)
        goals = np.where(rng.random(len(t)) < p_traj / (1.0 - p_cur + 1e-6), future, random_goals)
        return np.where(rng.random(len(t)) < p_cur, t, goals)

    def sample(self, rng: np.random.Generator, batch_size: int, t: np.ndarray | None = None) -> dict:
        """Index arrays of one batch: starts, next states, value/low/high goals, high targets; rewards, masks."""
        c = self.cfg
        if t is None:
            t = self.random_states(rng, batch_size)
        value_goals = self.sample_goals(rng, t, c["value_p_curgoal"], c["value_p_trajgoal"], c["value_geom_sample"])
        success = (t == value_goals).astype(np.float32)
        final = self.final[t]
        low_goals = np.minimum(t + c["subgoal_steps"], final)
        high_traj = self.geometric_future(rng, t) if c["actor_geom_sample"] else self.uniform_future(rng, t)
        high_random = self.random_states(rng, len(t))
        pick_random = rng.random(len(t)) < c["actor_p_randomgoal"]
        high_goals = np.where(pick_random, high_random, high_traj)
        high_targets = np.where(pick_random, low_goals, np.minimum(t + c["subgoal_steps"], high_traj))
        return {
            "t": t, "next": t + 1, "value_goals": value_goals, "low_goals": low_goals,
            "high_goals": high_goals, "high_targets": high_targets,
            "rewards": success - (1.0 if c["gc_negative"] else 0.0), "masks": 1.0 - success,
        }


class AgentBatcher:
    """Tensor batches for the hierarchical agents: OGBench's goals plus a CARL segment per start.

    The segment part (for the auxiliary objective, paper Algorithm 2) is drawn by a
    :class:`probe.data.segments.SegmentBatcher` at the starts t of the HIQL part: goal s_{t+i}
    with i ~ U{1..k} (or i = k without ``interior``), the action window a_t, a_{t+stride},
    ... padded at trajectory ends. With ``aux_data``, segments come from that dataset
    instead, at their own uniform starts.
    """

    def __init__(self, data: dict, cfg: dict, device: str = "cpu", with_segments: bool = True,
                 aux_data: dict | None = None):
        self.cfg = cfg
        self.sampler = HGCSampler(data, cfg)
        self.segments = None  # segments of ``data`` at the HIQL starts
        self.aux_batcher = None  # segments from another dataset (own starts), when given
        if with_segments:
            self.segments = SegmentBatcher(data, SegmentIndex(data, cfg["k"], cfg["stride"]), device)
            if aux_data is not None:
                self.aux_batcher = SegmentBatcher(aux_data, SegmentIndex(aux_data, cfg["k"], cfg["stride"]), device)
            self.obs, self.actions = self.segments.obs, self.segments.actions
        else:
            self.obs = obs_tensor(data["observations"], device)  # frames stay uint8 (and on the CPU)
            self.actions = torch.as_tensor(data["actions"], dtype=torch.float32, device=device)
        self.device = device

    def gather(self, idx: dict) -> dict:
        """Tensors for the index arrays of :meth:`HGCSampler.sample` (frames as uint8 batches on the device)."""
        batch = {key: gather(self.obs, idx[name], self.device) for key, name in FRAME_KEYS.items()}
        batch["actions"] = rows(self.actions, idx["t"])
        batch.update({key: to_device(np.asarray(idx[key], dtype=np.float32), self.device)
                      for key in ("rewards", "masks")})
        return batch

    def sample(self, rng: np.random.Generator, batch_size: int, aux: bool = False, single: bool = False,
               aux_rng: np.random.Generator | None = None) -> dict:
        """One training batch; with ``aux``, the segment part too (``aux_goals``, ``aux_actions``).

        ``aux_rng``: the generator of the segment part's own draws (default ``rng``). Training
        passes a stream of its own (:func:`aux_stream`), so that an agent with an auxiliary
        objective sees the same HIQL batches as the same agent without it (common random
        numbers for paired comparisons).
        """
        idx = self.sampler.sample(rng, batch_size)
        batch = self.gather(idx)
        if not aux:
            return batch
        if self.segments is None:
            raise ProbeError("this batcher was built without segments (with_segments=False): no auxiliary part")
        interior = self.cfg.get("interior", True)
        aux_rng = rng if aux_rng is None else aux_rng
        if self.aux_batcher is not None:
            seg = self.aux_batcher.sample(aux_rng, batch_size, single=single, interior=interior)
            batch["aux_observations"] = seg["s"]
        else:
            seg = self.segments.sample_at(aux_rng, idx["t"], single=single, interior=interior)
        batch.update(aux_goals=seg["g"], aux_actions=seg["a"])
        return batch


# The batch's observation entries and the index each is gathered at (the order of the batch dict's keys).
FRAME_KEYS = {"observations": "t", "next_observations": "next", "value_goals": "value_goals",
              "low_goals": "low_goals", "high_goals": "high_goals", "high_targets": "high_targets"}
AUX_STREAM = 0xA0C  # spawn key of the auxiliary sampler's stream (any constant other runs do not use)


def aux_stream(seed: int, step: int) -> np.random.Generator:
    """The auxiliary sampler's generator at one training step: a function of (seed, step) only.

    Being stateless, it needs no checkpoint of its own: a resumed run draws the same segments
    as an uninterrupted one, and the main sampler's stream is untouched by the auxiliary draws.
    """
    return np.random.default_rng([int(seed), AUX_STREAM, int(step)])

