"""Goal proposers: the pluggable source of curriculum goals for the training env.

A proposer has two sides, matching the two sides of DiCuRL's Algorithm 2:

* collection side -- :meth:`GoalProposer.propose`, called by
  :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform` at each reset with the envs'
  own desired goals, returns the curriculum goals ``g_c`` to condition the policy on;
* training side -- ``refresh(...)``, called by a trainer hook with data from the replay
  buffer: samples the diffusion model (no graph) and stores the result in a *pool*.
  ``propose`` only reads the pool, so it never runs the diffusion model.

The pool is a fixed-capacity buffer plus a size counter, both registered buffers: they
are part of ``state_dict()`` (checkpointing) and ``refresh`` writes them in place, so a
proposer whose memory is shared (:meth:`torch.nn.Module.share_memory`) keeps ParallelEnv
workers up to date (see :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform`).

Randomness (pool picks, goal noise, diffusion noise) comes from torch's global RNG, which
``torch.manual_seed`` and ``ParallelEnv.set_seed`` (one seed per worker) control.
"""
from __future__ import annotations

import abc
import logging
from collections.abc import Sequence

import torch
from torch import nn, Tensor

from torchrl_dicurl.curriculum.selection import (
    PICKS,
    CostFn,
    SelectionResult,
    hgg_cost,
    min_cost_matching,
    select_curriculum_goals,
)
from torchrl_dicurl.modules.diffusion import goal_bounds

logger = logging.getLogger(__name__)

Bound = float | Sequence[float] | Tensor | None


class GoalProposer(nn.Module, metaclass=abc.ABCMeta):
    """Base class of curriculum-goal sources (Algorithm 2, lines 3, 7 and 11-12).

    Subclasses implement :meth:`propose`; those that learn from data also offer a
    ``refresh(...)`` method that a trainer hook calls. Calling the module calls
    :meth:`propose`. Being an :class:`~torch.nn.Module`, a proposer checkpoints with
    ``state_dict()`` / ``load_state_dict()``.

    Examples:
        >>> import torch
        >>> class Origin(GoalProposer):
        ...     def propose(self, task_goal):
        ...         return torch.zeros_like(task_goal)
        >>> Origin()(torch.ones(3, 2))
        tensor([[0., 0.],
                [0., 0.],
                [0., 0.]])
    """

    @abc.abstractmethod
    def propose(self, task_goal: Tensor) -> Tensor:
        """Curriculum goals for the envs being reset.

        Args:
            task_goal: ``(n, d)`` the desired goals the envs being reset sampled.

        Returns:
            ``(n, d)`` curriculum goals.
        """

    def forward(self, task_goal: Tensor) -> Tensor:
        """Same as :meth:`propose`."""
        return self.propose(task_goal)


class PassThroughGoalProposer(GoalProposer):
    """Proposes the env's own desired goal: no curriculum (plain SAC on ``g_d``).

    Examples:
        >>> import torch
        >>> goal = torch.tensor([[0.0, 8.0]])
        >>> PassThroughGoalProposer().propose(goal)
        tensor([[0., 8.]])
    """

    def propose(self, task_goal: Tensor) -> Tensor:
        """Returns a copy of ``task_goal``."""
        _check_task_goal(task_goal, None)
        return task_goal.clone()


