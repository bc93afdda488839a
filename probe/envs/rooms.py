"""Five identical rooms (paper §5.1, Q1): a grid world for zero-shot skill reuse.

The paper gives only the idea: identical grid-world rooms whose only difference is the
global (x, y) in the state. Everything else here is probe's choice:

- a room is a 9 × 9 block (walls on the border) split by a horizontal wall with one
  doorway, ``ROOM``; the state is the agent's global cell (x, y) = (column, row) as floats;
- rooms are separate (no passage between them), room r's origin is ``room_origin(r)``:
  a row of rooms for the 5-room world, a 5-wide grid for the 20-room one;
- actions are continuous in [-1, 1]²: the agent moves one cell along the axis of the
  largest |component| in its sign, unless a wall is there (then it stays);
- offline data: per room, episodes of a noisy shortest-path oracle (BFS direction with
  probability 1 - ``EPSILON``, else a random direction) to a uniformly drawn goal cell,
  a new goal on arrival (OGBench's navigate protocol); recorded action = the executed
  direction + N(0, ``ACTION_NOISE``), clipped;
- evaluation tasks: five (start, goal) pairs in room coordinates, the same in every
  room; an episode succeeds when the agent stands on the goal cell within ``MAX_STEPS``;
  a room counts as solved when at least ``SOLVED_AT`` of its tasks succeed.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from probe.core import io as pio

ROOM = (
    "#########",
    "#.......#",
    "#.......#",
    "#.......#",
    "####.####",
    "#.......#",
    "#.......#",
    "#.......#",
    "#########",
)
ROOM_SIZE = len(ROOM)
SPACING = ROOM_SIZE + 1  # one empty column between neighbouring rooms
DIRECTIONS = np.array([[1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)  # +x, -x, +y, -y
EPSILON = 0.2
ACTION_NOISE = 0.1
MAX_STEPS = 40
TASKS = (((1, 1), (7, 7)), ((7, 1), (1, 7)), ((4, 7), (4, 1)), ((2, 2), (6, 2)), ((7, 6), (1, 1)))  # ((x, y), (x, y))
SOLVED_AT = 0.8
WORLDS = {5: dict(rooms=5, train_rooms=(0,), per_row=5), 20: dict(rooms=20, train_rooms=(0, 1, 2, 3), per_row=5)}


def room_origin(room: int, per_row: int = 5) -> np.ndarray:
    """Global (x, y) of room ``room``'s top-left corner."""
    return np.array([(room % per_row) * SPACING, (room // per_row) * SPACING], dtype=np.int64)


def free_cells() -> np.ndarray:
    """(n, 2) room-relative (x, y) of every free cell."""
    return np.array([(x, y) for y, row in enumerate(ROOM) for x, c in enumerate(row) if c == "."], dtype=np.int64)


class Rooms:
    """The world of ``n_rooms`` identical rooms: walls, dynamics, shortest-path oracle."""

    def __init__(self, n_rooms: int = 5, per_row: int = 5):
        self.n_rooms, self.per_row = n_rooms, per_row
        self.free = set()
        for r in range(n_rooms):
            for cell in free_cells() + room_origin(r, per_row):
                self.free.add((int(cell[0]), int(cell[1])))

    def room_of(self, xy) -> int:
        """Index of the room containing a global cell."""
        x, y = int(round(xy[0])), int(round(xy[1]))
        return (y // SPACING) * self.per_row + x // SPACING

    def step(self, xy: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Next cell: one cell along the dominant axis of ``action``, if free."""
        axis = int(np.argmax(np.abs(action)))
        move = np.zeros(2, dtype=np.int64)
        move[axis] = 1 if action[axis] >= 0 else -1
        nxt = np.asarray(xy, dtype=np.int64) + move
        return nxt if (int(nxt[0]), int(nxt[1])) in self.free else np.asarray(xy, dtype=np.int64)

    def oracle_direction(self, xy: np.ndarray, goal: np.ndarray) -> int:
        """Index into DIRECTIONS of a first move on a shortest path (BFS from the goal)."""
        dist = self._distances(tuple(int(v) for v in goal))
        here = dist.get((int(xy[0]), int(xy[1])))
        best = None
        for i, d in enumerate(DIRECTIONS):
            n = (int(xy[0] + d[0]), int(xy[1] + d[1]))
            if n in dist and here is not None and dist[n] < here and best is None:
                best = i
        return 0 if best is None else best

    def distance(self, xy, goal) -> int | None:
        """Shortest-path length in moves from cell ``xy`` to cell ``goal`` (BFS over the free cells,
        cached per goal); None when ``xy`` cannot reach it."""
        return self._distances((int(goal[0]), int(goal[1]))).get((int(xy[0]), int(xy[1])))

    def _distances(self, goal: tuple[int, int]) -> dict:
        cache = self.__dict__.setdefault("_bfs", {})
        if goal not in cache:
            dist, queue = {goal: 0}, deque([goal])
            while queue:
                c = queue.popleft()
                for d in DIRECTIONS:
                    n = (c[0] + int(d[0]), c[1] + int(d[1]))
                    if n in self.free and n not in dist:
                        dist[n] = dist[c] + 1
                        queue.append(n)
            cache[goal] = dist
        return cache[goal]


def generate(world: Rooms, rooms: list[int], episodes_per_room: int, episode_steps: int, seed: int = 0) -> dict:
    """Offline navigate data in OGBench's compact layout (``observations``, ``actions``, ``terminals``, ``valids``)."""
    rng = np.random.default_rng(seed)
    cells = free_cells()
    obs, acts, terms = [], [], []
    for r in rooms:
        origin = room_origin(r, world.per_row)
        for _ in range(episodes_per_room):
            xy = cells[rng.integers(len(cells))] + origin
            goal = cells[rng.integers(len(cells))] + origin
            for t in range(episode_steps + 1):
                if np.array_equal(xy, goal):
                    goal = cells[rng.integers(len(cells))] + origin
                i = world.oracle_direction(xy, goal) if rng.random() >= EPSILON else int(rng.integers(4))
                action = np.clip(DIRECTIONS[i] + rng.normal(0.0, ACTION_NOISE, 2), -1.0, 1.0)
                obs.append(xy.astype(np.float32))
                acts.append(action.astype(np.float32))
                terms.append(1.0 if t == episode_steps else 0.0)
                xy = world.step(xy, action)
    terminals = np.asarray(terms, dtype=np.float32)
    return {"observations": np.asarray(obs), "actions": np.asarray(acts), "terminals": terminals,
            "valids": 1.0 - terminals}


def write_dataset(path, data: dict) -> None:
    """Write OGBench-format arrays (``observations``, ``actions``, ``terminals``) atomically."""
    pio.write_npz_atomic(path, {k: data[k] for k in ("observations", "actions", "terminals")})


def evaluate_policy(policy, world: Rooms, rooms: list[int]) -> list[dict]:
    """Per room: success of every task under ``policy(xy, goal) -> action``, and whether the room is solved."""
    out = []
    for r in rooms:
        origin = room_origin(r, world.per_row)
        successes = []
        for start, goal in TASKS:
            xy, g = np.asarray(start) + origin, np.asarray(goal) + origin
            ok = False
            for _ in range(MAX_STEPS):
                xy = world.step(xy, np.asarray(policy(xy, g), dtype=np.float64))
                if np.array_equal(xy, g):
                    ok = True
                    break
            successes.append(float(ok))
        rate = float(np.mean(successes))
        out.append({"room": r, "success": rate, "solved": rate >= SOLVED_AT})
    return out


def evaluate_rooms(agent, world: Rooms, rooms: list[int]) -> list[dict]:
    """Per room: success of every task with the agent's deterministic policy, and whether the room is solved."""
    # torch (~0.7 s) only to evaluate an agent: building the rooms needs none
    import torch

    def policy(xy, goal):
        action, _z = agent.act(torch.as_tensor(xy, dtype=torch.float32)[None],
                               torch.as_tensor(goal, dtype=torch.float32)[None])
        return action[0].numpy()

    return evaluate_policy(policy, world, rooms)


def constant_policy(d: np.ndarray):
    """The policy that always takes the action ``d`` (as float64), whatever the position and goal."""
    return lambda xy, goal: d.astype(np.float64)


def floor_policies(seed: int = 0) -> dict:
    """The trivial policies every result is read against: each constant action, greedy
    move-toward-goal along the axis of the larger remaining distance, and uniform random actions."""
    rng = np.random.default_rng(seed)
    policies = {f"constant {name}": constant_policy(d) for name, d in zip(("+x", "-x", "+y", "-y"), DIRECTIONS)}
    policies["greedy"] = lambda xy, goal: np.asarray(goal, dtype=np.float64) - np.asarray(xy, dtype=np.float64)
    policies["random"] = lambda xy, goal: rng.uniform(-1.0, 1.0, 2)
    return policies


def floors(world: Rooms, rooms: list[int], seed: int = 0) -> dict:
    """Mean success over ``rooms`` of each :func:`floor_policies` policy (and its rooms solved)."""
    out = {}
    for name, policy in floor_policies(seed).items():
        per_room = evaluate_policy(policy, world, rooms)
        out[name] = {"success": float(np.mean([r["success"] for r in per_room])),
                     "solved": int(sum(r["solved"] for r in per_room)), "rooms": len(per_room)}
    return out
