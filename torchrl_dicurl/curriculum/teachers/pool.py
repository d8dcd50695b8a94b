"""The goal pool that pool-based teachers (DiCuRL, s_T, HGG) propose from.

The pool is a fixed-capacity buffer plus a size counter, both registered buffers: they are
part of ``state_dict()`` (checkpointing) and a refresh writes them in place, so a teacher
whose memory is shared (:meth:`torch.nn.Module.share_memory`) keeps ParallelEnv workers up to
date. The goal noise is a buffer too, so changing it reaches the workers as well.

Randomness (pool picks, goal noise) comes from torch's global RNG, which
``torch.manual_seed`` and ``ParallelEnv.set_seed`` (one seed per worker) control.
"""
from __future__ import annotations

import logging
from collections.abc import Sequence

import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import NO_GOAL_ID, GoalProposer, check_task_goal
from torchrl_dicurl.modules.diffusion import goal_bounds

logger = logging.getLogger(__name__)

__all__ = ["POOL_ORDERS", "Bound", "PoolGoalProposer", "required_goal_box", "uniform_in_box"]

Bound = float | Sequence[float] | Tensor | None


def required_goal_box(teacher: str, goal_low: Bound, goal_high: Bound) -> tuple[Tensor, Tensor]:
    """The ``(d,)`` float bounds of a teacher that samples from the goal box; both are required.

    Examples:
        >>> required_goal_box("ACL", 0.0, [1.0, 2.0])
        (tensor([0., 0.]), tensor([1., 2.]))
    """
    if goal_low is None or goal_high is None:
        raise ValueError(f"{teacher} needs a goal box: give goal_low and goal_high")
    return goal_bounds(goal_low, goal_high, torch.as_tensor(goal_high).numel())  # a float, sequence, array or tensor


def uniform_in_box(n: int, low: Tensor, high: Tensor) -> Tensor:
    """``(n, d)`` goals uniform in the box ``[low, high]`` (walls included), from torch's global RNG.

    Examples:
        >>> uniform_in_box(2, torch.zeros(3), torch.tensor([1.0, 1.0, 0.0]))[:, 2].tolist()  # a pinned dimension
        [0.0, 0.0]
    """
    return low + torch.rand(n, low.numel(), device=low.device) * (high - low)


POOL_ORDERS = ("uniform", "cyclic")
"""How a pool goal is picked at reset: uniformly at random, or slot ``n mod pool size`` for the
``n``-th goal handed out (the authors' code: episode ``n`` trains on slot ``n mod 100``)."""


