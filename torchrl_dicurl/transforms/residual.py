"""``ResidualGoalTransform``: keep exploring after the curriculum goal is reached.

The DiCuRL authors' maze code (inherited from OUTPACE, not described in the paper) does not
end a training episode when its curriculum goal is reached. The agent gets a new goal near
where it stands, a *residual* goal ``centre + U(-noise, noise)``, redrawn whenever it is
reached and every ``every`` steps, until the episode's time limit. Episodes then always run
to the horizon and carry the agent beyond the curriculum frontier, so the trajectories the
diffusion model learns from, and selects its goals from, reach past it too.
"""
from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.data import Bounded, Categorical, Composite

from torchrl_dicurl.modules.diffusion import goal_bounds
from torchrl_dicurl.transforms._keyed import KeyedTransform
from torchrl_dicurl.transforms.curriculum import add_state_specs

logger = logging.getLogger(__name__)

__all__ = ["ResidualGoalTransform"]

CentreFn = Callable[[TensorDictBase], Tensor]
ChooseFn = Callable[[Tensor], Tensor]


class ResidualGoalTransform(KeyedTransform):
    """Replaces a reached goal with a new one nearby, for the rest of the episode.

    Append it **after** a :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform` built
    with ``terminate_on_success=False`` (the episode must go on once the goal is reached).
    At each step it reads the success flag the curriculum transform computed for the goal
    the agent pursued, and writes the goal for the *next* step into ``next``:

    * once the goal is reached, the episode is in residual mode (``residual_goal`` True);
    * in residual mode a new goal ``centre_fn(next) + U(-noise, noise)``, clipped to
      ``[goal_low, goal_high]``, replaces the goal when it is reached or when it is
      ``every`` steps old (``goal_age``); with a ``choose_fn``, ``candidates`` such goals are
      drawn and ``choose_fn`` picks one (OUTPACE's residual walk).

    Both flags are observations (and state, so batched envs pass them to their workers);
    a reset clears them. The transition that reaches a goal keeps that goal at its root, so
    its reward and success are the ones of the goal pursued; replay buffers must read the
    root goal for the next state as well (the library's HER buffer does).

    Args:
        goal_low: lower bound of the goal space (float or ``(d,)``).
        goal_high: upper bound of the goal space.

    Keyword Args:
        noise: half-width of the uniform offset. Defaults to 2.5 (the authors' mazes).
        every: steps after which an unreached residual goal is replaced. Defaults to 10.
        centre_fn: ``next tensordict -> (*B, d)`` centre of new goals; defaults to the
            achieved goal. DiCuRL passes its diffusion model's goal for the current state.
        choose_fn: ``(*B, candidates, d) -> (*B, d)``, one goal among each env's candidates;
            ``None`` (default): the one draw.
        candidates: draws ``choose_fn`` chooses from. Defaults to 10 (OUTPACE).
        desired_goal_key, achieved_goal_key, success_key: keys read and written
            (:meth:`set_keys` also changes ``residual`` and ``goal_age``).

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> from torchrl_dicurl.curriculum import GoalProposer
        >>> from torchrl_dicurl.envs import make_env
        >>> from torchrl_dicurl.transforms import CurriculumGoalTransform
        >>> class StartGoal(GoalProposer):  # a curriculum goal at the maze start
        ...     def propose(self, task_goal, achieved_goal=None):
        ...         return torch.zeros_like(task_goal)
        >>> env = make_env("PointUMaze", seed=0, terminate_on_success=False)
        >>> env = env.append_transform(CurriculumGoalTransform(StartGoal(), terminate_on_success=False))
        >>> env = env.append_transform(ResidualGoalTransform(-2.0, 10.0))
        >>> check_env_specs(env)
        >>> td = env.step(env.reset().set("action", torch.zeros(2)))  # the start goal is reached
        >>> bool(td["next", "terminated"]), bool(td["next", "residual_goal"])
        (False, True)
        >>> bool((td["next", "desired_goal"] - td["next", "achieved_goal"]).abs().max() <= 2.5)
        True
    """

    @dataclass
    class _AcceptedKeys:
        """Keys read and written by the transform.

        Attributes:
            desired_goal: the goal the policy reads.
            achieved_goal: the goal-space image of the state.
            success: whether the goal pursued was reached (written by the curriculum transform).
            residual: whether the episode's curriculum goal has been reached.
            goal_age: steps since the current residual goal was drawn.
        """

        desired_goal: NestedKey = "desired_goal"
        achieved_goal: NestedKey = "achieved_goal"
        success: NestedKey = "is_success"
        residual: NestedKey = "residual_goal"
        goal_age: NestedKey = "goal_age"

    def __init__(
        self,
        goal_low: float | Tensor,
        goal_high: float | Tensor,
        *,
        noise: float = 2.5,
        every: int = 10,
        centre_fn: CentreFn | None = None,
        choose_fn: ChooseFn | None = None,
        candidates: int = 10,
        desired_goal_key: NestedKey = "desired_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
        success_key: NestedKey = "is_success",
    ) -> None:
        super().__init__()
        if noise < 0:
            raise ValueError(f"noise must be >= 0, got {noise}.")
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}.")
        if candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {candidates}.")
        goal_dim = max(torch.as_tensor(goal_low).numel(), torch.as_tensor(goal_high).numel())
        low, high = goal_bounds(goal_low, goal_high, goal_dim)
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.noise = float(noise)
        self.every = int(every)
        self.centre_fn = centre_fn
        self.choose_fn = choose_fn
        self.candidates = int(candidates)
        self.set_keys(desired_goal=desired_goal_key, achieved_goal=achieved_goal_key, success=success_key)

    def _keys_changed(self) -> None:
        keys = self._keys
        self.in_keys = [keys.achieved_goal, keys.desired_goal, keys.success, keys.residual, keys.goal_age]
        self.out_keys = [keys.desired_goal, keys.residual, keys.goal_age]

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        shape = (*tensordict_reset.batch_size, 1)
        device = tensordict_reset.device
        tensordict_reset.set(self._keys.residual, torch.zeros(shape, dtype=torch.bool, device=device))
        tensordict_reset.set(self._keys.goal_age, torch.zeros(shape, dtype=torch.long, device=device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        keys = self._keys
        shape = (*next_tensordict.batch_size, 1)
        reached = next_tensordict.get(keys.success).reshape(shape).bool()
        residual = tensordict.get(keys.residual).reshape(shape)
        # the age counts only residual goals: a curriculum goal is pursued until the time limit
        age = torch.where(residual, tensordict.get(keys.goal_age).reshape(shape) + 1, 0)
        redraw = reached | (residual & (age >= self.every))
        if redraw.any():
            goal = next_tensordict.get(keys.desired_goal)
            fresh = self._draw(next_tensordict).to(goal)
            next_tensordict.set(keys.desired_goal, torch.where(redraw, fresh, goal))
        next_tensordict.set(keys.residual, residual | reached)
        next_tensordict.set(keys.goal_age, torch.where(redraw, torch.zeros_like(age), age))
        return next_tensordict

    def _draw(self, next_tensordict: TensorDictBase) -> Tensor:
        """New goals around the centre, one per env, inside the goal box."""
        if self.centre_fn is None:
            centre = next_tensordict.get(self._keys.achieved_goal)
        else:
            centre = self.centre_fn(next_tensordict)
        if self.choose_fn is not None:
            centre = centre.unsqueeze(-2).expand(*centre.shape[:-1], self.candidates, centre.shape[-1])
        offset = (2 * torch.rand_like(centre) - 1) * self.noise
        low, high = self.goal_low.to(centre), self.goal_high.to(centre)
        goals = torch.clamp(centre + offset, min=low, max=high)
        return goals if self.choose_fn is None else self.choose_fn(goals)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """Adds the ``residual_goal`` flag and the ``goal_age`` counter."""
        for key, spec in self._flag_specs(observation_spec).items():
            observation_spec[key] = spec
        return observation_spec

    def transform_input_spec(self, input_spec: Composite) -> Composite:
        """Registers both as state, so batched envs pass them to each step."""
        return add_state_specs(input_spec, self._flag_specs(self.parent.full_observation_spec))

    def _flag_specs(self, observation_spec: Composite) -> dict[NestedKey, Categorical | Bounded]:
        shape, device = (*observation_spec.shape, 1), observation_spec.device
        return {
            self._keys.residual: Categorical(2, shape=shape, dtype=torch.bool, device=device),
            self._keys.goal_age: Bounded(0, self.every, shape=shape, dtype=torch.long, device=device),
        }

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Not available: the transform needs its env (the step before and after)."""
        raise NotImplementedError(f"{type(self).__name__} only works inside an env (TransformedEnv).")

    def extra_repr(self) -> str:
        return (f"noise={self.noise}, every={self.every}, centre_fn={self.centre_fn is not None}, "
                f"choose_fn={self.choose_fn is not None}")
