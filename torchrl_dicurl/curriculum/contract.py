"""The curriculum contract: what every teacher implements and what it is handed.

A teacher (a :class:`GoalProposer`) has three calls, one per side of a curriculum:

* **collection side** -- :meth:`GoalProposer.propose` (or :meth:`~GoalProposer.propose_with_ids`),
  called by :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform` at every reset with
  the envs' own desired goals and achieved goals; it may run inside ParallelEnv workers, so it
  only *reads* registered buffers that the training side writes in place;
* **per episode** -- :meth:`GoalProposer.update` with an :class:`EpisodeFeedback` (defined
  beside its builder in :mod:`torchrl_dicurl.data.episodes`), one row per finished episode
  (which goal, its id, success, return, length, where it started);
* **periodic retraining** -- :meth:`GoalProposer.refresh` with one :class:`RefreshContext`
  (replay buffer, trajectory pool, goal samplers, the agent's critic, counters), every
  :attr:`GoalProposer.refresh_every` finished episodes.

A teacher is an :class:`~torch.nn.Module`: its pool, weights and networks are in
``state_dict()``; Python-side learning state (optimiser moments, histories) goes through
``get_extra_state`` / ``set_extra_state``, so every teacher checkpoints with ``state_dict()``.
The hooks that call these (:class:`~torchrl_dicurl.trainers.CurriculumHook`) know nothing
about which teacher they drive.
"""
from __future__ import annotations

import abc
from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import torch
from torch import Tensor, nn
from torchrl.data import ReplayBuffer
from torchrl.objectives import LossModule

from torchrl_dicurl.data.episodes import NO_GOAL_ID, EpisodeFeedback
from torchrl_dicurl.data.her import sample_stored
from torchrl_dicurl.data.trajectories import TrajectoryPool
from torchrl_dicurl.objectives.common import agent_q_value

__all__ = ["EpisodeFeedback", "GoalProposer", "RefreshContext", "NO_GOAL_ID"]

@dataclass
class RefreshContext:
    """Everything a teacher may read when it retrains (:meth:`GoalProposer.refresh`).

    Attributes:
        replay_buffer: the agent's replay buffer (HER samples with ``replay_buffer.sample``,
            stored transitions with :meth:`sample_stored`).
        pool: the recent finished episodes, grouped (observations; achieved goals too).
        desired_goal_sampler: ``n -> (n, d)`` samples of the target (desired-goal) distribution.
        initial_goal_sampler: ``n -> (n, d)`` the tasks' initial achieved goals, or ``None``.
        agent_loss: the agent's ``SACLoss`` / ``DDPGLoss`` (its critic), or ``None``.
        aim_potential: the AIM potential ``f(ag, g)`` (:class:`~torchrl_dicurl.modules.AIMPotential`),
            or ``None``.
        env_steps: env steps collected so far.
        episodes: episodes finished so far.
        refreshes: refreshes done before this one.

    Examples:
        >>> ctx = RefreshContext(replay_buffer, pool, env.sample_desired_goals)  # doctest: +SKIP
        >>> teacher.refresh(ctx)  # doctest: +SKIP
    """

    replay_buffer: ReplayBuffer
    pool: TrajectoryPool
    desired_goal_sampler: Callable[[int], Tensor]
    initial_goal_sampler: Callable[[int], Tensor] | None = None
    agent_loss: LossModule | None = None
    aim_potential: nn.Module | None = None
    env_steps: int = 0
    episodes: int = 0
    refreshes: int = 0

    def sample_stored(self, batch_size: int, *, terminate_on_success: bool = False):
        """Transitions as stored: no HER relabelling, no reward transform (Eq. 10's data); with
        ``terminate_on_success``, terminated where the goal is reached, as the agent's samples are
        (:func:`~torchrl_dicurl.data.her.sample_stored`)."""
        return sample_stored(self.replay_buffer, batch_size, terminate_on_success=terminate_on_success)

    def desired_goals(self, n: int) -> Tensor:
        """``(n, d)`` float32 desired goals."""
        return torch.as_tensor(self.desired_goal_sampler(n), dtype=torch.float32)

    def initial_goals(self, n: int) -> Tensor:
        """``(n, d)`` float32 initial achieved goals of sampled tasks."""
        if self.initial_goal_sampler is None:
            raise ValueError("this refresh needs the tasks' initial achieved goals: give the hook an initial_goal_sampler")
        return torch.as_tensor(self.initial_goal_sampler(n), dtype=torch.float32)

    def q_value(self, observation: Tensor, goal: Tensor) -> Tensor:
        """``(*B, 1)`` the agent's ``Q(s, g, pi(s, g))`` with its parameters detached."""
        if self.agent_loss is None:
            raise ValueError("this refresh needs the agent's critic: give the hook the agent's loss")
        return agent_q_value(self.agent_loss, observation, goal)