class PoolGoalProposer(GoalProposer):
    """A pool of goals, picked uniformly (or in turn) with Gaussian noise, clipped to the goal box.

    Subclasses fill the pool in :meth:`refresh` with :meth:`set_pool`. Before the first
    refresh the pool is empty and :meth:`propose` returns the task goal (Algorithm 2,
    line 3: ``g_c <- g_d``). Goal ids are pool slots.

    Args:
        goal_dim: goal dimension.

    Keyword Args:
        goal_low: lower bound of the goal space (a float or ``(d,)``); with neither bound,
            goals are not clipped.
        goal_high: upper bound of the goal space.
        noise_std: std of the Gaussian noise added to each picked goal.
        capacity: most goals the pool holds; fixed so a refresh can write in place.
        refresh_every: finished episodes between refreshes (``None``: never).
        order: ``"uniform"`` (each goal a uniform pick) or ``"cyclic"`` (the ``n``-th goal
            handed out is slot ``n mod pool size``, counting on across refreshes; see
            :data:`POOL_ORDERS`).

    Examples:
        >>> import torch
        >>> proposer = PoolGoalProposer(2, goal_low=0.0, goal_high=1.0, noise_std=0.0)
        >>> proposer.set_pool(torch.tensor([[0.5, 2.0]]))
        >>> proposer.propose_with_ids(torch.zeros(2, 2))
        (tensor([[0.5000, 1.0000],
                [0.5000, 1.0000]]), tensor([0, 0]))
    """

    def __init__(
        self,
        goal_dim: int,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        noise_std: float = 0.5,
        capacity: int = 1024,
        refresh_every: int | None = None,
        order: str = "uniform",
    ) -> None:
        super().__init__()
        if order not in POOL_ORDERS:
            raise ValueError(f"order must be one of {POOL_ORDERS}, got {order!r}.")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}.")
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}.")
        if refresh_every is not None and refresh_every <= 0:
            raise ValueError(f"refresh_every must be positive, got {refresh_every}.")
        self.goal_dim = int(goal_dim)
        self.capacity = int(capacity)
        self.refresh_every = refresh_every
        low, high = goal_bounds(goal_low, goal_high, self.goal_dim)
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.register_buffer("_noise_std", torch.tensor(float(noise_std)))
        self.register_buffer("_pool", torch.zeros(self.capacity, self.goal_dim))
        self.register_buffer("pool_size", torch.zeros((), dtype=torch.long))
        self.order = order
        self.register_buffer("goals_handed_out", torch.zeros((), dtype=torch.long))

    @property
    def noise_std(self) -> float:
        """Std of the noise added to picked goals; set in place, so workers see changes."""
        return float(self._noise_std)

    @noise_std.setter
    def noise_std(self, value: float) -> None:
        if value < 0:
            raise ValueError(f"noise_std must be >= 0, got {value}.")
        self._noise_std.fill_(float(value))

    @property
    def pool(self) -> Tensor:
        """The current pool of goals, ``(pool_size, d)`` (a view of the buffer)."""
        return self._pool[: int(self.pool_size)]

    def curriculum_goals(self) -> Tensor:
        return self.pool

    def set_pool(self, goals: Tensor) -> None:
        """Replaces the pool with ``goals`` ``(n, d)`` clipped to the bounds, in place.

        Raises:
            ValueError: wrong shape, no goal, more goals than ``capacity``, or non-finite goals.
        """
        if goals.ndim != 2 or goals.shape[-1] != self.goal_dim:
            raise ValueError(f"pool goals must be (n, {self.goal_dim}), got {tuple(goals.shape)}.")
        if not len(goals):
            raise ValueError("set_pool got no goal: a refresh with no candidates would empty the curriculum.")
        if len(goals) > self.capacity:
            raise ValueError(
                f"{len(goals)} goals exceed the pool capacity {self.capacity}; "
                "build the proposer with a larger capacity."
            )
        if not torch.isfinite(goals).all():
            raise ValueError("pool goals hold non-finite values (NaN or inf).")
        self._pool[: len(goals)].copy_(self.clip(goals.detach()))
        self.pool_size.fill_(len(goals))
        logger.info("%s pool refreshed with %d goals", type(self).__name__, len(goals))

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Pool goals picked uniformly, plus ``N(0, noise_std)`` noise, clipped to the bounds."""
        return self.propose_with_ids(task_goal, achieved_goal)[0]

    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """As :meth:`propose`, with the pool slot of each goal (``-1`` for the task goal)."""
        check_task_goal(task_goal, self.goal_dim)
        size = int(self.pool_size)
        if size == 0:
            no_ids = torch.full((task_goal.shape[0],), NO_GOAL_ID, dtype=torch.long, device=task_goal.device)
            return task_goal.clone(), no_ids
        n = task_goal.shape[0]
        if self.order == "cyclic":
            picks = (self.goals_handed_out + torch.arange(n, device=self._pool.device)) % size
        else:
            picks = torch.randint(size, (n,), device=self._pool.device)
        self.goals_handed_out += n
        goals = self._pool[picks]
        goals = self.clip(goals + self._noise_std * torch.randn_like(goals))
        return goals.to(device=task_goal.device, dtype=task_goal.dtype), picks.to(task_goal.device)

    def clip(self, goals: Tensor) -> Tensor:
        """``goals`` clipped to the goal box (unchanged without bounds)."""
        if self.goal_low is None:
            return goals
        return torch.clamp(goals, min=self.goal_low.to(goals), max=self.goal_high.to(goals))

    def extra_repr(self) -> str:
        return f"goal_dim={self.goal_dim}, noise_std={self.noise_std}, capacity={self.capacity}, order={self.order!r}"

