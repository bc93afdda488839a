"""Probes of the rooms experiment beyond success (``studies/r1-rooms/preregistration.md``).

- :func:`invariance`: is φ translation invariant? The mean cos(φ(s, g), φ(s + Δ, g + Δ)) over
  every local pair (s, g) of free room cells (s ≠ g) and every pair of distinct rooms, Δ the
  difference of their origins; beside it the same mean over unrelated pairs (chance).
- :func:`oracle_subgoal_policy`: the low-level actor alone, the subgoal given: w = the state
  ``subgoal_steps`` moves ahead on a shortest path to the goal (the goal when closer), and
  a = π^ℓ([s; φ(s, w)]) (Algorithm 2) or π^ℓ(φ(s, w)) for the φ-input variant.
"""

from __future__ import annotations

import itertools

import numpy as np
import torch

from probe.envs import rooms as rooms_world

INVARIANCE_CHANCE_SEED = 0  # the permutation that draws the unrelated pairs


def local_pairs() -> tuple[np.ndarray, np.ndarray]:
    """Every ordered (s, g) of distinct free room cells, room-relative: two (n, 2) integer arrays."""
    cells = rooms_world.free_cells()
    pairs = [(a, b) for a, b in itertools.product(range(len(cells)), repeat=2) if a != b]
    idx = np.asarray(pairs, dtype=np.int64)
    return cells[idx[:, 0]], cells[idx[:, 1]]


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)


def invariance(embed, world: rooms_world.Rooms, room_ids: list[int]) -> dict:
    """``{"mean_cos", "chance_cos", "pairs", "room_pairs"}`` for ``embed(s, g) -> (n, d)`` numpy arrays.

    ``mean_cos``: over every local pair and every unordered pair of distinct rooms in
    ``room_ids``, cos(φ(s + o_r, g + o_r), φ(s + o_q, g + o_q)). ``chance_cos``: the same rooms
    with the second room's pairs permuted (a fixed seeded permutation), what unrelated pairs give.
    """
    s, g = local_pairs()
    emb = {}
    for r in room_ids:
        origin = rooms_world.room_origin(r, world.per_row)
        emb[r] = _unit(np.asarray(embed((s + origin).astype(np.float32), (g + origin).astype(np.float32)),
                                  dtype=np.float64))
    perm = np.random.default_rng(INVARIANCE_CHANCE_SEED).permutation(len(s))
    same, chance = [], []
    for r, q in itertools.combinations(room_ids, 2):
        same.append(float((emb[r] * emb[q]).sum(1).mean()))
        chance.append(float((emb[r] * emb[q][perm]).sum(1).mean()))
    return {"mean_cos": float(np.mean(same)) if same else None,
            "chance_cos": float(np.mean(chance)) if chance else None,
            "pairs": int(len(s)), "room_pairs": len(same)}


def encoder_embed(encoder):
    """``embed(s, g)`` with numpy in and out, for :func:`invariance`, from a module with ``embed``."""
    def embed(s: np.ndarray, g: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return encoder.embed(torch.as_tensor(s), torch.as_tensor(g)).numpy()
    return embed


def oracle_subgoal(world: rooms_world.Rooms, xy: np.ndarray, goal: np.ndarray, steps: int) -> np.ndarray:
    """The cell ``steps`` moves ahead of ``xy`` on a shortest path to ``goal`` (the goal when it is closer)."""
    here = np.asarray(xy, dtype=np.int64)
    goal = np.asarray(goal, dtype=np.int64)
    for _ in range(steps):
        if np.array_equal(here, goal):
            break
        here = world.step(here, rooms_world.DIRECTIONS[world.oracle_direction(here, goal)].astype(np.float64))
    return here


def oracle_subgoal_policy(agent, world: rooms_world.Rooms, steps: int, phi_only: bool):
    """``policy(xy, goal)`` for :func:`probe.envs.rooms.evaluate_policy`: the agent's low-level actor on
    φ(s, w) with w from :func:`oracle_subgoal`; fed [s; φ] (Algorithm 2) or φ alone (``phi_only``)."""
    def policy(xy, goal):
        w = oracle_subgoal(world, xy, goal, steps)
        s = torch.as_tensor(np.asarray(xy, dtype=np.float32))[None]
        with torch.no_grad():
            z = agent.goal_rep(s, torch.as_tensor(w.astype(np.float32))[None])
            x = z if phi_only else torch.cat([s, z], dim=-1)
            return agent.low_actor(x)[0].clamp(-1.0, 1.0).numpy()
    return policy
