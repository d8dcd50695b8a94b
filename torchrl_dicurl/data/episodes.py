"""Per-episode feedback for teachers, stitched from collector batches.

:class:`EpisodeFeedbackTracker` reads every collected batch (``[T]`` or ``[n_envs, T]``,
time last), follows each env's episode across batches and returns one
:class:`~torchrl_dicurl.curriculum.EpisodeFeedback` row per episode that finished in the
batch -- what a teacher's ``update`` reads.
"""
from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase, tensorclass
from tensordict.utils import NestedKey
from torch import Tensor


__all__ = ["NO_GOAL_ID", "EpisodeFeedback", "EpisodeFeedbackTracker"]

NO_GOAL_ID = -1
"""The goal id of a goal that no pool slot or arm stands for (the task goal, a uniform draw)."""


@tensorclass
class EpisodeFeedback:
    """One row per finished episode, built from collected batches in the main process.

    Built by :class:`~torchrl_dicurl.data.EpisodeFeedbackTracker`; handed to
    :meth:`GoalProposer.update`. Returns come from the success flags and lengths (the sparse
    ``-1 / 0`` reward with the episode ending at the first success), not from the ``reward``
    key, which holds the AIM reward while DiCuRL trains.

    Attributes:
        goals: ``(n, d)`` the curriculum goal of the episode's *first* step (residual goals
            rewrite ``desired_goal`` later in the episode).
        goal_ids: ``(n,)`` long, the pool slot or arm the goal came from; ``-1`` for none.
        task_goals: ``(n, d)`` the env's own desired goal.
        initial_achieved: ``(n, d)`` the achieved goal at the first step.
        final_achieved: ``(n, d)`` the achieved goal after the last step.
        initial_observations: ``(n, obs_dim)`` the first observation.
        success: ``(n,)`` bool, the curriculum goal reached at any step.
        final_success: ``(n,)`` bool, reached at the last step.
        returns: ``(n,)`` undiscounted sparse return, ``-(steps before the first success)``.
        discounted_returns: ``(n,)`` the same, discounted with the tracker's ``gamma``.
        lengths: ``(n,)`` long, steps in the episode.
        env_ids: ``(n,)`` long, the batch index of the env the episode ran in.
        value_estimates: ``(n,)`` the agent's ``Q(s_0, g, pi(s_0, g))``, for teachers with
            :attr:`GoalProposer.needs_values`; else ``None``.
        observations: ``(n, T, obs_dim)`` every step's observation, zero after the episode's
            ``lengths[i]`` steps (``T`` the longest), for teachers with
            :attr:`GoalProposer.needs_observations`; else ``None``.

    Examples:
        >>> import torch
        >>> fb = EpisodeFeedback.empty(goal_dim=2, obs_dim=4)
        >>> fb.batch_size, fb.goals.shape
        (torch.Size([0]), torch.Size([0, 2]))
    """

    goals: Tensor
    goal_ids: Tensor
    task_goals: Tensor
    initial_achieved: Tensor
    final_achieved: Tensor
    initial_observations: Tensor
    success: Tensor
    final_success: Tensor
    returns: Tensor
    discounted_returns: Tensor
    lengths: Tensor
    env_ids: Tensor
    value_estimates: Tensor | None = None
    observations: Tensor | None = None

    @classmethod
    def empty(cls, goal_dim: int, obs_dim: int) -> EpisodeFeedback:
        """Feedback with no episode in it (shapes only)."""
        def zeros(*shape: int, dtype: torch.dtype = torch.float32) -> Tensor:
            return torch.zeros(0, *shape, dtype=dtype)

        return cls(
            goals=zeros(goal_dim), goal_ids=zeros(dtype=torch.long), task_goals=zeros(goal_dim),
            initial_achieved=zeros(goal_dim), final_achieved=zeros(goal_dim),
            initial_observations=zeros(obs_dim), success=zeros(dtype=torch.bool),
            final_success=zeros(dtype=torch.bool), returns=zeros(), discounted_returns=zeros(),
            lengths=zeros(dtype=torch.long), env_ids=zeros(dtype=torch.long), batch_size=[0],
        )


