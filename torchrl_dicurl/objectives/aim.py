"""The AIM loss (paper Eq. 4) and the normalised AIM reward the agent is trained on."""
from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor
from torch.func import functional_call
from torchrl.objectives.common import LossModule

from torchrl_dicurl.modules.aim import AIMPotential
from torchrl_dicurl.objectives.common import check_batch, get_required

logger = logging.getLogger(__name__)

REWARD_NORMALIZATIONS = ("max", "mean")
"""How :class:`AIMLoss` turns potentials into rewards; see its docstring."""

__all__ = ["AIMLoss"]


AIM_SCALES = ("2sigma", "variance")
"""``AIMLoss.reward(scale=)``: what divides ``f - mu``."""
AIM_FITS = ("mean", "members")
"""``AIMLoss(fit=)``: what Eq. 4 fits, the ensemble mean or each member."""


class AIMLoss(LossModule):
    """Trains the AIM potential by estimating ``W_1(rho_pi, G)`` (Eq. 4, Durugkar et al., 2021).

    In the form the DiCuRL authors ran it, on replay transitions ``(ag, ag', g)``:

    ``L_phi = E[f(ag', g)] - E[f(g + N(0, sigma_g^2), g)]
    + lambda E[max(|f(ag', g) - f(ag, g)| - m, 0)^2]``

    with ``sigma_g = goal_noise_std`` and ``m = smoothness_margin``. The first two terms
    push the potential down on visited goals and up at the (jittered) desired goal; the
    penalty keeps it 1-Lipschitz in the time-step quasi-metric (one transition changes it by at
    most ``m``), so ``f`` increases along trajectories that progress towards ``g``.

    Each forward (in training mode, without grad) also stores the reward statistics ``mu`` and
    ``sigma`` of its batch in the buffers ``reward_mean`` / ``reward_std``; :meth:`reward`
    then gives the SAC reward ``(f(ag, g) - mu) / (2 sigma)`` with mu, sigma "from the last
    AIM update". How they are taken is ``reward_normalization``:

    * ``"max"`` (default, the authors' code): over the potentials of the jittered goals and
      the visited goals ``f(ag, g)``, ``mu = max + offset`` and ``sigma = std + offset``.
      Every reward is then (nearly) non-positive, so ending the episode at the goal, as the
      mazes do, is what the agent wants: with positive rewards near the goal, reaching it
      would forfeit them and the policy learns to hover just outside the success radius.
    * ``"mean"``: ``mu = mean f(ag', g)``, ``sigma = std f(ag', g)`` (a zero-mean reward;
      only sensible without termination on success).

    The ``potential`` should be the **same object** read by
    :class:`~torchrl_dicurl.transforms.AIMRewardTransform` and by
    :class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`, so that each AIM update changes
    the reward seen by SAC and by the diffusion model.

    Args:
        potential (AIMPotential): the AIM potential ``f_phi``.

    Keyword Args:
        lambda_ (float, optional): weight ``lambda`` of the smoothness penalty. Defaults to
            25 (the authors use 50 on the spiral maze).
        goal_noise_std (float, optional): std of the Gaussian jitter on the desired goal.
            Defaults to 0.1.
        smoothness_margin (float, optional): the margin ``m``. Defaults to 0.1.
        reward_normalization (str, optional): ``"max"`` or ``"mean"``, see above.
            Defaults to ``"max"``.
        reward_offset (float, optional): the offset added to ``mu`` and ``sigma`` under
            ``"max"``. Defaults to 0.1 (the authors' value).
        reward_eps (float, optional): lower bound on ``sigma`` in :meth:`reward`.
            Defaults to ``1e-6``.
        fit (str, optional): what Eq. 4 fits, ``"mean"`` (the ensemble mean, the potential
            the reward reads) or ``"members"`` (each member on its own, the penalty averaged
            over them, as the authors' code). The transport term is the same either way (it
            is linear); the smoothness penalty differs. Defaults to ``"mean"``.

    Examples:
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> loss_fn = AIMLoss(AIMPotential(goal_dim=2))
        >>> batch = TensorDict({
        ...     "achieved_goal": torch.randn(32, 2),
        ...     "desired_goal": torch.randn(32, 2),
        ...     ("next", "achieved_goal"): torch.randn(32, 2),
        ... }, [32])
        >>> loss_td = loss_fn(batch)
        >>> loss_td["loss_aim"].backward()
        >>> loss_fn.reward(torch.randn(32, 2), torch.randn(32, 2)).shape
        torch.Size([32, 1])
    """

    @dataclass
    class _AcceptedKeys:
        """Maintains default values for all configurable tensordict keys.

        Attributes:
            achieved_goal (NestedKey): achieved goal ``ag`` before the transition.
                Defaults to ``"achieved_goal"``.
            next_achieved_goal (NestedKey): achieved goal ``ag'`` after it.
                Defaults to ``("next", "achieved_goal")``.
            goal (NestedKey): the goal ``g`` the policy pursued (the curriculum goal, or the
                relabelled one). Defaults to ``"desired_goal"``.
        """

        achieved_goal: NestedKey = "achieved_goal"
        next_achieved_goal: NestedKey = ("next", "achieved_goal")
        goal: NestedKey = "desired_goal"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys

    out_keys = ["loss_aim"]

    def __init__(
        self,
        potential: AIMPotential,
        *,
        lambda_: float = 25.0,
        goal_noise_std: float = 0.1,
        smoothness_margin: float = 0.1,
        reward_normalization: str = "max",
        reward_offset: float = 0.1,
        reward_eps: float = 1e-6,
        fit: str = "mean",
    ) -> None:
        super().__init__()
        if reward_normalization not in REWARD_NORMALIZATIONS:
            raise ValueError(
                f"reward_normalization must be one of {REWARD_NORMALIZATIONS}, "
                f"got {reward_normalization!r}"
            )
        for name, value in (("lambda_", lambda_), ("goal_noise_std", goal_noise_std),
                            ("smoothness_margin", smoothness_margin), ("reward_offset", reward_offset)):
            if not value >= 0:
                raise ValueError(f"AIMLoss: {name} must be >= 0, got {value}")
        if not reward_eps > 0:
            raise ValueError(f"AIMLoss: reward_eps must be positive, got {reward_eps}")
        if fit not in AIM_FITS:
            raise ValueError(f"AIMLoss: fit must be one of {AIM_FITS}, got {fit!r}")
        self.fit = fit
        self.reward_normalization = reward_normalization
        self.reward_offset = reward_offset
        self.potential = potential
        self.lambda_ = lambda_
        self.goal_noise_std = goal_noise_std
        self.smoothness_margin = smoothness_margin
        self.reward_eps = reward_eps
        self.register_buffer("reward_mean", torch.zeros(()))
        self.register_buffer("reward_std", torch.ones(()))

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass

    def _get(self, tensordict: TensorDictBase, name: str) -> Tensor:
        return check_batch(self, name, get_required(self, tensordict, name))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Computes Eq. 4 on a batch of transitions and refreshes the reward statistics.

        Returns:
            a TensorDict with ``"loss_aim"`` and the detached diagnostics
            ``"wasserstein_estimate"`` (``E f(g) - E f(ag')``), ``"smoothness_penalty"``,
            ``"potential_next"`` (``E f(ag', g)``) and ``"potential_goal"``.
        """
        achieved = self._get(tensordict, "achieved_goal")
        next_achieved = self._get(tensordict, "next_achieved_goal")
        goal = self._get(tensordict, "goal")
        # (members, *B, 1): one member per row with fit="members", their mean otherwise
        values = self.potential.forward_ensemble if self.fit == "members" else self._mean_potential
        f_next = values(next_achieved, goal)
        f_now = values(achieved, goal)
        f_goal = values(goal + self.goal_noise_std * torch.randn_like(goal), goal)

        transport = f_next.mean() - f_goal.mean()
        penalty = (
            ((f_next - f_now).abs() - self.smoothness_margin).clamp_min(0.0).pow(2).mean()
        )
        f_next, f_now, f_goal = (f.mean(0) for f in (f_next, f_now, f_goal))  # the potential
        if self.training:
            self._update_reward_stats(f_now, f_next, f_goal)
        return TensorDict(
            {
                "loss_aim": transport + self.lambda_ * penalty,
                "wasserstein_estimate": -transport.detach(),
                "smoothness_penalty": penalty.detach(),
                "potential_next": f_next.detach().mean(),
                "potential_goal": f_goal.detach().mean(),
            },
            batch_size=[],
        )

    def _mean_potential(self, achieved_goal: Tensor, goal: Tensor) -> Tensor:
        return self.potential(achieved_goal, goal).unsqueeze(0)

    @torch.no_grad()
    def _update_reward_stats(self, f_now: Tensor, f_next: Tensor, f_goal: Tensor) -> None:
        if self.reward_normalization == "max":
            values = torch.cat([f_goal.reshape(-1), f_now.reshape(-1)])
            self.reward_mean.copy_(values.max() + self.reward_offset)
            self.reward_std.copy_(values.std(correction=0) + self.reward_offset)
        else:
            self.reward_mean.copy_(f_next.mean())
            self.reward_std.copy_(f_next.std(correction=0) if f_next.numel() > 1 else 1.0)
        logger.debug(
            "AIM reward stats: mu=%.4f sigma=%.4f", self.reward_mean, self.reward_std
        )

    def reward(self, achieved_goal: Tensor, goal: Tensor, scale: str = "2sigma") -> Tensor:
        """The normalised AIM reward ``r(ag, g) = (f(ag, g) - mu) / (2 sigma)``.

        ``scale="variance"`` divides by ``sigma^2`` instead (how the authors' code scales the
        AIM term of Eq. 11).

        Gradients flow into ``achieved_goal`` and ``goal`` (the diffusion model needs them
        for Eq. 11), never into the potential: its parameters enter detached.

        Args:
            achieved_goal (Tensor): shape ``(*B, goal_dim)``.
            goal (Tensor): shape ``(*B, goal_dim)`` (or broadcastable).
            scale (str, optional): ``"2sigma"`` or ``"variance"``. Defaults to ``"2sigma"``.

        Returns:
            a tensor of shape ``(*B, 1)``.
        """
        if scale not in AIM_SCALES:
            raise ValueError(f"AIMLoss.reward: scale must be one of {AIM_SCALES}, got {scale!r}")
        if torch.is_grad_enabled() and (achieved_goal.requires_grad or goal.requires_grad):
            params = {
                name: value.detach()
                for name, value in self.potential.named_parameters(remove_duplicate=False)
            }
            f = functional_call(self.potential, params, (achieved_goal, goal))
        else:  # the replay buffer's reward: no graph at all (a third of the sampling cost)
            with torch.no_grad():
                f = self.potential(achieved_goal, goal)
        sigma = self.reward_std.clamp_min(self.reward_eps)
        return (f - self.reward_mean) / (2.0 * sigma if scale == "2sigma" else sigma.square())
