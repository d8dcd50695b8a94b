"""Networks: the conditional goal diffusion model and the AIM potential."""
from __future__ import annotations

from torchrl_dicurl.modules.aim import AIMPotential
from torchrl_dicurl.modules.diffusion import (
    GoalDenoiser,
    GoalDiffusion,
    linear_beta_schedule,
    SinusoidalTimeEmbedding,
    vp_beta_schedule,
)

__all__ = [
    "AIMPotential",
    "GoalDenoiser",
    "GoalDiffusion",
    "SinusoidalTimeEmbedding",
    "linear_beta_schedule",
    "vp_beta_schedule",
]
