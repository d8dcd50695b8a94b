"""Small builders for the TorchRL parts of a run (SAC for the mazes, DDPG for Fetch).

They follow the layout of TorchRL's own SAC example (``make_*`` helpers that each build one
thing) so the training script reads as a list of parts.
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import Tensor, nn
from torchrl.checkpoint import Checkpoint
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer, TensorSpec
from torchrl.envs import EnvBase
from torchrl.modules import (
    MLP,
    AdditiveGaussianModule,
    EGreedyModule,
    ProbabilisticActor,
    TanhModule,
    TanhNormal,
    ValueOperator,
)
from torchrl.objectives import LossModule, SoftUpdate
from torchrl.objectives.value import TD0Estimator
from torchrl.trainers import ReplayBufferTrainer, TargetNetUpdaterHook, Trainer

from torchrl_dicurl.modules.normalization import FixedNormalizer, NormalizedInputs, RunningNormalizer
from torchrl_dicurl.objectives.ddpg import ActionPenaltyDDPGLoss
from torchrl_dicurl.objectives.sac import StackedCriticSACLoss
from torchrl_dicurl.trainers.hooks import DetachedOptimizationStepper
from torchrl_dicurl.trainers.run_dir import VerifiedCheckpointRotation
from torchrl_dicurl.trainers.run_logger import make_logger

OBSERVATION_KEY = "observation"
GOAL_KEY = "desired_goal"


def _mlp(out_features: int, hidden_dim: int, num_layers: int, normalizers: list[nn.Module | None],
         device: torch.device | str) -> nn.Module:
    """A ReLU MLP (lazy input size), behind the input normalisers when there are any."""
    net = MLP(out_features=out_features, num_cells=[hidden_dim] * num_layers, activation_class=nn.ReLU,
              device=device)
    return NormalizedInputs(net, normalizers) if any(n is not None for n in normalizers) else net


def make_sac_networks(
    env: EnvBase,
    *,
    hidden_dim: int = 512,
    num_layers: int = 3,
    observation_scale: tuple[Tensor, Tensor] | None = None,
    goal_scale: tuple[Tensor, Tensor] | None = None,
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
        observation_scale: optional ``(loc, scale)`` the networks apply to the observation
            (a :class:`~torchrl_dicurl.modules.FixedNormalizer` in
            :class:`~torchrl_dicurl.modules.NormalizedInputs`); ``None`` feeds it unscaled.
        goal_scale: the same for the goal.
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
    normalizers = [None if pair is None else FixedNormalizer(*pair).to(device)
                   for pair in (observation_scale, goal_scale)]

    def mlp(out_features: int) -> nn.Module:
        return _mlp(out_features, hidden_dim, num_layers, normalizers, device)

    # MLP concatenates its inputs; nn.Sequential would not, hence two modules
    actor_net = TensorDictSequential(
        TensorDictModule(
            mlp(2 * action_dim),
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
        mlp(1),
        in_keys=[OBSERVATION_KEY, GOAL_KEY, "action"],
    )
    # Lazy layers get their shapes from one forward pass on a real reset.
    with torch.no_grad():
        td = env.reset().to(device)
        actor(td)
        qvalue(td)
    return actor, qvalue


class ForeachSoftUpdate(SoftUpdate):
    """TorchRL's :class:`~torchrl.objectives.SoftUpdate` in one ``torch._foreach_lerp_`` call.

    The same update (``target <- (1 - tau) target + tau source`` for every target parameter)
    as one fused call over all parameter tensors instead of one ``lerp_`` per tensor.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> actor, qvalue = make_sac_networks(make_env("PointUMaze"), hidden_dim=32)
        >>> loss, updater = make_sac_loss(actor, qvalue)
        >>> updater.step()
    """

    def step(self) -> None:
        if not self.initialized:
            raise RuntimeError(f"{type(self).__name__} must be initialized (init_()) before step()")
        targets, sources = [], []
        for key, source in self._sources.items(include_nested=True, leaves_only=True):
            head, *rest = (key,) if isinstance(key, str) else key
            targets.append(self._targets.get((f"target_{head}", *rest)).data)
            sources.append(source.data)
        torch._foreach_lerp_(targets, sources, 1 - self.eps)


def make_adam(params: Iterable[Tensor], lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel (one call per step for all parameters, on CPU and CUDA)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


def make_sac_loss(
    actor: ProbabilisticActor,
    qvalue: ValueOperator,
    *,
    gamma: float = 0.99,
    tau: float = 0.01,
    alpha_init: float = 0.3,
    alpha_range: tuple[float, float] | None = (0.001, 0.5),
) -> tuple[StackedCriticSACLoss, SoftUpdate]:
    """TorchRL's SAC loss (twin critics, learned temperature, target entropy ``-|A|``), as
    :class:`~torchrl_dicurl.objectives.StackedCriticSACLoss` (both critics in one batched call).

    Args:
        actor: the policy from :func:`make_sac_networks`.
        qvalue: the Q network from :func:`make_sac_networks`.
        gamma: discount factor.
        tau: soft target-update rate.
        alpha_init: initial temperature.
        alpha_range: ``(min, max)`` the learned temperature is clamped to (authors:
            0.001 and 0.5: unclamped, it can grow until the entropy bonus outweighs the
            AIM reward and the policy stops committing to a route); ``None`` leaves it free.

    Returns:
        ``(loss, target_updater)``.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> actor, qvalue = make_sac_networks(make_env("PointUMaze"), hidden_dim=32)
        >>> loss, updater = make_sac_loss(actor, qvalue)
        >>> float(loss.target_entropy)  # -|A|
        -2.0
    """
    loss = StackedCriticSACLoss(
        actor_network=actor,
        qvalue_network=qvalue,
        num_qvalue_nets=2,
        loss_function="l2",
        alpha_init=alpha_init,
        min_alpha=None if alpha_range is None else alpha_range[0],
        max_alpha=None if alpha_range is None else alpha_range[1],
        target_entropy="auto",  # -prod(action shape) = -|A|
        delay_qvalue=True,
    )
    loss.make_value_estimator(gamma=gamma)
    return loss, ForeachSoftUpdate(loss, tau=tau)


def make_ddpg_networks(
    env: EnvBase,
    *,
    hidden_dim: int = 256,
    num_layers: int = 3,
    observation_normalizer: RunningNormalizer | None = None,
    goal_normalizer: RunningNormalizer | None = None,
    device: torch.device | str = "cpu",
) -> tuple[TensorDictSequential, ValueOperator]:
    """Goal-conditioned DDPG actor (deterministic, tanh-bounded) and Q network.

    Both read ``observation`` and ``desired_goal`` (the Q network also ``action``) in raw
    coordinates and normalise them inside the network with the given running normalisers
    (:class:`~torchrl_dicurl.modules.NormalizedInputs`), so the replay buffer, HER and the
    curriculum keep world coordinates. The HER paper's Fetch setting: 3 x 256 ReLU.

    Args:
        env: the (transformed) training env, read for its action spec.
        hidden_dim: width of each hidden layer (HER/HGG: 256).
        num_layers: number of hidden layers (HER/HGG: 3).
        observation_normalizer: running statistics of the observation (shared by both
            networks); ``None`` feeds it raw.
        goal_normalizer: the same for the goal.
        device: where the networks live.

    Returns:
        ``(actor, qvalue)``; the actor writes ``action`` (no exploration noise, see
        :func:`make_ddpg_exploration`).

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> env = make_env("FetchPush")
        >>> norms = RunningNormalizer(25), RunningNormalizer(3)
        >>> actor, qvalue = make_ddpg_networks(env, hidden_dim=32, observation_normalizer=norms[0],
        ...                                    goal_normalizer=norms[1])
        >>> td = qvalue(actor(env.reset()))
        >>> td["action"].shape, td["state_action_value"].shape
        (torch.Size([4]), torch.Size([1]))
    """
    action_spec = env.full_action_spec[env.action_key]
    normalizers = [observation_normalizer, goal_normalizer]

    def mlp(out_features: int) -> nn.Module:
        return _mlp(out_features, hidden_dim, num_layers, normalizers, device)

    actor = TensorDictSequential(
        TensorDictModule(mlp(action_spec.shape[-1]), in_keys=[OBSERVATION_KEY, GOAL_KEY], out_keys=["param"]),
        TanhModule(in_keys=["param"], out_keys=["action"], spec=action_spec),
    )
    qvalue = ValueOperator(mlp(1), in_keys=[OBSERVATION_KEY, GOAL_KEY, "action"])
    with torch.no_grad():  # lazy layers get their shapes from one forward pass
        qvalue(actor(env.reset().to(device)))
    return actor, qvalue


def make_ddpg_exploration(
    actor: TensorDictSequential,
    action_spec: TensorSpec,
    *,
    noise_std: float = 0.2,
    random_eps: float = 0.3,
) -> TensorDictSequential:
    """The HER paper's exploration: Gaussian noise on the action, and a uniformly random
    action with probability ``random_eps`` (TorchRL's ``AdditiveGaussianModule`` and
    ``EGreedyModule``, both at constant strength). Deterministic exploration (evaluation)
    turns both off.

    Args:
        actor: the deterministic actor.
        action_spec: the env's action spec (bounds of the noisy and the random actions).
        noise_std: std of the Gaussian noise (HER/HGG: 0.2 of the action range 1).
        random_eps: probability of a random action (HER/HGG: 0.3).

    Returns:
        The exploration policy, for the collector.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> env = make_env("FetchPush")
        >>> actor, _ = make_ddpg_networks(env, hidden_dim=32)
        >>> policy = make_ddpg_exploration(actor, env.action_spec)
        >>> bool(policy(env.reset())["action"].abs().max() <= 1.0)
        True
    """
    return TensorDictSequential(
        actor,
        AdditiveGaussianModule(action_spec, sigma_init=noise_std, sigma_end=noise_std, safe=True),
        EGreedyModule(action_spec, eps_init=random_eps, eps_end=random_eps),
    )


class ClippedTD0Estimator(TD0Estimator):
    """TD(0) targets clipped to ``[low, high]`` (the HER code's ``clip_return``).

    With rewards in ``{-1, 0}`` every true return lies in ``[-1 / (1 - gamma), 0]``;
    clipping the bootstrapped target to that range keeps the critic from drifting above 0
    (or below the floor) on the rarely visited goals HER relabels with.

    Keyword Args:
        low, high: the target range.
        **kwargs: :class:`~torchrl.objectives.value.TD0Estimator`'s (``gamma``,
            ``value_network``, ...).

    Examples:
        >>> from tensordict import TensorDict
        >>> est = ClippedTD0Estimator(gamma=0.98, value_network=None, low=-50.0, high=0.0)
        >>> td = TensorDict({"next": {"reward": torch.zeros(2, 1), "done": torch.zeros(2, 1, dtype=torch.bool),
        ...                           "terminated": torch.zeros(2, 1, dtype=torch.bool)}}, [2])
        >>> est.value_estimate(td, next_value=torch.tensor([[5.0], [-100.0]]))
        tensor([[  0.],
                [-50.]])
    """

    def __init__(self, *, low: float, high: float, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.low, self.high = float(low), float(high)

    def value_estimate(self, tensordict: TensorDictBase, *args: Any, **kwargs: Any) -> Tensor:
        return super().value_estimate(tensordict, *args, **kwargs).clamp(self.low, self.high)


def make_ddpg_loss(
    actor: TensorDictSequential,
    qvalue: ValueOperator,
    *,
    gamma: float = 0.98,
    polyak: float = 0.95,
    clip_target: tuple[float, float] | None = None,
    action_l2: float = 0.0,
) -> tuple[ActionPenaltyDDPGLoss, SoftUpdate]:
    """TorchRL's DDPG loss with target actor and critic, soft-updated with ``polyak``.

    Args:
        actor: the deterministic actor of :func:`make_ddpg_networks`.
        qvalue: the Q network of :func:`make_ddpg_networks`.
        gamma: discount factor (HER/HGG: 0.98).
        polyak: target <- polyak target + (1 - polyak) online (HER/HGG: 0.95).
        clip_target: if given, ``(low, high)`` bounds of the critic's TD(0) target
            (:class:`ClippedTD0Estimator`); HER/HGG use ``(-1 / (1 - gamma), 0)``.
        action_l2: weight of HER's action penalty in the actor loss
            (:class:`~torchrl_dicurl.objectives.ActionPenaltyDDPGLoss`; HER/HGG: 1.0).

    Returns:
        ``(loss, target_updater)``.

    Examples:
        >>> from torchrl_dicurl.envs import make_env
        >>> actor, qvalue = make_ddpg_networks(make_env("FetchPush"), hidden_dim=32)
        >>> loss, updater = make_ddpg_loss(actor, qvalue, clip_target=(-50.0, 0.0))
        >>> loss.delay_actor, loss.delay_value, type(loss.value_estimator).__name__
        (True, True, 'ClippedTD0Estimator')
    """
    loss = ActionPenaltyDDPGLoss(actor, qvalue, action_l2=action_l2, delay_actor=True, delay_value=True,
                                 loss_function="l2")
    loss.make_value_estimator(gamma=gamma)
    if clip_target is not None:
        default = loss.value_estimator
        clipped = ClippedTD0Estimator(
            gamma=gamma, value_network=loss.actor_critic, low=clip_target[0], high=clip_target[1]
        )
        clipped.set_keys(**{k: getattr(default.tensor_keys, k) for k in ("value", "reward", "done", "terminated")})
        # the property's setter; nn.Module.__setattr__ would register a submodule instead
        type(loss).value_estimator.fset(loss, clipped)
    return loss, ForeachSoftUpdate(loss, eps=polyak)


TARGET_UPDATE_STAGES = {"step": "post_optim", "batch": "post_steps"}
"""``make_trainer``'s ``target_update`` -> the Trainer stage its target-net update runs at."""


