"""ALP-GMM: goals sampled where the absolute learning progress is (Portelas et al., CoRL 2019).

Portelas, Colas, Hofmann, Oudeyer, *Teacher algorithms for curriculum learning of Deep RL in
continuously parameterized environments*, CoRL 2019. The update rule and the maze settings
follow ``../shared/BASELINES.md`` section 4.4 (the CURROT repository's defaults):

1. each finished episode ``(g, R)`` gets ``ALP = |R - R(g')|``, ``g'`` the nearest of the last
   ``history`` episodes' goals (0 until 6 episodes exist);
2. every ``fit_every`` episodes (the first ``fit_every`` are uniform: the bootstrap), Gaussian
   mixtures with 2..``max_components`` full-covariance components are fitted on the last
   ``fit_window`` vectors ``[g, ALP]`` and the best by AIC is kept;
3. a goal is, with probability ``uniform_prob`` (and before the first fit), uniform in the
   goal box; otherwise drawn from component ``j`` with probability proportional to its mean
   ALP, the ALP coordinate dropped, clipped to the box.

Unlike the CURROT port, the mixture is fitted on goals scaled to ``[0, 1]^d`` and on ALP
divided by the range of the returns seen: unscaled, ALP (up to ~100 for discounted -1 returns)
outweighs the coordinates and the components follow ALP magnitude, not places.
"""
from __future__ import annotations

import logging

import numpy as np
import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import EpisodeFeedback, GoalProposer, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box

logger = logging.getLogger(__name__)

__all__ = ["ALPGMMGoalProposer"]

MIN_EPISODES_FOR_ALP = 6


