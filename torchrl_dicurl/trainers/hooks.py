"""``TrainerHookBase`` hooks that turn a TorchRL ``Trainer`` running SAC into Algorithm 2.

Each hook does one line of the algorithm and owns the optimiser it needs, so the
``Trainer``'s own optimiser stays SAC's alone:

- :class:`CurriculumHook`: Algorithm 1 + Eq. 12 (train the goal diffusion, refresh the
  proposer's pool of curriculum goals) every few finished episodes;
- :class:`AIMHook`: Eq. 4, a few AIM-potential steps every K env steps;
- :class:`EvaluationHook`: lines 15-21, test rollouts on the env's true desired goal;
- :class:`HGGHook`: HGG's curriculum (the Fetch baseline) on :class:`CurriculumHook`;
- :class:`NormalizerHook`: running observation/goal statistics for DDPG + HER.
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
from torchrl_dicurl.objectives.common import agent_q_value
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
        loss: the diffusion goal loss (its model is shared with ``proposer``), or ``None``
            for a proposer that learns nothing of its own (HGG, see :class:`HGGHook`).
        optimizer: optimiser over the diffusion model's parameters only (or ``None``).
        proposer: the proposer used by the env's ``CurriculumGoalTransform``.
        replay_buffer: the SAC replay buffer (read only).
        pool: the trajectory pool fed by :meth:`extend` from collected batches.
        desired_goal_sampler: ``n -> (n, goal_dim)`` samples of the desired-goal distribution.
        every_episodes: update period in finished episodes (authors: 25).
        iterations: optimiser steps per update (authors: 300).
        batch_size: replay transitions per step (authors: 700).
        n_desired_goals: desired-goal samples matched in Eq. 12 (authors: 100).
        initial_goal_sampler: ``n -> (n, goal_dim)`` initial achieved goals of the tasks, for
            a proposer whose selection weighs where each task starts (Fetch: the object's
            start, ``DiffusionGoalProposer(start_weight=...)``); ``None`` on the mazes.
        goals_csv: if given, every update appends its pool of curriculum goals to this CSV
            (``env_steps, update, goal_0, goal_1, ...``) for the curriculum plots.

    Examples:
        >>> hook = CurriculumHook(loss, optimizer, proposer, rb, pool, env.sample_desired_goals)  # doctest: +SKIP
        >>> hook.register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        loss: LossModule | None,
        optimizer: torch.optim.Optimizer | None,
        proposer: GoalProposer,
        replay_buffer: ReplayBuffer,
        pool: TrajectoryPool,
        desired_goal_sampler: Callable[[int], torch.Tensor],
        *,
        every_episodes: int = 25,
        iterations: int = 300,
        batch_size: int = 700,
        n_desired_goals: int = 100,
        initial_goal_sampler: Callable[[int], torch.Tensor] | None = None,
        goals_csv: str | Path | None = None,
    ) -> None:
        self.loss = loss
        self.optimizer = optimizer
        self.proposer = proposer
        self.replay_buffer = replay_buffer
        self.pool = pool
        self.desired_goal_sampler = desired_goal_sampler
        self.initial_goal_sampler = initial_goal_sampler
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
        losses = {}
        for _ in range(self.iterations if self.loss is not None else 0):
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
        if self.initial_goal_sampler is None:
            self.proposer.refresh(self.pool.padded_states(), desired)
            return
        initial = torch.as_tensor(self.initial_goal_sampler(self.n_desired_goals), dtype=torch.float32)
        self.proposer.refresh(self.pool.padded_states(), desired, initial)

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
            "optimizer": self.optimizer.state_dict() if self.optimizer is not None else {},
            "proposer": self.proposer.state_dict(),
            "pool": self.pool.state_dict(),
            "last": self._period.last,
            "updates": self.updates,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        if self.optimizer is not None:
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


class HGGHook(CurriculumHook):
    """HGG's curriculum update (Ren et al., 2019) on the same hook machinery as DiCuRL's.

    Every ``every_episodes`` finished episodes it values each pooled trajectory's achieved
    goals from that trajectory's initial state with the agent's critic,
    ``V_it = Q(s_i0, a_it, pi(s_i0, a_it))`` clipped to HGG's ``[-1 / (1 - gamma), 0]``,
    samples ``n_desired_goals`` tasks (initial achieved goal, desired goal) and calls
    :meth:`~torchrl_dicurl.curriculum.HGGGoalProposer.refresh`. Nothing is trained here.

    Args:
        proposer: the :class:`~torchrl_dicurl.curriculum.HGGGoalProposer` of the env's
            ``CurriculumGoalTransform``.
        agent_loss: the agent's ``DDPGLoss`` (or ``SACLoss``), read for its critic.
        replay_buffer: the agent's replay buffer (only its size is read).
        pool: a :class:`TrajectoryPool` of achieved goals (``state_key="achieved_goal"``).
        observation_pool: a :class:`TrajectoryPool` of observations, fed the same batches.
        desired_goal_sampler: ``n -> (n, goal_dim)`` desired goals.
        initial_goal_sampler: ``n -> (n, goal_dim)`` initial achieved goals of the tasks.
        every_episodes: update period in finished episodes (HGG: 50, one cycle).
        n_desired_goals: tasks matched per update (HGG: 50).
        goals_csv: as for :class:`CurriculumHook`.

    Examples:
        >>> HGGHook(proposer, ddpg_loss, rb, goal_pool, obs_pool, env.sample_desired_goals,
        ...         env.sample_initial_achieved_goals).register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        proposer: GoalProposer,
        agent_loss: LossModule,
        replay_buffer: ReplayBuffer,
        pool: TrajectoryPool,
        observation_pool: TrajectoryPool,
        desired_goal_sampler: Callable[[int], torch.Tensor],
        initial_goal_sampler: Callable[[int], torch.Tensor],
        *,
        every_episodes: int = 50,
        n_desired_goals: int = 50,
        goals_csv: str | Path | None = None,
    ) -> None:
        super().__init__(
            None, None, proposer, replay_buffer, pool, desired_goal_sampler,
            every_episodes=every_episodes, iterations=0, batch_size=1,
            n_desired_goals=n_desired_goals, initial_goal_sampler=initial_goal_sampler, goals_csv=goals_csv,
        )
        self.agent_loss = agent_loss
        self.observation_pool = observation_pool

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op: pools the achieved goals and the observations."""
        self.observation_pool.extend(batch)
        return super().extend(batch)

    @torch.no_grad()
    def trajectory_values(self, achieved: torch.Tensor, observations: torch.Tensor) -> torch.Tensor:
        """``(M, T)`` clipped values of reaching each achieved goal from the initial state."""
        initial_state = observations[:, :1].expand(*achieved.shape[:2], -1)
        values = agent_q_value(self.agent_loss, initial_state, achieved).squeeze(-1)
        gamma = float(getattr(self.proposer, "gamma", 0.98))
        return values.clamp(-1.0 / (1.0 - gamma), 0.0)

    def _refresh_proposer(self) -> None:
        achieved, observations = self.pool.padded_states(), self.observation_pool.padded_states()
        n = self.n_desired_goals
        desired = torch.as_tensor(self.desired_goal_sampler(n), dtype=torch.float32)
        initial = torch.as_tensor(self.initial_goal_sampler(n), dtype=torch.float32)
        values = self.trajectory_values(achieved, observations)
        self.proposer.refresh(achieved, values, desired, initial)
        self._value_mean = float(values.mean())

    def update(self) -> dict[str, float]:
        """One HGG update: value the pooled trajectories, match, refill the pool."""
        super().update()
        self.last_metrics["curriculum/hgg_value_mean"] = self._value_mean
        return self.last_metrics

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "observation_pool": self.observation_pool.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        super().load_state_dict(state_dict)
        self.observation_pool.load_state_dict(state_dict["observation_pool"])


class NormalizerHook(TrainerHookBase):
    """Updates the running observation and goal statistics from each collected batch.

    The statistics are those of :class:`~torchrl_dicurl.modules.RunningNormalizer`,
    shared by the DDPG networks (HER's normalisation, clip 5). The goal statistics see
    both desired and achieved goals, since HER relabels goals with achieved ones. Updates
    happen on the collection side (``batch_process``), before the batch is stored.

    Args:
        observation_normalizer: statistics of ``observation``.
        goal_normalizer: statistics of the goals.
        observation_key: Defaults to ``"observation"``.
        goal_keys: Defaults to ``("desired_goal", "achieved_goal")``.

    Examples:
        >>> NormalizerHook(obs_norm, goal_norm).register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        observation_normalizer: torch.nn.Module,
        goal_normalizer: torch.nn.Module,
        *,
        observation_key: str = "observation",
        goal_keys: tuple[str, ...] = ("desired_goal", "achieved_goal"),
    ) -> None:
        self.observation_normalizer = observation_normalizer
        self.goal_normalizer = goal_normalizer
        self.observation_key = observation_key
        self.goal_keys = goal_keys

    def __call__(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op: adds the batch to the statistics and returns it unchanged."""
        self.observation_normalizer.update(batch.get(self.observation_key))
        for key in self.goal_keys:
            self.goal_normalizer.update(batch.get(key))
        return batch

    def state_dict(self) -> dict[str, Any]:
        return {
            "observation": self.observation_normalizer.state_dict(),
            "goal": self.goal_normalizer.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.observation_normalizer.load_state_dict(state_dict["observation"])
        self.goal_normalizer.load_state_dict(state_dict["goal"])

    def register(self, trainer: Trainer, name: str = "normalizer") -> None:
        trainer.register_op("batch_process", self)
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
    within the success radius at any step (``is_success``), or at the last step with
    ``success_at="final"``.

    Args:
        env: the evaluation env.
        policy: the SAC actor.
        every_steps: period in env steps (authors: 1000).
        episodes: rollouts per evaluation (authors: 10).
        max_steps: rollout length (the maze horizon).
        csv_path: if given, every evaluation appends a row to this CSV file.
        stop_at_success: if given, the first evaluation whose success rate reaches it asks the
            trainer to stop (benchmarks of "steps to success" need nothing after it).
        success_at: ``"any"`` (the mazes: the goal reached at any step) or ``"final"``
            (Fetch, as HER/HGG report it: the object at the goal at the last step).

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
        success_at: str = "any",
    ) -> None:
        if success_at not in ("any", "final"):
            raise ValueError(f"success_at must be 'any' or 'final', got {success_at!r}")
        self.success_at = success_at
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
                success = rollout["next", self.success_key]
                successes.append((success[-1] if self.success_at == "final" else success).any().item())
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
