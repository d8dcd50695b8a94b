"""The AIM potential ``f(achieved_goal, goal)`` (paper Sec. 3.3, Durugkar et al., 2021).

The potential is the Kantorovich dual function of ``W_1(rho_pi, G)``: trained with
:class:`~torchrl_dicurl.objectives.AIMLoss` (Eq. 4) it increases along trajectories that
progress towards the goal and peaks at the goal. The same object is read by
:class:`~torchrl_dicurl.transforms.AIMRewardTransform` (the SAC reward at replay-sample time)
and by :class:`~torchrl_dicurl.objectives.DiffusionGoalLoss` (the ``r_AIM`` term of Eq. 11).
"""
from __future__ import annotations

import logging

import torch
from torch import nn, Tensor
from torchrl.modules import MLP

from torchrl_dicurl.modules.normalization import FixedNormalizer

logger = logging.getLogger(__name__)

__all__ = ["AIMPotential"]


class AIMPotential(nn.Module):
    """Ensemble AIM potential ``f_phi(ag, g)`` whose input is the (achieved, desired) goal pair.

    Sizes follow the authors' maze runs: ``ensemble_size`` independent MLPs
    ``2 goal_dim -> hidden_dim -> hidden_dim -> 1`` with tanh hidden activations and a linear
    output. The potential is the **mean over the ensemble members**;
    :meth:`forward_ensemble` returns the members' values.

    Args:
        goal_dim (int): size of the goal space.
        hidden_dim (int, optional): width of the hidden layers. Defaults to 64.
        ensemble_size (int, optional): number of members. Defaults to 5.
        goal_scale (tuple of Tensors, optional): ``(loc, scale)``; both goals enter the
            members as ``(x - loc) / scale``. The authors map the maze box to [-1, 1] this
            way; unscaled maze coordinates (up to 18) saturate half the tanh units at
            initialisation and the potential stays a ramp across the maze instead of
            peaking at the goal. Defaults to ``None`` (unscaled).

    Examples:
        >>> potential = AIMPotential(goal_dim=2)
        >>> potential(torch.randn(16, 2), torch.randn(16, 2)).shape
        torch.Size([16, 1])
        >>> potential(torch.randn(16, 2), torch.zeros(2)).shape  # goal broadcasts
        torch.Size([16, 1])
        >>> potential.forward_ensemble(torch.randn(16, 2), torch.randn(16, 2)).shape
        torch.Size([5, 16, 1])
    """

    def __init__(
        self,
        goal_dim: int,
        hidden_dim: int = 64,
        ensemble_size: int = 5,
        goal_scale: tuple[Tensor, Tensor] | None = None,
    ) -> None:
        super().__init__()
        if ensemble_size < 1:
            raise ValueError(f"ensemble_size must be >= 1, got {ensemble_size}.")
        self.goal_dim = goal_dim
        self.goal_normalizer = None if goal_scale is None else FixedNormalizer(*goal_scale)
        self.members = nn.ModuleList(
            MLP(
                in_features=2 * goal_dim,
                out_features=1,
                num_cells=[hidden_dim, hidden_dim],
                activation_class=nn.Tanh,
            )
            for _ in range(ensemble_size)
        )

    def forward_ensemble(self, achieved_goal: Tensor, goal: Tensor) -> Tensor:
        """Values of every member, shape ``(ensemble_size, *B, 1)``.

        ``achieved_goal`` and ``goal`` (each ``(..., goal_dim)``) are broadcast together.
        """
        if achieved_goal.shape[-1] != self.goal_dim or goal.shape[-1] != self.goal_dim:
            raise ValueError(
                f"achieved_goal {tuple(achieved_goal.shape)} and goal {tuple(goal.shape)} "
                f"must both end in goal_dim={self.goal_dim}."
            )
        if self.goal_normalizer is not None:
            achieved_goal, goal = self.goal_normalizer(achieved_goal), self.goal_normalizer(goal)
        achieved_goal, goal = torch.broadcast_tensors(achieved_goal, goal)
        pair = torch.cat([achieved_goal, goal], dim=-1)
        return torch.stack([member(pair) for member in self.members])

    def forward(self, achieved_goal: Tensor, goal: Tensor) -> Tensor:
        """The potential ``f(ag, g)``: the ensemble mean, shape ``(*B, 1)``."""
        return self.forward_ensemble(achieved_goal, goal).mean(0)
