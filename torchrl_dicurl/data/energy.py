"""Energy-based episode priorities (Zhao & Tresp, 2018): HGG's and the DiCuRL authors' Fetch replay.

An episode is replayed in proportion to the work done on the object: the rise of its
potential plus its kinetic energy, summed over transitions, each transition's gain clipped
to ``[0, clip]``. Episodes that never touch the object have no energy and are (nearly) never
replayed; an episode that lifts it weighs the most, which is what a pick-and-place task
must learn from. :class:`~torchrl_dicurl.data.GoalReplayBuffer` applies it with
``episode_priority=trajectory_energy``.
"""
from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["FETCH_STEP_SECONDS", "trajectory_energy"]

FETCH_STEP_SECONDS = 0.04
"""Seconds per env step of the Fetch tasks (20 MuJoCo substeps of 2 ms): the energy's ``dt``."""


def trajectory_energy(
    object_positions: Tensor,
    *,
    dt: float = FETCH_STEP_SECONDS,
    clip: float = 0.5,
    gravity: float = 9.81,
    mass: float = 1.0,
) -> Tensor:
    """The clipped transition energy of an object's trajectory, summed over the episode.

    With ``h_t`` the object's height above its start and ``v_t = (x_t - x_{t-1}) / dt``:
    ``E_t = m g h_t + m |v_t|^2 / 2`` for ``t = 1..T``, each transition's gain
    ``e_1 = E_1``, ``e_t = E_t - E_{t-1}`` is clipped to ``[0, clip]``, and the episode's
    energy is ``sum_t e_t`` (the numbers of HGG's code: ``g = 9.81``, ``m = 1``,
    ``dt = 0.04``, ``clip = 0.5``).

    Args:
        object_positions: ``(..., T + 1, 3)``: the object's position (the achieved goal) at
            the episode's start and after each of its ``T`` steps; z is the height.

    Keyword Args:
        dt: seconds per step.
        clip: the largest energy one transition can contribute.
        gravity: ``g``.
        mass: ``m``.

    Returns:
        ``(...)``: the episode's energy, ``>= 0``.

    Raises:
        ValueError: fewer than two positions, or not 3-D positions.

    Examples:
        >>> still = torch.zeros(51, 3)
        >>> lifted = torch.zeros(51, 3)
        >>> lifted[1:, 2] = 0.1  # raised 10 cm in the first step, then held
        >>> trajectory_energy(torch.stack([still, lifted]))
        tensor([0.0000, 0.5000])
    """
    if object_positions.ndim < 2 or object_positions.shape[-2] < 2 or object_positions.shape[-1] != 3:
        raise ValueError(
            f"trajectory_energy needs (..., T + 1 >= 2, 3) object positions, got {tuple(object_positions.shape)}"
        )
    height = object_positions[..., 1:, 2] - object_positions[..., :1, 2]
    velocity = object_positions.diff(dim=-2) / dt
    energy = mass * gravity * height + 0.5 * mass * velocity.pow(2).sum(-1)
    gains = torch.cat([energy[..., :1], energy.diff(dim=-1)], dim=-1)
    return gains.clamp(0.0, clip).sum(-1)
