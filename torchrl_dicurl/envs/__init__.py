"""The paper's point mazes: gymnasium goal envs on the ``mujoco`` bindings, and ``make_env``.

Importing this package registers ``PointUMaze-v0``, ``PointNMaze-v0`` and
``PointSpiralMaze-v0`` with gymnasium, and the Fetch variants with the paper's harder goal
area ``DiCuRLFetchPush-v0`` / ``DiCuRLFetchPickAndPlace-v0`` (:mod:`torchrl_dicurl.envs.fetch`,
imported only when one is made). See ``docs/envs.md`` and ``docs/fetch.md``.
"""
from __future__ import annotations

from torchrl_dicurl.envs.factory import gym_envs, gym_unwrapped, make_env, make_serial_env
from torchrl_dicurl.envs.layouts import AGENT_RADIUS, MAZES, N_MAZE, SPIRAL_MAZE, U_MAZE, MazeSpec, get_maze
from torchrl_dicurl.envs.point_maze import SUCCESS_DISTANCE, PointMazeEnv
from torchrl_dicurl.envs.registration import register_envs

register_envs()

__all__ = [
    "AGENT_RADIUS",
    "MAZES",
    "MazeSpec",
    "N_MAZE",
    "PointMazeEnv",
    "SPIRAL_MAZE",
    "SUCCESS_DISTANCE",
    "U_MAZE",
    "get_maze",
    "gym_envs",
    "gym_unwrapped",
    "make_env",
    "make_serial_env",
    "register_envs",
]
