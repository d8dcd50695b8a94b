"""GRADIENT: goals along the Wasserstein geodesic from where the task starts to its goals.

Huang, Xu, Zhu, Ding, Zhao, *Curriculum Reinforcement Learning using Optimal Transport via
Gradual Domain Adaptation*, NeurIPS 2022, with the ``l2`` metric and the settings of its
repository's defaults (``PeideHuang/gradient``, the code the DiCuRL paper ran), as
``../shared/BASELINES.md`` section 4.2 sets it out:

1. **the geodesic**: the source ``mu_0`` and the target ``nu`` are point clouds (100 points
   each). Stage ``k = 0..K`` (``K = 10``) is the distribution at ``t = k / K`` on the
   ``W_2`` geodesic between them (:func:`wasserstein_geodesic`): with ``pi`` an optimal
   transport plan between the clouds (POT's exact solver ``ot.emd`` on squared Euclidean
   costs), the stage's support is ``(1 - t) x_i + t y_j`` with weight ``pi_ij``. The authors
   compute stage ``k`` as the free-support barycenter of stage ``k - 1`` and ``nu`` with
   weights ``(1 - 1/(K-k+1), 1/(K-k+1))`` (``ot.lp.free_support_barycenter``, 50
   iterations from ``N(0, I)``); that barycenter is this interpolant, which the iteration
   approaches, so the library computes it directly, once, from one plan.
2. **goals**: a support point drawn by its weight, plus ``N(0, 0.1^2)``, clipped to the box.
3. **the stage test**: the stage advances when the mean return of its recent episodes, in
   the GRADIENT maze's reward (``+1`` on reaching the goal, ``-0.01`` per step before it, rebuilt
   from each episode's sparse return: the steps before its first success, so residual goals
   after it do not count), is at least ``0.5``, or after ``100,000`` env
   steps on the stage. The last stage (``nu``) trains to the end. Unlike the repository, which
   tests on 8 extra stochastic rollouts on the stage every 4,960 steps, the test reads the
   stage's own training episodes, ``test_every`` (50, about 5,000 steps) at a time: no extra
   rollouts.

The Euclidean geodesic crosses walls; the paper blames this for GRADIENT's results on the
N and spiral mazes, so it is the method, not a bug. The recipes start ``mu_0`` at the maze's
start (``N(start, I)``, as the repository's ``N(0, I)`` on its U maze; Fetch: the object's
starts) and take ``nu`` from the task's desired goals.
"""
from __future__ import annotations

import logging

import numpy as np
import ot
import torch
from torch import Tensor

from torchrl_dicurl.curriculum.contract import EpisodeFeedback, GoalProposer, check_task_goal
from torchrl_dicurl.curriculum.teachers.pool import Bound, required_goal_box

logger = logging.getLogger(__name__)

__all__ = ["GRADIENT_POINTS", "GRADIENTGoalProposer", "gradient_maze_return", "wasserstein_geodesic"]

GRADIENT_POINTS = 100
"""Points of the source and target clouds (the repository's maze)."""


