"""The state-conditional goal diffusion model of DiCuRL (paper Sec. 3.4, 4 and Supp. A).

One function per variance schedule, one module for the noise predictor
``eps_theta(g_k, s, k)`` and one module, :class:`GoalDiffusion`, that holds the schedule
buffers and names each equation of the paper:

- ``q_sample``: Eq. 19-20, ``g_k = sqrt(alpha_bar_k) g_0 + sqrt(1 - alpha_bar_k) eps``;
- ``predict_start_from_noise``: Eq. 54,
  ``g_0 = (g_k - sqrt(1 - alpha_bar_k) eps) / sqrt(alpha_bar_k)``;
- ``q_posterior_mean``: Eq. 45, the mean of ``q(g_{k-1} | g_k, g_0)``;
- ``p_mean``: Eq. 8 / 70, ``mu_theta(g_k, s, k)``;
- ``p_sample``: Eq. 9, one reverse step with ``sigma_k = sqrt(beta_k)`` and no noise at ``k = 1``;
- ``sample``: Eq. 7, the whole reverse chain ``g_N -> g_0``;
- ``p_losses``: Eq. 10, the simplified noise-prediction loss.

Diffusion steps are indexed as in the paper, ``k = 1, ..., N``; the buffers are indexed
with ``k - 1``.
"""
from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Sequence
from typing import Any

import torch
from torch import nn, Tensor

logger = logging.getLogger(__name__)

__all__ = [
    "vp_beta_schedule",
    "linear_beta_schedule",
    "SinusoidalTimeEmbedding",
    "GoalDenoiser",
    "GoalDiffusion",
]


def vp_beta_schedule(n_steps: int) -> Tensor:
    """Variance-preserving schedule used by the DiCuRL authors.

    ``beta_k = 1 - exp(-b_min / N - 0.5 (b_max - b_min) (2k - 1) / N^2)`` with
    ``b_min = 0.1``, ``b_max = 10`` and ``k = 1, ..., N``: the discretisation of the VP SDE.
    For ``N = 10`` the betas run from about 0.058 to 0.613 (0.6135) and ``alpha_bar_N`` is
    about 0.006.

    Args:
        n_steps (int): number of diffusion steps ``N``.

    Returns:
        a float32 tensor of shape ``(N,)`` holding ``beta_1, ..., beta_N``.

    Examples:
        >>> betas = vp_beta_schedule(10)
        >>> betas.shape
        torch.Size([10])
        >>> round(betas[0].item(), 3), round(betas[-1].item(), 3)
        (0.058, 0.613)
    """
    _check_n_steps(n_steps)
    b_min, b_max = 0.1, 10.0
    k = torch.arange(1, n_steps + 1, dtype=torch.float64)
    exponent = -b_min / n_steps - 0.5 * (b_max - b_min) * (2 * k - 1) / n_steps**2
    return (1.0 - torch.exp(exponent)).float()


def linear_beta_schedule(
    n_steps: int, beta_start: float = 1e-4, beta_end: float = 2e-2
) -> Tensor:
    """Linear schedule of DDPM (Ho et al., 2020): ``beta_k`` evenly spaced.

    Args:
        n_steps (int): number of diffusion steps ``N``.
        beta_start (float, optional): ``beta_1``. Defaults to ``1e-4``.
        beta_end (float, optional): ``beta_N``. Defaults to ``2e-2``.

    Returns:
        a float32 tensor of shape ``(N,)``.

    Examples:
        >>> linear_beta_schedule(3, beta_start=0.1, beta_end=0.3)
        tensor([0.1000, 0.2000, 0.3000])
    """
    _check_n_steps(n_steps)
    if not 0.0 < beta_start <= beta_end < 1.0:
        raise ValueError(
            f"need 0 < beta_start <= beta_end < 1, got {beta_start=}, {beta_end=}."
        )
    return torch.linspace(beta_start, beta_end, n_steps, dtype=torch.float64).float()


_SCHEDULES = {"vp": vp_beta_schedule, "linear": linear_beta_schedule}


