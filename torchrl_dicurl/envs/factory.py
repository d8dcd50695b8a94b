"""TorchRL factory for the point mazes and the Fetch variants."""
from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import torch
from torchrl.data import Unbounded
from torchrl.envs import (
    Compose, DoubleToFloat, EnvBase, SerialEnv, StepCounter, TransformedEnv, default_info_dict_reader,
)
from torchrl.envs.libs.gym import GymEnv

from torchrl_dicurl.envs.layouts import get_maze
from torchrl_dicurl.envs.registration import FETCH_TASKS, register_envs

__all__ = ["gym_envs", "gym_unwrapped", "make_env", "make_serial_env"]


def make_env(
    name: str = "PointUMaze",
    *,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    **env_kwargs,
) -> TransformedEnv:
    """Build a point maze or a Fetch task as a TorchRL environment.

    A :class:`~torchrl.envs.libs.gym.GymEnv` over the registered gymnasium id (so the
    horizon's ``TimeLimit`` applies), with ``is_success`` read from the info dict into
    the tensordict (a bool of shape ``()`` per env), all float64 entries cast to
    float32 (:class:`~torchrl.envs.DoubleToFloat`) and a
    :class:`~torchrl.envs.StepCounter`. Keys: ``observation``, ``achieved_goal``,
    ``desired_goal``, ``is_success``, ``step_count`` (and the usual ``reward`` /
    ``done`` / ``terminated`` / ``truncated``). Picklable as a factory, so
    ``ParallelEnv(n, lambda: make_env(...))`` works.

    Args:
        name (str, optional): ``"PointUMaze"``, ``"PointNMaze"``, ``"PointSpiralMaze"``
            or their ``-v0`` ids, or ``"FetchPush"`` / ``"FetchPickAndPlace"`` (the
            harder goal area of :mod:`torchrl_dicurl.envs.fetch`, ids
            ``DiCuRLFetchPush-v0`` / ``DiCuRLFetchPickAndPlace-v0``). Defaults to
            ``"PointUMaze"``.

    Keyword Args:
        seed (int, optional): seed the env (``env.set_seed``).
        device (str or torch.device, optional): device of the tensordicts. Defaults
            to ``"cpu"``.
        **env_kwargs: passed through ``gym.make`` to
            :class:`~torchrl_dicurl.envs.PointMazeEnv` (``reward_type``,
            ``terminate_on_success``, ``desired_goal_noise``,
            ``allow_infeasible_goals``, ``render_mode``, ...) or to the Fetch env
            (``goal_area="hard"|"standard"``, ``reward_type``, ``render_mode``).

    Returns:
        The :class:`~torchrl.envs.TransformedEnv`.

    Raises:
        ValueError: unknown env name (the message lists the known mazes).

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = make_env("PointUMaze", seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["next", "achieved_goal"].dtype, td["next", "is_success"].shape
        (torch.float32, torch.Size([3]))
        >>> td = env.reset(options={"goal": [8.0, 0.0]})
        >>> td["desired_goal"]
        tensor([8., 0.])
        >>> fetch = make_env("FetchPush", seed=0)
        >>> fetch.reset()["observation"].shape
        torch.Size([25])
    """
    env_id = _fetch_id(name) or get_maze(name).env_id
    register_envs()  # a fresh worker process may not have imported the package
    base = GymEnv(env_id, device=device, **env_kwargs)
    reader = default_info_dict_reader(["is_success"], spec=[Unbounded(shape=(), dtype=torch.bool, device=device)])
    base.set_info_dict_reader(reader)
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter()))
    if seed is not None:
        env.set_seed(seed)
    return env


def _fetch_id(name: str) -> str | None:
    """The gymnasium id of a Fetch variant named by short name or id, else ``None``."""
    for short, (env_id, _) in FETCH_TASKS.items():
        if name in (short, env_id):
            return env_id
    return None


def make_serial_env(
    name: str,
    num_envs: int,
    *,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    **env_kwargs,
) -> SerialEnv:
    """``num_envs`` :func:`make_env` envs stepped together in this process.

    A TorchRL :class:`~torchrl.envs.SerialEnv`: one policy call per step serves every env,
    and a rollout with ``break_when_all_done=True`` stops stepping each env at its own end.
    Each env gets its own seed, drawn from ``numpy.random.SeedSequence(seed)``, so the envs'
    episodes are independent streams and no env repeats another run's seed.

    Args:
        name: as :func:`make_env`'s.
        num_envs: how many envs.

    Keyword Args:
        seed (int, optional): the root of the envs' seeds (``None``: unseeded).
        device: as :func:`make_env`'s.
        **env_kwargs: passed to every :func:`make_env`.

    Examples:
        >>> envs = make_serial_env("PointUMaze", 3, seed=0)
        >>> envs.reset()["achieved_goal"].shape
        torch.Size([3, 2])
        >>> len(gym_envs(envs))
        3
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be positive, got {num_envs}")
    seeds = np.random.SeedSequence(seed).generate_state(num_envs) if seed is not None else [None] * num_envs
    make_one = partial(make_env, name, device=device, **env_kwargs)
    return SerialEnv(num_envs, make_one, create_env_kwargs=[{"seed": None if s is None else int(s)} for s in seeds])


def gym_unwrapped(env: TransformedEnv) -> Any:
    """The gymnasium env behind a :func:`make_env` env (goal bounds, goal samplers).

    Raises:
        TypeError: ``env`` is a batched env (:func:`make_serial_env`): it holds several, see
            :func:`gym_envs`.

    Examples:
        >>> gym_unwrapped(make_env("PointUMaze")).goal_high
        array([10., 10.])
    """
    if env.batch_size:
        raise TypeError(f"{type(env).__name__} of batch size {tuple(env.batch_size)} holds several gymnasium envs: "
                        "use gym_envs(env)")
    return env.base_env._env.unwrapped


def gym_envs(env: EnvBase) -> list[Any]:
    """The gymnasium envs behind a :func:`make_env` or :func:`make_serial_env` env, in order.

    A serial env builds its envs when it starts, so one that has not started yet is started here.

    Examples:
        >>> [type(e).__name__ for e in gym_envs(make_env("PointUMaze"))]
        ['PointMazeEnv']
    """
    if isinstance(env, SerialEnv):
        if env.is_closed:
            env.start()
        return [gym_unwrapped(sub) for sub in env._envs]  # TorchRL has no public accessor for them
    return [gym_unwrapped(env)]
