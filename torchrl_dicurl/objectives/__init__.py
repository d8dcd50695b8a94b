"""Loss modules: the diffusion curriculum-goal loss (Eq. 11) and the AIM loss (Eq. 4)."""
from __future__ import annotations

from torchrl_dicurl.objectives.aim import AIMLoss
from torchrl_dicurl.objectives.diffusion_goal import DiffusionGoalLoss

__all__ = ["AIMLoss", "DiffusionGoalLoss"]
