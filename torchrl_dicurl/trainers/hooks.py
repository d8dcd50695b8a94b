"""``TrainerHookBase`` hooks that turn a TorchRL ``Trainer`` running SAC into Algorithm 2.

Each hook does one line of the algorithm and owns the optimiser it needs, so the
``Trainer``'s own optimiser stays SAC's alone:

- :class:`CurriculumHook`: Algorithm 1 + Eq. 12 (train the goal diffusion, refresh the
  proposer's pool of curriculum goals) every few finished episodes;
- :class:`AIMHook`: Eq. 4, a few AIM-potential steps every K env steps;
- :class:`EvaluationHook`: lines 15-21, test rollouts on the env's true desired goal.
"""
from __future__ import annotations

import csv
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.objectives import LossModule
from torchrl.trainers import DefaultOptimizationStepper, Trainer, TrainerHookBase

from torchrl_dicurl.curriculum.proposers import FinalStateGoalProposer, GoalProposer
from torchrl_dicurl.trainers.trajectories import TrajectoryPool

logger = logging.getLogger(__name__)


def sample_stored(replay_buffer: ReplayBuffer, batch_size: int) -> TensorDictBase:
    """Uniform transitions straight from storage: no HER relabelling, no reward transform.

    The diffusion loss (Eq. 10) models the states and goals the agent actually visited,
    so it must see stored achieved goals, not relabelled ones.

    Examples:
        >>> batch = sample_stored(replay_buffer, 700)  # doctest: +SKIP
    """
    storage = replay_buffer.storage
    index = torch.randint(len(storage), (batch_size,))
    return storage[index]


def optimizer_step(loss: LossModule, optimizer: torch.optim.Optimizer, batch: TensorDictBase) -> TensorDictBase:
    """One gradient step on the sum of the ``loss_*`` entries (TorchRL's convention).

    Returns:
        The loss module's output, detached (losses and diagnostics).

    Examples:
        >>> losses = optimizer_step(aim_loss, aim_optimizer, replay_buffer.sample(512))  # doctest: +SKIP
    """
    losses = loss(batch)
    total = sum(value for key, value in losses.items() if key.startswith("loss_"))
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    return losses.detach()


def _truncate_csv(path: Path, keep: Callable[[dict[str, str]], bool]) -> None:
    """Rewrites a CSV file with only the rows ``keep`` accepts."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        fields, rows = reader.fieldnames, [row for row in reader if keep(row)]
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


class DetachedOptimizationStepper(DefaultOptimizationStepper):
    """TorchRL's default SAC step, returning detached losses so loggers get plain numbers."""

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        return super().step(trainer, sub_batch).detach()


class _Periodic:
    """Fires once every ``every`` units of a growing counter (frames or episodes)."""

    def __init__(self, every: int) -> None:
        if every <= 0:
            raise ValueError(f"the period must be positive, got {every}")
        self.every = every
        self.last = 0

    def due(self, count: int) -> bool:
        if count - self.last >= self.every:
            self.last = count - count % self.every
            return True
        return False


