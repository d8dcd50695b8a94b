"""Trainer hooks and the assembly of DiCuRL's Algorithm 2 (mazes: SAC; Fetch: DDPG + HER,
HGG, DiCuRL) on TorchRL's ``Trainer``."""
from __future__ import annotations

from torchrl_dicurl.trainers.config import FETCH_LEARNERS, METHODS, DiCuRLConfig, FetchConfig, RunConfig
from torchrl_dicurl.trainers.dicurl import DiCuRLRun, build_run, steps_to_success, summarize, train, train_run
from torchrl_dicurl.trainers.fetch import FetchRun, build_fetch_run, train_fetch
from torchrl_dicurl.trainers.hooks import (
    AIMHook,
    CurriculumHook,
    DetachedOptimizationStepper,
    EvaluationHook,
    HGGHook,
    NormalizerHook,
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
    "FETCH_LEARNERS",
    "FetchConfig",
    "FetchRun",
    "HGGHook",
    "NormalizerHook",
    "RunConfig",
    "METHODS",
    "TrajectoryPool",
    "build_fetch_run",
    "build_run",
    "optimizer_step",
    "sample_stored",
    "steps_to_success",
    "summarize",
    "train",
    "train_fetch",
    "train_run",
]
