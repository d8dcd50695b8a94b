"""Small builders for the TorchRL parts of a DiCuRL run: one function per part.

They follow the layout of TorchRL's own SAC example (``make_*`` helpers that each build one
thing) so the training script reads as a list of parts.
"""
from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import HERReplayBuffer, LazyTensorStorage
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate
from torchrl.record.loggers import Logger, generate_exp_name, get_logger

from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform

OBSERVATION_KEY = "observation"
GOAL_KEY = "desired_goal"


def make_sac_networks(
    env: EnvBase,
    *,
    hidden_dim: int = 512,
    num_layers: int = 3,
    device: torch.device | str = "cpu",
) -> tuple[ProbabilisticActor, ValueOperator]:
    """Goal-conditioned SAC actor and Q network reading ``observation`` and ``desired_goal``.

    TorchRL's :class:`~torchrl.modules.MLP` concatenates several inputs, so the goal needs
    no concatenation transform and :class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`
    can feed generated goals straight into both networks.

    Args:
        env: the (transformed) training env, read for its action spec.
        hidden_dim: width of each hidden layer (authors: 512).
        num_layers: number of hidden layers (authors: 3).
        device: where the networks live.

    Returns:
        ``(actor, qvalue)``.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> env = make_env("PointUMaze")
        >>> actor, qvalue = make_sac_networks(env, hidden_dim=32, num_layers=2)
        >>> td = actor(env.reset())
        >>> td["action"].shape
        torch.Size([2])
    """
    action_spec = env.full_action_spec[env.action_key]
    action_dim = action_spec.shape[-1]
    cells = [hidden_dim] * num_layers
    # MLP concatenates its inputs; nn.Sequential would not, hence two modules
    actor_net = TensorDictSequential(
        TensorDictModule(
            MLP(out_features=2 * action_dim, num_cells=cells, activation_class=nn.ReLU, device=device),
            in_keys=[OBSERVATION_KEY, GOAL_KEY],
            out_keys=["params"],
        ),
        TensorDictModule(NormalParamExtractor(), in_keys=["params"], out_keys=["loc", "scale"]),
    )
    actor = ProbabilisticActor(
        actor_net,
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=False,
    )
    qvalue = ValueOperator(
        MLP(out_features=1, num_cells=cells, activation_class=nn.ReLU, device=device),
        in_keys=[OBSERVATION_KEY, GOAL_KEY, "action"],
    )
    # Lazy layers get their shapes from one forward pass on a real reset.
    with torch.no_grad():
        td = env.reset().to(device)
        actor(td)
        qvalue(td)
    return actor, qvalue


def make_sac_loss(
    actor: ProbabilisticActor,
    qvalue: ValueOperator,
    *,
    gamma: float = 0.99,
    tau: float = 0.01,
    alpha_init: float = 0.3,
) -> tuple[SACLoss, SoftUpdate]:
    """TorchRL's SAC loss (twin critics, learned temperature, target entropy -|A|).

    Args:
        actor: the policy from :func:`make_sac_networks`.
        qvalue: the Q network from :func:`make_sac_networks`.
        gamma: discount factor.
        tau: soft target-update rate.
        alpha_init: initial temperature.

    Returns:
        ``(loss, target_updater)``.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> actor, qvalue = make_sac_networks(make_env("PointUMaze"), hidden_dim=32)
        >>> loss, updater = make_sac_loss(actor, qvalue)
        >>> float(loss.target_entropy)  # -|A|
        -2.0
    """
    loss = SACLoss(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=alpha_init,
        target_entropy="auto",  # -prod(action shape) = -|A|
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss, SoftUpdate(loss, tau=tau)


def make_her_replay_buffer(
    reward: Callable[[TensorDictBase], torch.Tensor] | AIMRewardTransform,
    *,
    capacity: int = 1_000_000,
    her_ratio: float = 0.8,
) -> HERReplayBuffer:
    """TorchRL's HER buffer with the "future" strategy; rewards are recomputed on relabel.

    TorchRL applies buffer transforms before HER relabels, so an AIM reward needs both
    places: given an :class:`~torchrl_dicurl.transforms.AIMRewardTransform`, this uses its
    ``reward_fn`` for the relabelled share *and* appends it to the buffer for the rest.

    Args:
        reward: reward of a relabelled transition (e.g. the sparse reward), or an
            ``AIMRewardTransform`` that gives every sampled transition the current AIM reward.
        capacity: number of transitions kept.
        her_ratio: fraction of each batch relabelled with a future achieved goal.

    Returns:
        The replay buffer.

    Examples:
        >>> rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=100)
        >>> rb.her_ratio
        0.8
    """
    is_aim = isinstance(reward, AIMRewardTransform)
    buffer = HERReplayBuffer(
        reward.reward_fn if is_aim else reward,
        her_ratio=her_ratio,
        strategy="future",
        # no default batch size: SAC, AIM and the curriculum each sample their own
        storage=LazyTensorStorage(capacity),
    )
    if is_aim:
        buffer.append_transform(reward)
    return buffer


def make_logger(kind: str, output_dir: str, exp_name: str | None = None) -> Logger:
    """A TorchRL logger writing under ``output_dir`` (CSV by default).

    Args:
        kind: ``"csv"``, ``"tensorboard"`` or ``"wandb"``.
        output_dir: the run's output directory.
        exp_name: experiment name; a unique one is generated if omitted.

    Returns:
        The logger.

    Examples:
        >>> import tempfile
        >>> logger = make_logger("csv", tempfile.mkdtemp(), "demo")
        >>> logger.log_scalar("success_rate", 0.5, step=1000)
    """
    exp_name = exp_name or generate_exp_name("DiCuRL", "run")
    return get_logger(kind, logger_name=output_dir, experiment_name=exp_name)
