"""The state of a MuJoCo env in the middle of an episode, to checkpoint and put back.

A resumed run continues the episode its checkpoint cut (see
:class:`~torchrl_dicurl.trainers.hooks.EpisodeInProgress`): the env must then be where the
saved one was. Both env families implement ``get_state()`` / ``set_state(state)`` with these
two functions: MuJoCo's integration state (positions, velocities, actuator and mocap state,
time: ``mjSTATE_INTEGRATION``) plus the episode's desired goal, which MuJoCo does not hold.
"""
from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

__all__ = ["get_sim_state", "set_sim_state"]

_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION


def get_sim_state(model: mujoco.MjModel, data: mujoco.MjData, goal: np.ndarray) -> dict[str, np.ndarray]:
    """MuJoCo's integration state and the goal, as arrays (copies).

    Examples:
        >>> from torchrl_dicurl.envs import gym_unwrapped, make_env
        >>> maze = gym_unwrapped(make_env("PointUMaze", seed=0))
        >>> state = maze.get_state()
        >>> sorted(state)
        ['goal', 'integration']
    """
    state = np.empty(mujoco.mj_stateSize(model, _SPEC))
    mujoco.mj_getState(model, data, state, _SPEC)
    return {"integration": state, "goal": np.array(goal, dtype=np.float64)}


def set_sim_state(model: mujoco.MjModel, data: mujoco.MjData, state: dict[str, Any]) -> np.ndarray:
    """Writes ``state["integration"]`` into ``data`` (and recomputes positions); returns the goal.

    Raises:
        ValueError: the state was taken from a model of another size.
    """
    integration = np.asarray(state["integration"], dtype=np.float64)
    if integration.shape != (mujoco.mj_stateSize(model, _SPEC),):
        raise ValueError(f"a simulator state of {integration.shape} does not fit this model "
                         f"({mujoco.mj_stateSize(model, _SPEC)} numbers)")
    mujoco.mj_setState(model, data, integration, _SPEC)
    mujoco.mj_forward(model, data)
    return np.array(state["goal"], dtype=np.float64)
