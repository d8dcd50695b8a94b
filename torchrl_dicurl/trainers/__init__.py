"""Trainer hooks and the assembly of DiCuRL's Algorithm 2 on TorchRL's ``Trainer``."""
from __future__ import annotations

from torchrl_dicurl.trainers.config import METHODS, DiCuRLConfig
from torchrl_dicurl.trainers.dicurl import DiCuRLRun, build_run, steps_to_success, summarize, train
from torchrl_dicurl.trainers.hooks import (
    AIMHook,
    CurriculumHook,
    DetachedOptimizationStepper,
    EvaluationHook,
    optimizer_step,
    sample_stored,
)
from torchrl_dicurl.trainers.trajectories import TrajectoryPool

__all__ = [
    "AIMHook",
    "CurriculumHook",
    "DetachedOptimizationStepper",
    "DiCuRLConfig",
    "DiCuRLRun",
    "EvaluationHook",
    "METHODS",
    "TrajectoryPool",
    "build_run",
    "optimizer_step",
    "sample_stored",
    "steps_to_success",
    "summarize",
    "train",
]
