"""The goal-conditioned replay buffer: TorchRL's HER buffer with what DiCuRL's agent needs.

:class:`GoalReplayBuffer` is TorchRL's :class:`~torchrl.data.HERReplayBuffer` with three
additions, each a keyword argument: the AIM reward written once after relabelling
(Sec. 3.3), termination re-derived for the relabelled goal, and the pursued goal carried
into ``next`` (residual goals). :func:`make_her_replay_buffer` builds it with the library's
defaults; :func:`sample_stored` reads transitions as they were stored (the diffusion loss,
Eq. 10, must see visited states and goals, not relabelled ones).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import HERReplayBuffer, LazyTensorStorage, ReplayBuffer

from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform
from torchrl_dicurl.transforms.curriculum import goal_reached

__all__ = ["GoalReplayBuffer", "make_her_replay_buffer", "sample_stored", "stored_reward"]


class GoalReplayBuffer(HERReplayBuffer):
    """TorchRL's HER buffer, with the AIM reward, success termination and the pursued goal.

    Everything TorchRL's :class:`~torchrl.data.HERReplayBuffer` does (relabel a fraction
    ``her_ratio`` of each sampled batch with achieved goals of the same episode and recompute
    the reward with ``reward_fn``), plus:

    * ``aim_reward``: every sampled transition, relabelled or not, gets the *current* AIM
      reward, computed once after relabelling (TorchRL applies buffer transforms *before*
      relabelling, so an appended transform would miss the relabelled goals);
    * ``success_distance``: every sampled transition gets ``terminated = ||ag' - g|| <= d``
      for its (relabelled) goal and ``done = terminated | truncated``, so the critic stops
      bootstrapping where a relabelled goal is reached (the authors'
      ``consider_done_true_in_critic``); ``None`` keeps the stored flags (Fetch);
    * ``("next", goal)`` is set to the transition's root goal: the two differ where a
      :class:`~torchrl_dicurl.transforms.ResidualGoalTransform` handed out the next goal,
      and the critic's target must value the next state for the goal pursued.

    It also works once its storage is full: TorchRL 0.14.1 keys its episode-end cache on
    ``(len, last write cursor, is_full)`` and the tensor cursor makes that key's ``!=``
    raise; here the cursor is compared as a tuple.

    Args:
        reward_fn: ``td -> reward`` of a relabelled transition (e.g. the sparse reward).

    Keyword Args:
        success_distance: re-derive termination at this success radius (see above).
        aim_reward: an :class:`~torchrl_dicurl.transforms.AIMRewardTransform` writing the
            AIM reward of every sampled transition.
        **kwargs: :class:`~torchrl.data.HERReplayBuffer`'s (``her_ratio``, ``strategy``,
            ``storage``, keys, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage
        >>> rb = GoalReplayBuffer(lambda td: td["next", "reward"], storage=LazyTensorStorage(10),
        ...                       achieved_goal_key=("next", "achieved_goal"), success_distance=0.5)
        >>> done = torch.tensor([[False], [True]])
        >>> _ = rb.extend(TensorDict({
        ...     "desired_goal": torch.zeros(2, 2), "observation": torch.zeros(2, 2),
        ...     "next": {"achieved_goal": torch.tensor([[3.0, 0.0], [0.1, 0.0]]), "reward": torch.zeros(2, 1),
        ...              "done": done, "terminated": done, "truncated": torch.zeros(2, 1, dtype=torch.bool)},
        ... }, [2]))
        >>> sample = rb.sample(4)
        >>> bool((sample["next", "terminated"].squeeze(-1)
        ...       == ((sample["next", "achieved_goal"] - sample["desired_goal"]).norm(dim=-1) <= 0.5)).all())
        True
    """

    def __init__(
        self,
        reward_fn: Callable[[TensorDictBase], torch.Tensor],
        *args: Any,
        success_distance: float | None = None,
        aim_reward: AIMRewardTransform | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(reward_fn, *args, **kwargs)
        if success_distance is not None and success_distance < 0:
            raise ValueError(f"success_distance must be >= 0, got {success_distance}")
        self.success_distance = success_distance
        self.aim_reward = aim_reward

    def end_newest_episode(self) -> bool:
        """Marks the newest stored transition as the end of its episode (``truncated``, ``done``).

        For a resumed run: its collector starts a new episode, and without the mark HER
        would take the episode cut by the checkpoint and the next one for one episode.
        Stored by one env (the newest transition is that env's last).

        Returns:
            whether a transition was marked (``False``: empty, or it already ended an episode).
        """
        if not self.write_count:
            return False
        newest = (self.write_count - 1) % len(self.storage) if len(self.storage) else 0
        transition = self.storage.get(newest)
        if bool(transition.get(("next", "done")).any()):
            return False
        for key in (("next", "truncated"), ("next", "done")):
            if transition.get(key, None) is not None:
                transition.set(key, torch.ones_like(transition.get(key)))
        self.storage.set(newest, transition, set_cursor=False)
        return True

    def _sample(self, batch_size: int) -> tuple[Any, dict]:
        data, info = super()._sample(batch_size)
        with data.unlock_():
            if self.aim_reward is not None:
                self.aim_reward(data)
            next_goal_key = self._next_key(self.goal_key)
            if data.get(next_goal_key, None) is not None:
                data.set(next_goal_key, data.get(self.goal_key).clone())
            if self.success_distance is not None:
                _terminate_on_success(data, self.achieved_goal_key, self.goal_key, self.success_distance)
        return data, info

    def _storage_cache_key(self, storage) -> tuple:
        length, cursor, full = super()._storage_cache_key(storage)
        if torch.is_tensor(cursor):
            cursor = tuple(cursor.reshape(-1).tolist())
        return length, cursor, full


def _terminate_on_success(data: TensorDictBase, achieved_key: NestedKey, goal_key: NestedKey, distance: float) -> None:
    terminated = data.get(("next", "terminated"))
    success = goal_reached(data.get(achieved_key), data.get(goal_key), distance).reshape(terminated.shape)
    truncated = data.get(("next", "truncated"), None)
    data.set(("next", "terminated"), success)
    data.set(("next", "done"), success if truncated is None else success | truncated)


def make_her_replay_buffer(
    reward: Callable[[TensorDictBase], torch.Tensor] | AIMRewardTransform,
    *,
    capacity: int = 1_000_000,
    her_ratio: float = 0.8,
    success_distance: float | None = None,
    strategy: str = "future",
    device: torch.device | str = "cpu",
) -> GoalReplayBuffer:
    """A :class:`GoalReplayBuffer` on a lazy tensor storage (by default HER's "future" strategy).

    Given an :class:`~torchrl_dicurl.transforms.AIMRewardTransform`, every sampled
    transition gets the current AIM reward, computed once after relabelling.

    Args:
        reward: reward of a relabelled transition (e.g. the sparse reward), or an
            ``AIMRewardTransform`` that gives every sampled transition the current AIM reward.

    Keyword Args:
        capacity: number of transitions kept.
        her_ratio: fraction of each batch relabelled with a future achieved goal.
        success_distance: for envs that end episodes on success (the mazes), see
            :class:`GoalReplayBuffer`; ``None`` keeps the stored flags (Fetch).
        strategy: where relabelled goals come from: ``"future"`` (later in the episode, as
            HER), ``"episode"`` (anywhere in it), ``"final"`` or ``"random"``.
        device: where the storage lives (``"cuda"``: sampling and relabelling stay on the GPU).

    Returns:
        The replay buffer.

    Examples:
        >>> rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=100)
        >>> rb.her_ratio
        0.8
    """
    if capacity <= 0:
        raise ValueError(f"capacity must be positive, got {capacity}")
    is_aim = isinstance(reward, AIMRewardTransform)
    return GoalReplayBuffer(
        stored_reward if is_aim else reward,  # the AIM reward is written after relabelling
        her_ratio=her_ratio,
        strategy=strategy,
        # the goals reached *after* each step (the next achieved goals, as in the HER paper):
        # TorchRL's default, the achieved goal before it, never offers the last one reached
        achieved_goal_key=("next", "achieved_goal"),
        # no default batch size: the agent, the AIM and the curriculum each sample their own
        storage=LazyTensorStorage(capacity, device=device),
        success_distance=success_distance,
        aim_reward=reward if is_aim else None,
    )


def stored_reward(data: TensorDictBase) -> torch.Tensor:
    """A HER ``reward_fn`` that keeps the stored reward (for buffers whose users read none).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> stored_reward(TensorDict({"next": {"reward": torch.ones(2, 1)}}, [2])).shape
        torch.Size([2, 1])
    """
    return data.get(("next", "reward"))


def sample_stored(replay_buffer: ReplayBuffer, batch_size: int) -> TensorDictBase:
    """Uniform transitions straight from storage: no HER relabelling, no reward transform.

    The diffusion loss (Eq. 10) models the states and goals the agent actually visited,
    so it must see stored achieved goals, not relabelled ones.

    Examples:
        >>> batch = sample_stored(replay_buffer, 700)  # doctest: +SKIP
    """
    storage = replay_buffer.storage
    if not len(storage):
        raise RuntimeError("sample_stored: the replay buffer is empty")
    index = torch.randint(len(storage), (batch_size,))
    return storage[index]
