"""Trainer hooks and the assembly of DiCuRL's Algorithm 2 on TorchRL's ``Trainer``."""
from __future__ import annotations

from torchrl_dicurl.trainers.config import METHODS, DiCuRLConfig
from torchrl_dicurl.trainers.dicurl import DiCuRLRun, build_run, steps_to_success, summarize, train
from torchrl_dicurl.trainers.hooks import AIMHook, CurriculumHook, EvaluationHook
from torchrl_dicurl.trainers.trajectories import TrajectoryPool

__all__ = [
    "AIMHook",
    "CurriculumHook",
    "DiCuRLConfig",
    "DiCuRLRun",
    "EvaluationHook",
    "METHODS",
    "TrajectoryPool",
    "build_run",
    "steps_to_success",
    "summarize",
    "train",
]
