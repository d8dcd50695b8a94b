"""The paper's three point-maze layouts and the geometry queries on them.

A maze is a grid of square cells (``1`` wall, ``0`` free, ``R`` the robot's start
cell). Row index ``i``, column index ``j``; cell ``(i, j)`` has its centre at
``(x, y) = (cell_size * j - x_R, cell_size * i - y_R)``, so the start cell sits at
the origin and ``y`` grows with the row index. The grids, goals, extents and horizons
are the ones of the DiCuRL paper's Table 2 (mujoco_maze's ``PointUMaze``,
``PointNMaze`` and ``PointSpiralMaze``, paper Supp. C).

Everything here is plain numpy: the environment, the drawing code and the curriculum
code all ask the same :class:`MazeSpec` whether a point is free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import networkx as nx
import numpy as np

__all__ = [
    "AGENT_RADIUS",
    "MAZES",
    "MazeSpec",
    "N_MAZE",
    "PATH_SUBCELLS",
    "SPIRAL_MAZE",
    "U_MAZE",
    "get_maze",
]

#: Radius of the point agent used for wall collisions (mujoco_maze's point).
AGENT_RADIUS = 0.4

#: Sub-cells per cell side of the grid :meth:`MazeSpec.path_distance` measures on. Odd, so
#: that every cell centre (the start, the goals) is a sub-cell centre.
PATH_SUBCELLS = 5


def _readonly(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class MazeSpec:
    """An immutable description of one point maze.

    Args:
        name (str): the maze's name, e.g. ``"PointUMaze"``; the gymnasium id is
            ``f"{name}-v0"``.
        grid (tuple of str): one string per row, ``"1"`` wall, ``"0"`` free,
            ``"R"`` the (free) start cell. Row 0 is the lowest ``y``.
        goal (tuple of float): the nominal desired goal ``(x, y)``.
        horizon (int): episode length in env steps.
        cell_size (float, optional): side of a cell. Defaults to ``4.0``.

    Examples:
        >>> from torchrl_dicurl.envs.layouts import U_MAZE
        >>> U_MAZE.cell_center(3, 1)
        (0.0, 8.0)
        >>> U_MAZE.goal_low, U_MAZE.goal_high
        (array([-2., -2.]), array([10., 10.]))
        >>> U_MAZE.is_feasible([[0.0, 0.0], [0.0, 4.0]])
        array([ True, False])
    """

    name: str
    grid: tuple[str, ...]
    goal: tuple[float, float]
    horizon: int
    cell_size: float = 4.0

    def __post_init__(self) -> None:
        widths = {len(row) for row in self.grid}
        if len(widths) != 1:
            raise ValueError(f"{self.name}: grid rows have different lengths {sorted(widths)}")
        if set("".join(self.grid)) - set("01R"):
            raise ValueError(f"{self.name}: grid may only contain '0', '1' and 'R'")
        if "".join(self.grid).count("R") != 1:
            raise ValueError(f"{self.name}: grid needs exactly one start cell 'R'")

    # ------------------------------------------------------------------ grid
    @property
    def env_id(self) -> str:
        """The gymnasium id, ``f"{name}-v0"``."""
        return f"{self.name}-v0"

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, columns)`` of the grid."""
        return len(self.grid), len(self.grid[0])

    @cached_property
    def walls(self) -> np.ndarray:
        """Boolean ``(rows, columns)`` array, ``True`` on wall cells (read-only)."""
        return _readonly(np.array([[c == "1" for c in row] for row in self.grid]))

    @cached_property
    def start_cell(self) -> tuple[int, int]:
        """``(i, j)`` of the ``R`` cell."""
        for i, row in enumerate(self.grid):
            if "R" in row:
                return i, row.index("R")
        raise AssertionError("unreachable: __post_init__ checks for 'R'")

    @property
    def start(self) -> tuple[float, float]:
        """The nominal start ``(x, y)``; the origin by construction."""
        return self.cell_center(*self.start_cell)

    def cell_center(self, i: int, j: int) -> tuple[float, float]:
        """World ``(x, y)`` of the centre of cell ``(i, j)``."""
        i_r, j_r = self.start_cell
        return float(self.cell_size * (j - j_r)), float(self.cell_size * (i - i_r))

    def cell_index(self, points: np.ndarray | list) -> np.ndarray:
        """Integer ``(..., 2)`` array of the ``(i, j)`` cell containing each point.

        Points outside the grid get indices outside ``[0, rows) x [0, columns)``.
        """
        points = np.asarray(points, dtype=np.float64)
        i_r, j_r = self.start_cell
        half = self.cell_size / 2
        j = np.floor((points[..., 0] + half) / self.cell_size).astype(np.int64) + j_r
        i = np.floor((points[..., 1] + half) / self.cell_size).astype(np.int64) + i_r
        return np.stack([i, j], axis=-1)

    @cached_property
    def wall_centers(self) -> np.ndarray:
        """``(n_walls, 2)`` world centres of the wall cells (read-only)."""
        cells = np.argwhere(self.walls)
        return _readonly(np.array([self.cell_center(i, j) for i, j in cells], dtype=np.float64))

    @cached_property
    def free_cells(self) -> tuple[tuple[int, int], ...]:
        """``(i, j)`` of every free cell (including the start cell)."""
        return tuple((int(i), int(j)) for i, j in np.argwhere(~self.walls))

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` corners of the whole grid, outer walls included."""
        rows, cols = self.shape
        low = np.array(self.cell_center(0, 0)) - self.cell_size / 2
        high = np.array(self.cell_center(rows - 1, cols - 1)) + self.cell_size / 2
        return _readonly(low), _readonly(high)

    # --------------------------------------------------------------- extents
    @cached_property
    def goal_low(self) -> np.ndarray:
        """Lower corner of the maze extents (bounding box of the free cells)."""
        centers = np.array([self.cell_center(i, j) for i, j in self.free_cells])
        return _readonly(centers.min(axis=0) - self.cell_size / 2)

    @cached_property
    def goal_high(self) -> np.ndarray:
        """Upper corner of the maze extents (bounding box of the free cells)."""
        centers = np.array([self.cell_center(i, j) for i, j in self.free_cells])
        return _readonly(centers.max(axis=0) + self.cell_size / 2)

    def in_extents(self, points: np.ndarray | list) -> np.ndarray:
        """Boolean array: is each ``(..., 2)`` point inside ``[goal_low, goal_high]``."""
        points = np.asarray(points, dtype=np.float64)
        return np.all((points >= self.goal_low) & (points <= self.goal_high), axis=-1)

    # -------------------------------------------------------------- geometry
    def wall_distance(self, points: np.ndarray | list) -> np.ndarray:
        """Euclidean distance from each ``(..., 2)`` point to the nearest wall cell.

        Zero inside a wall. Brute force over all wall cells: exact and cheap for
        grids of a few dozen cells.
        """
        points = np.asarray(points, dtype=np.float64)
        delta = np.abs(points[..., None, :] - self.wall_centers) - self.cell_size / 2
        gap = np.linalg.norm(np.maximum(delta, 0.0), axis=-1)
        return gap.min(axis=-1)

    def in_wall(self, points: np.ndarray | list) -> np.ndarray:
        """Boolean array: does each point lie in a wall cell (or off the grid)."""
        cells = self.cell_index(points)
        rows, cols = self.shape
        inside = (cells[..., 0] >= 0) & (cells[..., 0] < rows) & (cells[..., 1] >= 0) & (cells[..., 1] < cols)
        walls = np.ones(cells.shape[:-1], dtype=bool)
        walls[inside] = self.walls[cells[inside][:, 0], cells[inside][:, 1]]
        return walls

    def is_feasible(self, points: np.ndarray | list, radius: float = AGENT_RADIUS) -> np.ndarray:
        """Boolean array: can the agent's centre be at each ``(..., 2)`` point.

        A point is feasible when it lies inside the grid, not in a wall cell, and at
        least ``radius`` away from every wall cell. The outer ring of the grid is
        all walls, so this is exactly "in free space, respecting the radius".

        Args:
            points (array-like): ``(..., 2)`` positions.
            radius (float, optional): clearance to keep from walls. Defaults to
                :data:`AGENT_RADIUS`.

        Returns:
            A boolean array of shape ``points.shape[:-1]``.
        """
        points = np.asarray(points, dtype=np.float64)
        if points.shape[-1:] != (2,):
            raise ValueError(f"points must have shape (..., 2), got {points.shape}")
        return ~self.in_wall(points) & (self.wall_distance(points) >= radius)

    # ----------------------------------------------------------- path length
    def path_distance(self, points: np.ndarray | list) -> np.ndarray:
        """Length of the shortest way through free space from the start to each point.

        Measured on a grid of :data:`PATH_SUBCELLS` x :data:`PATH_SUBCELLS` sub-cells a cell,
        from the start's sub-cell to the point's, with straight and diagonal moves (a diagonal
        only where both sub-cells beside it are free, so no way cuts a wall's corner). Unlike
        the straight-line distance, it grows along a corridor as the maze winds: it says how far
        along the maze a goal lies.

        Args:
            points (array-like): ``(..., 2)`` positions.

        Returns:
            A float array of shape ``points.shape[:-1]``, in world units; ``nan`` for a point in
            a wall or off the grid.

        Examples:
            >>> U_MAZE.path_distance([[0.0, 0.0], [8.0, 0.0], [0.0, 8.0], [0.0, 4.0]]).round(1)
            array([ 0. ,  8. , 18.9,  nan])

            The way to the goal round the U's bend hugs its inner corners: 18.9 against 24 for
            the corridors' centre lines.
        """
        points = np.asarray(points, dtype=np.float64)
        k, size = PATH_SUBCELLS, self.cell_size / PATH_SUBCELLS
        i_r, j_r = self.start_cell
        shift = (self.cell_size / 2) / size
        rows, cols = (np.floor(points[..., 1] / size + shift).astype(np.int64) + i_r * k,
                      np.floor(points[..., 0] / size + shift).astype(np.int64) + j_r * k)
        field = self._path_field
        inside = (rows >= 0) & (rows < field.shape[0]) & (cols >= 0) & (cols < field.shape[1])
        distance = np.full(points.shape[:-1], np.nan)
        distance[inside] = field[rows[inside], cols[inside]]
        return distance

    def path_progress(self, points: np.ndarray | list) -> np.ndarray:
        """:meth:`path_distance` as a share of the way from the start to the nominal goal.

        ``0`` at the start, ``1`` at :attr:`goal` (a little beyond ``1`` in the far corners of
        the goal's cell); ``nan`` in a wall or off the grid.

        Examples:
            >>> SPIRAL_MAZE.path_progress([[0.0, 0.0], [8.0, 8.0], [-8.0, -8.0], [8.0, -8.0]]).round(2)
            array([0.  , 0.27, 0.76, 1.  ])
        """
        return self.path_distance(points) / self.path_distance(self.goal)

    @cached_property
    def _path_field(self) -> np.ndarray:
        """:meth:`path_distance` at every sub-cell centre (read-only), from networkx's Dijkstra."""
        k = PATH_SUBCELLS
        free = np.repeat(np.repeat(~self.walls, k, axis=0), k, axis=1)
        graph = nx.Graph()
        for a, b in np.argwhere(free):
            for da, db in ((0, 1), (1, 0), (1, 1), (1, -1)):
                na, nb = a + da, b + db
                if (0 <= na < free.shape[0] and 0 <= nb < free.shape[1] and free[na, nb]
                        and free[a, nb] and free[na, b]):
                    graph.add_edge((a, b), (na, nb), weight=math.hypot(da, db))
        i_r, j_r = self.start_cell
        lengths = nx.single_source_dijkstra_path_length(graph, (i_r * k + k // 2, j_r * k + k // 2))
        field = np.full(free.shape, np.nan)
        for (a, b), length in lengths.items():
            field[a, b] = length * self.cell_size / k
        return _readonly(field)

    @cached_property
    def _lookup(self) -> tuple:
        # constants of point_is_free, gathered once: it runs a few times per env step
        rows, cols = self.shape
        walls = frozenset((int(i), int(j)) for i, j in np.argwhere(self.walls))
        return self.cell_size, self.cell_size / 2, *self.start_cell, rows, cols, walls

    def point_is_free(self, x: float, y: float, radius: float = AGENT_RADIUS) -> bool:
        """Scalar, pure-Python twin of :meth:`is_feasible` for the env's step loop.

        Only the 3 x 3 cells around the point can be closer than ``radius`` (which is
        smaller than half a cell), so this avoids numpy's per-call overhead.
        """
        size, half, i_r, j_r, rows, cols, walls = self._lookup
        u, v = (x + half) / size, (y + half) / size
        j, i = math.floor(u), math.floor(v)
        du, dv = (u - j) * size - half, (v - i) * size - half  # offset from the cell centre
        i, j = i + i_r, j + j_r
        if not (0 <= i < rows and 0 <= j < cols) or (i, j) in walls:
            return False
        inner = half - radius
        if -inner < du < inner and -inner < dv < inner:
            return True  # farther than radius from every side of a free cell: the usual case
        r2 = radius * radius
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                if (i + di, j + dj) not in walls:
                    continue
                gx = max(abs(du - size * dj) - half, 0.0)
                gy = max(abs(dv - size * di) - half, 0.0)
                if gx * gx + gy * gy < r2:
                    return False
        return True


U_MAZE = MazeSpec(
    name="PointUMaze",
    grid=("11111", "1R001", "11101", "10001", "11111"),
    goal=(0.0, 8.0),
    horizon=100,
)
N_MAZE = MazeSpec(
    name="PointNMaze",
    grid=("11111", "1R001", "11101", "10001", "10111", "10001", "11111"),
    goal=(8.0, 16.0),
    horizon=100,
)
SPIRAL_MAZE = MazeSpec(
    name="PointSpiralMaze",
    grid=("1111111", "1000001", "1011111", "101R001", "1011101", "1000001", "1111111"),
    goal=(8.0, -8.0),
    horizon=200,
)

#: The paper's mazes by name.
MAZES: dict[str, MazeSpec] = {m.name: m for m in (U_MAZE, N_MAZE, SPIRAL_MAZE)}


def get_maze(name: str | MazeSpec | Any) -> MazeSpec:
    """Look a maze up by name (``"PointUMaze"``), gymnasium id (``"PointUMaze-v0"``) or env.

    Args:
        name (str, MazeSpec or env): the maze; a :class:`MazeSpec` is returned as is, and
            a (wrapped) ``PointMazeEnv`` gives its own maze.

    Returns:
        The :class:`MazeSpec`.

    Raises:
        ValueError: the name is not one of :data:`MAZES` (the message lists them).

    Examples:
        >>> get_maze("PointSpiralMaze-v0").horizon
        200
    """
    if isinstance(name, MazeSpec):
        return name
    if not isinstance(name, str):
        unwrapped = getattr(name, "unwrapped", name)  # a gymnasium env, wrapped or not
        if isinstance(getattr(unwrapped, "maze", None), MazeSpec):
            return unwrapped.maze
        raise TypeError(f"expected a maze name, a MazeSpec or a PointMazeEnv, got {type(name).__name__}")
    key = name[: -len("-v0")] if isinstance(name, str) and name.endswith("-v0") else name
    if key not in MAZES:
        raise ValueError(f"Unknown maze {name!r}; known mazes: {', '.join(MAZES)}")
    return MAZES[key]
