"""CURROT: a curriculum of goal particles moved by optimal transport under a performance bound.

Klink, Yang, D'Eramo, Peters, Pajarinen, *Curriculum Reinforcement Learning via Constrained
Optimal Transport*, ICML 2022, in the form of the CURROT repository's ``main`` branch, as
``../shared/BASELINES.md`` section 4.3 sets it out. Every ``refresh_every`` (50) episodes,
with ``p`` the episodes' success (the undiscounted 0/1 return) and ``delta`` the bound:

1. **success buffer** (:meth:`CURROTGoalProposer._update_success_buffer`): before ``delta``
   is reached it holds the best episodes by ``p`` (new ones at or above its median go in);
   ``delta`` is reached when its median exceeds ``delta``. After that, successes replace its
   failures, and once it is all successes it keeps the ``n_particles`` points of buffer and
   new successes that an assignment to fresh target samples picks. Failures after that go to
   a ring of the last ``n_particles`` failures.
2. **performance model**: Nadaraya-Watson regression of ``p`` on the goal over both buffers
   (:func:`nadaraya_watson`).
3. **particle step** (:meth:`CURROTGoalProposer._move_particles`): particles predicted below
   ``delta`` are replaced by success-buffer points (plus search noise), matched by an
   assignment; a sliced-Wasserstein step towards target samples gives each particle a
   target point ``t_i``; each particle moves to the one of ``ball_samples`` points in a ball
   of radius ``min(sqrt(eps), |t_i - x_i|)`` (the half towards ``t_i`` for particles that meet
   ``delta``) that is nearest ``t_i`` among those predicted above ``delta``, or else to the
   best predicted one.

:meth:`~CURROTGoalProposer.propose` hands out a uniformly chosen particle with ``1e-3`` of the
box's width of uniform jitter. The target samples are the task's desired goals
(``RefreshContext.desired_goals``); the initial particles decide how easy the start is (the
DiCuRL mazes have no tolerance dimension, BASELINES.md section 3.2): the recipes put them in
the start cell.
"""
from __future__ import annotations

import logging
import math
from typing import Any

import torch
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from torchrl_dicurl.curriculum.contract import EpisodeFeedback, GoalProposer, RefreshContext, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box

logger = logging.getLogger(__name__)

__all__ = ["CURROT_PARTICLES", "CURROTGoalProposer", "nadaraya_watson", "sliced_wasserstein_step"]

CURROT_PARTICLES = 500
"""Particles, success-buffer and failure-ring size of the CURROT repository's maze."""
FALLBACK_NEIGHBOURS = 10
PREDICTION_CHUNK = 4096


def nadaraya_watson(queries: Tensor, points: Tensor, values: Tensor, bandwidth: float) -> Tensor:
    """Kernel regression ``sum_j k(q, x_j) y_j / sum_j k(q, x_j)`` with a Gaussian kernel.

    Only points within ``3 * bandwidth`` count; a query with none there uses its
    :data:`FALLBACK_NEIGHBOURS` nearest points (their plain mean if the kernel vanishes on all
    of them), so no prediction is NaN. Unlike the CURROT repository's compiled regressor, every
    neighbour in the radius counts (no random subsample): deterministic, and cheap at these sizes.

    Examples:
        >>> import torch
        >>> points, values = torch.tensor([[0.0], [1.0]]), torch.tensor([1.0, 0.0])
        >>> nadaraya_watson(torch.tensor([[0.0], [0.5], [9.0]]), points, values, 0.2).tolist()
        [1.0, 0.5, 0.5]
    """
    predictions = []
    k = min(FALLBACK_NEIGHBOURS, len(points))
    for chunk in queries.split(PREDICTION_CHUNK):
        sq = torch.cdist(chunk, points).square()
        kernel = torch.exp(-sq / (2 * bandwidth**2))
        in_radius = sq <= (3 * bandwidth) ** 2
        weights = kernel * in_radius
        empty = ~in_radius.any(-1)
        if empty.any():
            nearest = sq[empty].topk(k, dim=-1, largest=False).indices
            fallback = torch.zeros_like(sq[empty]).scatter_(-1, nearest, kernel[empty].gather(-1, nearest))
            vanished = fallback.sum(-1) == 0
            fallback[vanished] = torch.zeros_like(fallback[vanished]).scatter_(-1, nearest[vanished], 1.0)
            weights[empty] = fallback
        predictions.append((weights @ values) / weights.sum(-1))
    return torch.cat(predictions)