class EpisodeFeedbackTracker:
    """Turns collected batches into :class:`~torchrl_dicurl.curriculum.EpisodeFeedback` rows.

    An episode's goal, goal id, task goal, initial achieved goal and observation are read at
    its first step; success is the success flag at any step; returns are the sparse
    ``-(steps before the first success)`` and its discounted sum with ``gamma``.

    Args:
        gamma: discount of ``discounted_returns``.

    Keyword Args:
        keep_observations: also return every step's observation (``observations``).
        goal_key, goal_id_key, task_goal_key, achieved_goal_key, observation_key,
        success_key, done_key: where the batch holds each entry (``task_goal`` and the goal
            id may be missing: the goal and ``-1`` are used).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> tracker = EpisodeFeedbackTracker(gamma=0.5)
        >>> def batch(done, success):
        ...     n = len(done)
        ...     return TensorDict({"desired_goal": torch.ones(n, 2), "achieved_goal": torch.zeros(n, 2),
        ...                        "observation": torch.zeros(n, 3), "next": {
        ...                            "achieved_goal": torch.zeros(n, 2), "done": torch.tensor(done)[:, None],
        ...                            "is_success": torch.tensor(success)[:, None]}}, [n])
        >>> len(tracker.extend(batch([False, False], [False, False])))  # the episode goes on
        0
        >>> fb = tracker.extend(batch([False, True], [True, True]))  # success at its 3rd step
        >>> fb.lengths.tolist(), fb.returns.tolist(), fb.discounted_returns.tolist(), fb.success.tolist()
        ([4], [-2.0], [-1.5], [True])
    """

    def __init__(
        self,
        gamma: float = 0.99,
        *,
        keep_observations: bool = False,
        goal_key: NestedKey = "desired_goal",
        goal_id_key: NestedKey = "curriculum_goal_id",
        task_goal_key: NestedKey = "task_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
        observation_key: NestedKey = "observation",
        success_key: NestedKey = ("next", "is_success"),
        done_key: NestedKey = ("next", "done"),
    ) -> None:
        if not 0 <= gamma <= 1:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.gamma = float(gamma)
        self.keep_observations = keep_observations
        self.goal_key, self.goal_id_key, self.task_goal_key = goal_key, goal_id_key, task_goal_key
        self.achieved_goal_key, self.observation_key = achieved_goal_key, observation_key
        self.success_key, self.done_key = success_key, done_key
        self._open: dict[int, dict[str, Any]] = {}  # env index -> the episode so far

    def extend(self, batch: TensorDictBase) -> EpisodeFeedback:
        """Reads a collected batch; returns the episodes that finished in it (maybe none)."""
        if batch.ndim == 1:
            batch = batch.unsqueeze(0)
        columns = self._columns(batch)
        rows = []
        for env in range(batch.batch_size[0]):
            rows += self._extend_env(env, {k: v[env] for k, v in columns.items()})
        if not rows:
            return EpisodeFeedback.empty(columns["goal"].shape[-1], columns["observation"].shape[-1])
        return self._feedback(rows)

    def _columns(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        goal = _get(batch, self.goal_key).detach().cpu()
        goal_id = batch.get(self.goal_id_key, None)
        task_goal = batch.get(self.task_goal_key, None)
        return {
            "goal": goal,
            "goal_id": (torch.full(goal.shape[:-1], NO_GOAL_ID) if goal_id is None else goal_id.reshape(goal.shape[:-1])).cpu(),
            "task_goal": (goal if task_goal is None else task_goal.detach()).cpu(),
            "achieved": _get(batch, self.achieved_goal_key).detach().cpu(),
            "next_achieved": _get(batch, ("next", self.achieved_goal_key)).detach().cpu(),
            "observation": _get(batch, self.observation_key).detach().cpu(),
            "success": _get(batch, self.success_key).reshape(goal.shape[:-1]).bool().cpu(),
            "done": _get(batch, self.done_key).reshape(goal.shape[:-1]).bool().cpu(),
        }

    def _extend_env(self, env: int, column: dict[str, torch.Tensor]) -> list[dict[str, Any]]:
        finished, start = [], 0
        for end in (column["done"].nonzero().flatten() + 1).tolist() + [len(column["done"])]:
            if end == start:
                continue
            episode = self._open.pop(env, None) or _first_step(env, column, start)
            _add_steps(episode, column, start, end)
            if self.keep_observations:
                episode.setdefault("observations", []).append(column["observation"][start:end])
            if column["done"][end - 1]:
                finished.append(episode)
            else:
                self._open[env] = episode
            start = end
        return finished

    def _feedback(self, rows: list[dict[str, Any]]) -> EpisodeFeedback:
        lengths = torch.tensor([row["length"] for row in rows])
        before_success = torch.tensor([row["first_success"] if row["first_success"] is not None else row["length"]
                                       for row in rows], dtype=torch.float32)
        discounted = -(1 - self.gamma ** before_success) / (1 - self.gamma) if self.gamma < 1 else -before_success

        def stack(name: str) -> torch.Tensor:
            return torch.stack([row[name] for row in rows])

        return EpisodeFeedback(
            goals=stack("goal"), goal_ids=stack("goal_id").long(), task_goals=stack("task_goal"),
            initial_achieved=stack("achieved"), final_achieved=stack("final_achieved"),
            initial_observations=stack("observation"),
            success=torch.tensor([row["first_success"] is not None for row in rows]),
            final_success=torch.tensor([row["final_success"] for row in rows]),
            returns=-before_success, discounted_returns=discounted, lengths=lengths,
            env_ids=torch.tensor([row["env"] for row in rows]), batch_size=[len(rows)],
            observations=self._observations(rows),
        )

    def _observations(self, rows: list[dict[str, Any]]) -> torch.Tensor | None:
        if not self.keep_observations:
            return None
        return torch.nn.utils.rnn.pad_sequence([torch.cat(row["observations"]) for row in rows], batch_first=True)

    def drop_open_episodes(self) -> None:
        """Forgets the episodes still running (a resumed run's collector starts new ones)."""
        self._open.clear()

    def state_dict(self) -> dict[str, Any]:
        return {"open": {env: dict(episode) for env, episode in self._open.items()}}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._open = {int(env): dict(episode) for env, episode in state_dict["open"].items()}


def _first_step(env: int, column: dict[str, torch.Tensor], t: int) -> dict[str, Any]:
    """An episode starting at step ``t``: what teachers read at its first step."""
    return {
        "env": env, "goal": column["goal"][t], "goal_id": column["goal_id"][t], "task_goal": column["task_goal"][t],
        "achieved": column["achieved"][t], "observation": column["observation"][t],
        "length": 0, "first_success": None, "final_success": False, "final_achieved": column["achieved"][t],
    }


def _add_steps(episode: dict[str, Any], column: dict[str, torch.Tensor], start: int, end: int) -> None:
    success = column["success"][start:end]
    if episode["first_success"] is None and success.any():
        episode["first_success"] = episode["length"] + int(success.nonzero()[0])
    episode["length"] += end - start
    episode["final_success"] = bool(success[-1])
    episode["final_achieved"] = column["next_achieved"][end - 1]


def _get(batch: TensorDictBase, key: NestedKey) -> torch.Tensor:
    value = batch.get(key, None)
    if value is None:
        raise KeyError(f"EpisodeFeedbackTracker needs {key!r} in the collected batch")
    return value