def _check_n_steps(n_steps: int) -> None:
    if int(n_steps) != n_steps or n_steps < 1:
        raise ValueError(f"n_steps must be a positive integer, got {n_steps}.")


def goal_bounds(goal_low: Any, goal_high: Any, goal_dim: int) -> tuple[Tensor | None, Tensor | None]:
    """Goal-space bounds as two float tensors of shape ``(goal_dim,)``, or ``(None, None)``.

    Scalars broadcast to every goal dimension.

    Raises:
        ValueError: only one bound is given, or ``goal_low > goal_high`` somewhere.

    Examples:
        >>> goal_bounds(-2.0, [10.0, 18.0], 2)
        (tensor([-2., -2.]), tensor([10., 18.]))
    """
    if (goal_low is None) != (goal_high is None):
        raise ValueError("give both goal_low and goal_high, or neither.")
    if goal_low is None:
        return None, None
    low = torch.as_tensor(goal_low, dtype=torch.float32).expand(goal_dim).clone()
    high = torch.as_tensor(goal_high, dtype=torch.float32).expand(goal_dim).clone()
    if not (low <= high).all():
        raise ValueError(f"need goal_low <= goal_high, got {low.tolist()} and {high.tolist()}.")
    return low, high


class SinusoidalTimeEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step ``k`` (Vaswani et al., 2017).

    ``emb(k) = [sin(k w_0), ..., sin(k w_{d/2-1}), cos(k w_0), ..., cos(k w_{d/2-1})]``
    with ``w_i = 10000^(-i / (d/2 - 1))``.

    Args:
        dim (int): embedding size ``d``, even and at least 4. Defaults to 16.

    Examples:
        >>> emb = SinusoidalTimeEmbedding(16)
        >>> emb(torch.tensor([1, 5, 10])).shape
        torch.Size([3, 16])
    """

    def __init__(self, dim: int = 16) -> None:
        super().__init__()
        if dim % 2 or dim < 4:
            raise ValueError(f"dim must be even and >= 4, got {dim}.")
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half) / (half - 1))
        self.register_buffer("freqs", freqs)
        self.dim = dim

    def forward(self, k: Tensor) -> Tensor:
        """Embeds ``k`` of any shape into ``(*k.shape, dim)``."""
        angles = k.to(self.freqs.dtype).unsqueeze(-1) * self.freqs
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


class GoalDenoiser(nn.Module):
    """The noise predictor ``eps_theta(g_k, s, k)`` of Eq. 8-10.

    Sizes follow the authors' maze runs: the step ``k`` goes through a sinusoidal embedding
    (``time_embed_dim``) -> Linear ``2 time_embed_dim`` -> Mish -> Linear ``time_embed_dim``;
    the input ``cat[g_k, t_emb, s]`` goes through ``num_layers`` x (Linear ``hidden_dim`` +
    Mish) and a last Linear to ``goal_dim``. ``self.net[0]`` is the first Linear layer.

    Args:
        goal_dim (int): size of the goal space.
        state_dim (int): size of the conditioning state.
        hidden_dim (int, optional): width of the hidden layers. Defaults to 256.
        num_layers (int, optional): number of hidden layers. Defaults to 3.
        time_embed_dim (int, optional): size of the step embedding. Defaults to 16.

    Examples:
        >>> denoiser = GoalDenoiser(goal_dim=2, state_dim=6)
        >>> eps = denoiser(torch.randn(8, 2), torch.randn(8, 6), torch.randint(1, 11, (8,)))
        >>> eps.shape
        torch.Size([8, 2])
    """

    def __init__(
        self,
        goal_dim: int,
        state_dim: int,
        hidden_dim: int = 256,
        num_layers: int = 3,
        time_embed_dim: int = 16,
    ) -> None:
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"num_layers must be >= 1, got {num_layers}.")
        self.goal_dim = goal_dim
        self.state_dim = state_dim
        self.time_mlp = nn.Sequential(
            SinusoidalTimeEmbedding(time_embed_dim),
            nn.Linear(time_embed_dim, 2 * time_embed_dim),
            nn.Mish(),
            nn.Linear(2 * time_embed_dim, time_embed_dim),
        )
        layers: list[nn.Module] = []
        in_dim = goal_dim + time_embed_dim + state_dim
        for _ in range(num_layers):
            layers += [nn.Linear(in_dim, hidden_dim), nn.Mish()]
            in_dim = hidden_dim
        layers.append(nn.Linear(hidden_dim, goal_dim))
        self.net = nn.Sequential(*layers)

    def forward(self, noisy_goal: Tensor, state: Tensor, k: Tensor) -> Tensor:
        """Predicts the noise in ``noisy_goal``.

        Args:
            noisy_goal (Tensor): ``g_k``, shape ``(*B, goal_dim)``.
            state (Tensor): ``s``, shape ``(*B, state_dim)``.
            k (Tensor): long tensor of steps in ``1..N``, shape ``B`` (or broadcastable to it).

        Returns:
            ``eps_theta(g_k, s, k)``, shape ``(*B, goal_dim)``.
        """
        batch_shape = noisy_goal.shape[:-1]
        t_emb = self.time_mlp(k.expand(batch_shape))
        return self.net(torch.cat([noisy_goal, t_emb, state.expand(*batch_shape, -1)], -1))


REVERSE_VARIANCES = ("beta", "posterior")
"""``GoalDiffusion(reverse_variance=)``: ``sigma_k^2`` of Eq. 9's reverse step."""


