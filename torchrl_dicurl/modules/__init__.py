"""Networks: the conditional goal diffusion model, the AIM potential, OUTPACE's meta-NML classifier,
input normalisation."""
from __future__ import annotations

from torchrl_dicurl.modules.aim import AIMPotential
from torchrl_dicurl.modules.diffusion import (
    GoalDenoiser,
    GoalDiffusion,
    linear_beta_schedule,
    SinusoidalTimeEmbedding,
    vp_beta_schedule,
)
from torchrl_dicurl.modules.meta_nml import MetaNMLClassifier
from torchrl_dicurl.modules.normalization import FixedNormalizer, NormalizedInputs, RunningNormalizer

__all__ = [
    "AIMPotential",
    "GoalDenoiser",
    "GoalDiffusion",
    "FixedNormalizer",
    "MetaNMLClassifier",
    "NormalizedInputs",
    "RunningNormalizer",
    "SinusoidalTimeEmbedding",
    "linear_beta_schedule",
    "vp_beta_schedule",
]
