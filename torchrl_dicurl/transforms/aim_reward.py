"""Replay-buffer transform that relabels rewards with the current AIM potential."""
from __future__ import annotations

import logging
from collections.abc import Sequence

import torch
from torch import Tensor
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.envs.transforms import Transform

from torchrl_dicurl.objectives.aim import AIMLoss

logger = logging.getLogger(__name__)

__all__ = ["AIMRewardTransform"]


class AIMRewardTransform(Transform):
    """Writes the AIM reward ``(f(ag', g) - mu) / (2 sigma)`` into each sampled batch.

    The AIM potential keeps changing while the agent learns (:class:`AIMLoss`, Eq. 4), so
    the reward stored at collection time goes stale. Appended to a replay buffer, this
    transform recomputes the reward from the **current** potential and the last ``mu``,
    ``sigma`` of the shared ``aim_loss`` every time a batch is sampled (TorchRL's
    :class:`~torchrl.data.ReplayBuffer` calls the transform's :meth:`forward` on sampled
    data). The storage itself is left untouched. It runs without grad.

    Append it *after* any transform or sampler that relabels the desired goal (e.g. HER),
    so the reward matches the goal the batch ends up with.

    It is a replay-buffer transform only; inside an environment the key layout differs and
    :meth:`_call` raises.

    Args:
        aim_loss (AIMLoss): the loss whose potential and reward statistics are read; the
            same object the trainer steps.

    Keyword Args:
        in_keys (sequence of NestedKey, optional): the achieved goal after the transition and
            the desired goal. Defaults to ``(("next", "achieved_goal"), "desired_goal")``.
        out_keys (sequence of NestedKey, optional): the reward key. Defaults to
            ``(("next", "reward"),)``. An existing reward keeps its shape and dtype; otherwise
            the reward is written with shape ``(*B, 1)``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, ReplayBuffer
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> aim_loss = AIMLoss(AIMPotential(goal_dim=2))
        >>> rb = ReplayBuffer(storage=LazyTensorStorage(100), batch_size=8)
        >>> rb.append_transform(AIMRewardTransform(aim_loss))  # doctest: +ELLIPSIS
        ReplayBuffer(...)
        >>> rb.extend(TensorDict({
        ...     "achieved_goal": torch.randn(20, 2),
        ...     "desired_goal": torch.randn(20, 2),
        ...     "next": {"achieved_goal": torch.randn(20, 2), "reward": torch.zeros(20, 1)},
        ... }, [20]))  # doctest: +ELLIPSIS
        tensor(...)
        >>> batch = rb.sample()
        >>> batch["next", "reward"].shape
        torch.Size([8, 1])
    """

    def __init__(
        self,
        aim_loss: AIMLoss,
        *,
        in_keys: Sequence[NestedKey] = (("next", "achieved_goal"), "desired_goal"),
        out_keys: Sequence[NestedKey] = (("next", "reward"),),
    ) -> None:
        if len(in_keys) != 2 or len(out_keys) != 1:
            raise ValueError(
                "AIMRewardTransform needs in_keys=(achieved_goal, desired_goal) and "
                f"out_keys=(reward,), got {in_keys=} and {out_keys=}."
            )
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))
        # A reference, not a submodule: ReplayBuffer.append_transform calls .eval() on its
        # transforms, which would switch the shared AIMLoss out of training mode and freeze
        # its reward statistics (mu, sigma) for good.
        self.__dict__["aim_loss"] = aim_loss

    def reward_fn(self, tensordict: TensorDictBase) -> Tensor:
        """The current AIM reward of a batch, ``(*B, 1)``, without writing it.

        Usable as :class:`~torchrl.data.HERReplayBuffer`'s ``reward_fn``: TorchRL applies
        buffer transforms *before* HER relabels, so relabelled goals need this too.
        """
        achieved_key, goal_key = self.in_keys
        achieved, goal = tensordict.get(achieved_key, None), tensordict.get(goal_key, None)
        for key, value in ((achieved_key, achieved), (goal_key, goal)):
            if value is None:
                raise KeyError(f"AIMRewardTransform: key {key!r} not found in the batch.")
        with torch.no_grad():
            return self.aim_loss.reward(achieved, goal)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Overwrites the reward of a sampled batch with the current AIM reward."""
        (reward_key,) = self.out_keys
        reward = self.reward_fn(tensordict)
        previous = tensordict.get(reward_key, None)
        if previous is not None:
            reward = reward.reshape(previous.shape).to(previous.dtype)
        tensordict.set(reward_key, reward)
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "AIMRewardTransform relabels replay-buffer samples; append it to a ReplayBuffer "
            "(rb.append_transform), not to an environment."
        )