class GoalDiffusion(nn.Module):
    """Conditional DDPM over curriculum goals, ``p_theta(g_{0:N} | s)`` (Eq. 7).

    Holds the variance schedule as buffers (registered once, indexed with ``k - 1``) and a
    :class:`GoalDenoiser`. The same object is shared by the training side
    (:class:`~torchrl_dicurl.objectives.DiffusionGoalLoss`, Eq. 11) and the collection
    side (the goal proposer that samples curriculum goals without a graph).

    Args:
        denoiser (GoalDenoiser): the noise predictor ``eps_theta``.
        n_steps (int, optional): number of diffusion steps ``N``. Defaults to 10.
        schedule (str, optional): ``"vp"`` (the authors', :func:`vp_beta_schedule`) or
            ``"linear"`` (:func:`linear_beta_schedule`). Defaults to ``"vp"``.
        goal_low (float, sequence or Tensor, optional): lower bound of the goal space
            (the maze extents). Defaults to ``None`` (unbounded).
        goal_high (float, sequence or Tensor, optional): upper bound of the goal space.
            Give both bounds or neither. Defaults to ``None``.
        clip_denoised (bool, optional): clamp the predicted ``g_0`` to the bounds at each
            reverse step (as the authors do); no effect without bounds. Defaults to ``True``.
        reverse_variance (str, optional): the variance of a reverse step (Eq. 9),
            ``"beta"`` (``sigma_k^2 = beta_k``, as the paper writes it) or ``"posterior"``
            (the posterior variance ``beta~_k`` of ``q(g_{k-1} | g_k, g_0)``, the authors'
            sampler). Defaults to ``"beta"``.

    Attributes:
        goal_dim (int), state_dim (int), n_steps (int).

    Examples:
        >>> diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=6), n_steps=10,
        ...                           goal_low=[-2.0, -2.0], goal_high=[10.0, 10.0])
        >>> state = torch.randn(32, 6)
        >>> diffusion.p_losses(torch.rand(32, 2), state).shape
        torch.Size([])
        >>> goals = diffusion.sample(state)
        >>> goals.shape, bool((goals >= -2).all() and (goals <= 10).all())
        (torch.Size([32, 2]), True)
        >>> goals, chain = diffusion.sample(state, return_chain=True)
        >>> chain.shape  # g_N, ..., g_0
        torch.Size([11, 32, 2])
    """

    def __init__(
        self,
        denoiser: GoalDenoiser,
        n_steps: int = 10,
        schedule: str = "vp",
        goal_low: float | Sequence[float] | Tensor | None = None,
        goal_high: float | Sequence[float] | Tensor | None = None,
        clip_denoised: bool = True,
        reverse_variance: str = "beta",
    ) -> None:
        super().__init__()
        if reverse_variance not in REVERSE_VARIANCES:
            raise ValueError(f"reverse_variance must be one of {REVERSE_VARIANCES}, got {reverse_variance!r}.")
        if schedule not in _SCHEDULES:
            raise ValueError(f"schedule must be one of {sorted(_SCHEDULES)}, got {schedule!r}.")
        self.denoiser = denoiser
        self.goal_dim = denoiser.goal_dim
        self.state_dim = denoiser.state_dim
        self.n_steps = int(n_steps)
        self.schedule = schedule
        self.clip_denoised = clip_denoised
        self.reverse_variance = reverse_variance
        self._register_schedule(_SCHEDULES[schedule](self.n_steps))
        low, high = goal_bounds(goal_low, goal_high, self.goal_dim)
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)

    # ------------------------------------------------------------------ buffers
    def _register_schedule(self, betas: Tensor) -> None:
        betas = betas.double()
        alphas = 1.0 - betas
        alphas_cumprod = torch.cumprod(alphas, dim=0)
        alphas_cumprod_prev = torch.cat([alphas_cumprod.new_ones(1), alphas_cumprod[:-1]])
        buffers = {
            "betas": betas,
            "alphas": alphas,
            "alphas_cumprod": alphas_cumprod,
            "alphas_cumprod_prev": alphas_cumprod_prev,
            "sqrt_alphas_cumprod": alphas_cumprod.sqrt(),
            "sqrt_one_minus_alphas_cumprod": (1.0 - alphas_cumprod).sqrt(),
            "sqrt_recip_alphas_cumprod": alphas_cumprod.rsqrt(),
            "sqrt_recipm1_alphas_cumprod": (1.0 / alphas_cumprod - 1.0).sqrt(),
            # q(g_{k-1} | g_k, g_0) = N(coef1 g_0 + coef2 g_k, posterior_variance), Eq. 45
            "posterior_variance": betas * (1.0 - alphas_cumprod_prev) / (1.0 - alphas_cumprod),
            "posterior_mean_coef1": betas * alphas_cumprod_prev.sqrt() / (1.0 - alphas_cumprod),
            "posterior_mean_coef2": (1.0 - alphas_cumprod_prev)
            * alphas.sqrt()
            / (1.0 - alphas_cumprod),
        }
        for name, value in buffers.items():
            self.register_buffer(name, value.float())

    def _at(self, buffer: Tensor, k: Tensor) -> Tensor:
        """``buffer[k - 1]`` shaped ``(*k.shape, 1)`` to broadcast over the goal dimension."""
        return buffer[k - 1].unsqueeze(-1)

    def _steps(self, k: Tensor | int, batch_shape: torch.Size) -> Tensor:
        """Validates the steps ``k`` (``1..N``) and expands them to ``batch_shape``."""
        if isinstance(k, int):
            if not 1 <= k <= self.n_steps:
                raise ValueError(f"diffusion steps must lie in 1..{self.n_steps}, got {k}.")
            return torch.full(batch_shape, k, dtype=torch.long, device=self.betas.device)
        if ((k < 1) | (k > self.n_steps)).any():
            raise ValueError(f"diffusion steps must lie in 1..{self.n_steps}, got {k}.")
        return k.long().expand(batch_shape)

    def _check_dims(self, goal: Tensor | None = None, state: Tensor | None = None) -> None:
        if goal is not None and goal.shape[-1] != self.goal_dim:
            raise ValueError(
                f"goal has shape {tuple(goal.shape)}, expected last dim {self.goal_dim}."
            )
        if state is not None and state.shape[-1] != self.state_dim:
            raise ValueError(
                f"state has shape {tuple(state.shape)}, expected last dim {self.state_dim}."
            )

    # ---------------------------------------------------------- forward process
    def q_sample(self, g0: Tensor, k: Tensor, noise: Tensor | None = None) -> Tensor:
        """Samples ``g_k ~ q(g_k | g_0)`` in closed form (Eq. 19-20).

        Args:
            g0 (Tensor): clean goals, shape ``(*B, goal_dim)``.
            k (Tensor): steps in ``1..N``, shape ``B``.
            noise (Tensor, optional): ``eps ~ N(0, I)``; drawn if not given.

        Returns:
            ``sqrt(alpha_bar_k) g_0 + sqrt(1 - alpha_bar_k) eps``.
        """
        k = self._steps(k, g0.shape[:-1])
        if noise is None:
            noise = torch.randn_like(g0)
        return (
            self._at(self.sqrt_alphas_cumprod, k) * g0
            + self._at(self.sqrt_one_minus_alphas_cumprod, k) * noise
        )

    def predict_start_from_noise(self, g_k: Tensor, k: Tensor, eps: Tensor) -> Tensor:
        """Inverts Eq. 19 for ``g_0`` given the noise (Eq. 54)."""
        return self._predict_start(g_k, self._steps(k, g_k.shape[:-1]), eps)

    def _predict_start(self, g_k: Tensor, k: Tensor, eps: Tensor) -> Tensor:
        return (
            self._at(self.sqrt_recip_alphas_cumprod, k) * g_k
            - self._at(self.sqrt_recipm1_alphas_cumprod, k) * eps
        )

    def q_posterior_mean(self, g0: Tensor, g_k: Tensor, k: Tensor) -> Tensor:
        """Mean of the tractable posterior ``q(g_{k-1} | g_k, g_0)`` (Eq. 45)."""
        return self._posterior_mean(g0, g_k, self._steps(k, g_k.shape[:-1]))

    def _posterior_mean(self, g0: Tensor, g_k: Tensor, k: Tensor) -> Tensor:
        return (
            self._at(self.posterior_mean_coef1, k) * g0
            + self._at(self.posterior_mean_coef2, k) * g_k
        )

    # ---------------------------------------------------------- reverse process
    def clamp_goal(self, goal: Tensor) -> Tensor:
        """Clamps ``goal`` to ``[goal_low, goal_high]`` (identity without bounds)."""
        if self.goal_low is None:
            return goal
        return torch.clamp(goal, min=self.goal_low, max=self.goal_high)

    def p_mean(self, g_k: Tensor, state: Tensor, k: Tensor) -> Tensor:
        """Mean ``mu_theta(g_k, s, k)`` of one reverse step (Eq. 8 / 70).

        The noise prediction gives ``g_0`` (Eq. 54), which is clamped to the goal bounds
        when ``clip_denoised`` is set, then plugged into the posterior mean (Eq. 45).
        Without clamping this equals Eq. 8 exactly:
        ``(g_k - beta_k / sqrt(1 - alpha_bar_k) eps_theta) / sqrt(alpha_k)``.

        Args:
            g_k (Tensor): noisy goals, shape ``(*B, goal_dim)``.
            state (Tensor): conditioning states, shape ``(*B, state_dim)``.
            k (Tensor): steps in ``1..N``, shape ``B``.
        """
        return self._p_mean(g_k, state, self._steps(k, g_k.shape[:-1]))

    def _p_mean(self, g_k: Tensor, state: Tensor, k: Tensor) -> Tensor:
        g0 = self._predict_start(g_k, k, self.denoiser(g_k, state, k))
        if self.clip_denoised:
            g0 = self.clamp_goal(g0)
        return self._posterior_mean(g0, g_k, k)

    def p_sample(
        self, g_k: Tensor, state: Tensor, k: Tensor, noise: Tensor | None = None
    ) -> Tensor:
        """One reverse step ``g_{k-1} = mu_theta(g_k, s, k) + sigma_k eps`` (Eq. 9).

        ``sigma_k^2`` is ``beta_k`` (the paper) or the posterior variance (the authors'
        sampler), as ``reverse_variance`` says. As in the paper, no noise is added at
        ``k = 1``, so the last step is deterministic.

        Args:
            g_k (Tensor): noisy goals, shape ``(*B, goal_dim)``.
            state (Tensor): conditioning states, shape ``(*B, state_dim)``.
            k (Tensor): steps in ``1..N``, shape ``B``.
            noise (Tensor, optional): ``eps ~ N(0, I)``; drawn if not given.
        """
        k = self._steps(k, g_k.shape[:-1])
        mean = self._p_mean(g_k, state, k)
        if noise is None:
            noise = torch.randn_like(g_k)
        variance = self.betas if self.reverse_variance == "beta" else self.posterior_variance
        sigma = self._at(variance, k).sqrt() * (k > 1).unsqueeze(-1)
        return mean + sigma * noise

    def sample(
        self,
        state: Tensor,
        *,
        keep_graph: bool = False,
        return_chain: bool = False,
        generator: torch.Generator | None = None,
    ) -> Tensor | tuple[Tensor, Tensor]:
        """Runs the reverse chain ``g_N ~ N(0, I) -> ... -> g_0`` conditioned on ``state`` (Eq. 7).

        Args:
            state (Tensor): conditioning states, shape ``(*B, state_dim)``.
            keep_graph (bool, optional): keep autograd through all ``N`` steps, as Eq. 11
                needs; if ``False`` the chain runs under :func:`torch.no_grad`.
                Defaults to ``False``.
            return_chain (bool, optional): also return the chain. Defaults to ``False``.
            generator (torch.Generator, optional): source of the noise, for reproducible
                samples.

        Returns:
            the curriculum goals ``g_0``, shape ``(*B, goal_dim)``; with ``return_chain``
            the tuple ``(g_0, chain)`` where ``chain`` has shape ``(N + 1, *B, goal_dim)``
            and is ordered ``g_N, ..., g_0``.
        """
        self._check_dims(state=state)
        context = contextlib.nullcontext() if keep_graph else torch.no_grad()
        with context:
            chain = self._reverse_chain(state, generator)
        if return_chain:
            return chain[-1], torch.stack(chain)
        return chain[-1]

    def _reverse_chain(self, state: Tensor, generator: torch.Generator | None) -> list[Tensor]:
        shape = (*state.shape[:-1], self.goal_dim)

        def randn() -> Tensor:
            return torch.randn(shape, generator=generator, device=state.device, dtype=state.dtype)

        chain = [randn()]
        for k in range(self.n_steps, 0, -1):
            noise = randn() if k > 1 else torch.zeros(shape, device=state.device, dtype=state.dtype)
            chain.append(self.p_sample(chain[-1], state, k, noise=noise))
        return chain

    # -------------------------------------------------------------------- loss
    def p_losses(
        self,
        g0: Tensor,
        state: Tensor,
        *,
        k: Tensor | None = None,
        noise: Tensor | None = None,
    ) -> Tensor:
        """Simplified noise-prediction loss ``L_d`` (Eq. 10).

        ``E_{k ~ U{1..N}, eps ~ N(0, I)} ||eps - eps_theta(sqrt(alpha_bar_k) g_0 +
        sqrt(1 - alpha_bar_k) eps, s, k)||^2``, averaged over the batch *and* the goal
        dimensions (i.e. Eq. 10 divided by ``goal_dim``, the usual MSE convention).

        Args:
            g0 (Tensor): goals from the replay buffer (achieved goals), ``(*B, goal_dim)``.
            state (Tensor): the states they were achieved from, ``(*B, state_dim)``.
            k (Tensor, optional): steps to use instead of uniform draws, shape ``B``.
            noise (Tensor, optional): noise to use instead of fresh draws.

        Returns:
            a scalar tensor.
        """
        self._check_dims(g0, state)
        if state.shape[:-1] != g0.shape[:-1]:
            raise ValueError(
                f"goal {tuple(g0.shape)} and state {tuple(state.shape)} batch shapes differ."
            )
        if k is None:
            k = torch.randint(1, self.n_steps + 1, g0.shape[:-1], device=g0.device)
        if noise is None:
            noise = torch.randn_like(g0)
        g_k = self.q_sample(g0, k, noise)
        return (self.denoiser(g_k, state, k) - noise).pow(2).mean()