class _PoolGoalProposer(GoalProposer):
    """Shared machinery: a pool of goals, picked uniformly with Gaussian noise and clipped.

    Args:
        goal_dim: goal dimension.
        goal_low, goal_high: bounds of the goal space (floats or ``(d,)``); with neither,
            goals are not clipped.
        noise_std: std of the Gaussian noise added to each picked goal.
        capacity: most goals the pool holds; fixed so ``refresh`` can write in place.
    """

    def __init__(
        self,
        goal_dim: int,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        capacity: int = 1024,
    ) -> None:
        super().__init__()
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}.")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}.")
        self.goal_dim = int(goal_dim)
        self.noise_std = float(noise_std)
        self.capacity = int(capacity)
        low, high = goal_bounds(goal_low, goal_high, self.goal_dim)
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.register_buffer("_pool", torch.zeros(self.capacity, self.goal_dim))
        self.register_buffer("pool_size", torch.zeros((), dtype=torch.long))

    @property
    def pool(self) -> Tensor:
        """The current pool of goals, ``(pool_size, d)`` (a view of the buffer)."""
        return self._pool[: int(self.pool_size)]

    def set_pool(self, goals: Tensor) -> None:
        """Replaces the pool with ``goals`` ``(n, d)`` clipped to the bounds, in place.

        Writing in place keeps a shared-memory pool shared with ParallelEnv workers.

        Raises:
            ValueError: wrong shape, more goals than ``capacity``, or non-finite goals.

        Examples:
            >>> import torch
            >>> from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
            >>> proposer = FinalStateGoalProposer(
            ...     GoalDiffusion(GoalDenoiser(2, 6, hidden_dim=8)), goal_low=0.0, goal_high=1.0
            ... )
            >>> proposer.set_pool(torch.tensor([[0.5, 2.0]]))
            >>> proposer.pool
            tensor([[0.5000, 1.0000]])
        """
        if goals.ndim != 2 or goals.shape[-1] != self.goal_dim:
            raise ValueError(f"pool goals must be (n, {self.goal_dim}), got {tuple(goals.shape)}.")
        if len(goals) > self.capacity:
            raise ValueError(
                f"{len(goals)} goals exceed the pool capacity {self.capacity}; "
                "build the proposer with a larger capacity."
            )
        if not torch.isfinite(goals).all():
            raise ValueError("pool goals hold non-finite values (NaN or inf).")
        self._pool[: len(goals)].copy_(self._clip(goals.detach()))
        self.pool_size.fill_(len(goals))
        logger.info("%s pool refreshed with %d goals", type(self).__name__, len(goals))

    def propose(self, task_goal: Tensor) -> Tensor:
        """Pool goals picked uniformly, plus ``N(0, noise_std)`` noise, clipped to the bounds.

        Before the first refresh the pool is empty and ``task_goal`` is returned
        (Algorithm 2, line 3: ``g_c <- g_d``).
        """
        _check_task_goal(task_goal, self.goal_dim)
        size = int(self.pool_size)
        if size == 0:
            return task_goal.clone()
        picks = torch.randint(size, (task_goal.shape[0],), device=self._pool.device)
        goals = self._pool[picks]
        goals = self._clip(goals + self.noise_std * torch.randn_like(goals))
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)

    def _clip(self, goals: Tensor) -> Tensor:
        if self.goal_low is None:
            return goals
        return torch.clamp(goals, min=self.goal_low.to(goals), max=self.goal_high.to(goals))

    def extra_repr(self) -> str:
        return f"goal_dim={self.goal_dim}, noise_std={self.noise_std}, capacity={self.capacity}"


class _DiffusionPoolProposer(_PoolGoalProposer):
    """A pool filled from a goal diffusion model; bounds default to the model's clamp.

    Args:
        diffusion: the :class:`~torchrl_dicurl.modules.GoalDiffusion` shared with the
            training side.
        goal_low, goal_high, noise_std, capacity: as for the pool (bounds default to the
            diffusion model's).
    """

    def __init__(
        self,
        diffusion: nn.Module,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        capacity: int = 1024,
    ) -> None:
        if goal_low is None and goal_high is None:  # default: the diffusion model's clamp
            goal_low = getattr(diffusion, "goal_low", None)
            goal_high = getattr(diffusion, "goal_high", None)
        super().__init__(
            int(diffusion.goal_dim), goal_low=goal_low, goal_high=goal_high,
            noise_std=noise_std, capacity=capacity,
        )
        self.diffusion = diffusion