class GoalProposer(nn.Module, metaclass=abc.ABCMeta):
    """Base class of every teacher (Algorithm 2, lines 3, 7 and 10-12 for DiCuRL).

    Subclasses implement :meth:`propose`. Teachers that learn from episodes override
    :meth:`update`; teachers that retrain periodically set :attr:`refresh_every` and
    override :meth:`refresh` (and :meth:`ready`, if a refresh needs more than one pooled
    episode). Teachers that need to know later which goal an episode trained on override
    :meth:`propose_with_ids`. Calling the module calls :meth:`propose`.

    Attributes:
        refresh_every: finished episodes between two calls of :meth:`refresh`; ``None``:
            the teacher never refreshes.
        needs_values: the hook adds the agent's value estimates to the feedback.
        needs_observations: the feedback carries every step's observation (``observations``).
        needs_aim_potential: the refreshes read the AIM potential (``RefreshContext.aim_potential``);
            the recipes then train one whatever the agent's reward.

    Examples:
        >>> import torch
        >>> class Origin(GoalProposer):
        ...     def propose(self, task_goal, achieved_goal=None):
        ...         return torch.zeros_like(task_goal)
        >>> Origin()(torch.ones(3, 2))
        tensor([[0., 0.],
                [0., 0.],
                [0., 0.]])
        >>> Origin().propose_with_ids(torch.ones(1, 2))[1]
        tensor([-1])
    """

    refresh_every: int | None = None
    needs_values: ClassVar[bool] = False
    needs_observations: ClassVar[bool] = False
    needs_aim_potential: ClassVar[bool] = False

    @abc.abstractmethod
    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Curriculum goals for the envs being reset.

        Args:
            task_goal: ``(n, d)`` the desired goals the envs being reset sampled.
            achieved_goal: ``(n, d)`` their achieved goals at reset, when the env has them.

        Returns:
            ``(n, d)`` curriculum goals.
        """

    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Goals and the ``(n,)`` long ids of where each came from (``-1``: nowhere in particular)."""
        goals = self.propose(task_goal, achieved_goal)
        return goals, torch.full((goals.shape[0],), NO_GOAL_ID, dtype=torch.long, device=goals.device)

    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """Learns from finished episodes (training side, main process). Default: nothing."""
        return {}

    def ready(self, ctx: RefreshContext) -> bool:
        """Whether a refresh can run now. Default: once an episode is pooled."""
        return len(ctx.pool) > 0

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """Retrains and refills what :meth:`propose` reads (training side). Default: nothing.

        Returns:
            scalar diagnostics to log (``{name: value}``).
        """
        return {}

    def curriculum_goals(self) -> Tensor | None:
        """The goals the teacher now proposes from, for logs and plots (``None``: no such set)."""
        return None

    def forward(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Same as :meth:`propose`."""
        return self.propose(task_goal, achieved_goal)


def check_task_goal(task_goal: Tensor, goal_dim: int | None) -> None:
    """Raises a clear error unless ``task_goal`` is ``(n, goal_dim)``."""
    if task_goal.ndim != 2 or (goal_dim is not None and task_goal.shape[-1] != goal_dim):
        expected = f"(n, {goal_dim})" if goal_dim is not None else "(n, d)"
        raise ValueError(f"task_goal must be {expected}, got shape {tuple(task_goal.shape)}.")
