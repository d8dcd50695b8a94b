"""VDS: goals where an ensemble of Q-functions disagrees (value disagreement sampling).

Zhang, Abbeel, Pinto, *Automatic Curriculum Learning through Value Disagreement*, NeurIPS
2020, with the CURROT repository's maze settings, as ``../shared/BASELINES.md`` section 4.6
sets them out. Every ``refresh_every`` episodes:

1. an ensemble of ``members`` Q-functions ``Q_k(s, g, a)`` (3 x 128 tanh) is trained by TD on
   the agent's stored transitions, not relabelled, with their sparse reward:
   ``r + gamma (1 - d) Q_k(s', g, a')``, ``a'`` from the agent's stochastic policy, each member
   bootstrapping from itself (no target network) on its own mini-batch, ``epochs x batches``
   Adam steps;
2. ``candidates`` goals are drawn uniformly in the goal box (walls included) and scored by the
   disagreement ``std_k Q_k(s_0, g, pi(s_0, g))`` at an initial state of a pooled episode;
3. until the next refresh, goals are drawn from the candidates with probability proportional
   to the disagreement (uniform in the box before the first refresh, and uniform over the
   candidates if every disagreement is 0).

The reference trains on its own 50,000-transition buffer; here the mini-batches come from the
agent's replay buffer (``RefreshContext.sample_stored``), terminated where their goal is reached
(the maze's rule: episodes with residual goals go on past it and store no termination). Inputs
are standardised with the statistics of the first training batch.
"""
from __future__ import annotations

import logging
import math

import torch
from torch import Tensor, nn

from torchrl_dicurl.curriculum.contract import GoalProposer, RefreshContext, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box, uniform_in_box
from torchrl_dicurl.objectives.common import agent_action

logger = logging.getLogger(__name__)

__all__ = ["VDS_REFRESH_STEPS", "EnsembleQ", "VDSGoalProposer"]

VDS_REFRESH_STEPS = 10_000
"""Env steps between the reference's refreshes (the recipes divide it by the horizon)."""


class EnsembleQ(nn.Module):
    """``members`` MLPs evaluated at once: ``(members, B, in)`` or ``(B, in)`` -> ``(members, B)``.

    Examples:
        >>> import torch
        >>> EnsembleQ(5, 8)(torch.zeros(3, 8)).shape
        torch.Size([5, 3])
    """

    def __init__(self, members: int, in_dim: int, hidden_dim: int = 128, layers: int = 3) -> None:
        super().__init__()
        sizes = [in_dim, *([hidden_dim] * layers), 1]
        self.members = members
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for width_in, width_out in zip(sizes[:-1], sizes[1:]):
            bound = 1 / math.sqrt(width_in)  # nn.Linear's default initialisation, per member
            self.weights.append(nn.Parameter(torch.empty(members, width_in, width_out).uniform_(-bound, bound)))
            self.biases.append(nn.Parameter(torch.empty(members, 1, width_out).uniform_(-bound, bound)))

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim == 2:
            x = x.expand(self.members, -1, -1)
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(bias, x, weight)
            if i < len(self.weights) - 1:
                x = torch.tanh(x)
        return x.squeeze(-1)


