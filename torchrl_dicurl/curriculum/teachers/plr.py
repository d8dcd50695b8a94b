"""PLR: prioritized level replay over a buffer of goals, scored by positive value loss.

Jiang, Grefenstette, Rocktäschel, *Prioritized Level Replay*, ICML 2021, in the continuous-goal
form of the CURROT repository's port, as ``../shared/BASELINES.md`` section 4.7 sets it out:

1. a buffer of at most ``buffer_size`` goals, each with a score ``S_i``, the best return seen on
   it ``R_max,i`` and a staleness ``C_i``;
2. at reset, with probability ``replay_rate`` (and once the buffer holds a goal) a buffer goal
   is replayed, slot ``i`` drawn from ``(1 - rho) P_S + rho P_C`` with
   ``P_S ∝ (1 / rank_i)^(1 / beta)`` (rank 1: the highest score) and ``P_C ∝ C_i``; otherwise a
   new goal is drawn uniformly in the goal box;
3. after the episode, with ``R`` its discounted return and ``V(s_t)`` the value of each of its
   states up to its first success (where the reference's episodes end): a replayed goal gets
   ``R_max,i <- max(R_max,i, R)`` and ``S_i = mean_t max(R_max,i - V(s_t), 0)``; a new goal's
   ``S = mean_t max(R - V(s_t), 0)`` enters the buffer if it has room, or replaces the lowest
   score if ``S`` is larger;
4. every feedback event adds 1 to all staleness counters and zeroes the updated slot's.

``V`` is the teacher's own value network on ``[observation, goal]`` (3 x 128 ReLU, Adam 3e-4),
trained, as the reference, every ``value_every`` fed-back steps for 10 epochs of 32 minibatches
on the sparse return's value targets: unlike the agent's critic (trained on the AIM reward in
the maze recipe) it is in the units of ``R``. The targets are discounted returns-to-go (GAE with
``lambda = 1``; the reference uses 0.995), a timed-out episode not bootstrapped.

Goal ids are buffer slots (``-1`` for a new goal); a replayed goal is handed out without noise,
so an episode whose slot has since been given to another goal counts as a new goal.
"""
from __future__ import annotations

import logging
from typing import Any

import torch
from torch import Tensor, nn

from torchrl_dicurl.curriculum.contract import NO_GOAL_ID, EpisodeFeedback, GoalProposer, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box, uniform_in_box

logger = logging.getLogger(__name__)

__all__ = ["PLRGoalProposer", "replay_distribution"]


def replay_distribution(scores: Tensor, staleness: Tensor, beta: float, rho: float) -> Tensor:
    """``(1 - rho) P_S + rho P_C`` over the given slots.

    ``P_S ∝ (1 / rank)^(1 / beta)``, ranks from 1 (the highest score; ties by slot), computed in
    log space: ``beta = 0.15`` puts ~99 % of ``P_S`` on the top two ranks and overflows plainly.
    ``P_C ∝ staleness``, uniform while every staleness is 0.

    Examples:
        >>> import torch
        >>> p = replay_distribution(torch.tensor([0.1, 0.9, 0.5]), torch.tensor([0.0, 0.0, 4.0]), 1.0, 0.5)
        >>> [round(v, 3) for v in p.tolist()]
        [0.091, 0.273, 0.636]
    """
    ranks = torch.empty_like(scores)
    ranks[scores.argsort(descending=True, stable=True)] = torch.arange(1, len(scores) + 1, dtype=scores.dtype)
    by_score = torch.softmax(-torch.log(ranks) / beta, 0)
    total = staleness.sum()
    by_staleness = staleness / total if total > 0 else torch.full_like(staleness, 1 / len(staleness))
    return (1 - rho) * by_score + rho * by_staleness


