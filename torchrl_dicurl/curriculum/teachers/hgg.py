"""HGG's hindsight goal generation (Ren et al., 2019): the Fetch baseline of Fig. 16."""
from __future__ import annotations

import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import RefreshContext
from torchrl_dicurl.curriculum.selection import SelectionResult, hgg_cost, min_cost_matching
from torchrl_dicurl.curriculum.teachers.pool import Bound, PoolGoalProposer

__all__ = ["HGGGoalProposer"]


class HGGGoalProposer(PoolGoalProposer):
    """HGG's hindsight goal generation (Ren et al., 2019) as a teacher.

    :meth:`refresh` (training side, every ``refresh_every`` episodes, one HGG cycle) values
    each pooled trajectory's achieved goals from that trajectory's initial state with the
    agent's critic, ``V_it = Q(s_i0, a_it, pi(s_i0, a_it))`` clipped to
    ``[-1 / (1 - gamma), 0]``, samples ``K`` tasks (desired goal ``g*``, initial achieved goal
    ``a0*``) and matches trajectories to tasks with the value-aware cost
    :func:`~torchrl_dicurl.curriculum.hgg_cost`
    ``min_t ||a_t - g*|| - V (1 - gamma) D / L + c ||a_0 - a0*||``, solved by the same
    :func:`~torchrl_dicurl.curriculum.min_cost_matching` as Eq. 12; each matched pair gives
    the achieved goal ``a_t`` at the minimising step. :meth:`propose` picks among those goals
    (uniform pick, optional noise, clipped) and returns the task goal before the first refresh.

    The refresh context's pool must keep ``achieved_goal`` beside the observations
    (``TrajectoryPool(extra_keys=("achieved_goal",))``).

    Args:
        goal_dim: goal dimension (3 on Fetch).

    Keyword Args:
        goal_low: lower bound of the goal space; goals are clipped to the bounds.
        goal_high: upper bound of the goal space.
        c: weight of the initial-state distance (HGG: 3).
        L: Lipschitz constant of the value term (HGG: 5).
        gamma: the agent's discount (0.98 on Fetch).
        max_distance: ``D``, the largest initial distance between achieved and desired goals.
        noise_std: std of the noise added to picked goals, in every dimension. Defaults to 0:
            HGG's code adds ``N(0, delta^2)`` (delta the success radius) to x and y on Fetch,
            which is not built here (``docs/fetch.md``).
        solver: see :func:`~torchrl_dicurl.curriculum.min_cost_matching`.
        n_desired_goals: ``K``, tasks matched per refresh (HGG: 50).
        capacity: most goals the pool holds (at least ``K``).
        refresh_every: finished episodes between refreshes (HGG: 50, one cycle).

    Examples:
        >>> import torch
        >>> proposer = HGGGoalProposer(2, max_distance=10.0)
        >>> achieved = torch.tensor([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 3.0]]])
        >>> desired = torch.tensor([[2.0, 0.0], [0.0, 4.0]])
        >>> selection = proposer.select(achieved, torch.zeros(2, 2), desired, torch.zeros(2, 2))
        >>> selection.goals  # each trajectory's step nearest its matched task
        tensor([[1., 0.],
                [0., 3.]])
        >>> proposer.propose(torch.zeros(3, 2)).shape
        torch.Size([3, 2])
    """

    achieved_goal_key = "achieved_goal"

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
        n_desired_goals: int = 50,
        capacity: int = 1024,
        refresh_every: int = 50,
    ) -> None:
        super().__init__(goal_dim, goal_low=goal_low, goal_high=goal_high, noise_std=noise_std,
                         capacity=capacity, refresh_every=refresh_every)
        if L <= 0 or max_distance <= 0 or c < 0:
            raise ValueError(f"need L > 0, max_distance > 0 and c >= 0, got L={L}, max_distance={max_distance}, c={c}.")
        if not 0 <= gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}.")
        if n_desired_goals <= 0:
            raise ValueError(f"n_desired_goals must be positive, got {n_desired_goals}.")
        self.c, self.L, self.gamma, self.max_distance = float(c), float(L), float(gamma), float(max_distance)
        self.solver = solver
        self.n_desired_goals = int(n_desired_goals)

    @torch.no_grad()
    def trajectory_values(self, ctx: RefreshContext, achieved: Tensor, observations: Tensor) -> Tensor:
        """``(M, T)`` clipped values of reaching each achieved goal from the initial state."""
        initial_state = observations[:, :1].expand(*achieved.shape[:2], -1)
        values = ctx.q_value(initial_state, achieved).squeeze(-1)
        return values.clamp(-1.0 / (1.0 - self.gamma), 0.0)

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """One HGG update: value the pooled trajectories, match them to sampled tasks, refill."""
        achieved, observations = ctx.pool.padded_states(self.achieved_goal_key), ctx.pool.padded_states()
        desired = ctx.desired_goals(self.n_desired_goals)
        initial = ctx.initial_goals(self.n_desired_goals)
        values = self.trajectory_values(ctx, achieved, observations)
        self.select(achieved, values, desired, initial)
        return {"curriculum/hgg_value_mean": float(values.mean())}

    def select(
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
        achieved_goals = self.clip(achieved_goals)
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
