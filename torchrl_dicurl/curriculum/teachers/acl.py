"""ACL: an Exp3.S bandit over a grid of goal cells, rewarded by learning progress.

Graves, Bellemare, Menick, Munos, Kavukcuoglu, *Automated Curriculum Learning for Neural
Networks*, ICML 2017, in the reward-progress form of the CURROT repository's port, as
``../shared/BASELINES.md`` section 4.8 sets it out:

1. the goal box is cut into ``bins`` cells per dimension, one bandit arm each;
2. an arm is drawn from ``p = (1 - eps) softmax(w) + eps / N``; its goal is the cell centre
   plus uniform jitter of half a cell;
3. after the episode the arm's reward is the progress ``|R - R_prev(arm)|`` (0 on its first
   visit), scaled to ``[-1, 1]`` by the running min and max of all rewards seen (0 while they
   are equal);
4. Exp3.S: ``w_arm += eta * r / p_arm``, then ``w <- log((1 - a_t) e^w + a_t mean(e^w))``
   with ``a_t = 1 / t``, in log space.

Goal ids are arm indices, so the feedback names the arm of each episode.
"""
from __future__ import annotations

import math

import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import NO_GOAL_ID, EpisodeFeedback, GoalProposer, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box

__all__ = ["ACLGoalProposer"]


class ACLGoalProposer(GoalProposer):
    """ACL (Exp3.S over goal cells) on the curriculum contract.

    Dimensions of zero width (FetchPush's pinned z) get one cell. All state is in registered
    buffers (``state_dict()`` checkpoints it); arms and jitter come from torch's global RNG.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.

    Keyword Args:
        bins: cells per dimension (CURROT maze: 20, so 400 arms for 2-D goals).
        eta: Exp3.S learning rate (0.05).
        eps: the uniform share of the arm distribution (0.2).

    Examples:
        >>> import torch
        >>> teacher = ACLGoalProposer([0.0, 0.0], [1.0, 1.0], bins=4)
        >>> goals, arms = teacher.propose_with_ids(torch.zeros(3, 2))
        >>> teacher.n_arms, goals.shape, bool((arms < 16).all())
        (16, torch.Size([3, 2]), True)
    """

    def __init__(self, goal_low: Bound, goal_high: Bound, *, bins: int = 20, eta: float = 0.05,
                 eps: float = 0.2) -> None:
        super().__init__()
        if bins < 1:
            raise ValueError(f"bins must be >= 1, got {bins}")
        if eta <= 0:
            raise ValueError(f"eta must be positive, got {eta}")
        if not 0.0 <= eps <= 1.0:
            raise ValueError(f"eps must be in [0, 1], got {eps}")
        low, high = required_goal_box("ACL", goal_low, goal_high)
        self.goal_dim, self.eta, self.eps = low.numel(), eta, eps
        per_dim = torch.where(high > low, bins, 1)
        cell = (high - low) / per_dim
        axes = [low[i] + cell[i] * (torch.arange(int(per_dim[i])) + 0.5) for i in range(self.goal_dim)]
        centres = torch.cartesian_prod(*axes).reshape(-1, self.goal_dim)  # "ij" order; ids say which
        self.n_arms = len(centres)
        self.register_buffer("centres", centres)
        self.register_buffer("half_cell", cell / 2)
        self.register_buffer("log_weights", torch.zeros(self.n_arms))
        self.register_buffer("last_return", torch.zeros(self.n_arms))
        self.register_buffer("visited", torch.zeros(self.n_arms, dtype=torch.bool))
        self.register_buffer("reward_range", torch.tensor([math.inf, -math.inf]))  # running min, max
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    def arm_probabilities(self) -> Tensor:
        """``p = (1 - eps) softmax(w) + eps / N``."""
        return (1 - self.eps) * torch.softmax(self.log_weights, 0) + self.eps / self.n_arms

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        return self.propose_with_ids(task_goal, achieved_goal)[0]

    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """A cell per goal drawn from the arm distribution, plus uniform jitter within the cell."""
        check_task_goal(task_goal, self.goal_dim)
        arms = torch.multinomial(self.arm_probabilities(), task_goal.shape[0], replacement=True)
        jitter = (2 * torch.rand(len(arms), self.goal_dim, device=self.centres.device) - 1) * self.half_cell
        goals = self.centres[arms] + jitter
        return goals.to(device=task_goal.device, dtype=task_goal.dtype), arms.to(task_goal.device)

    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """One Exp3.S step per finished episode on its arm (episodes without one are skipped)."""
        for arm, ret in zip(feedback.goal_ids.tolist(), feedback.discounted_returns.tolist()):
            if arm == NO_GOAL_ID:
                continue
            self._exp3s_step(int(arm), self._progress(int(arm), float(ret)))
        return {"curriculum/acl_max_arm_probability": float(self.arm_probabilities().max())}

    def _progress(self, arm: int, ret: float) -> float:
        """``|R - R_prev(arm)|`` (0 on a first visit), scaled to [-1, 1] by the running range."""
        progress = abs(ret - float(self.last_return[arm])) if bool(self.visited[arm]) else 0.0
        self.last_return[arm], self.visited[arm] = ret, True
        low, high = min(float(self.reward_range[0]), progress), max(float(self.reward_range[1]), progress)
        self.reward_range.copy_(torch.tensor([low, high]))
        return 0.0 if high == low else 2 * (progress - low) / (high - low) - 1

    def _exp3s_step(self, arm: int, reward: float) -> None:
        p = self.arm_probabilities()[arm]
        self.log_weights[arm] += self.eta * reward / p
        self.updates += 1
        alpha = 1.0 / int(self.updates)
        mixed = torch.logsumexp(self.log_weights, 0) - math.log(self.n_arms) + math.log(alpha)
        kept = self.log_weights + math.log(1 - alpha) if alpha < 1 else torch.full_like(self.log_weights, -math.inf)
        self.log_weights.copy_(torch.logaddexp(kept, mixed))

    def curriculum_goals(self) -> Tensor:
        """The cell centres of the ten most likely arms."""
        return self.centres[self.arm_probabilities().topk(min(10, self.n_arms)).indices]
