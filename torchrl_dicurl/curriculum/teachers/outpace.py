"""OUTPACE: goals where the agent's reach is uncertain and far from its start.

Cho, Lee, Kim, *Outcome-directed Reinforcement Learning by Uncertainty & Temporal Distance-Aware
Curriculum Goal Generation*, ICLR 2023, as its official code runs it on the mazes and
``../shared/BASELINES.md`` section 4.1 sets it out. Every ``refresh_every`` (20) episodes:

1. **the classifier** (every ``nml_every_steps`` = 3,000 env steps, 3 epochs the first time, 1
   after): the :class:`~torchrl_dicurl.modules.meta_nml.MetaNMLClassifier` is meta-trained on
   negatives, achieved goals of stored transitions (label 0), against positives, 100 desired
   goals plus ``N(0, 0.5^2)`` (label 1);
2. **the cost** of each achieved goal ``a_t`` of the last ``pool_trajectories`` (100) pooled
   episodes that moved more than 0.2 (the last half of each, every 4th step, and the final
   one): ``-log p_NML(1 | a_t) - v(a_t) D (1 - gamma) / L``, with ``v`` the AIM "temporal
   distance" from the episode's start, ``-f(a_0, a_t)``, min-max scaled to ``[-1, 1]`` over the
   pool (:func:`outpace_cost`); ``D`` is the largest initial distance to the goal, ``L = 50``;
3. **the selection**: the reference matches trajectories to 20 desired goals by an HGG min-cost
   flow, but its edge cost does not depend on the desired goal, so the matching is a top-K: the
   pool (repeated in order to 100 trajectories, as its ``pad()``) is ranked by each
   trajectory's least cost, and the ``n_goals`` (20) best give their least-cost points.

:meth:`~OUTPACEGoalProposer.propose` picks a pool goal uniformly, adds ``N(0, 0.5^2)``, clips to
the box, and draws again (up to 10 times) where the goal is already achieved at reset. With
``gamma = 0.99`` and ``L = 50`` the AIM term weighs about 0.002 x ``D``: the uncertainty term
decides and the temporal distance breaks ties, as in the reference.

OUTPACE's residual random walk chooses each new residual goal among 10 candidates by ``p_NML``
(:meth:`~OUTPACEGoalProposer.choose_residual_goal`), with ``curriculum.residual_goal_choice=nml``
(off by default and in the committed runs: every teacher's residual goals are then one uniform
draw, so that teachers differ in their curriculum goals only). Not built: the 20 % share of
random-walk transitions in SAC batches.
"""
from __future__ import annotations

import logging

import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import RefreshContext
from torchrl_dicurl.curriculum.teachers.pool import Bound, PoolGoalProposer
from torchrl_dicurl.modules.meta_nml import MetaNMLClassifier

logger = logging.getLogger(__name__)

__all__ = ["OUTPACEGoalProposer", "outpace_cost", "scored_steps"]

RESIDUAL_BOUND, RESIDUAL_BOUND_STEP, RESIDUAL_TEMPERATURE = 0.4, 0.02, 0.1
"""The residual walk's choice: ``p_NML`` at least 0.4 (lowered by 0.02 until one qualifies), ``softmax(p / 0.1)``."""


