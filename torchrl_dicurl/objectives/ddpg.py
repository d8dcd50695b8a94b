"""DDPG with HER's action penalty, the learner of the Fetch experiments (paper Supp. E)."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torchrl.objectives import DDPGLoss


class ActionPenaltyDDPGLoss(DDPGLoss):
    """TorchRL's :class:`~torchrl.objectives.DDPGLoss` with the action penalty of HER's DDPG.

    HER (Andrychowicz et al., 2017), HGG and the DiCuRL authors' Fetch code add
    ``action_l2 * mean(pi(s)^2)`` to the actor loss (actions in ``[-1, 1]``, weight 1.0): it
    keeps the deterministic policy off the action bounds, where a sparse-reward critic gives
    it no reason to stay away from. Everything else is ``DDPGLoss``'s; ``action_l2=0`` is
    ``DDPGLoss`` itself.

    The actor's action is read from ``tensor_keys.action`` (``"action"``; ``set_keys(action=...)``
    for another), next to ``DDPGLoss``'s own keys.

    Args:
        actor_network: the deterministic actor, as for ``DDPGLoss``.
        value_network: the Q network, as for ``DDPGLoss``.
        action_l2: weight of the penalty (HER / HGG: 1.0).
        **kwargs: the other ``DDPGLoss`` arguments.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_dicurl.trainers.builders import make_ddpg_networks
        >>> env = make_env("FetchPush")
        >>> actor, qvalue = make_ddpg_networks(env, hidden_dim=16)
        >>> loss = ActionPenaltyDDPGLoss(actor, qvalue, action_l2=1.0)
        >>> updater = SoftUpdate(loss, tau=0.05)  # the target networks' update, as with DDPGLoss
        >>> td = env.rollout(4)
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_action_l2', 'loss_actor', 'loss_value']
        >>> loss.tensor_keys.action, loss.tensor_keys.reward
        ('action', 'reward')
    """

    @dataclass
    class _AcceptedKeys(DDPGLoss._AcceptedKeys):
        """``DDPGLoss``'s keys and the actor's output action.

        Attributes:
            action (NestedKey): where the actor writes its action. Defaults to ``"action"``.
        """

        action: NestedKey = "action"

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys

    def __init__(
        self, actor_network: TensorDictModule, value_network: TensorDictModule, *, action_l2: float = 1.0, **kwargs
    ) -> None:
        if action_l2 < 0:
            raise ValueError(f"action_l2 must be >= 0, got {action_l2}")
        super().__init__(actor_network, value_network, **kwargs)
        self.action_l2 = action_l2

    def action_penalty(self, tensordict: TensorDictBase) -> torch.Tensor:
        """``action_l2 * mean(pi(s)^2)`` of the online actor on the batch's states."""
        td = tensordict.select(*self.actor_in_keys, strict=False).detach()
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            action = self.actor_network(td).get(self.tensor_keys.action)
        return self.action_l2 * action.pow(2).mean()

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        if self.action_l2 > 0:
            # a separate key: the Trainer's optimiser sums every "loss_*" entry
            out.set("loss_action_l2", self.action_penalty(tensordict))
        return out