class CurriculumHook(TrainerHookBase):
    """Trains the goal diffusion model and refreshes the curriculum (Algorithm 2, lines 10-12).

    Every ``every_episodes`` finished episodes it runs ``iterations`` optimiser steps of
    :class:`~torchrl_dicurl.objectives.DiffusionGoalLoss` on replay transitions, then asks
    the proposer for new curriculum goals from the pooled trajectories: the diffusion
    proposer conditions on every state of the last trajectories and selects with Eq. 12;
    the s_T proposer (Supp. B) conditions on their final states.

    Args:
        loss: the diffusion goal loss (its model is shared with ``proposer``).
        optimizer: optimiser over the diffusion model's parameters only.
        proposer: the proposer used by the env's ``CurriculumGoalTransform``.
        replay_buffer: the SAC replay buffer (read only).
        pool: the trajectory pool fed by :meth:`extend` from collected batches.
        desired_goal_sampler: ``n -> (n, goal_dim)`` samples of the desired-goal distribution.
        every_episodes: update period in finished episodes (authors: 25).
        iterations: optimiser steps per update (authors: 300).
        batch_size: replay transitions per step (authors: 700).
        n_desired_goals: desired-goal samples matched in Eq. 12 (authors: 100).
        goals_csv: if given, every update appends its pool of curriculum goals to this CSV
            (``env_steps, update, goal_0, goal_1, ...``) for the curriculum plots.

    Examples:
        >>> hook = CurriculumHook(loss, optimizer, proposer, rb, pool, env.sample_desired_goals)  # doctest: +SKIP
        >>> hook.register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        loss: LossModule,
        optimizer: torch.optim.Optimizer,
        proposer: GoalProposer,
        replay_buffer: ReplayBuffer,
        pool: TrajectoryPool,
        desired_goal_sampler: Callable[[int], torch.Tensor],
        *,
        every_episodes: int = 25,
        iterations: int = 300,
        batch_size: int = 700,
        n_desired_goals: int = 100,
        goals_csv: str | Path | None = None,
    ) -> None:
        self.loss = loss
        self.optimizer = optimizer
        self.proposer = proposer
        self.replay_buffer = replay_buffer
        self.pool = pool
        self.desired_goal_sampler = desired_goal_sampler
        self.iterations = iterations
        self.batch_size = batch_size
        self.n_desired_goals = n_desired_goals
        self.goals_csv = Path(goals_csv) if goals_csv is not None else None
        self._period = _Periodic(every_episodes)
        self._trainer: Trainer | None = None
        self.updates = 0
        self.last_metrics: dict[str, float] = {}

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op: pools the collected trajectories."""
        self.pool.extend(batch)
        return batch

    def __call__(self) -> None:
        """``post_steps`` op: updates when enough episodes have finished since the last one."""
        if len(self.replay_buffer) < self.batch_size or not len(self.pool):
            return
        if self._period.due(self.pool.episodes_finished):
            self.update()

    def update(self) -> dict[str, float]:
        """One curriculum update: ``iterations`` steps of Eq. 11, then a proposer refresh."""
        start = time.perf_counter()
        losses = None
        for _ in range(self.iterations):
            losses = optimizer_step(self.loss, self.optimizer, sample_stored(self.replay_buffer, self.batch_size))
        self._refresh_proposer()
        self.updates += 1
        self._record_goals()
        self.last_metrics = {f"curriculum/{k}": float(v) for k, v in losses.items() if v.numel() == 1}
        self.last_metrics["curriculum/update_seconds"] = time.perf_counter() - start
        logger.debug("curriculum update %d: %s", self.updates, self.last_metrics)
        return self.last_metrics

    def _refresh_proposer(self) -> None:
        if isinstance(self.proposer, FinalStateGoalProposer):
            self.proposer.refresh(self.pool.final_states(last=self._period.every))
            return
        desired = torch.as_tensor(self.desired_goal_sampler(self.n_desired_goals), dtype=torch.float32)
        self.proposer.refresh(self.pool.padded_states(), desired)

    def _record_goals(self) -> None:
        if self.goals_csv is None:
            return
        goals = self.proposer.pool.detach().cpu().tolist()
        steps = self._trainer.collected_frames if self._trainer is not None else -1
        new_file = not self.goals_csv.exists()
        with self.goals_csv.open("a", newline="") as f:
            writer = csv.writer(f)
            if new_file:
                writer.writerow(["env_steps", "update", *(f"goal_{i}" for i in range(len(goals[0])))])
            writer.writerows([steps, self.updates, *goal] for goal in goals)

    def log(self, batch: TensorDictBase) -> dict[str, Any] | None:
        """``post_steps_log`` op: reports the last update's losses once."""
        metrics, self.last_metrics = self.last_metrics, {}
        return metrics or None

    def state_dict(self) -> dict[str, Any]:
        return {
            "optimizer": self.optimizer.state_dict(),
            "proposer": self.proposer.state_dict(),
            "pool": self.pool.state_dict(),
            "last": self._period.last,
            "updates": self.updates,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state_dict["optimizer"])
        self.proposer.load_state_dict(state_dict["proposer"])
        self.pool.load_state_dict(state_dict["pool"])
        self._period.last = int(state_dict["last"])
        self.updates = int(state_dict["updates"])
        if self.goals_csv is not None and self.goals_csv.exists():
            # a crash after the checkpoint left rows that the resumed run will write again
            _truncate_csv(self.goals_csv, lambda row: int(row["update"]) <= self.updates)

    def register(self, trainer: Trainer, name: str = "curriculum") -> None:
        self._trainer = trainer
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("post_steps", self)
        trainer.register_op("post_steps_log", self.log)
        trainer.register_module(name, self)