class DiffusionGoalProposer(_DiffusionPoolProposer):
    """DiCuRL's proposer: diffusion-generated goals selected by min-cost max-flow (Eq. 7, 12).

    :meth:`refresh` (training side, Algorithm 2 lines 10-12) runs the reverse diffusion
    chain (Eq. 7, without a graph) on the states of ``M`` stored trajectories, giving one
    goal set of ``T`` goals per trajectory, and keeps the ``min(M, K)`` goals that
    :func:`~torchrl_dicurl.curriculum.select_curriculum_goals` matches to the ``K`` desired
    goals. :meth:`propose` (collection side, at each reset) returns pool goals picked
    uniformly plus ``N(0, noise_std)`` noise, clipped to the goal space -- the authors'
    ``noise 0.5`` -- and the task goal itself until the first refresh.

    The diffusion model is the same object the training side optimises
    (:class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`); the proposer only samples it.

    Args:
        diffusion: a :class:`~torchrl_dicurl.modules.GoalDiffusion`.

    Keyword Args:
        goal_low, goal_high: goal-space bounds (floats or ``(d,)``); default to the
            diffusion model's; without any, goals are not clipped.
        noise_std: std of the noise added to picked goals. Defaults to 0.5 (authors).
        cost: edge cost of the selection, ``"spread"`` (Eq. 12), ``"distance"`` or a
            callable; see :func:`~torchrl_dicurl.curriculum.select_curriculum_goals`.
        solver: ``"auto"``, ``"assignment"`` or ``"networkx"``.
        pick: which goal of a matched trajectory's set enters the pool, ``"nearest"`` to
            its desired goal or ``"last"`` (from its last state, the authors' code).
            Defaults to ``"nearest"``.
        start_weight: weight of HGG's initial-state term in the selection cost (see
            :func:`~torchrl_dicurl.curriculum.select_curriculum_goals`); when positive,
            :meth:`refresh` needs the tasks' ``initial_goals``. Defaults to 0 (mazes; the
            authors' Fetch code uses 3 with the ``"distance"`` cost).
        capacity: most goals the pool holds (at least the number of desired goals ``K``).
            Defaults to 1024.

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
        >>> selection = proposer.refresh(states, desired_goals=task_goal.repeat(2, 1))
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
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        cost: str | CostFn = "spread",
        solver: str = "auto",
        pick: str = "nearest",
        start_weight: float = 0.0,
        capacity: int = 1024,
    ) -> None:
        super().__init__(
            diffusion, goal_low=goal_low, goal_high=goal_high, noise_std=noise_std, capacity=capacity
        )
        if pick not in PICKS:
            raise ValueError(f"pick must be one of {PICKS}, got {pick!r}.")
        if start_weight < 0:
            raise ValueError(f"start_weight must be >= 0, got {start_weight}.")
        self.cost = cost
        self.solver = solver
        self.pick = pick
        self.start_weight = float(start_weight)

    def refresh(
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
        if trajectory_states.ndim != 3:
            raise ValueError(
                "trajectory_states must be (M, T, state_dim), got shape "
                f"{tuple(trajectory_states.shape)}."
            )
        # Clip before selecting, so the spread is measured on goals the agent can get.
        candidate_goals = self._clip(self.diffusion.sample(trajectory_states, keep_graph=False))
        desired_goals = desired_goals.to(candidate_goals)
        selection = select_curriculum_goals(
            candidate_goals, desired_goals, cost=self.cost, solver=self.solver, pick=self.pick,
            initial_goals=initial_goals, start_weight=self.start_weight,
        )
        self.set_pool(selection.goals)
        return selection


class FinalStateGoalProposer(_DiffusionPoolProposer):
    """The ``s_T`` strategy of Supp. B (Algorithms 3-4): one goal per episode's final state.

    :meth:`refresh` runs the diffusion model on the final states ``s_T`` of recent episodes
    and stores one goal per final state, with no selection step (paper footnote 2).
    :meth:`propose` picks among them as :class:`DiffusionGoalProposer` does (uniform pick,
    ``N(0, noise_std)`` noise, clipped), and returns the task goal before the first refresh.

    Args:
        diffusion: a :class:`~torchrl_dicurl.modules.GoalDiffusion`.

    Keyword Args:
        goal_low, goal_high, noise_std, capacity: as for :class:`DiffusionGoalProposer`.

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
        >>> diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=6, hidden_dim=32))
        >>> proposer = FinalStateGoalProposer(diffusion, goal_low=-2.0, goal_high=10.0)
        >>> proposer.refresh(torch.randn(5, 6)).shape  # 5 final states -> 5 goals
        torch.Size([5, 2])
        >>> proposer.propose(torch.zeros(3, 2)).shape
        torch.Size([3, 2])
    """

    def refresh(self, final_states: Tensor) -> Tensor:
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


class HGGGoalProposer(_PoolGoalProposer):
    """HGG's hindsight goal generation (Ren et al., 2019) behind the proposer interface.

    :meth:`refresh` (training side) matches ``M`` stored trajectories of achieved goals to
    ``K`` tasks (desired goal ``g*`` and initial achieved goal ``a0*``) with the
    value-aware cost :func:`~torchrl_dicurl.curriculum.hgg_cost`
    ``min_t ||a_t - g*|| - V (1 - gamma) D / L + c ||a_0 - a0*||`` solved by the same
    :func:`~torchrl_dicurl.curriculum.min_cost_matching` as Eq. 12; each matched pair gives
    the achieved goal ``a_t`` at the minimising step. :meth:`propose` (collection side)
    picks among those goals as the diffusion proposers do (uniform pick, optional
    ``N(0, noise_std)`` noise, clipped), and returns the task goal before the first refresh.
    The values ``V`` come from the agent's critic; the trainer's HGG hook computes them.

    Args:
        goal_dim: goal dimension (3 on Fetch).

    Keyword Args:
        goal_low, goal_high: goal-space bounds; goals are clipped to them.
        c: weight of the initial-state distance (HGG: 3).
        L: Lipschitz constant of the value term (HGG: 5).
        gamma: the agent's discount (0.98 on Fetch).
        max_distance: ``D``, the largest initial distance between achieved and desired goals.
        noise_std: std of the noise added to picked goals. Defaults to 0 (HGG's goals are
            used as selected).
        solver: see :func:`~torchrl_dicurl.curriculum.min_cost_matching`.
        capacity: most goals the pool holds (at least ``K``, HGG: 50).

    Examples:
        >>> import torch
        >>> proposer = HGGGoalProposer(2, max_distance=10.0)
        >>> achieved = torch.tensor([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 3.0]]])
        >>> desired = torch.tensor([[2.0, 0.0], [0.0, 4.0]])
        >>> selection = proposer.refresh(achieved, torch.zeros(2, 2), desired, torch.zeros(2, 2))
        >>> selection.goals  # each trajectory's step nearest its matched task
        tensor([[1., 0.],
                [0., 3.]])
        >>> proposer.propose(torch.zeros(3, 2)).shape
        torch.Size([3, 2])
    """

    def __init__(
        self,
        goal_dim: int,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        c: float = 3.0,
        L: float = 5.0,
        gamma: float = 0.98,
        max_distance: float = 1.0,
        noise_std: float = 0.0,
        solver: str = "auto",
        capacity: int = 1024,
    ) -> None:
        super().__init__(goal_dim, goal_low=goal_low, goal_high=goal_high, noise_std=noise_std, capacity=capacity)
        if L <= 0 or max_distance <= 0 or c < 0:
            raise ValueError(f"need L > 0, max_distance > 0 and c >= 0, got L={L}, max_distance={max_distance}, c={c}.")
        self.c, self.L, self.gamma, self.max_distance = float(c), float(L), float(gamma), float(max_distance)
        self.solver = solver

    def refresh(
        self, achieved_goals: Tensor, values: Tensor, desired_goals: Tensor, initial_goals: Tensor
    ) -> SelectionResult:
        """Matches trajectories to tasks and refills the pool with the chosen achieved goals.

        Args:
            achieved_goals: ``(M, T, d)`` achieved goals of ``M`` stored trajectories.
            values: ``(M, T)`` value of reaching ``achieved_goals[i, t]`` from trajectory
                ``i``'s initial state.
            desired_goals: ``(K, d)`` desired goals of ``K`` sampled tasks.
            initial_goals: ``(K, d)`` the same tasks' initial achieved goals.

        Returns:
            the :class:`~torchrl_dicurl.curriculum.SelectionResult`; its ``goals`` are the
            new pool.
        """
        achieved_goals = self._clip(achieved_goals)
        desired_goals, initial_goals, values = (x.to(achieved_goals) for x in (desired_goals, initial_goals, values))
        cost = hgg_cost(
            achieved_goals, values, desired_goals, initial_goals,
            c=self.c, L=self.L, gamma=self.gamma, max_distance=self.max_distance,
        )
        match = min_cost_matching(cost.cost, solver=self.solver)
        rows, cols = match.rows.to(achieved_goals.device), match.cols.to(achieved_goals.device)
        goals = achieved_goals[rows, cost.best_step[rows, cols]]
        self.set_pool(goals)
        return SelectionResult(goals, rows, cols, match.total_cost)

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, c={self.c}, L={self.L}, max_distance={self.max_distance:.3f}"


def _check_task_goal(task_goal: Tensor, goal_dim: int | None) -> None:
    if task_goal.ndim != 2 or (goal_dim is not None and task_goal.shape[-1] != goal_dim):
        expected = f"(n, {goal_dim})" if goal_dim is not None else "(n, d)"
        raise ValueError(f"task_goal must be {expected}, got shape {tuple(task_goal.shape)}.")
