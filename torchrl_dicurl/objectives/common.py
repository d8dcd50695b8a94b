"""What this project's loss modules share."""
from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives.common import LossModule


def get_required(loss: LossModule, tensordict: TensorDictBase, name: str) -> Tensor:
    """The entry of ``tensordict`` at the loss's ``tensor_keys.<name>``, or a clear error.

    Raises:
        ValueError: naming the loss, the key and how to change it with ``set_keys``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> loss = AIMLoss(AIMPotential(2))
        >>> get_required(loss, TensorDict({"desired_goal": torch.zeros(3, 2)}, [3]), "goal").shape
        torch.Size([3, 2])
    """
    key = getattr(loss.tensor_keys, name)
    value = tensordict.get(key, None)
    if value is None:
        raise ValueError(
            f"{type(loss).__name__}: key {key!r} ({name}) is missing from the input tensordict "
            f"(keys: {list(tensordict.keys(True, True))}); change it with set_keys({name}=...)."
        )
    return value


def check_batch(loss: LossModule, name: str, value: Tensor) -> Tensor:
    """``value`` if it is a non-empty, finite batch entry; else a clear error naming the loss and key.

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> check_batch(AIMLoss(AIMPotential(2)), "goal", torch.tensor([[float("nan"), 0.0]]))
        Traceback (most recent call last):
            ...
        ValueError: AIMLoss: 'desired_goal' (goal) holds non-finite values (NaN or inf).
    """
    key = getattr(loss.tensor_keys, name)
    if not value.numel():
        raise ValueError(f"{type(loss).__name__}: {key!r} ({name}) is empty: the loss needs a non-empty batch.")
    if value.is_floating_point() and not torch.isfinite(value).all():
        raise ValueError(f"{type(loss).__name__}: {key!r} ({name}) holds non-finite values (NaN or inf).")
    return value


def optimizer_step(loss: LossModule, optimizer: torch.optim.Optimizer, batch: TensorDictBase) -> TensorDictBase:
    """One gradient step on the sum of the ``loss_*`` entries (TorchRL's convention).

    Returns:
        The loss module's output, detached (losses and diagnostics).

    Examples:
        >>> losses = optimizer_step(aim_loss, aim_optimizer, replay_buffer.sample(512))  # doctest: +SKIP
    """
    losses = loss(batch)
    total = sum(value for key, value in losses.items() if key.startswith("loss_"))
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    return losses.detach()


def scalars(losses: TensorDictBase, prefix: str) -> dict[str, float]:
    """The scalar entries of a loss output as ``{prefix/name: float}``, for loggers.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> scalars(TensorDict({"loss_x": torch.tensor(1.0), "v": torch.zeros(3)}, []), "aim")
        {'aim/loss_x': 1.0}
    """
    return {f"{prefix}/{key}": float(value) for key, value in losses.items() if value.numel() == 1}


Q_REDUCTIONS = {
    "min": lambda values: values.min(0).values,
    "mean": lambda values: values.mean(0),
    "first": lambda values: values[0],
}
"""How :func:`agent_q_value` reduces the critics' ``(n_critics, *B, 1)`` values."""


