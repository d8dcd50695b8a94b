"""Gymnasium registration of the point mazes."""
from __future__ import annotations

import gymnasium as gym

from torchrl_dicurl.envs.layouts import MAZES

__all__ = ["register_envs"]

_ENTRY_POINT = "torchrl_dicurl.envs.point_maze:PointMazeEnv"


def register_envs() -> None:
    """Register ``PointUMaze-v0``, ``PointNMaze-v0`` and ``PointSpiralMaze-v0`` (idempotent).

    ``max_episode_steps`` is each maze's horizon (100, 100, 200). Called when
    :mod:`torchrl_dicurl.envs` is imported.

    Examples:
        >>> import gymnasium as gym
        >>> register_envs()
        >>> gym.spec("PointSpiralMaze-v0").max_episode_steps
        200
    """
    for maze in MAZES.values():
        if maze.env_id in gym.registry:
            continue
        gym.register(
            id=maze.env_id,
            entry_point=_ENTRY_POINT,
            kwargs={"maze": maze.name},
            max_episode_steps=maze.horizon,
        )