def sliced_wasserstein_step(source: Tensor, target: Tensor, projections: int = 100) -> Tensor:
    """Per-point displacements ``(n, d)`` of ``source`` towards ``target`` (both ``(n, d)``).

    On each of ``projections`` random unit directions the sorted projections are matched; a
    point's displacement is the average of its matched 1-D moves along their directions, times
    ``d`` (for ``projections >> d`` that is the full-space move of a matched point, since the
    directions' outer products average to ``I / d``).

    Examples:
        >>> import torch
        >>> _ = torch.manual_seed(0)
        >>> source = torch.randn(200, 2)
        >>> step = sliced_wasserstein_step(source, source + torch.tensor([3.0, 0.0]), projections=500)
        >>> [round(v, 1) for v in step.mean(0).tolist()]
        [3.0, 0.0]
    """
    n, d = source.shape
    directions = torch.nn.functional.normalize(torch.randn(projections, d, dtype=source.dtype), dim=-1)
    src, tgt = source @ directions.T, target @ directions.T  # (n, projections)
    order = src.argsort(0)
    moves = torch.empty_like(src)
    moves.scatter_(0, order, tgt.sort(0).values - src.gather(0, order))
    return d * (moves @ directions) / projections


class CURROTGoalProposer(GoalProposer):
    """CURROT on the curriculum contract: episodes buffered, the particles moved every 50.

    All state (particles, both buffers, the episodes since the last refresh) is in registered
    buffers and the extra state, so ``state_dict()`` checkpoints it. Randomness comes from
    torch's global RNG.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.
        initial_particles: ``(n_particles, d)`` the curriculum's start (the recipes: uniform in
            the start cell).

    Keyword Args:
        delta: the performance bound on the 0/1 success (CURROT maze: 0.8).
        eps: the metric epsilon (1.5): ball radius ``sqrt(eps)``, kernel bandwidth
            ``0.3 sqrt(eps)``.
        refresh_every: episodes between particle updates (50).
        ball_samples: candidate points per particle (100).
        projections: sliced-Wasserstein directions (100).

    Examples:
        >>> import torch
        >>> teacher = CURROTGoalProposer([0.0, 0.0], [10.0, 10.0], torch.rand(500, 2))
        >>> teacher.propose(torch.zeros(4, 2)).shape
        torch.Size([4, 2])
    """

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        initial_particles: Tensor,
        *,
        delta: float = 0.8,
        eps: float = 1.5,
        refresh_every: int = 50,
        ball_samples: int = 100,
        projections: int = 100,
    ) -> None:
        super().__init__()
        low, high = required_goal_box("CURROT", goal_low, goal_high)
        particles = torch.as_tensor(initial_particles, dtype=torch.float32)
        if particles.ndim != 2 or particles.shape[-1] != low.numel() or len(particles) < 2:
            raise ValueError(f"initial_particles must be (n >= 2, {low.numel()}), got {tuple(particles.shape)}")
        if not 0.0 < delta <= 1.0:
            raise ValueError(f"delta is a success rate bound in (0, 1], got {delta}")
        for name, value in (("eps", eps), ("refresh_every", refresh_every), ("ball_samples", ball_samples),
                            ("projections", projections)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        n, d = particles.shape
        self.goal_dim, self.delta, self.eps = d, float(delta), float(eps)
        self.refresh_every, self.ball_samples, self.projections = refresh_every, ball_samples, projections
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        self.register_buffer("particles", particles.clamp(low, high))
        self.register_buffer("success_goals", torch.zeros(n, d))  # sorted by performance, best first
        self.register_buffer("success_perf", torch.zeros(n))
        self.register_buffer("success_size", torch.zeros((), dtype=torch.long))
        self.register_buffer("delta_reached", torch.zeros((), dtype=torch.bool))
        self.register_buffer("failure_goals", torch.zeros(n, d))  # a ring, filled once delta is reached
        self.register_buffer("failure_count", torch.zeros((), dtype=torch.long))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self._pending: list[tuple[Tensor, Tensor]] = []  # (goals, success) since the last refresh

    @property
    def n_particles(self) -> int:
        return len(self.particles)

    # ------------------------------------------------------------------ propose
    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """A uniformly drawn particle each, with uniform jitter of ``1e-3`` of the box width."""
        check_task_goal(task_goal, self.goal_dim)
        n = task_goal.shape[0]
        picked = self.particles[torch.randint(self.n_particles, (n,), device=self.particles.device)]
        jitter = (2 * torch.rand_like(picked) - 1) * 1e-3 * (self.goal_high - self.goal_low)
        goals = self._clip(picked + jitter)
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)

    def curriculum_goals(self) -> Tensor:
        """The particles."""
        return self.particles

    # ------------------------------------------------------------------ learn
    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """Keeps the episodes' goals and successes for the next refresh."""
        if len(feedback):
            self._pending.append((feedback.goals.float().cpu(), feedback.success.float().cpu()))
        return {}

    def ready(self, ctx: RefreshContext) -> bool:
        """Once an episode has been fed back since the last refresh."""
        return bool(self._pending)

    def refresh(self, ctx: RefreshContext) -> dict[str, float]:
        """Steps 1-3 of the module docstring on the episodes since the last refresh."""
        goals = torch.cat([g for g, _ in self._pending]).to(self.particles)
        perf = torch.cat([p for _, p in self._pending]).to(self.particles)
        self._pending = []
        targets = ctx.desired_goals(self.n_particles).to(self.particles)
        self._update_success_buffer(goals, perf, targets)
        points, values = self._training_set()
        predicted = self._move_particles(points, values, targets)
        self.updates += 1
        stats = {"curriculum/currot_success_rate": float(perf.mean()),
                 "curriculum/currot_predicted_performance": float(predicted.mean()),
                 "curriculum/currot_delta_reached": float(self.delta_reached),
                 "curriculum/currot_target_distance": float(torch.cdist(self.particles, targets).min(-1).values.mean())}
        logger.debug("CURROT update %d: %s", int(self.updates), stats)
        return stats

    # ------------------------------------------------------------------ step 1: the buffers
    def _update_success_buffer(self, goals: Tensor, perf: Tensor, targets: Tensor) -> None:
        size = int(self.success_size)
        if not bool(self.delta_reached):
            keep = perf >= _median(self.success_perf[:size]) if size else torch.ones_like(perf, dtype=torch.bool)
            self._set_success_buffer(torch.cat([self.success_goals[:size], goals[keep]]),
                                     torch.cat([self.success_perf[:size], perf[keep]]))
            size = int(self.success_size)
            self.delta_reached.fill_(bool(_median(self.success_perf[:size]) > self.delta))
            return
        self._remember_failures(goals[perf < self.delta])
        self._add_successes(goals[perf >= self.delta], perf[perf >= self.delta], targets)

    def _set_success_buffer(self, goals: Tensor, perf: Tensor) -> None:
        """The best ``n_particles`` of ``goals``, best first."""
        order = perf.argsort(descending=True, stable=True)[: self.n_particles]
        self.success_size.fill_(len(order))
        self.success_goals[: len(order)] = goals[order]
        self.success_perf[: len(order)] = perf[order]

    def _remember_failures(self, goals: Tensor) -> None:
        for goal in goals:
            self.failure_goals[int(self.failure_count) % self.n_particles] = goal
            self.failure_count += 1

    def _add_successes(self, goals: Tensor, perf: Tensor, targets: Tensor) -> None:
        """Successes replace failures, fill free room, then compete by assignment to the targets."""
        size = int(self.success_size)
        buffer_goals, buffer_perf = self.success_goals[:size], self.success_perf[:size]
        failing = (buffer_perf < self.delta).nonzero().flatten().flip(0)  # worst first (sorted buffer)
        replaced = min(len(failing), len(goals))
        buffer_goals[failing[:replaced]], buffer_perf[failing[:replaced]] = goals[:replaced], perf[:replaced]
        goals, perf = goals[replaced:], perf[replaced:]
        candidates, candidate_perf = torch.cat([buffer_goals, goals]), torch.cat([buffer_perf, perf])
        if len(candidates) > self.n_particles:
            _, chosen = linear_sum_assignment(torch.cdist(targets, candidates).square().cpu().numpy())
            candidates, candidate_perf = candidates[chosen], candidate_perf[chosen]
        self._set_success_buffer(candidates, candidate_perf)

    def _training_set(self) -> tuple[Tensor, Tensor]:
        """Success buffer and remembered failures (performance 0) for the regression."""
        size, failures = int(self.success_size), min(int(self.failure_count), self.n_particles)
        points = torch.cat([self.success_goals[:size], self.failure_goals[:failures]])
        values = torch.cat([self.success_perf[:size], torch.zeros(failures).to(self.success_perf)])
        return points, values

    # ------------------------------------------------------------------ steps 2-3: the particles
    def _predict(self, goals: Tensor, points: Tensor, values: Tensor) -> Tensor:
        return nadaraya_watson(goals, points, values, 0.3 * math.sqrt(self.eps))

    def _move_particles(self, points: Tensor, values: Tensor, targets: Tensor) -> Tensor:
        particles = self._successful_start(points, values)
        meets = self._predict(particles, points, values) >= self.delta
        aims = particles + sliced_wasserstein_step(particles, targets, self.projections)
        candidates = self._ball(particles, aims, half=meets)  # (n, ball_samples, d)
        predicted = self._predict(candidates.reshape(-1, self.goal_dim), points, values).reshape(candidates.shape[:2])
        distance = (candidates - aims[:, None]).norm(dim=-1)
        good = predicted > self.delta
        nearest_good = torch.where(good, distance, math.inf).argmin(-1)
        best = predicted.argmax(-1)
        choice = torch.where(good.any(-1), nearest_good, best)
        self.particles.copy_(candidates[torch.arange(len(choice)), choice])
        return predicted.gather(-1, choice[:, None]).squeeze(-1)

    def _successful_start(self, points: Tensor, values: Tensor) -> Tensor:
        """Particles predicted below ``delta`` replaced by noisy success-buffer points, by assignment."""
        particles = self.particles.clone()
        failing = (self._predict(particles, points, values) < self.delta).nonzero().flatten()
        size = int(self.success_size)
        if not len(failing) or not size:
            return particles
        repeats = math.ceil(len(failing) / size)
        goals, perf = self.success_goals[:size].repeat(repeats, 1), self.success_perf[:size].repeat(repeats)
        # the search noise grows with how far a buffer point falls short of delta (0/1 success: min 0)
        width = self.goal_high - self.goal_low
        std = 0.005 * self.eps + (self.delta - perf).clamp(min=0)[:, None] / self.delta * width / 4
        replacements = self._clip(goals + std * torch.randn_like(goals))
        cost = torch.cdist(particles[failing], replacements).square().cpu().numpy()
        rows, cols = linear_sum_assignment(cost)
        particles[failing[rows]] = replacements[cols]
        return particles

    def _ball(self, centres: Tensor, aims: Tensor, half: Tensor) -> Tensor:
        """``ball_samples`` uniform points in each ball of radius ``min(sqrt(eps), |aim - centre|)``;
        where ``half``, points away from the aim are reflected into the half towards it."""
        free = (self.goal_high > self.goal_low).to(centres)  # pinned dimensions (Fetch's z) stay
        toward = aims - centres
        radius = toward.norm(dim=-1).clamp(max=math.sqrt(self.eps))
        direction = torch.nn.functional.normalize(torch.randn(*centres.shape[:1], self.ball_samples, self.goal_dim,
                                                              device=centres.device) * free, dim=-1)
        scale = torch.rand(direction.shape[:2], device=centres.device) ** (1 / max(int(free.sum()), 1))
        offsets = direction * (radius[:, None] * scale)[..., None]
        unit = torch.nn.functional.normalize(toward, dim=-1)[:, None]
        along = (offsets * unit).sum(-1, keepdim=True)
        reflect = half[:, None, None] & (along < 0)
        offsets = torch.where(reflect, offsets - 2 * along * unit, offsets)
        return self._clip(centres[:, None] + offsets)

    def _clip(self, goals: Tensor) -> Tensor:
        return goals.clamp(self.goal_low, self.goal_high)

    # ------------------------------------------------------------------ checkpointing
    def get_extra_state(self) -> dict[str, Any]:
        return {"pending": [(g.clone(), p.clone()) for g, p in self._pending]}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self._pending = [(g.clone(), p.clone()) for g, p in state["pending"]]


def _median(values: Tensor) -> Tensor:
    """The median as numpy takes it, the mean of the middle two of an even count
    (``Tensor.median`` takes the lower: on 0/1 successes half and half, 0 rather than 0.5)."""
    return values.quantile(0.5)