class AIMHook(TrainerHookBase):
    """Updates the AIM potential every ``every_steps`` env steps (Algorithm 2, line 14).

    Args:
        loss: the :class:`~torchrl_dicurl.objectives.AIMLoss`.
        optimizer: optimiser over the potential's parameters only.
        replay_buffer: a HER buffer: its samples carry relabelled goals, so the potential
            learns about goals the agent has reached.
        every_steps: period in env steps (authors: 1000).
        iterations: optimiser steps per update (authors: 10).
        batch_size: transitions per step (authors: 512).
        fills_buffer: the hook writes each collected batch into ``replay_buffer`` itself and
            checkpoints it. Use it for a buffer of the AIM's own: the authors train the
            potential on the most recent transitions only (10,000 on the U- and N-maze), so
            it forgets the early visits and pushes down where the agent is *now*, e.g. a
            corner it got stuck in. Leave it False for a buffer another hook fills.

    Examples:
        >>> recent = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=10_000)  # doctest: +SKIP
        >>> AIMHook(aim_loss, optimizer, recent, fills_buffer=True).register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        loss: LossModule,
        optimizer: torch.optim.Optimizer,
        replay_buffer: ReplayBuffer,
        *,
        every_steps: int = 1000,
        iterations: int = 10,
        batch_size: int = 512,
        fills_buffer: bool = False,
    ) -> None:
        self.loss = loss
        self.optimizer = optimizer
        self.replay_buffer = replay_buffer
        self.fills_buffer = fills_buffer
        self.iterations = iterations
        self.batch_size = batch_size
        self._period = _Periodic(every_steps)
        self._trainer: Trainer | None = None
        self.last_metrics: dict[str, float] = {}

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op (with ``fills_buffer``): stores the collected transitions."""
        self.replay_buffer.extend(batch.reshape(-1))
        return batch

    def __call__(self) -> None:
        """``post_steps`` op."""
        if len(self.replay_buffer) < self.batch_size:
            return
        if self._period.due(self._trainer.collected_frames):
            self.update()

    def update(self) -> dict[str, float]:
        """``iterations`` steps of Eq. 4 on replay samples."""
        self.loss.train()  # the reward statistics (mu, sigma) update in training mode only
        for _ in range(self.iterations):
            losses = optimizer_step(self.loss, self.optimizer, self.replay_buffer.sample(self.batch_size))
        self.last_metrics = {f"aim/{k}": float(v) for k, v in losses.items() if v.numel() == 1}
        return self.last_metrics

    def log(self, batch: TensorDictBase) -> dict[str, Any] | None:
        """``post_steps_log`` op: reports the last update's losses once."""
        metrics, self.last_metrics = self.last_metrics, {}
        return metrics or None

    def state_dict(self) -> dict[str, Any]:
        state = {"optimizer": self.optimizer.state_dict(), "last": self._period.last}
        if self.fills_buffer:
            state["replay_buffer"] = self.replay_buffer.state_dict()
        return state

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.optimizer.load_state_dict(state_dict["optimizer"])
        self._period.last = int(state_dict["last"])
        if self.fills_buffer:
            self.replay_buffer.load_state_dict(state_dict["replay_buffer"])

    def register(self, trainer: Trainer, name: str = "aim") -> None:
        self._trainer = trainer
        if self.fills_buffer:
            trainer.register_op("batch_process", self.extend)
        trainer.register_op("post_steps", self)
        trainer.register_op("post_steps_log", self.log)
        trainer.register_module(name, self)