def agent_q_value(
    agent_loss: LossModule,
    state: Tensor,
    goal: Tensor,
    *,
    context: TensorDictBase | None = None,
    observation_key: NestedKey = "observation",
    goal_key: NestedKey = "desired_goal",
    random_action: bool = False,
    reduction: Literal["min", "mean", "first"] = "min",
) -> Tensor:
    """``Q(s, g, pi(s, g))`` of a goal-conditioned agent with its parameters detached.

    Differentiable in ``goal`` and ``state`` (the diffusion loss's Q term, Eq. 11); no agent
    parameter receives a gradient. Works with TorchRL's ``SACLoss`` (an ensemble of
    critics, reduced with ``reduction``) and ``DDPGLoss`` (one critic). The action is the
    actor's deterministic one unless ``random_action``; HGG's value term uses the same.

    Args:
        agent_loss: the agent's ``SACLoss`` or ``DDPGLoss``.
        state: ``(*B, obs_dim)``.
        goal: ``(*B, goal_dim)``.
        context: further inputs the networks read are taken from it.
        observation_key, goal_key: where the networks read state and goal.
        random_action: sample the action instead of the deterministic one.
        reduction: ``"min"`` or ``"mean"`` over the critics, or ``"first"``: the first
            critic alone (the authors' Eq. 11 reads Q1).

    Returns:
        ``(*B, 1)`` values.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> from torchrl_dicurl.trainers.builders import make_ddpg_loss, make_ddpg_networks
        >>> loss, _ = make_ddpg_loss(*make_ddpg_networks(make_env("FetchPush"), hidden_dim=16))
        >>> agent_q_value(loss, torch.zeros(7, 25), torch.zeros(7, 3)).shape
        torch.Size([7, 1])
    """
    action_key = getattr(agent_loss.tensor_keys, "action", "action")  # DDPG has no action key
    critic, critic_params = _critics(agent_loss)
    td = TensorDict(batch_size=state.shape[:-1], device=state.device)
    if context is not None:
        for key in {*agent_loss.actor_network.in_keys, *critic.in_keys} - {action_key}:
            if key in context.keys(True):
                td.set(key, context.get(key))
    td.set(observation_key, state)
    td.set(goal_key, goal)
    td = _act(agent_loss, td, random_action)
    values = []
    for params in critic_params:
        with params.to_module(critic):
            td_q = critic(td.select(*critic.in_keys))
        values.append(td_q.get(agent_loss.tensor_keys.state_action_value))
    return Q_REDUCTIONS[reduction](torch.stack(values))


def agent_action(agent_loss: LossModule, state: Tensor, goal: Tensor, *, random_action: bool = False,
                 observation_key: NestedKey = "observation", goal_key: NestedKey = "desired_goal") -> Tensor:
    """``pi(s, g)``, ``(*B, action_dim)``: the agent's action (deterministic unless
    ``random_action``) with the actor's parameters detached.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> from torchrl_dicurl.trainers.builders import make_ddpg_loss, make_ddpg_networks
        >>> loss, _ = make_ddpg_loss(*make_ddpg_networks(make_env("FetchPush"), hidden_dim=16))
        >>> agent_action(loss, torch.zeros(7, 25), torch.zeros(7, 3)).shape
        torch.Size([7, 4])
    """
    td = TensorDict({observation_key: state, goal_key: goal}, batch_size=state.shape[:-1], device=state.device)
    return _act(agent_loss, td, random_action).get(getattr(agent_loss.tensor_keys, "action", "action"))


def _act(agent_loss: LossModule, td: TensorDictBase, random_action: bool) -> TensorDictBase:
    exploration = ExplorationType.RANDOM if random_action else ExplorationType.DETERMINISTIC
    with set_exploration_type(exploration), agent_loss.actor_network_params.detach().to_module(
        agent_loss.actor_network
    ):
        return agent_loss.actor_network(td)


def _critics(agent_loss: LossModule) -> tuple[TensorDictModuleBase, list[TensorDictBase]]:
    """The agent's Q network and its detached parameter sets, one per critic.

    SAC keeps a stacked ensemble (``qvalue_network`` / ``qvalue_network_params``), DDPG a
    single critic (``value_network`` / ``value_network_params``).
    """
    if hasattr(agent_loss, "qvalue_network_params"):
        return agent_loss.qvalue_network, list(agent_loss.qvalue_network_params.detach().unbind(0))
    if hasattr(agent_loss, "value_network_params"):
        return agent_loss.value_network, [agent_loss.value_network_params.detach()]
    raise TypeError(
        f"needs an actor-critic loss with a Q network (SACLoss or DDPGLoss), got {type(agent_loss).__name__}."
    )
