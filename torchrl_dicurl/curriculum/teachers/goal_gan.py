"""GoalGAN: a least-squares GAN that generates goals of intermediate difficulty.

Florensa, Held, Geng, Abbeel, *Automatic Goal Generation for Reinforcement Learning Agents*,
ICML 2018, with the CURROT repository's maze settings, as ``../shared/BASELINES.md``
section 4.5 sets them out:

1. the generator ``G(z)``, ``z ~ N(0, I)``, fills a pool of goals (plus Gaussian noise of
   ``noise_level`` times the box width); a reset picks a pool goal, or with probability
   ``p_old`` (once it holds any) a success-buffer goal with the same noise;
2. each pool goal is labelled after ``n_rollouts`` episodes on it: **GOID** (1) if its success
   rate is in ``goid`` = [0.25, 0.75], else 0; goals above 0.75 enter the success buffer
   unless one within 0.01 of the box diagonal is there;
3. after ``update_size`` labels, if any is GOID, ``gan_iterations`` LSGAN steps (the
   discriminator: labelled goals to ``2y - 1``, generated ones to ``-1``; the generator:
   ``D(G(z))`` to 1), then a new pool; without a GOID label the GAN is not trained (as the
   reference), the pool is drawn again;
4. before anything, ``pretrain_iterations`` steps on 1,000 uniform goals, all labelled 1.

Goals reach the networks scaled to ``[-1, 1]`` by the box; the generator's tanh output is
doubled, so, as the reference's ``StateGAN``, it covers twice the box, clipped after the noise.
Pool goals are handed out exactly (the noise is drawn with the pool) with their slot as the
goal id, so an episode's result is credited to its goal by id; unlike the reference, which
repeats a goal ``n_rollouts`` times in a row, slots are picked at random (ParallelEnv workers
share the pool, not a queue), so a training's 200 labels take about 1,400 pool episodes (1,700
with ``p_old``) against the reference's 800 (1,000). The label is the episode's success at any
step: the reference's episodes end at their goal, so its final success is that (the maze
recipe's residual goals let an episode go on past it).
"""
from __future__ import annotations

import logging
from typing import Any

import torch
from torch import Tensor, nn

from torchrl_dicurl.curriculum.contract import NO_GOAL_ID, EpisodeFeedback, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, PoolGoalProposer, required_goal_box

logger = logging.getLogger(__name__)

__all__ = ["GoalGANGoalProposer"]

PRETRAIN_GOALS = 1000


