"""No curriculum: the env's own desired goal (plain SAC / DDPG + HER on ``g_d``)."""
from __future__ import annotations

from torch import Tensor

from torchrl_dicurl.curriculum.contract import GoalProposer, check_task_goal

__all__ = ["PassThroughGoalProposer"]


class PassThroughGoalProposer(GoalProposer):
    """Proposes the env's own desired goal: no curriculum.

    Also the teacher of the random-start baseline (``method=sac_random_start``), whose
    curriculum is in the env's start state, not in its goal.

    Examples:
        >>> import torch
        >>> goal = torch.tensor([[0.0, 8.0]])
        >>> PassThroughGoalProposer().propose(goal)
        tensor([[0., 8.]])
    """

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Returns a copy of ``task_goal``."""
        check_task_goal(task_goal, None)
        return task_goal.clone()
