"""R1 post-hoc diagnostic (written after R1's numbers were read; not part of the pre-registration).

Does an agent choose, for the same local (s, g) pair, the same move in a held-out room as in the training room,
and is that move a shortest-path move? Per arm and seed, over every local pair of free cells (s != g):
``same_move_as_room0`` = share of pairs whose executed direction (dominant axis and sign) in room r equals the one
in room 0 (mean over rooms 1-4); ``shortest_path_move_room0`` / ``_heldout`` = share of pairs whose move lowers the
BFS distance to the goal. Reads the trained runs under RUNS (default runs/r1/rooms5), writes moves.json beside this
file (or OUT) and prints what moves-stdout.txt holds:

    .venv/bin/python studies/r1-rooms/moves.py [RUNS [OUT]]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from probe.analysis.rooms.local_agent import load_local_agent
from probe.envs import rooms
from probe.training.runs import load_agent

HERE = Path(__file__).resolve().parent
ARMS = ("hiql", "hiql+carl", "hiql-phi", "hiql+carl-phi")
SEEDS = range(5)
WORLD = rooms.Rooms(5, 5)


def local_pairs() -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair of distinct free room cells (room-relative), as float32 (n, 2) starts and goals."""
    cells = rooms.free_cells()
    pairs = [(s, g) for s in cells for g in cells if tuple(s) != tuple(g)]
    return (np.array([p[0] for p in pairs], dtype=np.float32), np.array([p[1] for p in pairs], dtype=np.float32))


def direction(a: np.ndarray) -> np.ndarray:
    """Index of the executed move per row: 2 * dominant axis + (1 if its sign is negative)."""
    axis = np.argmax(np.abs(a), 1)
    positive = a[np.arange(len(a)), axis] >= 0
    return axis * 2 + (~positive)


def shortest(s_local, g_local, action, origin) -> bool:
    """Whether ``action``, executed by the world's own dynamics (:meth:`probe.envs.rooms.Rooms.step`) from local cell
    ``s_local`` of the room at ``origin``, lowers the BFS distance (:meth:`probe.envs.rooms.Rooms.distance`) to
    local goal ``g_local``."""
    s, g = np.asarray(s_local) + origin, np.asarray(g_local) + origin
    nxt = WORLD.step(s, np.asarray(action, dtype=np.float64))
    return WORLD.distance(nxt, g) < WORLD.distance(s, g)


def shortest_share(starts, goals, actions: np.ndarray, origin) -> float:
    """Share of the local pairs whose action (one row per pair) is a shortest-path move."""
    return float(np.mean([shortest(si, gi, a, origin) for si, gi, a in zip(starts, goals, actions)]))


def arm_row(runs: Path, arm: str, starts, goals) -> dict:
    """The three shares of one arm, one value per seed (rounded to 3 decimals)."""
    agree, opt0, optr = [], [], []
    for seed in SEEDS:
        d = runs / arm / f"seed{seed}"
        agent, _ = load_local_agent(d) if arm.endswith("-phi") else load_agent(d)
        actions, shares = {}, {}
        for r in range(5):
            o = rooms.room_origin(r)
            with torch.no_grad():
                a, _z = agent.act(torch.as_tensor(starts + o.astype(np.float32)),
                                  torch.as_tensor(goals + o.astype(np.float32)))
            actions[r] = a.numpy()
            shares[r] = shortest_share(starts, goals, actions[r], o)
        moves = {r: direction(actions[r]) for r in actions}
        agree.append(np.mean([np.mean(moves[r] == moves[0]) for r in range(1, 5)]))
        opt0.append(shares[0])
        optr.append(np.mean([shares[r] for r in range(1, 5)]))
    return dict(same_move_as_room0=np.round(agree, 3).tolist(), shortest_path_move_room0=np.round(opt0, 3).tolist(),
                shortest_path_move_heldout=np.round(optr, 3).tolist())


def main(argv: list[str]) -> int:
    """Measure every arm under ``argv[0]`` (default runs/r1/rooms5) and write ``argv[1]`` (default moves.json here)."""
    runs = Path(argv[0]) if argv else HERE.parents[1] / "runs" / "r1" / "rooms5"
    out = Path(argv[1]) if len(argv) > 1 else HERE / "moves.json"
    starts, goals = local_pairs()
    o0 = rooms.room_origin(0)
    rows = {"random_policy_expected": {"shortest_path_move": float(np.mean(
        [np.mean([shortest(si, gi, d, o0) for d in rooms.DIRECTIONS]) for si, gi in zip(starts, goals)]))}}
    print("a uniformly random move is a shortest-path move with probability",
          round(rows["random_policy_expected"]["shortest_path_move"], 3), flush=True)
    for arm in ARMS:
        rows[arm] = arm_row(runs, arm, starts, goals)
        print(arm, {k: (round(float(np.mean(v)), 3), v) for k, v in rows[arm].items()}, flush=True)
    out.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
