"""torchrl_dicurl: diffusion-based curriculum reinforcement learning on TorchRL.

Importing the package registers the paper's point mazes with gymnasium
(``PointUMaze-v0``, ``PointNMaze-v0``, ``PointSpiralMaze-v0``). :class:`DiCuRLCurriculum`
adds the whole curriculum to a hand-written TorchRL loop (``examples/sac_curriculum_loop.py``).
"""
from __future__ import annotations

from torchrl_dicurl.envs import make_env
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.transforms import AIMRewardTransform, CurriculumGoalTransform, ResidualGoalTransform
from torchrl_dicurl.dropin import DiCuRLCurriculum  # after the pieces it bundles

__version__ = "0.1.0"

__all__ = [
    "AIMLoss",
    "AIMRewardTransform",
    "CurriculumGoalTransform",
    "DiCuRLCurriculum",
    "DiffusionGoalLoss",
    "ResidualGoalTransform",
    "make_env",
]
