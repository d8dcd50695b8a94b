"""The loss that trains the curriculum-goal diffusion model (paper Eq. 11, Algorithm 1)."""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal, TYPE_CHECKING

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torchrl.objectives.common import LossModule

from torchrl_dicurl.modules.diffusion import GoalDiffusion
from torchrl_dicurl.objectives.aim import AIM_SCALES, AIMLoss
from torchrl_dicurl.objectives.common import Q_REDUCTIONS, agent_q_value, check_batch, get_required

if TYPE_CHECKING:
    from torchrl.objectives import DDPGLoss, SACLoss

logger = logging.getLogger(__name__)

__all__ = ["DENOISE_TARGETS", "DiffusionGoalLoss"]

DENOISE_TARGETS = ("achieved", "samples")
"""What ``L_d`` (Eq. 10) denoises: the batch's achieved goals (the paper) or the model's own
reverse-chain samples, detached (the authors' maze code)."""


class DiffusionGoalLoss(LossModule):
    """Diffusion curriculum-goal loss of DiCuRL (Eq. 11).

    ``L = xi_d L_d(theta) - E[xi_q Q_phi(s, g_0, pi(s, g_0)) + xi_r r_phi(g_0, g_d)]``

    * ``L_d`` is the noise-prediction loss (Eq. 10) on ``(state, achieved goal)`` pairs of the
      replay batch, as the paper writes it; with ``denoise_target="samples"`` it denoises the
      model's own samples ``g_0`` of this step instead (detached: a target, not a path for
      gradients), as the authors' maze code does, and the batch needs no achieved goal.
    * ``g_0 = diffusion.sample(s, keep_graph=True)`` runs the reverse chain (Eq. 9) with
      autograd through all ``N`` steps, so the Q and AIM terms reach the denoiser.
    * The Q term feeds ``(s, g_0)`` to the SAC actor and critics with **detached**
      parameters: gradients reach ``g_0`` but no SAC parameter gets a ``.grad``. The action
      is the actor's deterministic action (``tanh`` of the mean for a ``TanhNormal``) by
      default, or a reparameterised sample with ``action_mode="random"``. The critics'
      values are reduced with the **min** over the ensemble (as SAC's own actor loss), or
      the mean with ``q_reduction="mean"``.
    * The AIM term is :meth:`AIMLoss.reward` of ``(g_0, g_d)``, where ``g_d`` is the env's
      own goal (the ``task_goal`` key written by ``CurriculumGoalTransform``); the potential
      enters detached.

    The output carries the *weighted* terms ``"loss_diffusion" = xi_d L_d``,
    ``"loss_q" = -xi_q mean Q`` and ``"loss_aim" = -xi_r mean r``, so summing the keys that
    start with ``"loss"`` (what TorchRL's trainers and optimisation steppers do) gives Eq. 11.
    Their sum is also returned under ``"total_loss"``, a name that does *not* start with
    ``"loss"`` and is therefore not counted twice by those trainers. A weight of 0 skips its
    term (the ablations of Fig. 4); the entry is then a zero tensor. Detached diagnostics:
    ``"diffusion_loss"`` (unweighted ``L_d``), ``"q_value"``, ``"aim_reward"`` (NaN when
    ``xi_r == 0`` and the batch has no task goal), ``"goal_mean"`` and ``"goal_std"``.

    ``diffusion`` is owned by this module (``parameters()`` yields exactly its parameters,
    so ``Adam(loss.parameters())`` optimises the denoiser only); ``sac_loss`` and
    ``aim_loss`` are *referenced*, not registered as submodules, so they are neither in
    ``parameters()`` nor in ``state_dict()`` and are not moved by ``.to()``.

    Args:
        diffusion (GoalDiffusion): the curriculum-goal diffusion model (shared with the
            goal proposer).
        sac_loss (SACLoss or DDPGLoss): the agent's loss; its ``actor_network`` reads
            ``[observation, desired_goal]`` and its Q network (SAC's ``qvalue_network``
            ensemble or DDPG's single ``value_network``, as on Fetch)
            ``[observation, desired_goal, action]``.
        aim_loss (AIMLoss): the AIM loss holding the potential and the reward statistics.

    Keyword Args:
        xi_d (float, optional): weight of ``L_d``. Defaults to 1.
        xi_q (float, optional): weight of the Q term. Defaults to 10 (mazes).
        xi_r (float, optional): weight of the AIM-reward term. Defaults to 1.
        action_mode (str, optional): ``"deterministic"`` or ``"random"`` (see above).
        q_reduction (str, optional): ``"min"`` or ``"mean"`` over the critics, or ``"first"``
            (the first critic alone, as the authors' code reads Q1).
        aim_scale (str, optional): how the AIM term's ``f - mu`` is scaled, ``"2sigma"`` (the
            paper's reward) or ``"variance"`` (the authors' code). Defaults to ``"2sigma"``.
        denoise_target (str, optional): ``"achieved"`` or ``"samples"`` (see above).
            Defaults to ``"achieved"``.

    Examples:
        >>> import torch
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SACLoss
        >>> from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> obs_dim, goal_dim, act_dim = 6, 2, 2
        >>> actor = ProbabilisticActor(
        ...     TensorDictSequential(
        ...         TensorDictModule(MLP(in_features=obs_dim + goal_dim,
        ...                              out_features=2 * act_dim, num_cells=[32]),
        ...                          in_keys=["observation", "desired_goal"], out_keys=["param"]),
        ...         TensorDictModule(NormalParamExtractor(), in_keys=["param"],
        ...                          out_keys=["loc", "scale"])),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal, return_log_prob=True)
        >>> qvalue = ValueOperator(
        ...     MLP(in_features=obs_dim + goal_dim + act_dim, out_features=1, num_cells=[32]),
        ...     in_keys=["observation", "desired_goal", "action"])
        >>> sac_loss = SACLoss(actor, qvalue)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(16, obs_dim),
        ...     "achieved_goal": torch.randn(16, goal_dim),
        ...     "desired_goal": torch.randn(16, goal_dim),
        ...     "task_goal": torch.randn(16, goal_dim),
        ... }, [16])
        >>> diffusion = GoalDiffusion(GoalDenoiser(goal_dim, obs_dim, hidden_dim=32))
        >>> loss_fn = DiffusionGoalLoss(diffusion, sac_loss, AIMLoss(AIMPotential(goal_dim)))
        >>> loss_td = loss_fn(batch)
        >>> loss_td["total_loss"].backward()
        >>> sorted(k for k in loss_td.keys() if k.startswith("loss"))
        ['loss_aim', 'loss_diffusion', 'loss_q']
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        Attributes:
            observation (NestedKey): the state ``s`` that conditions the diffusion model
                and the SAC networks. Defaults to ``"observation"``.
            achieved_goal (NestedKey): the denoising target ``g_0`` of ``L_d`` (read only
                with ``denoise_target="achieved"``). Defaults to ``"achieved_goal"``.
            desired_goal (NestedKey): the key the SAC actor and critics read the goal from;
                the generated ``g_0`` is written there. Defaults to ``"desired_goal"``.
            task_goal (NestedKey): the env's own desired goal ``g_d`` of the AIM term.
                Defaults to ``"task_goal"``.
        """

        observation: NestedKey = "observation"
        achieved_goal: NestedKey = "achieved_goal"
        desired_goal: NestedKey = "desired_goal"
        task_goal: NestedKey = "task_goal"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    out_keys = ["loss_diffusion", "loss_q", "loss_aim"]

    def __init__(
        self,
        diffusion: GoalDiffusion,
        sac_loss: SACLoss | DDPGLoss,
        aim_loss: AIMLoss,
        *,
        xi_d: float = 1.0,
        xi_q: float = 10.0,
        xi_r: float = 1.0,
        action_mode: Literal["deterministic", "random"] = "deterministic",
        q_reduction: Literal["min", "mean", "first"] = "min",
        aim_scale: Literal["2sigma", "variance"] = "2sigma",
        denoise_target: Literal["achieved", "samples"] = "achieved",
    ) -> None:
        super().__init__()
        _check_weights(xi_d=xi_d, xi_q=xi_q, xi_r=xi_r)
        if action_mode not in ("deterministic", "random"):
            raise ValueError(
                f"action_mode must be 'deterministic' or 'random', got {action_mode!r}."
            )
        if aim_scale not in AIM_SCALES:
            raise ValueError(f"aim_scale must be one of {AIM_SCALES}, got {aim_scale!r}.")
        self.aim_scale = aim_scale
        if denoise_target not in DENOISE_TARGETS:
            raise ValueError(f"denoise_target must be one of {DENOISE_TARGETS}, got {denoise_target!r}.")
        self.denoise_target = denoise_target
        if q_reduction not in Q_REDUCTIONS:
            raise ValueError(f"q_reduction must be one of {tuple(Q_REDUCTIONS)}, got {q_reduction!r}.")
        self.diffusion = diffusion
        # referenced, not owned: keep them out of parameters() / state_dict()
        self.__dict__["sac_loss"] = sac_loss
        self.__dict__["aim_loss"] = aim_loss
        self.xi_d, self.xi_q, self.xi_r = float(xi_d), float(xi_q), float(xi_r)
        self.action_mode = action_mode
        self.q_reduction = q_reduction

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    @property
    def in_keys(self) -> list[NestedKey]:
        """The batch keys :meth:`forward` reads: the observation, the achieved goal (with
        ``denoise_target="achieved"``) and the task goal (with ``xi_r > 0``)."""
        keys = [self.tensor_keys.observation]
        if self.denoise_target == "achieved":
            keys.append(self.tensor_keys.achieved_goal)
        if self.xi_r != 0:
            keys.append(self.tensor_keys.task_goal)
        return keys

    # ----------------------------------------------------------------- inputs
    def _get(self, tensordict: TensorDictBase, name: str) -> Tensor:
        return check_batch(self, name, get_required(self, tensordict, name))

    def _check_goal(self, name: str, goal: Tensor, state: Tensor) -> None:
        expected = (*state.shape[:-1], self.diffusion.goal_dim)
        if tuple(goal.shape) != expected:
            raise ValueError(
                f"DiffusionGoalLoss: {name} {getattr(self.tensor_keys, name)!r} has shape "
                f"{tuple(goal.shape)}, expected {expected} (observation shape "
                f"{tuple(state.shape)}, diffusion goal_dim {self.diffusion.goal_dim})."
            )

    def _check_state(self, state: Tensor) -> None:
        if state.shape[-1] != self.diffusion.state_dim:
            raise ValueError(
                f"DiffusionGoalLoss: observation {self.tensor_keys.observation!r} has shape "
                f"{tuple(state.shape)}, expected last dim {self.diffusion.state_dim}."
            )

    # ------------------------------------------------------------------ terms
    def q_value(self, tensordict: TensorDictBase, state: Tensor, goal: Tensor) -> Tensor:
        """``Q_phi(s, g, pi(s, g))`` with detached agent parameters, shape ``(*B, 1)``.

        Differentiable in ``goal`` (and ``state``); no SAC parameter receives a gradient.
        Any further input the SAC networks read is taken from ``tensordict``.
        """
        return agent_q_value(
            self.sac_loss,
            state,
            goal,
            context=tensordict,
            observation_key=self.tensor_keys.observation,
            goal_key=self.tensor_keys.desired_goal,
            random_action=self.action_mode == "random",
            reduction=self.q_reduction,
        )

    def _aim_reward(self, tensordict: TensorDictBase, state: Tensor, goal: Tensor) -> Tensor | None:
        if self.xi_r == 0 and tensordict.get(self.tensor_keys.task_goal, None) is None:
            return None
        task_goal = self._get(tensordict, "task_goal")
        self._check_goal("task_goal", task_goal, state)
        return self.aim_loss.reward(goal, task_goal, scale=self.aim_scale)

    def _denoise_and_sample(self, tensordict: TensorDictBase, state: Tensor) -> tuple[Tensor, Tensor]:
        """``L_d`` (Eq. 10) on the chosen target, and ``g_0`` of the reverse chain (Eq. 9)."""
        keep_graph = self.xi_q != 0 or self.xi_r != 0
        if self.denoise_target == "samples":
            goal = self.diffusion.sample(state, keep_graph=keep_graph)
            return self.diffusion.p_losses(goal.detach(), state), goal
        achieved_goal = self._get(tensordict, "achieved_goal")
        self._check_goal("achieved_goal", achieved_goal, state)
        return self.diffusion.p_losses(achieved_goal, state), self.diffusion.sample(state, keep_graph=keep_graph)

    # ---------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes Eq. 11 on a replay batch (Algorithm 1, lines 4-11).

        Args:
            tensordict: a batch holding the observation, the achieved goal (only with
                ``denoise_target="achieved"``) and the task goal (only when ``xi_r > 0``).

        Returns:
            a TensorDict with ``"loss_diffusion"``, ``"loss_q"``, ``"loss_aim"``,
            ``"total_loss"`` and the detached diagnostics listed in the class docstring.
        """
        state = self._get(tensordict, "observation")
        self._check_state(state)
        diffusion_loss, goal = self._denoise_and_sample(tensordict, state)
        zero = diffusion_loss.new_zeros(())

        with torch.set_grad_enabled(torch.is_grad_enabled() and self.xi_q != 0):
            q = self.q_value(tensordict, state, goal)
        with torch.set_grad_enabled(torch.is_grad_enabled() and self.xi_r != 0):
            reward = self._aim_reward(tensordict, state, goal)

        losses = {
            "loss_diffusion": self.xi_d * diffusion_loss,
            "loss_q": -self.xi_q * q.mean() if self.xi_q != 0 else zero,
            "loss_aim": -self.xi_r * reward.mean() if self.xi_r != 0 else zero,
        }
        losses["total_loss"] = sum(losses.values())
        return TensorDict(
            {**losses, **self._diagnostics(diffusion_loss, q, reward, goal)}, batch_size=[]
        )

    @staticmethod
    def _diagnostics(
        diffusion_loss: Tensor, q: Tensor, reward: Tensor | None, goal: Tensor
    ) -> dict[str, Tensor]:
        flat_goal = goal.detach().reshape(-1, goal.shape[-1])
        nan = diffusion_loss.new_full((), float("nan"))
        return {
            "diffusion_loss": diffusion_loss.detach(),
            "q_value": q.detach().mean(),
            "aim_reward": reward.detach().mean() if reward is not None else nan,
            "goal_mean": flat_goal.mean(0),
            "goal_std": flat_goal.std(0, correction=0),
        }


def _check_weights(**weights: float) -> None:
    for name, value in weights.items():
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}.")
    if all(value == 0 for value in weights.values()):
        raise ValueError(f"at least one of {', '.join(weights)} must be > 0.")