def _mlp(sizes: list[int], activation: type[nn.Module], **kwargs: Any) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (width_in, width_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        linear = nn.Linear(width_in, width_out)
        nn.init.xavier_uniform_(linear.weight)
        nn.init.zeros_(linear.bias)
        layers.append(linear)
        if i < len(sizes) - 2:
            layers.append(activation(**kwargs))
    return nn.Sequential(*layers)


class GoalGANGoalProposer(PoolGoalProposer):
    """GoalGAN on the curriculum contract: labels per goal id, the GAN trained every 200 labels.

    The pool, the counts, the labels and the success buffer are registered buffers, the
    generator and discriminator submodules, their RMSprop states extra state: ``state_dict()``
    checkpoints everything. Randomness comes from torch's global RNG.

    Args:
        goal_low: the goal box's lower bound (a float or ``(d,)``).
        goal_high: its upper bound.

    Keyword Args:
        pool_size: GAN goals per pool (250).
        noise_level: goal noise, as a share of the box width (0.1).
        p_old: probability of a success-buffer goal (0.2).
        n_rollouts: episodes before a goal is labelled (4).
        goid: the success-rate interval of a GOID label ((0.25, 0.75)).
        update_size: labels per GAN training (200).
        gan_iterations: LSGAN steps per training (250).
        pretrain_iterations: steps on uniform goals at construction (500).
        batch_size: labelled and generated goals per step (64).
        success_capacity: the most goals the success buffer keeps (the newest are dropped beyond).

    Examples:
        >>> import torch
        >>> teacher = GoalGANGoalProposer([0.0, 0.0], [10.0, 10.0], pretrain_iterations=10)
        >>> goals, ids = teacher.propose_with_ids(torch.zeros(3, 2))
        >>> goals.shape, bool((ids >= 0).all())  # pool slots: the success buffer is still empty
        (torch.Size([3, 2]), True)
    """

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        *,
        pool_size: int = 250,
        noise_level: float = 0.1,
        p_old: float = 0.2,
        n_rollouts: int = 4,
        goid: tuple[float, float] = (0.25, 0.75),
        update_size: int = 200,
        gan_iterations: int = 250,
        pretrain_iterations: int = 500,
        batch_size: int = 64,
        success_capacity: int = 10_000,
    ) -> None:
        low, high = required_goal_box("GoalGAN", goal_low, goal_high)
        d = low.numel()
        super().__init__(d, goal_low=low, goal_high=high, noise_std=0.0, capacity=pool_size)
        if not 0.0 <= p_old <= 1.0:
            raise ValueError(f"p_old must be in [0, 1], got {p_old}")
        if not 0.0 <= goid[0] <= goid[1] <= 1.0:
            raise ValueError(f"goid must be an interval in [0, 1], got {goid}")
        for name, value in (("n_rollouts", n_rollouts), ("update_size", update_size), ("batch_size", batch_size),
                            ("success_capacity", success_capacity), ("noise_level", noise_level)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.p_old, self.n_rollouts, self.goid, self.update_size = p_old, n_rollouts, goid, update_size
        self.gan_iterations, self.batch_size = gan_iterations, batch_size
        half = (self.goal_high - self.goal_low) / 2
        self.register_buffer("centre", (self.goal_low + self.goal_high) / 2)
        self.register_buffer("half_width", half)
        self.register_buffer("goal_noise", noise_level * 2 * half)
        self.min_distance = 0.01 * float((2 * half).norm())
        self.register_buffer("tries", torch.zeros(pool_size, dtype=torch.long))
        self.register_buffer("successes", torch.zeros(pool_size, dtype=torch.long))
        self.register_buffer("labels", torch.zeros(update_size))
        self.register_buffer("labelled_goals", torch.zeros(update_size, d))
        self.register_buffer("label_count", torch.zeros((), dtype=torch.long))
        self.register_buffer("success_goals", torch.zeros(success_capacity, d))
        self.register_buffer("success_size", torch.zeros((), dtype=torch.long))
        self.register_buffer("trainings", torch.zeros((), dtype=torch.long))
        self.generator = nn.Sequential(_mlp([d, 256, 256, d], nn.ReLU), nn.Tanh())
        self.discriminator = _mlp([d, 128, 128, 1], nn.LeakyReLU, negative_slope=0.1)
        self.generator_optimizer = torch.optim.RMSprop(self.generator.parameters(), lr=1e-3)
        self.discriminator_optimizer = torch.optim.RMSprop(self.discriminator.parameters(), lr=1e-3)
        uniform = 2 * torch.rand(PRETRAIN_GOALS, d) - 1
        self._train_gan(uniform * (half > 0), torch.ones(PRETRAIN_GOALS), pretrain_iterations)
        self._new_pool()

    # ------------------------------------------------------------------ propose
    def propose_with_ids(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Pool goals with their slots; with probability ``p_old`` a noisy success-buffer goal (id ``-1``)."""
        check_task_goal(task_goal, self.goal_dim)
        goals, ids = super().propose_with_ids(task_goal, achieved_goal)
        size = int(self.success_size)
        if size:
            n, device = len(goals), self.success_goals.device
            old = self.success_goals[torch.randint(size, (n,), device=device)]
            old = self.clip(old + self.goal_noise * torch.randn_like(old)).to(goals)
            replay = (torch.rand(n, device=device) < self.p_old).to(goals.device)
            goals = torch.where(replay[:, None], old, goals)
            ids = torch.where(replay, torch.full_like(ids, NO_GOAL_ID), ids)
        return goals, ids

    def curriculum_goals(self) -> Tensor:
        """The generated pool."""
        return self.pool

    # ------------------------------------------------------------------ update
    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """Counts each pool goal's results, labels it after ``n_rollouts``, trains at ``update_size`` labels."""
        stats: dict[str, float] = {}
        for goal, slot, success in zip(feedback.goals.to(self._pool), feedback.goal_ids.tolist(), feedback.success.tolist()):
            if slot == NO_GOAL_ID or slot >= int(self.pool_size) or int(self.tries[slot]) >= self.n_rollouts:
                continue  # a success-buffer goal, or a goal labelled already
            if not bool((self._pool[slot] == goal).all()):
                continue  # the slot holds a newer pool's goal
            self.tries[slot] += 1
            self.successes[slot] += int(success)
            if int(self.tries[slot]) == self.n_rollouts:
                self._label(slot)
            if int(self.label_count) >= self.update_size:
                stats = self._train_on_labels()
        return stats

    def _label(self, slot: int) -> None:
        goal, rate = self._pool[slot], int(self.successes[slot]) / self.n_rollouts
        n = int(self.label_count)
        self.labelled_goals[n], self.labels[n] = goal, float(self.goid[0] <= rate <= self.goid[1])
        self.label_count += 1
        if rate > self.goid[1]:
            self._remember_success(goal)

    def _remember_success(self, goal: Tensor) -> None:
        size = int(self.success_size)
        if size == len(self.success_goals):
            return
        if size and float((self.success_goals[:size] - goal).norm(dim=-1).min()) <= self.min_distance:
            return
        self.success_goals[size] = goal
        self.success_size += 1

    def _train_on_labels(self) -> dict[str, float]:
        goid = float(self.labels.sum())
        if goid > 0:
            self._train_gan(self._scaled(self.labelled_goals), self.labels.clone(), self.gan_iterations)
            self.trainings += 1
        logger.info("GoalGAN: %d of %d labels GOID%s", goid, self.update_size, "" if goid else ", not trained")
        self.label_count.zero_()
        self._new_pool()
        return {"curriculum/goal_gan_goid_share": goid / self.update_size,
                "curriculum/goal_gan_success_buffer": float(self.success_size)}

    # ------------------------------------------------------------------ the GAN
    def _scaled(self, goals: Tensor) -> Tensor:
        """Goals as the networks see them: ``[-1, 1]`` over the box (0 in pinned dimensions)."""
        return (goals - self.centre) / torch.where(self.half_width > 0, self.half_width, torch.ones_like(self.half_width))

    def _generate(self, n: int) -> Tensor:
        """Scaled generator outputs, doubled as the reference's (they cover twice the box)."""
        return 2 * self.generator(torch.randn(n, self.goal_dim, device=self.centre.device))

    def _new_pool(self) -> None:
        with torch.no_grad():
            goals = self.centre + self._generate(self.capacity) * self.half_width
        self.set_pool(goals + self.goal_noise * torch.randn_like(goals))
        self.tries.zero_()
        self.successes.zero_()

    def _train_gan(self, goals: Tensor, labels: Tensor, iterations: int) -> None:
        """LSGAN steps: D(labelled) to ``2y - 1`` and D(generated) to -1, then D(G(z)) to 1."""
        fake_target = -torch.ones(self.batch_size, 1, device=goals.device)
        for _ in range(iterations):
            picks = torch.randint(len(goals), (self.batch_size,), device=goals.device)
            inputs = torch.cat([goals[picks], self._generate(self.batch_size).detach()])
            targets = torch.cat([(2 * labels[picks] - 1)[:, None], fake_target])
            d_loss = (targets - self.discriminator(inputs)).square().mean()
            self.discriminator_optimizer.zero_grad()
            d_loss.backward()
            self.discriminator_optimizer.step()
            g_loss = (self.discriminator(self._generate(self.batch_size)) - 1).square().mean()
            self.generator_optimizer.zero_grad()
            g_loss.backward()
            self.generator_optimizer.step()
        if iterations:
            logger.debug("GoalGAN: D loss %.3f, G loss %.3f", float(d_loss.detach()), float(g_loss.detach()))

    # ------------------------------------------------------------------ checkpointing
    def get_extra_state(self) -> dict[str, Any]:
        return {"generator": self.generator_optimizer.state_dict(), "discriminator": self.discriminator_optimizer.state_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.generator_optimizer.load_state_dict(state["generator"])
        self.discriminator_optimizer.load_state_dict(state["discriminator"])
