"""Transforms: the curriculum goal on the env side, the AIM reward on the replay side."""
from __future__ import annotations

from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform
from torchrl_dicurl.transforms.curriculum import CurriculumGoalTransform, goal_reached, sparse_goal_reward

__all__ = ["AIMRewardTransform", "CurriculumGoalTransform", "goal_reached", "sparse_goal_reward"]
