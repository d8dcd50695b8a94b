"""DiCuRL's teachers: diffusion-generated goals, selected by min-cost max-flow (Eq. 7, 11, 12).

Both teachers share the goal diffusion model with the training side. A refresh (Algorithm 2,
lines 10-12) first trains it (:class:`DiffusionTraining`: ``iterations`` steps of
:class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`, Eq. 11, on stored transitions), then
samples it without a graph (Eq. 7) and refills the pool:

* :class:`DiffusionGoalProposer` -- one goal set per pooled trajectory, the ``K`` goals that
  :func:`~torchrl_dicurl.curriculum.select_curriculum_goals` matches to desired goals (Eq. 12);
* :class:`FinalStateGoalProposer` -- the ``s_T`` strategy of Supp. B: one goal per recent
  episode's final state, no selection.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import Tensor, nn
from torchrl.objectives import LossModule

from torchrl_dicurl.curriculum.contract import RefreshContext
from torchrl_dicurl.curriculum.selection import PICKS, CostFn, SelectionResult, select_curriculum_goals
from torchrl_dicurl.curriculum.teachers.pool import Bound, PoolGoalProposer
from torchrl_dicurl.objectives.common import optimizer_step, scalars

__all__ = ["DIFFUSION_DATA", "DiffusionGoalProposer", "DiffusionTraining", "FinalStateGoalProposer"]

DIFFUSION_DATA = ("replay", "pool_final")
"""What Eq. 11 trains on: transitions as stored in the replay buffer (ours), or the final steps
of the pooled episodes (the authors' Fetch code)."""


@dataclass
class DiffusionTraining:
    """The training half of a refresh: ``iterations`` optimiser steps of Eq. 11.

    Kept beside the teacher rather than registered in it: the loss reads the agent's critic
    and the AIM potential, which their own owners checkpoint; the teacher checkpoints the
    diffusion model (its submodule) and this optimiser's state (its extra state).

    Attributes:
        loss: the :class:`~torchrl_dicurl.objectives.DiffusionGoalLoss` over the teacher's
            diffusion model.
        optimizer: optimiser over the diffusion model's parameters only.
        iterations: optimiser steps per refresh (authors: 300).
        batch_size: stored transitions per step (authors: 700).
        every_refreshes: train at every this-many-th refresh only (1: each). The authors'
            code selects goals (Eq. 12) at every reset and trains every 25 episodes: refresh
            every episode with ``every_refreshes=25``.
        data: what each step's batch is drawn from (:data:`DIFFUSION_DATA`): ``"replay"``,
            transitions as stored (no HER), or ``"pool_final"``, where the pooled episodes
            ended (:meth:`~torchrl_dicurl.data.TrajectoryPool.final_steps`), drawn with
            replacement (the authors' Fetch code). The pool must then keep ``("next", key)``
            for each key of ``loss.in_keys``; :func:`~torchrl_dicurl.trainers.build_run`'s does.
    """

    loss: LossModule
    optimizer: torch.optim.Optimizer
    iterations: int = 300
    batch_size: int = 700
    every_refreshes: int = 1
    data: str = "replay"

    def __post_init__(self) -> None:
        if self.iterations < 0 or self.batch_size <= 0 or self.every_refreshes <= 0:
            raise ValueError("need iterations >= 0, batch_size > 0 and every_refreshes > 0, got "
                             f"{self.iterations}, {self.batch_size} and {self.every_refreshes}")
        if self.data not in DIFFUSION_DATA:
            raise ValueError(f"data must be one of {DIFFUSION_DATA}, got {self.data!r}.")

    def run(self, ctx: RefreshContext) -> dict[str, float]:
        """``iterations`` steps on batches from ``data``; returns the last step's scalars.

        Skipped (``{}``) unless ``ctx.refreshes`` is a multiple of ``every_refreshes``: the
        hook checkpoints that count, so the schedule survives a resume.
        """
        if ctx.refreshes % self.every_refreshes:
            return {}
        losses = None
        for batch in self._batches(ctx):
            losses = optimizer_step(self.loss, self.optimizer, batch)
        return {} if losses is None else scalars(losses, "curriculum")

    def _batches(self, ctx: RefreshContext) -> Iterator[TensorDictBase]:
        if self.data == "replay":
            for _ in range(self.iterations):
                yield ctx.sample_stored(self.batch_size)
            return
        device = next(self.loss.parameters()).device  # the pool lives on the CPU
        final = ctx.pool.final_steps(self.loss.in_keys).to(device)  # the pool changes between refreshes only
        for _ in range(self.iterations):
            yield final[torch.randint(len(final), (self.batch_size,), device=device)]


class _DiffusionPoolProposer(PoolGoalProposer):
    """A pool filled from a goal diffusion model; bounds default to the model's clamp."""

    def __init__(
        self,
        diffusion: nn.Module,
        *,
        training: DiffusionTraining | None = None,
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        capacity: int = 1024,
        refresh_every: int = 25,
        order: str = "uniform",
    ) -> None:
        if goal_low is None and goal_high is None:  # default: the diffusion model's clamp
            goal_low = getattr(diffusion, "goal_low", None)
            goal_high = getattr(diffusion, "goal_high", None)
        super().__init__(
            int(diffusion.goal_dim), goal_low=goal_low, goal_high=goal_high,
            noise_std=noise_std, capacity=capacity, refresh_every=refresh_every, order=order,
        )
        self.diffusion = diffusion
        self.training_step = training

    def ready(self, ctx: RefreshContext) -> bool:
        """Once an episode is pooled and the buffer holds a training batch."""
        batch_size = self.training_step.batch_size if self.training_step is not None else 1
        return len(ctx.pool) > 0 and len(ctx.replay_buffer) >= batch_size

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """Algorithm 2, lines 10-12: train the diffusion model (Eq. 11), then refill the pool."""
        metrics = self.training_step.run(ctx) if self.training_step is not None else {}
        self.refill(ctx)
        return metrics

    def refill(self, ctx: RefreshContext) -> Any:
        raise NotImplementedError

    def get_extra_state(self) -> dict[str, Any]:
        optimizer = self.training_step.optimizer if self.training_step is not None else None
        return {"optimizer": optimizer.state_dict() if optimizer is not None else None}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        if self.training_step is not None and state.get("optimizer") is not None:
            self.training_step.optimizer.load_state_dict(state["optimizer"])


class DiffusionGoalProposer(_DiffusionPoolProposer):
    """DiCuRL's teacher: diffusion-generated goals selected by min-cost max-flow (Eq. 7, 12).

    :meth:`refresh` (training side, Algorithm 2 lines 10-12) trains the diffusion model with
    ``training`` (Eq. 11), then runs the reverse chain (Eq. 7, without a graph) on the
    states of the ``M`` pooled trajectories, giving one goal set of ``T`` goals per
    trajectory, and keeps the ``min(M, K)`` goals that
    :func:`~torchrl_dicurl.curriculum.select_curriculum_goals` matches to ``K`` desired goals.
    :meth:`propose` (collection side, at each reset) returns pool goals picked uniformly plus
    ``N(0, noise_std)`` noise, clipped to the goal space -- the authors' ``noise 0.5`` -- and
    the task goal itself until the first refresh.

    The diffusion model is the same object the training side optimises
    (:class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`); the proposer only samples it.

    Args:
        diffusion: a :class:`~torchrl_dicurl.modules.GoalDiffusion`.

    Keyword Args:
        training: the Eq. 11 steps each refresh starts with; ``None``: the model is trained
            elsewhere and a refresh only samples it.
        goal_low: lower bound of the goal space (a float or ``(d,)``); both bounds default
            to the diffusion model's; without any, goals are not clipped.
        goal_high: upper bound of the goal space.
        noise_std: std of the noise added to picked goals. Defaults to 0.5 (authors).
        cost: edge cost of the selection, ``"spread"`` (Eq. 12), ``"distance"`` or a
            callable; see :func:`~torchrl_dicurl.curriculum.select_curriculum_goals`.
        solver: ``"auto"``, ``"assignment"`` or ``"networkx"``.
        pick: which goal of a matched trajectory's set enters the pool, ``"nearest"`` to
            its desired goal or ``"last"`` (from its last state, the authors' code, and
            what every committed run used). Defaults to ``"last"``.
        start_weight: weight of HGG's initial-state term in the selection cost; when
            positive, a refresh reads the tasks' initial goals. Defaults to 0 (mazes; the
            authors' Fetch code uses 3 with the ``"distance"`` cost).
        n_desired_goals: ``K``, desired goals matched per refresh (authors: 100).
        capacity: most goals the pool holds (at least ``K``). Defaults to 1024.
        refresh_every: finished episodes between refreshes (authors: 25).
        order: how goals are picked from the pool at reset: ``"uniform"`` or ``"cyclic"``
            (the authors' code: episode ``n`` takes slot ``n mod K``); see
            :class:`~torchrl_dicurl.curriculum.teachers.pool.PoolGoalProposer`.

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
        >>> diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=6, hidden_dim=32))
        >>> proposer = DiffusionGoalProposer(diffusion, goal_low=-2.0, goal_high=10.0)
        >>> task_goal = torch.tensor([[0.0, 8.0], [0.0, 8.0]])
        >>> proposer.propose(task_goal)  # empty pool: the task goal
        tensor([[0., 8.],
                [0., 8.]])
        >>> states = torch.randn(7, 50, 6)  # 7 trajectories x 50 states
        >>> selection = proposer.select(states, desired_goals=task_goal.repeat(2, 1))
        >>> proposer.pool.shape, selection.candidate_index.shape
        (torch.Size([4, 2]), torch.Size([4]))
        >>> goals = proposer.propose(task_goal)
        >>> goals.shape, bool(((goals >= -2) & (goals <= 10)).all())
        (torch.Size([2, 2]), True)
    """

    def __init__(
        self,
        diffusion: nn.Module,
        *,
        training: DiffusionTraining | None = None,
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        cost: str | CostFn = "spread",
        solver: str = "auto",
        pick: str = "last",
        start_weight: float = 0.0,
        n_desired_goals: int = 100,
        capacity: int = 1024,
        refresh_every: int = 25,
        order: str = "uniform",
    ) -> None:
        super().__init__(
            diffusion, training=training, goal_low=goal_low, goal_high=goal_high, noise_std=noise_std,
            capacity=capacity, refresh_every=refresh_every, order=order,
        )
        if pick not in PICKS:
            raise ValueError(f"pick must be one of {PICKS}, got {pick!r}.")
        if start_weight < 0:
            raise ValueError(f"start_weight must be >= 0, got {start_weight}.")
        if n_desired_goals <= 0:
            raise ValueError(f"n_desired_goals must be positive, got {n_desired_goals}.")
        self.cost = cost
        self.solver = solver
        self.pick = pick
        self.start_weight = float(start_weight)
        self.n_desired_goals = int(n_desired_goals)

    def refill(self, ctx: RefreshContext) -> SelectionResult:
        """Eq. 12 on the pooled trajectories and ``K`` sampled desired goals."""
        desired = ctx.desired_goals(self.n_desired_goals)
        initial = ctx.initial_goals(self.n_desired_goals) if self.start_weight > 0 else None
        return self.select(ctx.pool.padded_states(), desired, initial)

    def select(
        self, trajectory_states: Tensor, desired_goals: Tensor, initial_goals: Tensor | None = None
    ) -> SelectionResult:
        """Samples goal sets from trajectory states and refills the pool by selection (Eq. 12).

        Args:
            trajectory_states: ``(M, T, state_dim)``, the states of ``M`` trajectories.
            desired_goals: ``(K, d)`` samples of the desired-goal distribution.
            initial_goals: ``(K, d)`` the same tasks' initial achieved goals; used (and
                required) when ``start_weight > 0``.

        Returns:
            the :class:`~torchrl_dicurl.curriculum.SelectionResult`; its ``goals`` are the
            new pool.
        """
        if trajectory_states.ndim != 3 or not trajectory_states.shape[0]:
            raise ValueError(
                "trajectory_states must be (M, T, state_dim) with M > 0, got shape "
                f"{tuple(trajectory_states.shape)}."
            )
        # Clip before selecting, so the spread is measured on goals the agent can get.
        candidate_goals = self.clip(self.diffusion.sample(trajectory_states, keep_graph=False))
        desired_goals = desired_goals.to(candidate_goals)
        selection = select_curriculum_goals(
            candidate_goals, desired_goals, cost=self.cost, solver=self.solver, pick=self.pick,
            initial_goals=initial_goals, start_weight=self.start_weight,
        )
        self.set_pool(selection.goals)
        return selection


class FinalStateGoalProposer(_DiffusionPoolProposer):
    """The ``s_T`` strategy of Supp. B (Algorithms 3-4): one goal per episode's final state.

    :meth:`refresh` trains the diffusion model as :class:`DiffusionGoalProposer` does, runs
    it on the final states ``s_T`` of the last ``refresh_every`` pooled episodes and stores
    one goal per final state, with no selection step (paper footnote 2). :meth:`propose`
    picks among them as :class:`DiffusionGoalProposer` does (uniform pick,
    ``N(0, noise_std)`` noise, clipped), and returns the task goal before the first refresh.

    Args:
        diffusion: a :class:`~torchrl_dicurl.modules.GoalDiffusion`.

    Keyword Args:
        training: as for :class:`DiffusionGoalProposer`.
        goal_low: as for :class:`DiffusionGoalProposer`.
        goal_high: as for :class:`DiffusionGoalProposer`.
        noise_std: as for :class:`DiffusionGoalProposer`.
        capacity: as for :class:`DiffusionGoalProposer`.
        refresh_every: as for :class:`DiffusionGoalProposer`.
        order: as for :class:`DiffusionGoalProposer`.

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
        >>> diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=6, hidden_dim=32))
        >>> proposer = FinalStateGoalProposer(diffusion, goal_low=-2.0, goal_high=10.0)
        >>> proposer.select(torch.randn(5, 6)).shape  # 5 final states -> 5 goals
        torch.Size([5, 2])
        >>> proposer.propose(torch.zeros(3, 2)).shape
        torch.Size([3, 2])
    """

    def refill(self, ctx: RefreshContext) -> Tensor:
        """One goal per final state of the episodes since the last refresh."""
        return self.select(ctx.pool.final_states(last=self.refresh_every))

    def select(self, final_states: Tensor) -> Tensor:
        """Samples one goal per final state and makes them the pool.

        Args:
            final_states: ``(B, state_dim)``, the last state ``s_T`` of ``B`` episodes.

        Returns:
            the new pool ``(B, d)``.
        """
        if final_states.ndim != 2:
            raise ValueError(
                f"final_states must be (B, state_dim), got shape {tuple(final_states.shape)}."
            )
        goals = self.diffusion.sample(final_states, keep_graph=False)
        self.set_pool(goals)
        return self.pool
