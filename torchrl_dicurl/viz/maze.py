"""Top-down matplotlib drawings of the point mazes.

Cheap (no OpenGL) and in world coordinates, so curricula, reward maps and rollouts can
be drawn on top with ordinary ``ax.scatter`` / ``ax.plot`` calls.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from torchrl_dicurl.envs.layouts import MazeSpec, get_maze
from torchrl_dicurl.envs.mjcf import wall_boxes
from torchrl_dicurl.envs.point_maze import SUCCESS_DISTANCE

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["draw_maze"]

# the paper's figures: orange dot for the agent, red dot for the desired goal
START_COLOR = "tab:orange"
GOAL_COLOR = "tab:red"


def _as_xy(value: Any, what: str) -> np.ndarray:
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.shape[0] < 2:
        raise ValueError(f"{what} needs at least (x, y), got {value!r}")
    return array[:2]


def draw_maze(
    maze: str | MazeSpec | Any,
    ax: Axes | None = None,
    *,
    goal: Any = None,
    start: Any = None,
    points: Any = None,
    values: Any = None,
    show_goal: bool = True,
    show_start: bool = True,
    cmap: str = "viridis",
    point_size: float = 8.0,
    point_color: str = "tab:blue",
    colorbar: bool = False,
    colorbar_label: str | None = None,
    title: str | None = None,
    wall_color: str = "0.3",
) -> Axes:
    """Draw a maze from above: walls, start, goal and optional coloured points.

    Args:
        maze (str, MazeSpec or PointMazeEnv): what to draw.
        ax (Axes, optional): where to draw; a new figure is made when ``None``.

    Keyword Args:
        goal (array-like, optional): ``(x, y)`` of the goal; the maze's nominal goal
            when ``None``. Drawn as a red dot inside the 0.5 success circle.
        start (array-like, optional): ``(x, y)`` of the start; the maze's start when
            ``None``. Drawn as an orange dot.
        points (array-like, optional): ``(n, 2)`` points to scatter (curriculum goals,
            visited states, ...).
        values (array-like, optional): ``(n,)`` values colouring ``points``.
        show_goal (bool, optional): draw the goal. Defaults to ``True``.
        show_start (bool, optional): draw the start. Defaults to ``True``.
        cmap (str, optional): colormap for ``values``. Defaults to ``"viridis"``.
        point_size (float, optional): scatter marker size.
        point_color (str, optional): colour of ``points`` when ``values`` is ``None``.
        colorbar (bool, optional): add a colorbar for ``values``.
        colorbar_label (str, optional): its label.
        title (str, optional): axes title; the maze name when ``None``.
        wall_color (str, optional): matplotlib colour of the walls.

    Returns:
        The :class:`~matplotlib.axes.Axes`.

    Examples:
        >>> import numpy as np
        >>> from torchrl_dicurl.viz.maze import draw_maze
        >>> pts = np.random.default_rng(0).uniform(-2, 10, size=(50, 2))
        >>> ax = draw_maze("PointUMaze", points=pts, values=pts[:, 1], colorbar=True)
        >>> ax.figure.savefig("/tmp/umaze.png")
    """
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    spec = get_maze(maze)
    if ax is None:
        _, ax = plt.subplots(figsize=(4, 4 * spec.shape[0] / spec.shape[1]))
    for x, y, hx, hy in wall_boxes(spec):
        ax.add_patch(Rectangle((x - hx, y - hy), 2 * hx, 2 * hy, facecolor=wall_color, edgecolor="none"))
    if points is not None:
        _scatter(ax, points, values, cmap, point_size, point_color, colorbar, colorbar_label)
    if show_start:
        sx, sy = _as_xy(spec.start if start is None else start, "start")
        ax.plot(sx, sy, "o", color=START_COLOR, markersize=9, zorder=4, label="start")
    if show_goal:
        gx, gy = _as_xy(spec.goal if goal is None else goal, "goal")
        ax.add_patch(Circle((gx, gy), SUCCESS_DISTANCE, facecolor=GOAL_COLOR, alpha=0.25, zorder=3))
        ax.plot(gx, gy, "o", color=GOAL_COLOR, markersize=9, zorder=4, label="goal")
    low, high = spec.bounds
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_title(spec.name if title is None else title)
    return ax


def _scatter(ax: Axes, points: Any, values: Any, cmap: str, size: float, color: str, colorbar: bool,
             label: str | None) -> None:
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if values is None:
        ax.scatter(points[:, 0], points[:, 1], s=size, color=color, zorder=2)
        return
    values = np.asarray(values, dtype=np.float64).reshape(-1)
    if values.shape[0] != points.shape[0]:
        raise ValueError(f"values has {values.shape[0]} entries for {points.shape[0]} points")
    mappable = ax.scatter(points[:, 0], points[:, 1], s=size, c=values, cmap=cmap, zorder=2)
    if colorbar:
        ax.figure.colorbar(mappable, ax=ax, label=label)
