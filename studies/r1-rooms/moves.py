"""R1 post-hoc diagnostic (written after R1's numbers were read; not part of the pre-registration).

Does an agent choose, for the same local (s, g) pair, the same move in a held-out room as in the training room,
and is that move a shortest-path move? Per arm and seed, over every local pair of free cells (s != g):
``same_move_as_room0`` = share of pairs whose executed direction (dominant axis and sign) in room r equals the one
in room 0 (mean over rooms 1-4); ``shortest_path_move_room0`` / ``_heldout`` = share of pairs whose move lowers the
BFS distance to the goal. Reads the trained runs under RUNS (default runs/r1/rooms5) and writes
studies/r1-rooms/moves.json:

    .venv/bin/python studies/r1_moves.py [RUNS]
"""
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
RUNS = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "runs" / "r1" / "rooms5"
from probe.envs import rooms  # noqa: E402
from probe.training.runs import load_agent  # noqa: E402
from probe.analysis.rooms.local_agent import load_local_agent  # noqa: E402

world = rooms.Rooms(5, 5)
cells = rooms.free_cells()
pairs = [(s, g) for s in cells for g in cells if tuple(s) != tuple(g)]
S = np.array([p[0] for p in pairs], dtype=np.float32)
G = np.array([p[1] for p in pairs], dtype=np.float32)


def direction(a: np.ndarray) -> np.ndarray:
    """Index of the executed move per row: 2 * dominant axis + (1 if its sign is negative)."""
    axis = np.argmax(np.abs(a), 1)
    positive = a[np.arange(len(a)), axis] >= 0
    return axis * 2 + (~positive)


def shortest(s_local, g_local, action, origin) -> bool:
    """Whether ``action``, executed by the world's own dynamics (:meth:`probe.envs.rooms.Rooms.step`) from local cell
    ``s_local`` of the room at ``origin``, lowers the BFS distance to local goal ``g_local``."""
    s, g = np.asarray(s_local) + origin, np.asarray(g_local) + origin
    dist = world._distances((int(g[0]), int(g[1])))
    nxt = world.step(s, np.asarray(action, dtype=np.float64))
    return dist[(int(nxt[0]), int(nxt[1]))] < dist[(int(s[0]), int(s[1]))]


def shortest_share(actions: np.ndarray, origin) -> float:
    """Share of the local pairs whose action (one row per pair) is a shortest-path move."""
    return float(np.mean([shortest(si, gi, a, origin) for si, gi, a in zip(S, G, actions)]))


o0 = rooms.room_origin(0)
rows = {"random_policy_expected": {"shortest_path_move": float(np.mean(
    [np.mean([shortest(si, gi, d, o0) for d in rooms.DIRECTIONS]) for si, gi in zip(S, G)]))}}
print("a uniformly random move is a shortest-path move with probability",
      round(rows["random_policy_expected"]["shortest_path_move"], 3), flush=True)
for arm in ["hiql", "hiql+carl", "hiql-phi", "hiql+carl-phi"]:
    agree, opt0, optr = [], [], []
    for seed in range(5):
        d = RUNS / arm / f"seed{seed}"
        agent, _ = (load_local_agent(d) if arm.endswith("-phi") else load_agent(d))
        actions, shares = {}, {}
        for r in range(5):
            o = rooms.room_origin(r)
            with torch.no_grad():
                a, _z = agent.act(torch.as_tensor(S + o.astype(np.float32)), torch.as_tensor(G + o.astype(np.float32)))
            actions[r] = a.numpy()
            shares[r] = shortest_share(actions[r], o)
        moves = {r: direction(actions[r]) for r in actions}
        agree.append(np.mean([np.mean(moves[r] == moves[0]) for r in range(1, 5)]))
        opt0.append(shares[0])
        optr.append(np.mean([shares[r] for r in range(1, 5)]))
    rows[arm] = dict(same_move_as_room0=np.round(agree, 3).tolist(), shortest_path_move_room0=np.round(opt0, 3).tolist(),
                     shortest_path_move_heldout=np.round(optr, 3).tolist())
    print(arm, {k: (round(float(np.mean(v)), 3), v) for k, v in rows[arm].items()}, flush=True)
(ROOT / "studies" / "r1-rooms" / "moves.json").write_text(json.dumps(rows, indent=1) + "\n")
