"""Transforms: the curriculum and residual goals on the env side, the AIM reward on the replay side."""
from __future__ import annotations

from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform
from torchrl_dicurl.transforms.curriculum import CurriculumGoalTransform, goal_reached, sparse_goal_reward
from torchrl_dicurl.transforms.residual import ResidualGoalTransform

__all__ = [
    "AIMRewardTransform",
    "CurriculumGoalTransform",
    "ResidualGoalTransform",
    "goal_reached",
    "sparse_goal_reward",
]
