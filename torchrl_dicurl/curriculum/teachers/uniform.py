"""Uniform goals over the feasible goal space: the floor every curriculum must beat."""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import GoalProposer, check_task_goal

__all__ = ["UniformGoalProposer"]


class UniformGoalProposer(GoalProposer):
    """Each episode trains on a goal drawn uniformly from the feasible goal space.

    No feedback and no refresh: the baseline a curriculum must beat (the "uniform" /
    "random" teacher of Portelas et al., 2020, *Automatic Curriculum Learning for Deep RL:
    A Short Survey*, and of the CURROT repository's comparisons).

    Args:
        goal_sampler: ``n -> (n, goal_dim)`` goals (a tensor or an array), uniform over the feasible goal space (the
            mazes: :meth:`~torchrl_dicurl.envs.PointMazeEnv.sample_feasible_points`, free
            cells only; Fetch: the goal box). Its randomness is its own (the mazes' env RNG,
            checkpointed with the run).
        goal_dim: the goal dimension, checked against every task goal.

    Examples:
        >>> import torch
        >>> proposer = UniformGoalProposer(lambda n: torch.rand(n, 2) * 4, goal_dim=2)
        >>> goals = proposer.propose(torch.zeros(3, 2))
        >>> goals.shape, bool(((goals >= 0) & (goals <= 4)).all())
        (torch.Size([3, 2]), True)
    """

    def __init__(self, goal_sampler: Callable[[int], Tensor | np.ndarray], goal_dim: int) -> None:
        super().__init__()
        self.goal_sampler = goal_sampler
        self.goal_dim = int(goal_dim)

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """``len(task_goal)`` fresh uniform goals, on the task goal's device and dtype."""
        check_task_goal(task_goal, self.goal_dim)
        goals = torch.as_tensor(self.goal_sampler(task_goal.shape[0]))
        if goals.shape != task_goal.shape:
            raise ValueError(f"goal_sampler({task_goal.shape[0]}) gave {tuple(goals.shape)}, "
                             f"expected {tuple(task_goal.shape)}")
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)
