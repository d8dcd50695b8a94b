"""Loss modules: the diffusion curriculum-goal loss (Eq. 11), the AIM loss (Eq. 4) and DDPG
with HER's action penalty (the Fetch learner)."""
from __future__ import annotations

from torchrl_dicurl.objectives.aim import AIMLoss
from torchrl_dicurl.objectives.ddpg import ActionPenaltyDDPGLoss
from torchrl_dicurl.objectives.diffusion_goal import DiffusionGoalLoss

__all__ = ["AIMLoss", "ActionPenaltyDDPGLoss", "DiffusionGoalLoss"]
