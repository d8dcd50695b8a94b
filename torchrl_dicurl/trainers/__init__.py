"""Algorithm 2 on TorchRL's ``Trainer``: the config, one assembler, the hooks and the run loop.

* :mod:`~torchrl_dicurl.trainers.algorithm` -- Algorithm 2 line by line, and the order its hooks run in;
* :mod:`~torchrl_dicurl.trainers.config` -- :class:`TrainConfig`, nested by concern, and
  :func:`compose_config` over the Hydra config groups;
* :mod:`~torchrl_dicurl.trainers.assemble` -- :func:`build_run`, one assembler for mazes and Fetch;
* :mod:`~torchrl_dicurl.trainers.hooks` -- the ``TrainerHookBase`` hooks;
* :mod:`~torchrl_dicurl.trainers.runner` -- :func:`train`: resume, train, summarise.
* :mod:`~torchrl_dicurl.trainers.provenance` -- what each stretch of a run ran on (commit, machine, load).
"""
from __future__ import annotations

from torchrl_dicurl.trainers.algorithm import Algorithm2Hooks, register_algorithm2
from torchrl_dicurl.trainers.assemble import METHOD_TEACHERS, Run, build_run
from torchrl_dicurl.trainers.config import (
    METHODS,
    AgentConfig,
    CurriculumConfig,
    EnvConfig,
    TrainConfig,
    compose_config,
)
from torchrl_dicurl.trainers.hooks import (
    AIMHook,
    CurriculumHook,
    DetachedOptimizationStepper,
    EnvRandomState,
    EpisodeInProgress,
    EvaluationHook,
    NormalizerHook,
    rollout_episodes,
)
from torchrl_dicurl.trainers.runner import summarize, train, train_run
from torchrl_dicurl.trainers.success import steps_to_success, success_summary, sustained_success_step

__all__ = [
    "AIMHook",
    "AgentConfig",
    "Algorithm2Hooks",
    "CurriculumConfig",
    "CurriculumHook",
    "DetachedOptimizationStepper",
    "EnvConfig",
    "EnvRandomState",
    "EpisodeInProgress",
    "EvaluationHook",
    "METHODS",
    "METHOD_TEACHERS",
    "NormalizerHook",
    "Run",
    "TrainConfig",
    "build_run",
    "compose_config",
    "register_algorithm2",
    "rollout_episodes",
    "steps_to_success",
    "success_summary",
    "sustained_success_step",
    "summarize",
    "train",
    "train_run",
]
