"""Maze geometry of OGBench's locomaze envs, in one place (maps, cells, positions, walls).

Conventions as OGBench's: a maze map has 1 for a wall and 0 for a free cell; cell (i, j)
is row i (along y) and column j (along x), centred at (j·unit - offset_x, i·unit - offset_y)
(``xy_to_ij``). Used by the probe sets (``probe umap``), the data generators (start and goal
cells) and the evaluation recording (walls and floor).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from probe.envs.ids import make_env


@dataclasses.dataclass(frozen=True)
class Maze:
    """A maze map (1 = wall) with OGBench's cell size and offsets (``xy_to_ij`` conventions)."""

    maze_map: np.ndarray
    unit: float
    offset_x: float
    offset_y: float

    @classmethod
    def from_env(cls, env_name: str) -> "Maze":
        """The maze of a real OGBench locomaze env (e.g. ``pointmaze-medium-v0``)."""
        env = make_env(env_name)
        try:
            return cls.of(env)
        finally:
            env.close()

    @classmethod
    def of(cls, env) -> "Maze":
        """The maze of an open OGBench locomaze env (its ``unwrapped`` map, cell size and offsets)."""
        u = env.unwrapped
        return cls(np.array(u.maze_map), float(u._maze_unit), float(u._offset_x), float(u._offset_y))

    def xy_to_ij(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Vectorised OGBench ``xy_to_ij``: (rows, columns) of positions (..., 2)."""
        xy = np.asarray(xy, dtype=np.float64)
        i = np.floor((xy[..., 1] + self.offset_y + 0.5 * self.unit) / self.unit).astype(np.int64)
        j = np.floor((xy[..., 0] + self.offset_x + 0.5 * self.unit) / self.unit).astype(np.int64)
        return i, j

    def cell_id(self, xy: np.ndarray) -> np.ndarray:
        """One integer per position naming its cell (i * columns + j)."""
        i, j = self.xy_to_ij(xy)
        return i * self.maze_map.shape[1] + j

    def centres(self, cells) -> np.ndarray:
        """(n, 2) world (x, y) centres of cells given as (i, j) pairs."""
        ij = np.asarray(cells, np.float64).reshape(-1, 2)
        return np.stack([ij[:, 1] * self.unit - self.offset_x, ij[:, 0] * self.unit - self.offset_y], axis=1)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the whole map, cell edges included."""
        rows, cols = self.maze_map.shape
        u, ox, oy = self.unit, self.offset_x, self.offset_y
        return (-ox - u / 2, (cols - 1) * u - ox + u / 2, -oy - u / 2, (rows - 1) * u - oy + u / 2)

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """True where a position lies in a free (0) cell inside the map."""
        i, j = self.xy_to_ij(xy)
        rows, cols = self.maze_map.shape
        inside = (i >= 0) & (i < rows) & (j >= 0) & (j < cols)
        free = np.zeros(i.shape, dtype=bool)
        free[inside] = self.maze_map[i[inside], j[inside]] == 0
        return free

    def path_free(self, start: np.ndarray, delta: np.ndarray, step_frac: float, clearance_frac: float) -> np.ndarray:
        """True where the straight path start -> start + delta (and its clearance band) is free.

        ``start`` (n, 2), ``delta`` (n, 2) or (2,). Points are checked every
        ``step_frac`` cells along the path, both ends included, on the centre line and
        ``clearance_frac`` cells to each side.
        """
        start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
        delta = np.broadcast_to(np.asarray(delta, dtype=np.float64), start.shape)
        length = np.linalg.norm(delta, axis=1)
        n_pts = int(np.ceil(length.max(initial=0.0) / (step_frac * self.unit))) + 1
        frac = np.linspace(0.0, 1.0, max(n_pts, 2))
        unit_dir = delta / np.maximum(length, 1e-12)[:, None]
        perp = np.stack([-unit_dir[:, 1], unit_dir[:, 0]], axis=1) * clearance_frac * self.unit
        ok = np.ones(len(start), dtype=bool)
        for side in (-1.0, 0.0, 1.0):
            pts = start[:, None, :] + frac[None, :, None] * delta[:, None, :] + side * perp[:, None, :]
            ok &= self.is_free(pts).all(axis=1)
        return ok


def maze_cells(maze_map: np.ndarray) -> tuple[list, list]:
    """(all free cells, vertex cells) of a maze map, with OGBench's hallway rule
    (``generate_locomaze.py``: a vertex cell is any free cell that is not a straight corridor)."""
    all_cells, vertex_cells = [], []
    for i in range(maze_map.shape[0]):
        for j in range(maze_map.shape[1]):
            if maze_map[i, j] != 0:
                continue
            all_cells.append((i, j))
            vertical_hall = (maze_map[i - 1, j] == 0 and maze_map[i + 1, j] == 0
                             and maze_map[i, j - 1] == 1 and maze_map[i, j + 1] == 1)
            horizontal_hall = (maze_map[i, j - 1] == 0 and maze_map[i, j + 1] == 0
                               and maze_map[i - 1, j] == 1 and maze_map[i + 1, j] == 1)
            if not (vertical_hall or horizontal_hall):
                vertex_cells.append((i, j))
    return all_cells, vertex_cells


def maze_geometry(env) -> dict:
    """The maze layout of an open OGBench locomaze env (``env.unwrapped`` is read), as drawn.

    Returns ``grid`` (the :class:`Maze`: map, cell size, offsets, ``xy_to_ij``),
    ``maze_map`` (rows i along y, columns j along x; 1 = wall), ``unit`` (cell size),
    ``offset`` (x, y) with cell (i, j) centred at (j·unit - offset_x, i·unit - offset_y),
    ``wall_height``, ``walls`` and ``free`` (n, 2) cell centres, and ``bounds``
    (x_min, x_max, y_min, y_max) of the whole map.
    """
    grid = Maze.of(env)
    maze_map, unit = grid.maze_map, grid.unit
    off = np.array([grid.offset_x, grid.offset_y])
    free, _ = maze_cells(maze_map)
    walls = [(i, j) for i in range(maze_map.shape[0]) for j in range(maze_map.shape[1]) if maze_map[i, j] == 1]
    return {"grid": grid, "maze_map": maze_map, "unit": unit, "offset": off,
            "wall_height": float(env.unwrapped._maze_height) * unit, "walls": grid.centres(walls),
            "free": grid.centres(free), "bounds": grid.bounds}