def scored_steps(length: int, stride: int = 4) -> Tensor:
    """The steps OUTPACE scores in an episode of ``length``: the last half, every ``stride``-th, and the last.

    Examples:
        >>> scored_steps(10).tolist()
        [5, 9]
        >>> scored_steps(1).tolist()
        [0]
    """
    steps = torch.arange(length // 2, length, stride)
    return torch.unique(torch.cat([steps, torch.tensor([length - 1])]))


def outpace_cost(nml_probability: Tensor, temporal_distance: Tensor, weight: float) -> Tensor:
    """``-log p - weight * v_hat``, with ``v_hat`` the temporal distance min-max scaled to ``[-1, 1]``.

    Examples:
        >>> import torch
        >>> outpace_cost(torch.tensor([0.5, 0.5, 0.25]), torch.tensor([0.0, 2.0, 1.0]), weight=0.1)
        tensor([0.7931, 0.5931, 1.3863])
    """
    spread = temporal_distance.max() - temporal_distance.min()
    scaled = 2 * (temporal_distance - temporal_distance.min()) / spread.clamp(min=1e-12) - 1
    return -torch.log(nml_probability.clamp(min=1e-12)) - weight * scaled


class OUTPACEGoalProposer(PoolGoalProposer):
    """OUTPACE on the curriculum contract: the meta-NML classifier and the AIM potential score the
    pooled achieved goals; the best 20 are the pool.

    Reads the AIM potential through :class:`RefreshContext` (``aim_potential``) and the stored
    transitions' achieved goals (``achieved_goal``). The classifier is a submodule, so
    ``state_dict()`` checkpoints it with the pool.

    Args:
        goal_dim: goal dimension.

    Keyword Args:
        goal_low: the goal box's lower bound; goals are clipped to it.
        goal_high: its upper bound.
        max_distance: ``D``, the largest initial distance between achieved and desired goals.
        distance_threshold: the task's success radius (the already-achieved check at reset).
        classifier: the meta-NML classifier (default: OUTPACE's 2 x 2048).
        gamma: the discount of the cost's AIM term (0.99).
        L: its Lipschitz constant (50).
        n_goals: goals kept per refresh (20).
        pool_trajectories: pooled episodes scored (100).
        min_movement: an episode is scored only if its achieved goal moved more than this (0.2).
        noise_std: std of the noise on a picked goal (0.5).
        positives: desired goals the classifier takes as positives (100).
        positive_noise: std of the noise on them (0.5).
        negatives: stored achieved goals it takes as negatives (512).
        nml_every_steps: env steps between classifier trainings (3,000), on a grid from the first:
            each comes at the first refresh past its step.
        first_epochs: epochs of its first training (3); later ones: 1.
        redraws: draws at reset before an already-achieved goal is kept (10).
        refresh_every: episodes between refreshes (20).

    Examples:
        >>> import torch
        >>> teacher = OUTPACEGoalProposer(2, goal_low=-2.0, goal_high=10.0, max_distance=8.0,
        ...                               distance_threshold=0.5, classifier=MetaNMLClassifier(2, hidden_dim=16))
        >>> teacher.propose(torch.ones(3, 2))  # before the first refresh: the task's goals
        tensor([[1., 1.],
                [1., 1.],
                [1., 1.]])
    """

    achieved_goal_key = "achieved_goal"
    needs_aim_potential = True

    def __init__(
        self,
        goal_dim: int,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        max_distance: float,
        distance_threshold: float,
        classifier: MetaNMLClassifier | None = None,
        gamma: float = 0.99,
        L: float = 50.0,
        n_goals: int = 20,
        pool_trajectories: int = 100,
        min_movement: float = 0.2,
        noise_std: float = 0.5,
        positives: int = 100,
        positive_noise: float = 0.5,
        negatives: int = 512,
        nml_every_steps: int = 3000,
        first_epochs: int = 3,
        redraws: int = 10,
        refresh_every: int = 20,
    ) -> None:
        super().__init__(goal_dim, goal_low=goal_low, goal_high=goal_high, noise_std=noise_std,
                         capacity=n_goals, refresh_every=refresh_every)
        for name, value in (("max_distance", max_distance), ("L", L), ("pool_trajectories", pool_trajectories),
                            ("positives", positives), ("negatives", negatives), ("nml_every_steps", nml_every_steps)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if not 0 <= gamma < 1:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        self.classifier = classifier if classifier is not None else MetaNMLClassifier(goal_dim)
        if self.classifier.in_dim != goal_dim:
            raise ValueError(f"the classifier reads {self.classifier.in_dim}-D points, the goals are {goal_dim}-D")
        self.max_distance, self.distance_threshold = float(max_distance), float(distance_threshold)
        self.gamma, self.L, self.n_goals = float(gamma), float(L), int(n_goals)
        self.pool_trajectories, self.min_movement = int(pool_trajectories), float(min_movement)
        self.n_positives, self.positive_noise, self.n_negatives = int(positives), float(positive_noise), int(negatives)
        self.nml_every_steps, self.first_epochs, self.redraws = int(nml_every_steps), int(first_epochs), int(redraws)
        self.register_buffer("last_fit_step", torch.zeros((), dtype=torch.long))

    @property
    def aim_weight(self) -> float:
        """The weight of the scaled temporal distance in the cost: ``D (1 - gamma) / L``."""
        return self.max_distance * (1 - self.gamma) / self.L

    # ------------------------------------------------------------------ collection side
    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Pool goals with noise; a goal already achieved at reset is drawn again (``redraws`` tries)."""
        goals, ids = super().propose_with_ids(task_goal, achieved_goal)
        if achieved_goal is None or not int(self.pool_size):
            return goals, ids
        for _ in range(self.redraws - 1):
            achieved = (goals - achieved_goal).norm(dim=-1) < self.distance_threshold
            if not achieved.any():
                break
            goals[achieved], ids[achieved] = super().propose_with_ids(task_goal[achieved], achieved_goal[achieved])
        return goals, ids

    @torch.no_grad()
    def choose_residual_goal(self, candidates: Tensor) -> Tensor:
        """OUTPACE's residual walk: one of each row's candidates ``(*B, K, d)``, drawn with
        probability ``softmax(p_NML / 0.1)`` among those with ``p_NML >= 0.4`` (the bound lowered
        by 0.02 until one qualifies); the first candidate before the classifier is trained."""
        *batch, k, d = candidates.shape
        flat = candidates.reshape(-1, k, d)
        if not int(self.classifier.fits):
            return flat[:, 0].reshape(*batch, d)  # the candidates are i.i.d.: a uniform pick
        p = self.classifier.nml_probability(flat.reshape(-1, d)).reshape(-1, k).to(flat)
        best = p.max(-1, keepdim=True).values
        lowered = torch.ceil(((RESIDUAL_BOUND - best) / RESIDUAL_BOUND_STEP - 1e-6).clamp(min=0))
        qualifies = (p >= RESIDUAL_BOUND - RESIDUAL_BOUND_STEP * lowered) | (p == best)
        weights = torch.softmax(torch.where(qualifies, p / RESIDUAL_TEMPERATURE, -torch.inf), dim=-1)
        picks = torch.multinomial(weights, 1).squeeze(-1)
        return flat[torch.arange(len(flat)), picks].reshape(*batch, d)

    # ------------------------------------------------------------------ training side
    def ready(self, ctx: RefreshContext) -> bool:
        """Once an episode is pooled and a transition stored."""
        return len(ctx.pool) > 0 and len(ctx.replay_buffer) > 0

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """Steps 1-3 of the module docstring."""
        if ctx.aim_potential is None:
            raise ValueError("OUTPACE needs the AIM potential: give the hook the AIM potential (aim_potential=)")
        stats = self._train_classifier(ctx)
        trajectories = self._scored_trajectories(ctx)
        if not trajectories:
            return stats
        points = torch.cat([steps for _, steps in trajectories])
        starts = torch.cat([start.expand(len(steps), -1) for start, steps in trajectories])
        probability = self.classifier.nml_probability(points)
        with torch.no_grad():
            temporal_distance = -ctx.aim_potential(starts, points).flatten()  # -f(a_0, a_t)
        cost = outpace_cost(probability, temporal_distance.to(probability), self.aim_weight)
        goals, least = self._select(trajectories, cost)
        self.set_pool(goals)
        stats.update({"curriculum/outpace_nml_probability": float(probability.mean()),
                      "curriculum/outpace_least_cost": float(least.mean()),
                      "curriculum/outpace_trajectories": float(len(trajectories))})
        return stats

    def _train_classifier(self, ctx: RefreshContext) -> dict[str, float]:
        first = not int(self.classifier.fits)
        since = ctx.env_steps - int(self.last_fit_step)
        if not first and since < self.nml_every_steps:
            return {}
        desired = ctx.desired_goals(self.n_positives)
        positives = desired + self.positive_noise * torch.randn_like(desired)
        negatives = ctx.sample_stored(self.n_negatives)[self.achieved_goal_key].reshape(-1, self.goal_dim)
        loss = self.classifier.fit(positives, negatives.float(), epochs=self.first_epochs if first else 1)
        # the fits keep to a grid of nml_every_steps from the first, though they can only come at
        # a refresh (every 20 episodes): counted from each late fit instead, they would drift apart
        on_grid = int(self.last_fit_step) + since // self.nml_every_steps * self.nml_every_steps
        self.last_fit_step.fill_(ctx.env_steps if first else on_grid)
        # How well the fitted classifier separates its own training set, logged at every fit: a
        # p_NML near 0.5 on both means it cannot tell visited goals from desired ones.
        return {"curriculum/outpace_meta_nml_loss": loss,
                "curriculum/outpace_nml_p_visited": float(self.classifier.nml_probability(negatives).mean()),
                "curriculum/outpace_nml_p_desired": float(self.classifier.nml_probability(positives).mean())}

    def _scored_trajectories(self, ctx: RefreshContext) -> list[tuple[Tensor, Tensor]]:
        """``(a_0 (1, d), scored achieved goals (k, d))`` of the last pooled episodes that moved."""
        scored = []
        for episode in list(ctx.pool.episodes)[-self.pool_trajectories:]:
            achieved = episode[self.achieved_goal_key].float()
            if (achieved[-1] - achieved[0]).norm() > self.min_movement:
                scored.append((achieved[:1], achieved[scored_steps(len(achieved))]))
        return scored

    def _select(self, trajectories: list[tuple[Tensor, Tensor]], cost: Tensor) -> tuple[Tensor, Tensor]:
        """Top-K over the pool repeated to ``pool_trajectories``: the goals and their costs."""
        least, best = [], []
        for (_, points), costs in zip(trajectories, cost.split([len(steps) for _, steps in trajectories])):
            i = int(costs.argmin())
            least.append(costs[i])
            best.append(points[i])
        least, best = torch.stack(least), torch.stack(best)
        repeated = torch.arange(self.pool_trajectories) % len(trajectories)
        order = least[repeated].argsort(stable=True)[: self.n_goals]
        return best[repeated[order]], least[repeated[order]]

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, n_goals={self.n_goals}, aim_weight={self.aim_weight:.4f}"