class VDSGoalProposer(GoalProposer):
    """VDS on the curriculum contract: a Q ensemble trained and candidates scored at each refresh.

    Reads the agent's actor through :class:`RefreshContext` (``agent_loss``). The candidates,
    their weights and the input statistics are registered buffers, the ensemble a submodule and
    its Adam state extra state, so ``state_dict()`` checkpoints everything.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.
        obs_dim, action_dim: the sizes the ensemble reads.

    Keyword Args:
        members: ensemble size (CURROT maze: 5).
        gamma: the TD discount (the agent's).
        lr: Adam's learning rate (5e-4).
        epochs, batches: training steps per refresh, ``epochs x batches`` (10 x 80).
        batch_size: most transitions per member per step (626: the reference's full buffer of
            50,000 / 80 + 1); below it, the reference's ``stored / batches + 1``.
        candidates: goals scored per refresh (1000).
        refresh_every: episodes between refreshes (100: the reference's 10,000 steps at the
            maze's 100-step episodes; the recipes pass ``VDS_REFRESH_STEPS // horizon``).

    Examples:
        >>> import torch
        >>> teacher = VDSGoalProposer([0.0, 0.0], [1.0, 1.0], obs_dim=6, action_dim=2)
        >>> teacher.propose(torch.zeros(3, 2)).shape  # uniform in the box before the first refresh
        torch.Size([3, 2])
    """

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        obs_dim: int,
        action_dim: int,
        *,
        members: int = 5,
        gamma: float = 0.99,
        lr: float = 5e-4,
        epochs: int = 10,
        batches: int = 80,
        batch_size: int = 626,
        candidates: int = 1000,
        refresh_every: int = 100,
    ) -> None:
        super().__init__()
        low, high = required_goal_box("VDS", goal_low, goal_high)
        if members < 2:
            raise ValueError(f"members must be >= 2 (a disagreement needs two), got {members}")
        for name, value in (("obs_dim", obs_dim), ("action_dim", action_dim), ("epochs", epochs),
                            ("batches", batches), ("batch_size", batch_size), ("candidates", candidates),
                            ("refresh_every", refresh_every)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        d = low.numel()
        self.goal_dim, self.gamma, self.epochs, self.batches, self.batch_size = d, gamma, epochs, batches, batch_size
        self.refresh_every = refresh_every
        in_dim = obs_dim + d + action_dim
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.register_buffer("candidates", torch.zeros(candidates, d))
        self.register_buffer("weights", torch.zeros(candidates))
        self.register_buffer("refreshes", torch.zeros((), dtype=torch.long))
        self.register_buffer("input_mean", torch.zeros(in_dim))
        self.register_buffer("input_std", torch.ones(in_dim))
        self.ensemble = EnsembleQ(members, in_dim)
        self.optimizer = torch.optim.Adam(self.ensemble.parameters(), lr=lr)

    # ------------------------------------------------------------------ propose
    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """Candidates drawn in proportion to their disagreement (uniform in the box before any)."""
        check_task_goal(task_goal, self.goal_dim)
        n = task_goal.shape[0]
        if int(self.refreshes) == 0:
            goals = uniform_in_box(n, self.goal_low, self.goal_high)
        else:
            weights = self.weights if float(self.weights.sum()) > 0 else torch.ones_like(self.weights)
            goals = self.candidates[torch.multinomial(weights, n, replacement=True)]
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)

    def curriculum_goals(self) -> Tensor | None:
        """The 20 candidates of most disagreement."""
        if int(self.refreshes) == 0:
            return None
        return self.candidates[self.weights.topk(min(20, len(self.weights))).indices]

    # ------------------------------------------------------------------ refresh
    def ready(self, ctx: RefreshContext) -> bool:
        """Once the replay buffer holds a transition and an episode is pooled."""
        return len(ctx.replay_buffer) > 0 and len(ctx.pool) > 0

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """Trains the ensemble on stored transitions, then scores fresh candidates."""
        if ctx.agent_loss is None:
            raise ValueError("VDS reads the agent's actor: give the hook the agent's loss")
        loss = self._train(ctx)
        disagreement = self._score(ctx)
        self.refreshes += 1
        return {"curriculum/vds_ensemble_loss": loss, "curriculum/vds_mean_disagreement": float(disagreement.mean())}

    def q_values(self, observation: Tensor, goal: Tensor, action: Tensor) -> Tensor:
        """``(members, *B)`` the ensemble's values."""
        x = self._inputs(observation, goal, action)
        return self.ensemble(x.reshape(-1, x.shape[-1])).reshape(self.ensemble.members, *x.shape[:-1])

    def _inputs(self, observation: Tensor, goal: Tensor, action: Tensor) -> Tensor:
        return (torch.cat([observation, goal, action], dim=-1) - self.input_mean) / self.input_std

    def member_batch(self, stored: int) -> int:
        """Transitions per member per step with ``stored`` in the buffer: the reference's
        ``stored / batches + 1`` (an epoch of ``batches`` steps covers its buffer), at most
        ``batch_size``."""
        return min(self.batch_size, stored // self.batches + 1)

    def _train(self, ctx: RefreshContext) -> float:
        members, size = self.ensemble.members, self.member_batch(len(ctx.replay_buffer))

        def per_member(t: Tensor) -> Tensor:
            return t.reshape(members, size, *t.shape[1:])

        for step in range(self.epochs * self.batches):
            batch = ctx.sample_stored(members * size, terminate_on_success=True)
            batch = batch.to(self.candidates.device)
            obs, goal = batch["observation"].float(), batch["desired_goal"].float()
            action, next_obs = batch["action"].float(), batch["next", "observation"].float()
            if int(self.refreshes) == 0 and step == 0:
                inputs = torch.cat([obs, goal, action], dim=-1)
                self.input_mean.copy_(inputs.mean(0))
                self.input_std.copy_(inputs.std(0).clamp(min=1e-3))
            reward = per_member(batch["next", "reward"].float().reshape(-1))
            done = per_member(batch["next", "terminated"].float().reshape(-1))
            with torch.no_grad():
                next_action = agent_action(ctx.agent_loss, next_obs, goal, random_action=True)
                next_q = self.ensemble(per_member(self._inputs(next_obs, goal, next_action)))
                target = reward + self.gamma * (1 - done) * next_q  # each member bootstraps from itself
            loss = (self.ensemble(per_member(self._inputs(obs, goal, action))) - target).square().mean()
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        return float(loss.detach())

    def _score(self, ctx: RefreshContext) -> Tensor:
        n = len(self.candidates)
        device = self.candidates.device
        goals = uniform_in_box(n, self.goal_low, self.goal_high)
        episodes = list(ctx.pool.episodes)
        starts = torch.stack([episodes[int(i)]["observation"][0] for i in torch.randint(len(episodes), (n,))]).to(device)
        with torch.no_grad():
            action = agent_action(ctx.agent_loss, starts.float(), goals, random_action=False)
            disagreement = self.q_values(starts.float(), goals, action).std(0)
        self.candidates.copy_(goals)
        self.weights.copy_(disagreement)
        logger.info("VDS refresh %d: mean disagreement %.3f", int(self.refreshes) + 1, float(disagreement.mean()))
        return disagreement

    # ------------------------------------------------------------------ checkpointing
    def get_extra_state(self) -> dict:
        return {"optimizer": self.optimizer.state_dict()}

    def set_extra_state(self, state: dict) -> None:
        self.optimizer.load_state_dict(state["optimizer"])
