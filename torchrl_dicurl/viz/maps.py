"""AIM reward and Q-value maps over the maze (paper Figs. 11, 13, 15; Fig. 4d).

For a grid of goals ``g`` over the maze extents (the goal space) the maps show

- the AIM reward ``r(g, g_d)`` to the desired goal ``g_d`` (Eq. 4, normalised as the agent
  sees it), and
- ``Q(s_0, g, pi(s_0, g))`` from the start state at rest, with SAC's deterministic action
  and the min over the critics -- the Q term of Eq. 11,

as 10-level contour plots with the walls drawn on top. The data functions take plain
callables, so any reward or critic can be mapped; :func:`run_maps` wires a trained run.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from torch import Tensor

from torchrl_dicurl.objectives.common import agent_q_value
from torchrl_dicurl.trainers.assemble import Run
from torchrl_dicurl.envs import get_maze, gym_unwrapped
from torchrl_dicurl.viz.maze import draw_maze

logger = logging.getLogger(__name__)

__all__ = [
    "aim_reward_map",
    "goal_grid",
    "goal_map",
    "plot_contour_map",
    "plot_maps",
    "q_value_map",
    "rest_state",
    "run_maps",
    "sac_q_function",
]

GoalMap = tuple[np.ndarray, np.ndarray, np.ndarray]
"""``(X, Y, Z)``, each ``(resolution, resolution)``: goal x, goal y and the mapped value."""

MAP_TITLES = {
    "aim": "AIM reward $r(g, g_d)$",
    "q": "$Q(s_0, g, \\pi(s_0, g))$",
}


def goal_grid(maze: Any, resolution: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """A ``resolution x resolution`` grid of goals over the maze extents.

    Examples:
        >>> X, Y = goal_grid("PointUMaze", resolution=3)
        >>> X[0].tolist(), Y[:, 0].tolist()
        ([-2.0, 4.0, 10.0], [-2.0, 4.0, 10.0])
    """
    spec = get_maze(maze)
    xs = np.linspace(spec.goal_low[0], spec.goal_high[0], resolution)
    ys = np.linspace(spec.goal_low[1], spec.goal_high[1], resolution)
    return np.meshgrid(xs, ys)


@torch.no_grad()
def goal_map(fn: Callable[[Tensor], Tensor], maze: Any, resolution: int = 60) -> GoalMap:
    """Evaluates ``fn`` on a goal grid: ``fn`` maps ``(n, 2)`` goals to ``(n,)`` or ``(n, 1)``.

    Examples:
        >>> X, Y, Z = goal_map(lambda g: g.sum(dim=-1), "PointUMaze", resolution=4)
        >>> Z.shape, Z[0, 0].item(), Z[-1, -1].item()
        ((4, 4), -4.0, 20.0)
    """
    X, Y = goal_grid(maze, resolution)
    goals = torch.as_tensor(np.stack([X, Y], axis=-1).reshape(-1, 2), dtype=torch.float32)
    values = fn(goals).detach().float().cpu().numpy()
    return X, Y, values.reshape(X.shape)


def aim_reward_map(
    reward: Callable[[Tensor, Tensor], Tensor], maze: Any, desired_goal: Any = None, resolution: int = 60
) -> GoalMap:
    """The AIM reward ``r(g, g_d)`` of every grid goal ``g`` to the desired goal (Fig. 11a).

    Args:
        reward: ``(achieved_goal, goal) -> (n, 1)``, e.g. ``AIMLoss.reward``.
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv``.
        desired_goal: ``g_d``; the maze's nominal goal when ``None``.
        resolution: grid points per axis.

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> X, Y, R = aim_reward_map(AIMLoss(AIMPotential(2)).reward, "PointUMaze", resolution=5)
        >>> R.shape, bool(np.isfinite(R).all())
        ((5, 5), True)
    """
    target = get_maze(maze).goal if desired_goal is None else desired_goal
    target = torch.as_tensor(np.asarray(target, dtype=np.float32)[:2])
    return goal_map(lambda g: reward(g, target.expand_as(g)), maze, resolution)


def q_value_map(
    q_value: Callable[[Tensor, Tensor], Tensor], maze: Any, state: Tensor, resolution: int = 60
) -> GoalMap:
    """``Q(s, g, pi(s, g))`` of every grid goal ``g`` from one state ``s`` (Fig. 11b).

    Args:
        q_value: ``(states, goals) -> (n, 1)``, e.g. :func:`sac_q_function`.
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv``.
        state: ``(state_dim,)``, e.g. :func:`rest_state` at the start.
        resolution: grid points per axis.

    Examples:
        >>> import torch
        >>> q = lambda s, g: -(s[:, :2] - g).norm(dim=-1, keepdim=True)
        >>> X, Y, Q = q_value_map(q, "PointUMaze", rest_state((0.0, 0.0)), resolution=5)
        >>> Q.shape, float(Q.max()) <= 0
        ((5, 5), True)
    """
    state = torch.as_tensor(state, dtype=torch.float32).reshape(1, -1)
    return goal_map(lambda g: q_value(state.expand(len(g), -1), g), maze, resolution)


def rest_state(xy: Any, state_dim: int = 6) -> Tensor:
    """The maze state ``[x, y, theta=0, vx=0, vy=0, omega=0]`` of an agent at rest at ``xy``.

    Examples:
        >>> rest_state((0.0, 8.0))
        tensor([0., 8., 0., 0., 0., 0.])
    """
    state = torch.zeros(state_dim)
    state[:2] = torch.as_tensor(np.asarray(xy, dtype=np.float32)[:2])
    return state


def sac_q_function(run: Run) -> Callable[[Tensor, Tensor], Tensor]:
    """``(states, goals) -> Q(s, g, pi(s, g))`` of a run's critics, as Eq. 11 reads them:
    deterministic action, min over the critics, detached parameters.

    Examples:
        >>> q = sac_q_function(run)  # doctest: +SKIP
        >>> q(torch.zeros(3, 6), torch.zeros(3, 2)).shape  # doctest: +SKIP
        torch.Size([3, 1])
    """

    def q_value(states: Tensor, goals: Tensor) -> Tensor:
        return agent_q_value(run.agent_loss, states, goals)

    return q_value


def run_maps(run: Run, resolution: int = 60) -> dict[str, GoalMap]:
    """The AIM-reward and Q maps of a trained run, from the start at rest to its task goal.

    The ``"aim"`` map is left out for runs that never train the AIM potential (sparse-reward
    SAC), whose potential is still at its initialisation.

    Returns:
        ``{"aim": (X, Y, R), "q": (X, Y, Q)}``.

    Examples:
        >>> with load_run("runs/umaze_seed0") as run:  # doctest: +SKIP
        ...     maps = run_maps(run)
    """
    env = gym_unwrapped(run.train_env)
    maps = {}
    if run.aim_loss is not None:
        maps["aim"] = aim_reward_map(run.aim_loss.reward, env, env.goal, resolution)
    state = rest_state(env.maze.start, run.train_env.observation_spec["observation"].shape[-1])
    maps["q"] = q_value_map(sac_q_function(run), env, state, resolution)
    return maps


def plot_contour_map(
    maze: Any,
    field: GoalMap,
    ax: Axes | None = None,
    *,
    levels: int = 10,
    cmap: str = "viridis",
    title: str | None = None,
    colorbar_label: str | None = None,
    goal: Any = None,
    start: Any = None,
) -> Axes:
    """A filled ``levels``-level contour plot of a goal map with the maze drawn on top.

    Examples:
        >>> m = goal_map(lambda g: -g.norm(dim=-1), "PointUMaze", resolution=20)
        >>> ax = plot_contour_map("PointUMaze", m, title="-|g|")
    """
    if ax is None:
        _, ax = plt.subplots(figsize=(4.5, 4))
    X, Y, Z = field
    filled = ax.contourf(X, Y, Z, levels=levels, cmap=cmap, zorder=0)
    ax.figure.colorbar(filled, ax=ax, label=colorbar_label)
    return draw_maze(maze, ax, goal=goal, start=start, title=title)


def plot_maps(maze: Any, maps: dict[str, GoalMap], *, title: str | None = None, **kwargs: Any) -> Figure:
    """Side-by-side contour plots of :func:`run_maps`' maps (AIM reward, Q), as Figs. 11-15.

    Args:
        maze: the maze (or the run's ``PointMazeEnv``, for its goal).
        maps: name -> goal map; names in ``MAP_TITLES`` get the paper's titles.
        title: figure title.
        **kwargs: passed to :func:`plot_contour_map`.

    Examples:
        >>> m = goal_map(lambda g: g[:, 0], "PointUMaze", resolution=10)
        >>> len(plot_maps("PointUMaze", {"aim": m, "q": m}).axes)  # two panels, two colorbars
        4
    """
    fig, axes = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.0), squeeze=False, layout="constrained")
    for ax, (name, field) in zip(axes.flat, maps.items()):
        plot_contour_map(maze, field, ax, title=MAP_TITLES.get(name, name), **kwargs)
    if title:
        fig.suptitle(title)
    return fig