class EvaluationHook(TrainerHookBase):
    """Test rollouts on the env's true desired goal with deterministic actions (lines 15-21).

    The evaluation env has no curriculum transform (or one that is disabled), so the policy
    is conditioned on the task's own desired goal. An episode succeeds when the agent gets
    within the success radius at any step (``is_success``).

    Args:
        env: the evaluation env.
        policy: the SAC actor.
        every_steps: period in env steps (authors: 1000).
        episodes: rollouts per evaluation (authors: 10).
        max_steps: rollout length (the maze horizon).
        csv_path: if given, every evaluation appends a row to this CSV file.
        stop_at_success: if given, the first evaluation whose success rate reaches it asks the
            trainer to stop (benchmarks of "steps to success" need nothing after it).

    Examples:
        >>> EvaluationHook(eval_env, actor, max_steps=100).register(trainer)  # doctest: +SKIP
    """

    FIELDS = ("env_steps", "success_rate", "mean_final_distance", "wall_clock_s")

    def __init__(
        self,
        env: EnvBase,
        policy: Callable[[TensorDictBase], TensorDictBase],
        *,
        every_steps: int = 1000,
        episodes: int = 10,
        max_steps: int = 100,
        csv_path: str | Path | None = None,
        success_key: str = "is_success",
        stop_at_success: float | None = None,
    ) -> None:
        self.env = env
        self.stop_at_success = stop_at_success
        self.policy = policy
        self.episodes = episodes
        self.max_steps = max_steps
        self.csv_path = Path(csv_path) if csv_path is not None else None
        self.success_key = success_key
        self._period = _Periodic(every_steps)
        self._trainer: Trainer | None = None
        self.history: list[dict[str, float]] = []
        self.wall_clock_offset = 0.0
        self._start = time.perf_counter()

    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Runs ``episodes`` deterministic rollouts and returns success rate and distance."""
        successes, distances = [], []
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(self.episodes):
                rollout = self.env.rollout(self.max_steps, self.policy, break_when_any_done=True)
                successes.append(rollout["next", self.success_key].any().item())
                final = rollout[-1]["next"]
                distances.append((final["achieved_goal"] - final["desired_goal"]).norm().item())
        return {
            "success_rate": sum(successes) / len(successes),
            "mean_final_distance": sum(distances) / len(distances),
        }

    def wall_clock(self) -> float:
        """Seconds of training so far, including time before a resume."""
        return self.wall_clock_offset + time.perf_counter() - self._start

    def __call__(self, batch: TensorDictBase | None = None) -> dict[str, Any] | None:
        """``post_steps_log`` op: evaluates when due and returns metrics to log."""
        frames = self._trainer.collected_frames
        if not self._period.due(frames):
            return None
        row = {"env_steps": frames, **self.evaluate(), "wall_clock_s": self.wall_clock()}
        self.history.append(row)
        self._append_csv(row)
        logger.info("eval at %d steps: success %.2f", frames, row["success_rate"])
        if self.reached_stop():
            self._trainer.request_stop(f"success rate {row['success_rate']:.2f} at {frames} env steps")
        return {"eval/success_rate": row["success_rate"], "eval/mean_final_distance": row["mean_final_distance"], "log_pbar": True}

    def reached_stop(self) -> bool:
        """Whether an evaluation so far reached ``stop_at_success``."""
        if self.stop_at_success is None:
            return False
        return any(row["success_rate"] >= self.stop_at_success - 1e-9 for row in self.history)

    def _append_csv(self, row: dict[str, float]) -> None:
        if self.csv_path is None:
            return
        new_file = not self.csv_path.exists()
        with self.csv_path.open("a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.FIELDS)
            if new_file:
                writer.writeheader()
            writer.writerow(row)

    def state_dict(self) -> dict[str, Any]:
        return {"history": list(self.history), "last": self._period.last, "wall_clock": self.wall_clock()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.history = list(state_dict["history"])
        self._period.last = int(state_dict["last"])
        self.wall_clock_offset = float(state_dict["wall_clock"])
        self._start = time.perf_counter()
        if self.csv_path is not None and self.csv_path.exists():
            # a crash after the checkpoint left rows that the resumed run will write again
            last = self.history[-1]["env_steps"] if self.history else -1
            _truncate_csv(self.csv_path, lambda row: float(row["env_steps"]) <= last)

    def register(self, trainer: Trainer, name: str = "evaluation") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps_log", self)
        trainer.register_module(name, self)