def make_trainer(
    cfg: Any,
    collector: Collector,
    loss: LossModule,
    target_updater: SoftUpdate,
    replay_buffer: ReplayBuffer,
    output_dir: Path,
    checkpoint: Checkpoint,
) -> Trainer:
    """TorchRL's ``Trainer`` for an off-policy agent with a replay buffer and target nets.

    One optimiser (Adam, ``cfg.agent.lr``) over ``loss``; ``optim_steps_per_batch =
    frames_per_batch * updates_per_step``; each optimisation batch is sampled from
    ``replay_buffer`` (``cfg.agent.batch_size``), every collected batch is stored in it, and
    the target networks are soft-updated after each optimisation step
    (``cfg.agent.target_update="step"``: SAC, as the authors) or once per collected batch,
    after its optimisation steps (``"batch"``: HER / HGG's DDPG, one update per episode).
    Checkpoints go to ``output_dir/checkpoints`` every ``cfg.checkpoint_every_steps`` env
    steps (the last two kept, each verified by checksums:
    :class:`~torchrl_dicurl.trainers.run_dir.VerifiedCheckpointRotation`), logs to
    ``output_dir/logs``.

    Args:
        cfg: a :class:`~torchrl_dicurl.trainers.TrainConfig`.
        collector: the collector (``total_frames=-1``: the Trainer stops at
            ``cfg.total_steps``, also after a resume).
        loss: the agent's loss.
        target_updater: its target-network updater.
        replay_buffer: the agent's replay buffer.
        output_dir: the run's output directory.
        checkpoint: what the checkpoint holds beyond the trainer's own modules.

    Returns:
        The trainer; hooks are registered on it afterwards
        (:func:`~torchrl_dicurl.trainers.algorithm.register_algorithm2`).

    Examples:
        >>> trainer = make_trainer(cfg, collector, loss, updater, rb, out, Checkpoint())  # doctest: +SKIP
    """
    agent = cfg.agent
    rotation = VerifiedCheckpointRotation(Path(output_dir) / "checkpoints")
    rotation.remove_staging_leftovers()
    trainer = Trainer(
        collector=collector,
        total_frames=cfg.total_steps,
        frame_skip=1,
        optim_steps_per_batch=max(1, round(agent.frames_per_batch * agent.updates_per_step)),
        loss_module=loss,
        optimizer=make_adam(loss.parameters(), agent.lr),
        optimization_stepper=DetachedOptimizationStepper(),
        logger=make_logger(cfg.logger, str(output_dir), exp_name="logs"),
        progress_bar=cfg.progress_bar,
        log_interval=0,
        # the Trainer saves once more than this many frames have passed: one less saves on
        # the period itself (at 1,000, not 1,050, with 50-step batches)
        save_trainer_interval=cfg.checkpoint_every_steps - 1,
        checkpoint=checkpoint,
        checkpoint_rotation=rotation,
    )
    # ReplayBufferTrainer.register would also add a priority update this uniform buffer lacks
    replay_hook = ReplayBufferTrainer(replay_buffer, batch_size=agent.batch_size)
    trainer.register_op("batch_process", replay_hook.extend)
    trainer.register_op("process_optim_batch", replay_hook.sample)
    trainer.register_module("replay_buffer", replay_hook)
    trainer.register_op(TARGET_UPDATE_STAGES[agent.target_update], TargetNetUpdaterHook(target_updater))
    return trainer