class ALPGMMGoalProposer(GoalProposer):
    """ALP-GMM on the curriculum contract: feedback per episode, a mixture refit every 200.

    All state (the episode history, the fitted mixture) is in registered buffers, so
    ``state_dict()`` checkpoints it. Sampling uses torch's global RNG; the fits use
    scikit-learn's ``GaussianMixture`` with a seed derived from the fit count.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.

    Keyword Args:
        fit_every: episodes between fits, also the uniform bootstrap (CURROT maze: 200).
        history: episodes the nearest-goal ALP looks back over (500).
        fit_window: most recent ``[g, ALP]`` vectors a fit uses (200).
        max_components: the largest mixture tried (10; the smallest is 2).
        uniform_prob: probability of a uniform goal once a mixture exists (0.2).
        reg_covar: scikit-learn's covariance regulariser.

    Examples:
        >>> import torch
        >>> teacher = ALPGMMGoalProposer([0.0, 0.0], [1.0, 1.0], fit_every=10)
        >>> teacher.propose(torch.zeros(4, 2)).shape  # the bootstrap: uniform in the box
        torch.Size([4, 2])
    """

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        *,
        fit_every: int = 200,
        history: int = 500,
        fit_window: int = 200,
        max_components: int = 10,
        uniform_prob: float = 0.2,
        reg_covar: float = 1e-6,
    ) -> None:
        super().__init__()
        low, high = required_goal_box("ALP-GMM", goal_low, goal_high)
        if not bool((high > low).any()):
            raise ValueError("ALP-GMM needs a goal box with goal_high > goal_low in some dimension")
        for name, value in (("fit_every", fit_every), ("history", history), ("fit_window", fit_window)):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if max_components < 2:
            raise ValueError(f"max_components must be >= 2, got {max_components}")
        if not 0.0 <= uniform_prob <= 1.0:
            raise ValueError(f"uniform_prob must be in [0, 1], got {uniform_prob}")
        d = low.numel()
        self.goal_dim, self.fit_every, self.history, self.fit_window = d, fit_every, history, fit_window
        self.max_components, self.uniform_prob, self.reg_covar = max_components, uniform_prob, reg_covar
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        # a pinned dimension (FetchPush's z) scales by 1: its scaled value stays 0
        self.register_buffer("goal_width", torch.where(high > low, high - low, torch.ones_like(low)))
        size = max(history, fit_window)
        self.register_buffer("goals", torch.zeros(size, d))  # scaled to [0, 1]; a ring buffer
        self.register_buffer("returns", torch.zeros(size))
        self.register_buffer("alps", torch.zeros(size))
        self.register_buffer("episodes", torch.zeros((), dtype=torch.long))
        self.register_buffer("weights", torch.zeros(max_components))  # 0 for unused components
        self.register_buffer("means", torch.zeros(max_components, d))
        self.register_buffer("scale_tril", torch.eye(d).repeat(max_components, 1, 1))
        self.register_buffer("fits", torch.zeros((), dtype=torch.long))

    # ------------------------------------------------------------------ propose
    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Goals from the mixture (uniform with ``uniform_prob``, and before the first fit)."""
        check_task_goal(task_goal, self.goal_dim)
        n = task_goal.shape[0]
        unit = torch.rand(n, self.goal_dim, device=self.goals.device)
        if int(self.fits) > 0 and float(self.weights.sum()) > 0:
            from_gmm = torch.rand(n, device=unit.device) >= self.uniform_prob
            component = torch.multinomial(self.weights, n, replacement=True)
            noise = torch.randn(n, self.goal_dim, 1, device=unit.device)
            drawn = self.means[component] + (self.scale_tril[component] @ noise).squeeze(-1)
            unit = torch.where(from_gmm[:, None], drawn, unit)
        goals = self.goal_low + unit.clamp(0.0, 1.0) * (self.goal_high - self.goal_low)  # pinned dims: low
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)

    # ------------------------------------------------------------------ update
    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """ALP of each finished episode; a refit every ``fit_every`` episodes."""
        stats: dict[str, float] = {}
        scaled = (feedback.goals.to(self.goals) - self.goal_low) / self.goal_width
        for goal, ret in zip(scaled, feedback.discounted_returns.to(self.returns)):
            self._record(goal, ret)
            if int(self.episodes) % self.fit_every == 0:
                stats = self.fit()
        return stats

    def _record(self, goal: Tensor, ret: Tensor) -> None:
        n = int(self.episodes)
        past = min(n, self.history)
        alp = torch.zeros(())
        if n >= MIN_EPISODES_FOR_ALP:
            slots = torch.arange(n - past, n) % len(self.goals)
            # nearest in the goal space itself (the reference's KD-tree), not in the unit box
            nearest = slots[((self.goals[slots] - goal) * self.goal_width).norm(dim=-1).argmin()]
            alp = (ret - self.returns[nearest]).abs()
        slot = n % len(self.goals)
        self.goals[slot], self.returns[slot], self.alps[slot] = goal, ret, alp
        self.episodes += 1

    def fit(self) -> dict[str, float]:
        """Fits the mixtures on the last ``fit_window`` ``[g, ALP]`` and keeps the best by AIC."""
        from sklearn.mixture import GaussianMixture

        n = int(self.episodes)
        slots = torch.arange(max(0, n - self.fit_window), n) % len(self.goals)
        kept = torch.arange(max(0, n - self.history), n) % len(self.goals)
        spread = float(self.returns[kept].max() - self.returns[kept].min())
        alp = self.alps[slots] / (spread if spread > 0 else 1.0)
        data = torch.cat([self.goals[slots], alp[:, None]], dim=1).double().cpu().numpy()
        ks = range(2, min(self.max_components, len(data) - 1) + 1)
        if not ks:
            return {}
        gmms = [GaussianMixture(k, covariance_type="full", reg_covar=self.reg_covar,
                                random_state=int(self.fits) * 100 + k).fit(data) for k in ks]
        best = min(gmms, key=lambda g: g.aic(data))
        k = best.n_components
        mean_alp = np.clip(best.means_[:, -1], 0.0, None)
        # no progress anywhere: every component alike (the reference's proportional_choice)
        weights = mean_alp / mean_alp.sum() if mean_alp.sum() > 0 else np.full(k, 1.0 / k)
        covariances = torch.as_tensor(best.covariances_[:, :-1, :-1], dtype=torch.float64)
        self.weights.zero_()
        self.weights[:k] = torch.as_tensor(weights, dtype=torch.float32)
        self.means[:k] = torch.as_tensor(best.means_[:, :-1], dtype=torch.float32)
        self.scale_tril[:k] = torch.linalg.cholesky(covariances).float()
        self.fits += 1
        logger.info("ALP-GMM fit %d: %d components, mean ALP %.3f", int(self.fits), k, float(alp.mean()))
        return {"curriculum/alp_gmm_components": float(k), "curriculum/mean_alp": float(alp.mean())}

    def curriculum_goals(self) -> Tensor | None:
        """The mixture's component means (goal space), the used components only."""
        if int(self.fits) == 0:
            return None
        used = self.weights > 0
        return self.goal_low + self.means[used] * (self.goal_high - self.goal_low)
