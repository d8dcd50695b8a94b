"""torchrl_dicurl: diffusion-based curriculum reinforcement learning on TorchRL.

Importing the package registers the paper's point mazes with gymnasium
(``PointUMaze-v0``, ``PointNMaze-v0``, ``PointSpiralMaze-v0``).
"""
from __future__ import annotations

from torchrl_dicurl.envs import make_env
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.transforms import AIMRewardTransform, CurriculumGoalTransform, ResidualGoalTransform

__version__ = "0.1.0"

__all__ = [
    "AIMLoss",
    "AIMRewardTransform",
    "CurriculumGoalTransform",
    "DiffusionGoalLoss",
    "ResidualGoalTransform",
    "make_env",
]
