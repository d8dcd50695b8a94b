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
from torchrl.data import HERReplayBuffer, LazyTensorStorage, PrioritizedSampler, ReplayBuffer

from torchrl_dicurl.data.energy import trajectory_energy
from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform
from torchrl_dicurl.transforms.curriculum import goal_reached

__all__ = ["GoalReplayBuffer", "make_her_replay_buffer", "sample_stored", "stored_reward"]

REPLAY_PRIORITIES = ("uniform", "energy")
"""``make_her_replay_buffer(priority=)``: uniform transitions, or episodes by their energy."""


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
    * ``episode_priority``: episodes are replayed in proportion to a score of their
      achieved goals (e.g. :func:`~torchrl_dicurl.data.trajectory_energy`, HGG's energy
      prioritisation on Fetch), steps uniformly within one. Each transition's priority in the
      buffer's :class:`~torchrl.data.PrioritizedSampler` is its episode's score over the
      episode's length, set when the episode ends; until then it is 0 and the transition
      is (nearly) never drawn, as in HGG, which stores whole episodes. Stored by one env;
      with a CUDA storage the priorities stay on the CPU (the sampler's ``device="cpu"``).

    It also works once its storage is full: TorchRL 0.14.1 keys its episode-end cache on
    ``(len, last write cursor, is_full)`` and the tensor cursor makes that key's ``!=``
    raise; here the cursor is compared as a tuple.

    Args:
        reward_fn: ``td -> reward`` of a relabelled transition (e.g. the sparse reward).

    Keyword Args:
        success_distance: re-derive termination at this success radius (see above).
        aim_reward: an :class:`~torchrl_dicurl.transforms.AIMRewardTransform` writing the
            AIM reward of every sampled transition.
        episode_priority: ``(T + 1, goal_dim) achieved goals -> score >= 0`` of a finished
            episode (see above); needs a :class:`~torchrl.data.PrioritizedSampler` on the CPU
            with ``alpha=1`` (what :func:`make_her_replay_buffer` builds for
            ``priority="energy"``) and ``achieved_goal_key=("next", ...)``.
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
        episode_priority: Callable[[torch.Tensor], torch.Tensor] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(reward_fn, *args, **kwargs)
        if success_distance is not None and success_distance < 0:
            raise ValueError(f"success_distance must be >= 0, got {success_distance}")
        if episode_priority is not None:
            _check_episode_priority_setup(self)
        self.success_distance = success_distance
        self.aim_reward = aim_reward
        self.episode_priority = episode_priority

    def extend(self, data: TensorDictBase, *args: Any, **kwargs: Any) -> torch.Tensor:
        """Stores transitions (TorchRL's ``extend``); with ``episode_priority``, also sets their
        priorities: 0 for now, and each episode that ends in ``data`` gets its score."""
        index = super().extend(data, *args, **kwargs)
        if self.episode_priority is not None:
            index = torch.as_tensor(index).reshape(-1)
            self.sampler.update_priority(index, torch.zeros(len(index)))
            ends = data.get(self.end_key).reshape(-1).cpu()
            for end in index[ends].tolist():
                self._prioritise_episode(end)
        return index

    def add(self, data: TensorDictBase) -> int:
        """Stores one transition; with ``episode_priority``, as a batch of one (see :meth:`extend`)."""
        if self.episode_priority is None:
            return super().add(data)
        return int(self.extend(data.unsqueeze(0))[0])

    def _prioritise_episode(self, end: int) -> None:
        """Gives the steps of the episode that ends at storage index ``end`` its score over its
        length. The episode's start comes from the stored done flags (HER's episode ends), so
        an episode stored over several batches, or over a checkpoint and a resume, is one."""
        start, stop = self._get_episode_range(torch.tensor([end]), self._get_episode_ends(self.storage))
        steps = torch.arange(int(start), int(stop) + 1)
        episode = self.storage.get(steps)
        positions = torch.cat([episode.get(self._root_achieved_key)[:1], episode.get(self.achieved_goal_key)])
        score = torch.as_tensor(self.episode_priority(positions.float().cpu()), dtype=torch.float32)
        if score.numel() != 1 or not bool(torch.isfinite(score)) or score < 0:
            raise ValueError(f"episode_priority must give one finite score >= 0 per episode, got {score}")
        self.sampler.update_priority(steps, (score / len(steps)).expand(len(steps)))

    @property
    def _root_achieved_key(self) -> NestedKey:
        """The achieved goal before a step (the episode's start is the positions' first entry)."""
        return self.achieved_goal_key[1:]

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
        self._last_cache_key = (-1, None, False)  # HER's episode ends: one more now
        if self.episode_priority is not None:  # the cut episode is whole now: score it
            self._prioritise_episode(newest)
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


def _check_episode_priority_setup(buffer: GoalReplayBuffer) -> None:
    """Episode priorities need a CPU :class:`PrioritizedSampler` and the achieved goal after each step."""
    sampler = buffer.sampler
    if not isinstance(sampler, PrioritizedSampler):
        raise ValueError(f"episode_priority needs a PrioritizedSampler, got {type(sampler).__name__}")
    storage_device = getattr(buffer.storage, "device", None)
    on_cuda = storage_device not in (None, "auto") and torch.device(storage_device).type != "cpu"
    if on_cuda and getattr(sampler, "_device", None) != torch.device("cpu"):
        # without a device the sampler rebuilds its trees, empty, for a CUDA storage at the first sample
        raise ValueError("episode_priority with a CUDA storage needs PrioritizedSampler(..., device='cpu'): "
                         "its priorities are set on the CPU as episodes end")
    key = buffer.achieved_goal_key
    if not (isinstance(key, tuple) and key[0] == "next"):
        raise ValueError(f"episode_priority needs achieved_goal_key=('next', ...), the goal reached after each "
                         f"step, got {key!r}")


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
    priority: str = "uniform",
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
        priority: which transitions a batch draws: ``"uniform"``, or ``"energy"``: episodes in
            proportion to the energy their object gained (:func:`trajectory_energy`, HGG's
            default replay on Fetch; the achieved goal must be the object's 3-D position).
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
    if priority not in REPLAY_PRIORITIES:
        raise ValueError(f"priority must be one of {REPLAY_PRIORITIES}, got {priority!r}")
    energy = priority == "energy"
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
        # alpha 1: drawn in proportion to the priority, as HGG does; beta 0: no importance weights
        sampler=PrioritizedSampler(capacity, alpha=1.0, beta=0.0, device="cpu") if energy else None,
        success_distance=success_distance,
        aim_reward=reward if is_aim else None,
        episode_priority=trajectory_energy if energy else None,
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


def sample_stored(
    replay_buffer: ReplayBuffer, batch_size: int, *, terminate_on_success: bool = False
) -> TensorDictBase:
    """Uniform transitions straight from storage: no HER relabelling, no reward transform.

    The diffusion loss (Eq. 10) models the states and goals the agent actually visited,
    so it must see stored achieved goals, not relabelled ones.

    Args:
        replay_buffer: the agent's buffer.
        batch_size: transitions to draw.
        terminate_on_success: where the buffer re-derives termination on success
            (``GoalReplayBuffer(success_distance=...)``), do so here too. Episodes that go on past
            their goal (residual goals) store ``terminated=False`` throughout, so a TD learner on
            the stored transitions needs the task's rule, as the agent's own samples get it.

    Examples:
        >>> batch = sample_stored(replay_buffer, 700)  # doctest: +SKIP
    """
    storage = replay_buffer.storage
    if not len(storage):
        raise RuntimeError("sample_stored: the replay buffer is empty")
    index = torch.randint(len(storage), (batch_size,))
    batch = storage[index]
    distance = getattr(replay_buffer, "success_distance", None)
    if terminate_on_success and distance is not None:
        _terminate_on_success(batch, replay_buffer.achieved_goal_key, replay_buffer.goal_key, distance)
    return batch
