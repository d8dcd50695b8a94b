"""Algorithm 2 of the paper, as the stages of TorchRL's ``Trainer`` run it.

One iteration of ``Trainer.train()`` is one pass through the algorithm's loop; each line of
the paper's Algorithm 2 is done by one part, at one stage::

    Algorithm 2 (DiCuRL)                              who                          Trainer stage
    ------------------------------------------------  ---------------------------  ----------------
    3   g_c <- g_d until the first refresh            teacher.propose              (env reset)
    5-7 reset, g_c from the curriculum pool           CurriculumGoalTransform      (env reset)
    8   roll out pi(a | s, g_c)                       Collector                    (collection)
    9   store (s, a, r, s', g_c)                      replay buffer extend         batch_process
        (Fetch) running input statistics              NormalizerHook               batch_process
        (AIM's own recent-transition buffer)          AIMHook.extend               batch_process
        pool the episode, feedback to the teacher     CurriculumHook.extend        batch_process
    13  SAC / DDPG step on HER samples, AIM reward    Trainer optimiser            optimizer
        target networks                               TargetNetUpdaterHook         post_optim | post_steps
    14  every K steps: AIM potential (Eq. 4)          AIMHook                      post_steps
    10  every K episodes: Eq. 11 on the diffusion     teacher.refresh              post_steps
    11-12 sample goals (Eq. 7), select them (Eq. 12)  (DiCuRL: DiffusionGoalProposer)
    15-21 every K steps: test on the true goal        EvaluationHook               post_steps_log

:func:`register_algorithm2` registers the hooks in this order (the replay buffer and the
target update come with :func:`~torchrl_dicurl.trainers.builders.make_trainer`), so a
reader can follow a run here line by line; every recipe (mazes, Fetch) goes through it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from torchrl.trainers import Trainer, TrainerHookBase

from torchrl_dicurl.trainers.hooks import AIMHook, CurriculumHook, EvaluationHook

__all__ = ["Algorithm2Hooks", "register_algorithm2"]


@dataclass
class Algorithm2Hooks:
    """The hooks of one run, by the lines of Algorithm 2 they do.

    Attributes:
        agent: the agent's own hooks (DDPG's running normalisers), first after storage.
        aim: line 14, or ``None`` when nothing reads the AIM potential.
        curriculum: lines 10-12 and the teacher's episode feedback.
        evaluation: lines 15-21.
    """

    evaluation: EvaluationHook
    curriculum: CurriculumHook | None = None
    aim: AIMHook | None = None
    agent: list[TrainerHookBase] = field(default_factory=list)


def register_algorithm2(trainer: Trainer, hooks: Algorithm2Hooks) -> Trainer:
    """Registers the hooks of Algorithm 2 on ``trainer`` in the algorithm's order.

    Within a ``Trainer`` stage, ops run in registration order: storage (line 9) before the
    teacher pools the batch; the AIM step (line 14) before the curriculum refresh (line 10)
    reads the AIM potential; evaluation last, on the updated policy.

    Args:
        trainer: a trainer from :func:`~torchrl_dicurl.trainers.builders.make_trainer`.
        hooks: the run's hooks.

    Returns:
        ``trainer``.

    Examples:
        >>> register_algorithm2(trainer, Algorithm2Hooks(evaluation, curriculum, aim))  # doctest: +SKIP
    """
    for hook in hooks.agent:
        hook.register(trainer)
    if hooks.aim is not None:
        hooks.aim.register(trainer)
    if hooks.curriculum is not None:
        hooks.curriculum.register(trainer)
    hooks.evaluation.register(trainer)
    return trainer