def wasserstein_geodesic(source: Tensor, target: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """The pairs ``(x_i, y_j)`` and weights ``pi_ij`` of an optimal ``W_2`` plan between two clouds.

    Both clouds carry uniform weights. The geodesic at ``t`` is supported on
    ``(1 - t) x_i + t y_j`` with weights ``pi_ij`` (McCann's interpolant).

    Returns:
        ``(starts (m, d), ends (m, d), weights (m,))`` over the plan's ``m`` non-zero entries.

    Examples:
        >>> import torch
        >>> starts, ends, weights = wasserstein_geodesic(torch.tensor([[0.0], [1.0]]), torch.tensor([[11.0], [10.0]]))
        >>> sorted(zip(starts.flatten().tolist(), ends.flatten().tolist()))  # sorted matches sorted
        [(0.0, 10.0), (1.0, 11.0)]
        >>> weights.tolist()
        [0.5, 0.5]
    """
    a = np.full(len(source), 1.0 / len(source))
    b = np.full(len(target), 1.0 / len(target))
    xs, ys = source.double().cpu().numpy(), target.double().cpu().numpy()
    plan = ot.emd(a, b, ot.dist(xs, ys, metric="sqeuclidean"))
    rows, cols = np.nonzero(plan > 1e-12)
    weights = torch.as_tensor(plan[rows, cols], dtype=torch.float32)
    return source[rows].float(), target[cols].float(), weights / weights.sum()


def gradient_maze_return(success: Tensor, sparse_returns: Tensor) -> Tensor:
    """Episode returns in the GRADIENT maze's reward, ``+1`` on reaching and ``-0.01`` for each
    step before, from the sparse returns ``-(steps before the first success)`` (``-T`` if none).

    Examples:
        >>> import torch
        >>> gradient_maze_return(torch.tensor([True, False]), torch.tensor([-10.0, -100.0])).tolist()
        [0.8999999761581421, -1.0]
    """
    steps_before = -sparse_returns.float()
    return torch.where(success, 1.0 - 0.01 * steps_before, -0.01 * steps_before)


class GRADIENTGoalProposer(GoalProposer):
    """GRADIENT on the curriculum contract: a stage of the geodesic at a time, advanced on returns.

    The plan's pairs and the stage are registered buffers (``propose`` reads them, the stage
    test writes the stage in place), and the test's counters are too, so ``state_dict()``
    checkpoints everything. Randomness comes from torch's global RNG.

    Args:
        goal_low: the goal box's lower bound ``(d,)``.
        goal_high: its upper bound.
        source: ``(n, d)`` the source cloud ``mu_0`` (where the task is easy).
        target: ``(m, d)`` the target cloud ``nu`` (the task's goals).

    Keyword Args:
        stages: ``K``, the geodesic's steps (the repository's default 10; its README uses 5).
        return_threshold: the stage test's bound on the mean GRADIENT-maze return (0.5).
        test_every: episodes per stage test (50).
        stage_max_steps: env steps after which a stage advances anyway (100,000).
        noise_std: std of the noise added to a support point (0.1).

    Examples:
        >>> import torch
        >>> teacher = GRADIENTGoalProposer([-2.0, -2.0], [10.0, 10.0], torch.zeros(100, 2), torch.full((100, 2), 8.0))
        >>> teacher.stage_goals().mean(0)  # stage 0: the source
        tensor([0., 0.])
        >>> teacher.advance()
        >>> teacher.stage_goals().mean(0)  # a tenth of the way to the target
        tensor([0.8000, 0.8000])
    """

    def __init__(
        self,
        goal_low: Bound,
        goal_high: Bound,
        source: Tensor,
        target: Tensor,
        *,
        stages: int = 10,
        return_threshold: float = 0.5,
        test_every: int = 50,
        stage_max_steps: int = 100_000,
        noise_std: float = 0.1,
    ) -> None:
        super().__init__()
        low, high = required_goal_box("GRADIENT", goal_low, goal_high)
        d = low.numel()
        source, target = (torch.as_tensor(c, dtype=torch.float32) for c in (source, target))
        for name, cloud in (("source", source), ("target", target)):
            if cloud.ndim != 2 or cloud.shape[-1] != d or not len(cloud):
                raise ValueError(f"{name} must be a (n >= 1, {d}) point cloud, got {tuple(cloud.shape)}")
        for name, value in (("stages", stages), ("test_every", test_every), ("stage_max_steps", stage_max_steps)):
            if value <= 0:
                raise ValueError(f"{name} must be positive, got {value}")
        if noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        self.goal_dim, self.stages, self.return_threshold = d, int(stages), float(return_threshold)
        self.test_every, self.stage_max_steps, self.noise_std = int(test_every), int(stage_max_steps), float(noise_std)
        self.register_buffer("goal_low", low)
        self.register_buffer("goal_high", high)
        starts, ends, weights = wasserstein_geodesic(source.clamp(low, high), target.clamp(low, high))
        self.register_buffer("pair_starts", starts)
        self.register_buffer("pair_ends", ends)
        self.register_buffer("pair_weights", weights)
        self.register_buffer("stage", torch.zeros((), dtype=torch.long))
        self.register_buffer("stage_steps", torch.zeros((), dtype=torch.long))
        self.register_buffer("_test_returns", torch.zeros(self.test_every))
        self.register_buffer("_test_count", torch.zeros((), dtype=torch.long))

    @property
    def t(self) -> float:
        """Where the current stage sits on the geodesic, in ``[0, 1]``."""
        return int(self.stage) / self.stages

    def stage_goals(self) -> Tensor:
        """``(m, d)`` the current stage's support points (weights: ``pair_weights``)."""
        return (1 - self.t) * self.pair_starts + self.t * self.pair_ends

    def curriculum_goals(self) -> Tensor:
        return self.stage_goals()

    def propose(self, task_goal: Tensor, achieved_goal: Tensor | None = None) -> Tensor:
        """A support point of the stage each, drawn by its weight, plus ``N(0, noise_std^2)``."""
        check_task_goal(task_goal, self.goal_dim)
        picks = torch.multinomial(self.pair_weights, task_goal.shape[0], replacement=True)
        goals = self.stage_goals()[picks]
        goals = (goals + self.noise_std * torch.randn_like(goals)).clamp(self.goal_low, self.goal_high)
        return goals.to(device=task_goal.device, dtype=task_goal.dtype)

    def update(self, feedback: EpisodeFeedback) -> dict[str, float]:
        """Runs the stage test on the finished episodes (step 3 of the module docstring)."""
        stats: dict[str, float] = {}
        returns = gradient_maze_return(feedback.success.cpu(), feedback.returns.cpu())
        for ret, length in zip(returns.tolist(), feedback.lengths.tolist()):
            if int(self.stage) == self.stages:
                break  # the target: trains to the end
            self._test_returns[int(self._test_count)] = ret
            self._test_count += 1
            self.stage_steps += int(length)
            if int(self._test_count) == self.test_every:
                stats["curriculum/gradient_test_return"] = float(self._test_returns.mean())
                if stats["curriculum/gradient_test_return"] >= self.return_threshold:
                    self.advance()
                self._test_count.zero_()
            if int(self.stage_steps) >= self.stage_max_steps:
                self.advance()
        stats["curriculum/gradient_stage"] = float(self.stage)
        return stats

    def advance(self) -> None:
        """Moves to the next stage (in place, so workers see it) and restarts its test."""
        if int(self.stage) < self.stages:
            self.stage += 1
            logger.info("GRADIENT stage %d of %d (t = %.2f)", int(self.stage), self.stages, self.t)
        self.stage_steps.zero_()
        self._test_count.zero_()

    def extra_repr(self) -> str:
        return f"goal_dim={self.goal_dim}, stages={self.stages}, stage={int(self.stage)}"