class PLRGoalProposer(GoalProposer):
    """PLR on the curriculum contract: goals replayed by score and staleness, or new uniform ones.

    Needs every step's observation in the feedback (:attr:`needs_observations`); the hook asks
    the tracker for them. The buffer is in registered buffers, the value network is a
    submodule, its optimiser and the steps waiting to train it are extra state, so
    ``state_dict()`` checkpoints everything. Randomness comes from torch's global RNG.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.
        obs_dim: the observation size the value network reads.

    Keyword Args:
        gamma: the discount of the value targets (the agent's; the feedback's returns use it too).
        replay_rate: probability of replaying a buffer goal (CURROT maze, SAC: 0.55).
        buffer_size: goals kept (100).
        beta: the rank temperature (0.15).
        rho: the staleness share (0.45).
        value_every: fed-back steps between value-network trainings (2048).
        hidden_dim: the value network's width (128, three layers).

    Examples:
        >>> import torch
        >>> teacher = PLRGoalProposer([0.0, 0.0], [1.0, 1.0], obs_dim=4)
        >>> goals, ids = teacher.propose_with_ids(torch.zeros(3, 2))  # an empty buffer: new goals
        >>> goals.shape, ids.tolist()
        (torch.Size([3, 2]), [-1, -1, -1])
    """

    needs_observations = True

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        obs_dim: int,
        *,
        gamma: float = 0.99,
        replay_rate: float = 0.55,
        buffer_size: int = 100,
        beta: float = 0.15,
        rho: float = 0.45,
        value_every: int = 2048,
        hidden_dim: int = 128,
    ) -> None:
        super().__init__()
        for name, value in (("replay_rate", replay_rate), ("rho", rho), ("gamma", gamma)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {value}")
        for name, value in (("obs_dim", obs_dim), ("buffer_size", buffer_size), ("beta", beta),
                            ("value_every", value_every), ("hidden_dim", hidden_dim)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        low, high = required_goal_box("PLR", goal_low, goal_high)
        d = low.numel()
        self.goal_dim, self.gamma, self.replay_rate, self.beta, self.rho = d, gamma, replay_rate, beta, rho
        self.value_every = value_every
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.register_buffer("goals", torch.zeros(buffer_size, d))
        self.register_buffer("scores", torch.zeros(buffer_size))
        self.register_buffer("max_returns", torch.zeros(buffer_size))
        self.register_buffer("staleness", torch.zeros(buffer_size))
        self.register_buffer("size", torch.zeros((), dtype=torch.long))
        layers: list[nn.Module] = []
        for width_in in (obs_dim + d, hidden_dim, hidden_dim):
            layers += [nn.Linear(width_in, hidden_dim), nn.ReLU()]
        self.value = nn.Sequential(*layers, nn.Linear(hidden_dim, 1))
        self.value_optimizer = torch.optim.Adam(self.value.parameters(), lr=3e-4, eps=1e-5)
        self._waiting: list[tuple[Tensor, Tensor]] = []  # (value inputs, targets) not trained on yet

    @property
    def buffer_size(self) -> int:
        return len(self.goals)

    # ------------------------------------------------------------------ propose
    def replay_probabilities(self) -> Tensor:
        """The replay distribution over the filled slots."""
        n = int(self.size)
        return replay_distribution(self.scores[:n], self.staleness[:n], self.beta, self.rho)

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        return self.propose_with_ids(task_goal, achieved_goal)[0]

    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """A replayed buffer goal (its slot the id) with probability ``replay_rate``, else a new one."""
        check_task_goal(task_goal, self.goal_dim)
        n, device = task_goal.shape[0], self.goals.device
        goals = uniform_in_box(n, self.goal_low, self.goal_high)
        ids = torch.full((n,), NO_GOAL_ID, dtype=torch.long, device=device)
        if int(self.size) > 0:
            replay = torch.rand(n, device=device) < self.replay_rate
            slots = torch.multinomial(self.replay_probabilities(), n, replacement=True)
            goals = torch.where(replay[:, None], self.goals[slots], goals)
            ids = torch.where(replay, slots, ids)
        return goals.to(device=task_goal.device, dtype=task_goal.dtype), ids.to(task_goal.device)

    def curriculum_goals(self) -> Tensor:
        """The buffer's goals."""
        return self.goals[: int(self.size)]

    # ------------------------------------------------------------------ update
    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """Scores, inserts and ages goals for each finished episode; trains ``V`` when due."""
        if not len(feedback):
            return {}
        if feedback.observations is None:
            raise ValueError("PLR needs every step's observation: build the EpisodeFeedbackTracker with keep_observations=True")
        device = self.goals.device
        observations, goals = feedback.observations.to(device), feedback.goals.to(device).float()
        inputs = torch.cat([observations, goals[:, None].expand(-1, observations.shape[1], -1)], dim=-1)
        scored = _scored_steps(feedback).to(device)
        steps = torch.arange(observations.shape[1], device=device) < scored[:, None]
        with torch.no_grad():
            values = self.value(inputs).squeeze(-1)
        for i in range(len(feedback)):
            self._score(goals[i], int(feedback.goal_ids[i]), float(feedback.discounted_returns[i]), values[i, steps[i]])
        self._waiting.append((inputs[steps], self._targets(feedback, steps)[steps]))
        stats = {"curriculum/plr_buffer_size": float(self.size), "curriculum/plr_mean_score": float(self.scores[: int(self.size)].mean())}
        if sum(len(t) for _, t in self._waiting) >= self.value_every:
            stats["curriculum/plr_value_loss"] = self._train_value()
        return stats

    def _score(self, goal: Tensor, slot: int, ret: float, values: Tensor) -> None:
        replayed = slot != NO_GOAL_ID and slot < int(self.size) and bool((self.goals[slot] == goal).all())
        if replayed:
            self.max_returns[slot] = max(float(self.max_returns[slot]), ret)
            self.scores[slot] = (self.max_returns[slot] - values).clamp(min=0).mean()
        else:
            slot = self._insert(goal, ret, float((ret - values).clamp(min=0).mean()))
        self.staleness += 1
        if slot != NO_GOAL_ID:
            self.staleness[slot] = 0

    def _insert(self, goal: Tensor, ret: float, score: float) -> int:
        """The slot a new goal enters (the next free one, or the lowest score's if it beats it), or -1."""
        n = int(self.size)
        if n < self.buffer_size:
            slot = n
            self.size += 1
        else:
            slot = int(self.scores.argmin())
            if score <= float(self.scores[slot]):
                return NO_GOAL_ID
        self.goals[slot], self.scores[slot], self.max_returns[slot] = goal, score, ret
        return slot

    def _targets(self, feedback: EpisodeFeedback, steps: Tensor) -> Tensor:
        """``(n, T)`` discounted sparse returns-to-go: ``-(1 - gamma^(b - t)) / (1 - gamma)`` with
        ``b`` the steps before the first success (0 from it on)."""
        before = -feedback.returns.to(steps.device)[:, None]
        left = (before - torch.arange(steps.shape[1], device=steps.device)).clamp(min=0)
        if self.gamma == 1:
            return -left
        return -(1 - self.gamma**left) / (1 - self.gamma)

    def _train_value(self, epochs: int = 10, minibatches: int = 32) -> float:
        inputs = torch.cat([x for x, _ in self._waiting])
        targets = torch.cat([t for _, t in self._waiting])
        self._waiting = []
        size = max(1, len(inputs) // minibatches)
        for _ in range(epochs):
            for batch in torch.randperm(len(inputs), device=inputs.device).split(size):
                loss = (self.value(inputs[batch]).squeeze(-1) - targets[batch]).square().mean()
                self.value_optimizer.zero_grad()
                loss.backward()
                self.value_optimizer.step()
        logger.debug("PLR value network: loss %.3f on %d steps", float(loss.detach()), len(inputs))
        return float(loss.detach())

    # ------------------------------------------------------------------ checkpointing
    def get_extra_state(self) -> dict[str, Any]:
        return {"value_optimizer": self.value_optimizer.state_dict(), "waiting": list(self._waiting)}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.value_optimizer.load_state_dict(state["value_optimizer"])
        self._waiting = list(state["waiting"])


def _scored_steps(feedback: EpisodeFeedback) -> Tensor:
    """``(n,)`` steps of each episode that PLR scores and trains ``V`` on: up to and including
    the first success. The reference's episodes end there; with residual goals they go on, and
    the later steps (the goal reached, the agent gone on elsewhere) would dilute the score and
    teach ``V`` a return of 0 far from the goal."""
    return torch.minimum(feedback.lengths, (-feedback.returns).long() + 1)
