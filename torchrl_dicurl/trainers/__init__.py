"""Algorithm 2 on TorchRL's ``Trainer``: hooks, the assembler and the run loop."""
from __future__ import annotations

from torchrl_dicurl.trainers.hooks import AIMHook, CurriculumHook, DetachedOptimizationStepper, EvaluationHook, NormalizerHook

__all__ = ["AIMHook", "CurriculumHook", "DetachedOptimizationStepper", "EvaluationHook", "NormalizerHook"]
