"""Loss modules: the diffusion curriculum-goal loss (Eq. 11), the AIM loss (Eq. 4), SAC with
its twin critics in one batched call (the maze learner) and DDPG with HER's action penalty (the
Fetch learner)."""
from __future__ import annotations

from torchrl_dicurl.objectives.aim import AIMLoss
from torchrl_dicurl.objectives.ddpg import ActionPenaltyDDPGLoss
from torchrl_dicurl.objectives.diffusion_goal import DiffusionGoalLoss
from torchrl_dicurl.objectives.sac import StackedCriticSACLoss, StackedCritics

__all__ = ["AIMLoss", "ActionPenaltyDDPGLoss", "DiffusionGoalLoss", "StackedCriticSACLoss", "StackedCritics"]
