"""``TrainerHookBase`` hooks that turn a TorchRL ``Trainer`` into Algorithm 2.

Each hook does one line of the algorithm and owns the optimiser it needs, so the
``Trainer``'s own optimiser stays the agent's alone (the order they run in is
:mod:`torchrl_dicurl.trainers.algorithm`):

- :class:`CurriculumHook`: drives any teacher on the curriculum contract -- episode
  feedback after every batch, a refresh every ``teacher.refresh_every`` finished episodes
  (DiCuRL: Algorithm 1 + Eq. 11-12);
- :class:`AIMHook`: Eq. 4, a few AIM-potential steps every K env steps;
- :class:`EvaluationHook`: lines 15-21, test rollouts on the env's true desired goal
  (:func:`rollout_episodes`: one after another, or all at once in a batched env);
- :class:`NormalizerHook`: running observation/goal statistics for DDPG + HER;
- :class:`EnvRandomState` and :class:`EpisodeInProgress`: what a checkpoint must hold
  besides TorchRL's for a resumed run to be the run it continues.
"""
from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import nn
from tensordict import TensorDict, TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type
from torchrl.objectives import LossModule
from torchrl.trainers import DefaultOptimizationStepper, Trainer, TrainerHookBase

from torchrl_dicurl.curriculum.contract import EpisodeFeedback, GoalProposer, RefreshContext
from torchrl_dicurl.data import EpisodeFeedbackTracker, TrajectoryPool
from torchrl_dicurl.objectives.common import agent_q_value, optimizer_step, scalars
from torchrl_dicurl.trainers.success import steps_to_success

logger = logging.getLogger(__name__)


class DetachedOptimizationStepper(DefaultOptimizationStepper):
    """TorchRL's default optimisation step without its per-step extras; returns detached losses.

    The sum of the ``loss_*`` entries, backward, gradient clipping when the Trainer sets it,
    the optimiser step and ``zero_grad(set_to_none=True)``. TorchRL's default also computes a
    gradient norm at every step (a reduction per parameter tensor) that no hook here logs;
    skipping it is part of what brings the SAC update near a plain PyTorch one
    (``benchmarks/sac_update.py``). The losses come back detached so loggers get numbers.
    """

    def step(self, trainer: Trainer, sub_batch: TensorDictBase) -> TensorDictBase:
        losses = trainer.compute_loss(sub_batch)
        keys = [key for key in losses.keys() if key.startswith("loss")]
        if self.loss_components is not None:
            keys = [key for key in keys if key in self.loss_components]
        sum(losses.get(key) for key in keys).backward()
        if trainer.clip_norm is not None:  # the Trainer's default (None) clips nothing
            self._compute_and_clip_grad_norm(trainer.optimizer, trainer.clip_grad_norm, trainer.clip_norm)
        trainer.optimizer.step()
        trainer.optimizer.zero_grad(set_to_none=True)
        return losses.detach()


class _Periodic:
    """Fires once every ``every`` units of a growing counter (frames or episodes)."""

    def __init__(self, every: int, name: str = "the period") -> None:
        if every <= 0:
            raise ValueError(f"{name} must be positive, got {every}")
        self.every = every
        self.last = 0

    def due(self, count: int) -> bool:
        if count - self.last >= self.every:
            self.last = count - count % self.every
            return True
        return False


class CurriculumHook(TrainerHookBase):
    """Drives a teacher on the curriculum contract from a TorchRL ``Trainer``.

    * ``batch_process``: every collected batch goes into the trajectory pool, and the
      episodes that finished in it reach ``teacher.update`` as one
      :class:`~torchrl_dicurl.curriculum.EpisodeFeedback` (with the agent's value
      estimates when the teacher ``needs_values``, every step's observation when it
      ``needs_observations``);
    * ``post_steps``: every ``teacher.refresh_every`` finished episodes, once
      ``teacher.ready(ctx)``, ``teacher.refresh(ctx)`` with one
      :class:`~torchrl_dicurl.curriculum.RefreshContext` (DiCuRL: Algorithm 2, lines 10-12).

    The hook knows nothing about which teacher it drives.

    Args:
        teacher: the :class:`~torchrl_dicurl.curriculum.GoalProposer` behind the env's
            ``CurriculumGoalTransform``.
        replay_buffer: the agent's replay buffer (read only).
        pool: the trajectory pool this hook feeds from collected batches.
        desired_goal_sampler: ``n -> (n, goal_dim)`` samples of the desired-goal distribution.

    Keyword Args:
        initial_goal_sampler: ``n -> (n, goal_dim)`` initial achieved goals of the tasks
            (Fetch: the object's start), for teachers that weigh where each task starts.
        agent_loss: the agent's ``SACLoss`` / ``DDPGLoss``, for teachers that read its critic.
        aim_potential: the AIM potential, for teachers that read it (OUTPACE).
        feedback: the tracker that builds episode feedback (default: one with the sparse
            return's ``gamma`` 0.99).
        goals_table: if given, every refresh logs the teacher's ``curriculum_goals()`` to this
            table of the trainer's :class:`~torchrl_dicurl.trainers.run_logger.RunLogger`
            (``<output_dir>/<goals_table>.csv``: ``env_steps, update, goal_0, goal_1, ...``)
            for the curriculum plots.
        episodes_table: if given, every finished episode logs its goal, goal id and success to
            this table (``env_steps, episode, goal_id, success, goal_0, ...``), and the achieved
            goal at its first step and after its last (``initial_achieved_0, ...``,
            ``final_achieved_0, ...``): what any teacher proposed, whether or not it refreshes,
            and where the episode started and ended (a Fetch object in the gripper or lifted).

    Examples:
        >>> hook = CurriculumHook(teacher, rb, TrajectoryPool(700), env.sample_desired_goals)  # doctest: +SKIP
        >>> hook.register(trainer)  # doctest: +SKIP
    """

    def __init__(
        self,
        teacher: GoalProposer,
        replay_buffer: ReplayBuffer,
        pool: TrajectoryPool,
        desired_goal_sampler: Callable[[int], torch.Tensor],
        *,
        initial_goal_sampler: Callable[[int], torch.Tensor] | None = None,
        agent_loss: LossModule | None = None,
        aim_potential: nn.Module | None = None,
        feedback: EpisodeFeedbackTracker | None = None,
        goals_table: str | None = None,
        episodes_table: str | None = None,
    ) -> None:
        if teacher.needs_values and agent_loss is None:
            raise ValueError(f"{type(teacher).__name__} needs value estimates: give CurriculumHook the agent_loss")
        if teacher.needs_aim_potential and aim_potential is None:
            raise ValueError(f"{type(teacher).__name__} reads the AIM potential: give CurriculumHook the aim_potential")
        self.teacher = teacher
        self.replay_buffer = replay_buffer
        self.pool = pool
        self.desired_goal_sampler = desired_goal_sampler
        self.initial_goal_sampler = initial_goal_sampler
        self.agent_loss = agent_loss
        self.aim_potential = aim_potential
        self.feedback = feedback if feedback is not None else EpisodeFeedbackTracker()
        if teacher.needs_observations:
            self.feedback.keep_observations = True  # before the first batch, so every episode has them all
        self.goals_table = goals_table
        self.episodes_table = episodes_table
        self.episodes = 0  # finished episodes fed back
        every = teacher.refresh_every
        self._period = _Periodic(every, f"{type(teacher).__name__}.refresh_every") if every is not None else None
        self._trainer: Trainer | None = None
        self.env_steps = 0
        self.updates = 0
        self.last_metrics: dict[str, float] = {}

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op: pools the collected trajectories, gives the teacher feedback."""
        self.pool.extend(batch)
        feedback = self.feedback.extend(batch)
        if len(feedback):
            self._record_episodes(feedback, batch.numel())
            self.last_metrics.update(self.teacher.update(self._with_values(feedback)))
        return batch

    def _record_episodes(self, feedback: EpisodeFeedback, batch_steps: int) -> None:
        first, self.episodes = self.episodes, self.episodes + len(feedback)
        if self.episodes_table is None or self._trainer is None:
            return
        env_steps = self._trainer.collected_frames + batch_steps  # the Trainer counts the batch after this op
        columns = {"goal": feedback.goals, "initial_achieved": feedback.initial_achieved,
                   "final_achieved": feedback.final_achieved}  # where it was sent, where it started and ended
        rows = [{"env_steps": env_steps, "episode": first + i + 1, "goal_id": goal_id, "success": int(success)}
                for i, (goal_id, success) in enumerate(zip(feedback.goal_ids.tolist(), feedback.success.tolist()))]
        for name, values in columns.items():
            for row, vector in zip(rows, values.tolist()):
                row.update({f"{name}_{j}": x for j, x in enumerate(vector)})
        self._trainer.logger.log_rows(self.episodes_table, rows)

    def _with_values(self, feedback: EpisodeFeedback) -> EpisodeFeedback:
        if not self.teacher.needs_values:
            return feedback
        with torch.no_grad():
            values = agent_q_value(self.agent_loss, feedback.initial_observations, feedback.goals)
        feedback.value_estimates = values.squeeze(-1).cpu()
        return feedback

    def context(self) -> RefreshContext:
        """What a refresh now reads."""
        return RefreshContext(
            replay_buffer=self.replay_buffer, pool=self.pool, desired_goal_sampler=self.desired_goal_sampler,
            initial_goal_sampler=self.initial_goal_sampler, agent_loss=self.agent_loss, aim_potential=self.aim_potential,
            env_steps=self.env_steps,
            episodes=self.pool.episodes_finished, refreshes=self.updates,
        )

    def __call__(self) -> None:
        """``post_steps`` op: refreshes when enough episodes have finished since the last one."""
        self.step(self._trainer.collected_frames)

    def step(self, env_steps: int) -> None:
        """Refreshes if due (the same schedule without a ``Trainer``: plain loops call this)."""
        self.env_steps = env_steps
        if self._period is None:
            return
        self._period.every = self.teacher.refresh_every  # read at every step: a teacher may change it
        ctx = self.context()
        if self.teacher.ready(ctx) and self._period.due(self.pool.episodes_finished):
            self.refresh(ctx)

    def refresh(self, ctx: RefreshContext | None = None) -> dict[str, float]:
        """One refresh of the teacher now, whatever the schedule."""
        start = time.perf_counter()
        metrics = self.teacher.refresh(ctx if ctx is not None else self.context())
        self.updates += 1
        self._record_goals()
        self.last_metrics.update(metrics)
        self.last_metrics["curriculum/update_seconds"] = time.perf_counter() - start
        logger.debug("curriculum update %d: %s", self.updates, self.last_metrics)
        return self.last_metrics

    def _record_goals(self) -> None:
        goals = self.teacher.curriculum_goals()
        if self.goals_table is None or self._trainer is None or goals is None or not len(goals):
            return
        rows = [{"env_steps": self.env_steps, "update": self.updates, **{f"goal_{i}": float(x) for i, x in enumerate(goal)}}
                for goal in goals.detach().cpu().tolist()]
        self._trainer.logger.log_rows(self.goals_table, rows)

    def log(self, batch: TensorDictBase) -> dict[str, Any] | None:
        """``post_steps_log`` op: reports the last metrics once."""
        metrics, self.last_metrics = self.last_metrics, {}
        return metrics or None

    def state_dict(self) -> dict[str, Any]:
        return {
            "teacher": self.teacher.state_dict(),
            "pool": self.pool.state_dict(),
            "feedback": self.feedback.state_dict(),
            "last": self._period.last if self._period is not None else 0,
            "updates": self.updates,
            "episodes": self.episodes,
        }

    def drop_open_episodes(self) -> None:
        """Forgets the episodes still running (a resume that cannot continue them, see
        :class:`EpisodeInProgress`): dropped, never joined to the next."""
        self.pool.drop_open_episodes()
        self.feedback.drop_open_episodes()

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.teacher.load_state_dict(state_dict["teacher"])
        self.pool.load_state_dict(state_dict["pool"])
        self.feedback.load_state_dict(state_dict["feedback"])
        if self._period is not None:
            self._period.last = int(state_dict["last"])
        self.updates = int(state_dict["updates"])
        self.episodes = int(state_dict.get("episodes", 0))  # checkpoints before the episodes table: 0
        if self._trainer is not None:
            for table, column, kept in ((self.goals_table, "update", self.updates), (self.episodes_table, "episode", self.episodes)):
                if table is not None:
                    self._trainer.logger.truncate(table, lambda row, column=column, kept=kept: int(row[column]) <= kept)

    def register(self, trainer: Trainer, name: str = "curriculum") -> None:
        self._trainer = trainer
        trainer.register_op("batch_process", self.extend)
        trainer.register_op("post_steps", self)
        trainer.register_op("post_steps_log", self.log)
        trainer.register_module(name, self)


class EnvRandomState(TrainerHookBase):
    """Checkpoints the random generators of gymnasium envs (start states, goal samples).

    TorchRL's checkpoint restores torch's, numpy's and Python's global generators; the
    envs' own (``env.unwrapped.np_random``) would start afresh from their seeds on a resume,
    so the evaluation episodes after it would not be those of the run it continues.

    Args:
        envs: ``{name: gymnasium env}`` (the unwrapped envs behind the TorchRL envs).

    Examples:
        >>> from torchrl_dicurl.envs import gym_unwrapped, make_env
        >>> maze = gym_unwrapped(make_env("PointUMaze", seed=0))
        >>> rng = EnvRandomState({"train": maze})
        >>> saved = rng.state_dict()
        >>> first = maze.np_random.uniform()
        >>> rng.load_state_dict(saved)
        >>> maze.np_random.uniform() == first
        True
    """

    def __init__(self, envs: dict[str, Any]) -> None:
        self.envs = envs

    def state_dict(self) -> dict[str, Any]:
        return {name: env.np_random.bit_generator.state for name, env in self.envs.items()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        missing = sorted(self.envs.keys() - state_dict.keys())
        if missing:
            raise KeyError(f"the checkpoint holds no generator for the envs {missing} (it holds {sorted(state_dict)}); "
                           "was it written with other eval settings (batched_eval, eval_episodes)?")
        for name, env in self.envs.items():
            env.np_random.bit_generator.state = state_dict[name]

    def register(self, trainer: Trainer, name: str = "env_rng") -> None:
        trainer.register_module(name, self)


class EpisodeInProgress(TrainerHookBase):
    """Checkpoints the episode the collector is in, so that a resumed run goes on with it.

    A checkpoint falls between two collected batches, where the collector carries the last
    step's tensordict (after an auto-reset: the new episode's first observation and its
    curriculum goal, drawn before the checkpoint) and the env holds the simulator's state.
    Both are saved -- the carried tensordict, the env's ``get_state()`` (MuJoCo's state and
    the goal), the ``TimeLimit``'s step count and the collector's trajectory counter -- and
    put back on load, so the resumed collector steps on from there and collects what the
    uninterrupted run would (torch's generators and the envs' are restored beside it,
    :class:`EnvRandomState`); the open episodes of the trajectory pool and the feedback
    tracker stay joined to it.

    Where the env has no ``get_state`` (or the checkpoint none), the episode the checkpoint
    cut is ended instead: ``on_cut`` callbacks (the replay buffer marks its newest
    transition as an episode end, the curriculum hook drops its open episodes) run on load,
    and the new collector starts a new episode.

    TorchRL's checkpoint loads its components in name order; this one's,
    ``trainer_module.episode_in_progress``, comes after the collector's, the replay buffer's
    and the ``aim`` and ``curriculum`` hooks', whose loaded state the carried step and the cut
    callbacks replace.

    Args:
        collector: the run's collector.
        gym_env: the gymnasium env behind the training env, wrappers included (its
            ``TimeLimit`` keeps the episode's step count).
        on_cut: called on load when no episode state is restored.

    Examples:
        >>> from torchrl.collectors import Collector
        >>> from torchrl_dicurl.envs import make_env
        >>> env = make_env("PointUMaze", seed=0)
        >>> collector = Collector(env, None, frames_per_batch=10, total_frames=-1)
        >>> episode = EpisodeInProgress(collector, env.base_env._env)
        >>> saved = episode.state_dict()
        >>> step_count = saved["elapsed_steps"]
        >>> _ = next(iter(collector))
        >>> episode.load_state_dict(saved)  # back to where the state was taken
        >>> episode.restored, episode.time_limit._elapsed_steps == step_count
        (True, True)
    """

    def __init__(self, collector: Any, gym_env: Any, *, on_cut: Sequence[Callable[[], Any]] = ()) -> None:
        self.collector = collector
        self.env = gym_env.unwrapped
        self.time_limit = _find_wrapper_with(gym_env, "_elapsed_steps")
        self.on_cut = list(on_cut)
        self.restored = False

    @property
    def supported(self) -> bool:
        """Whether the env can save and restore its state mid-episode."""
        return hasattr(self.env, "get_state") and hasattr(self.env, "set_state")

    def state_dict(self) -> dict[str, Any]:
        carrier = getattr(self.collector, "_carrier", None)
        if not self.supported or carrier is None:
            return {}
        return {
            # as plain tensors: the checkpoint writer stores nested dicts, not TensorDicts
            "carrier": carrier.to_dict(),
            "carrier_batch_size": list(carrier.batch_size),
            "sim": self.env.get_state(),
            "elapsed_steps": None if self.time_limit is None else self.time_limit._elapsed_steps,
            "traj_pool": self.collector._traj_pool.state_dict(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.restored = bool(state_dict) and self.supported
        if not self.restored:
            for cut in self.on_cut:
                cut()
            return
        self.env.set_state(state_dict["sim"])
        if self.time_limit is not None:
            self.time_limit._elapsed_steps = state_dict["elapsed_steps"]
        self.collector._carrier = TensorDict(state_dict["carrier"], batch_size=state_dict["carrier_batch_size"]).clone()
        self.collector._traj_pool.load_state_dict(state_dict["traj_pool"])

    def register(self, trainer: Trainer, name: str = "episode_in_progress") -> None:
        # the name is a checkpoint component's (runner.load_checkpoint reads older checkpoints)
        trainer.register_module(name, self)


def _find_wrapper_with(env: Any, attribute: str) -> Any:
    while env is not None:
        if attribute in vars(env):
            return env
        env = getattr(env, "env", None)
    return None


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
        self._period = _Periodic(every_steps, "AIMHook every_steps")
        self._trainer: Trainer | None = None
        self.last_metrics: dict[str, float] = {}

    def extend(self, batch: TensorDictBase) -> TensorDictBase:
        """``batch_process`` op (with ``fills_buffer``): stores the collected transitions."""
        self.replay_buffer.extend(batch.reshape(-1))
        return batch

    def __call__(self) -> None:
        """``post_steps`` op."""
        self.step(self._trainer.collected_frames)

    def step(self, env_steps: int) -> None:
        """Updates if due (the same schedule without a ``Trainer``: plain loops call this)."""
        if len(self.replay_buffer) < self.batch_size:
            return
        if self._period.due(env_steps):
            self.update()

    def update(self) -> dict[str, float]:
        """``iterations`` steps of Eq. 4 on replay samples."""
        self.loss.train()  # the reward statistics (mu, sigma) update in training mode only
        for _ in range(self.iterations):
            losses = optimizer_step(self.loss, self.optimizer, self.replay_buffer.sample(self.batch_size))
        self.last_metrics = scalars(losses, "aim")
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

    def end_newest_episode(self) -> None:
        """Ends the episode its own buffer holds last (a resume that cannot continue it, see
        :class:`EpisodeInProgress`)."""
        if self.fills_buffer:
            self.replay_buffer.end_newest_episode()

    def register(self, trainer: Trainer, name: str = "aim") -> None:
        self._trainer = trainer
        if self.fills_buffer:
            trainer.register_op("batch_process", self.extend)
        trainer.register_op("post_steps", self)
        trainer.register_op("post_steps_log", self.log)
        trainer.register_module(name, self)


def rollout_episodes(env: EnvBase, policy: Callable[[TensorDictBase], TensorDictBase], episodes: int,
                     max_steps: int) -> list[TensorDictBase]:
    """``episodes`` rollouts of ``policy`` in ``env``, each cut at its end (at most ``max_steps``).

    An env of batch size ``[n]`` (:func:`~torchrl_dicurl.envs.make_serial_env`) runs ``n``
    episodes at once, one policy call per step for all of them; each env stops at its own end
    (TorchRL's partial steps: ``break_when_all_done``) and its episode is cut there. An unbatched
    env runs them one after another.

    Examples:
        >>> from torchrl_dicurl.envs import make_serial_env
        >>> [len(ep) for ep in rollout_episodes(make_serial_env("PointUMaze", 2, seed=0), None, 3, 5)]
        [5, 5, 5]
    """
    if len(env.batch_size) > 1:
        raise ValueError(f"rollout_episodes takes an env of batch size [] or [n], got {list(env.batch_size)}")
    found: list[TensorDictBase] = []
    while len(found) < episodes:
        if not env.batch_size:
            found.append(env.rollout(max_steps, policy, break_when_any_done=True))
            continue
        rollout = env.rollout(max_steps, policy, break_when_any_done=False, break_when_all_done=True)
        for episode in rollout.unbind(0):
            # after its end, an env's entries repeat its last step: cut at the first done
            done = episode["next", "done"].reshape(len(episode), -1).any(-1)
            found.append(episode[: int(done.nonzero()[0]) + 1] if done.any() else episode)
    return found[:episodes]


class EvaluationHook(TrainerHookBase):
    """Test rollouts on the env's true desired goal with deterministic actions (lines 15-21).

    The evaluation env has no curriculum transform (or one that is disabled), so the policy
    is conditioned on the task's own desired goal. An episode succeeds when the agent gets
    within the success radius at any step (``is_success``), or at the last step with
    ``success_at="final"``.

    Args:
        env: the evaluation env: unbatched (episodes one after another) or of batch size
            ``[n]`` (``n`` episodes at once, see :func:`rollout_episodes`).
        policy: the SAC actor.
        every_steps: period in env steps (authors: 1000).
        episodes: rollouts per evaluation (authors: 10).
        max_steps: rollout length (the maze horizon).
        table: if given, every evaluation logs a row (``env_steps, success_rate,
            mean_final_distance, wall_clock_s``) to this table of the trainer's
            :class:`~torchrl_dicurl.trainers.run_logger.RunLogger` (``<output_dir>/<table>.csv``).
        stop_at_success: if given, the trainer stops ``stop_margin_steps`` env steps after the
            first evaluation whose success rate reaches it.
        stop_margin_steps: how long the run goes on after that first hit (0: it stops at the
            hit; a margin of a few evaluations shows whether the success holds).
        success_at: ``"any"`` (the mazes: the goal reached at any step) or ``"final"``
            (Fetch, as HER/HGG report it: the object at the goal at the last step).
        progress: if given, maps the episodes' final achieved goals ``(n, goal_dim)`` to how far
            along the task they lie (a maze's :meth:`~torchrl_dicurl.envs.layouts.MazeSpec.path_progress`:
            0 at the start, 1 at the goal); each evaluation then also reports their mean,
            ``mean_final_progress``, the table's last column. In a maze the straight-line
            distance misleads (an agent pressed against the wall nearest the goal looks close):
            this says how far along the maze the policy gets while its success is still 0.

    Examples:
        >>> EvaluationHook(eval_env, actor, max_steps=100).register(trainer)  # doctest: +SKIP
    """

    FIELDS = ("env_steps", "success_rate", "mean_final_distance", "wall_clock_s")
    """The table's columns; ``mean_final_progress`` follows them when the hook has ``progress``."""

    def __init__(
        self,
        env: EnvBase,
        policy: Callable[[TensorDictBase], TensorDictBase],
        *,
        every_steps: int = 1000,
        episodes: int = 10,
        max_steps: int = 100,
        table: str | None = None,
        success_key: str = "is_success",
        stop_at_success: float | None = None,
        stop_margin_steps: int = 0,
        success_at: str = "any",
        progress: Callable[[torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        if success_at not in ("any", "final"):
            raise ValueError(f"success_at must be 'any' or 'final', got {success_at!r}")
        self.success_at = success_at
        self.progress = progress
        self.fields = self.FIELDS + (("mean_final_progress",) if progress is not None else ())
        self.env = env
        self.stop_at_success = stop_at_success
        self.stop_margin_steps = stop_margin_steps
        self.policy = policy
        self.episodes = episodes
        self.max_steps = max_steps
        self.table = table
        self.success_key = success_key
        self._period = _Periodic(every_steps, "EvaluationHook every_steps")
        self._trainer: Trainer | None = None
        self.history: list[dict[str, float]] = []
        self.wall_clock_offset = 0.0
        self._start = time.perf_counter()

    @torch.no_grad()
    def evaluate(self) -> dict[str, float]:
        """Runs ``episodes`` deterministic rollouts and returns their success rate, mean final
        distance to the goal and, with ``progress``, mean final progress."""
        successes, distances, finals = [], [], []
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            for episode in rollout_episodes(self.env, self.policy, self.episodes, self.max_steps):
                success = episode["next", self.success_key]
                successes.append((success[-1] if self.success_at == "final" else success).any().item())
                final = episode[-1]["next"]
                distances.append((final["achieved_goal"] - final["desired_goal"]).norm().item())
                finals.append(final["achieved_goal"])
        scores = {
            "success_rate": sum(successes) / len(successes),
            "mean_final_distance": sum(distances) / len(distances),
        }
        if self.progress is not None:
            scores["mean_final_progress"] = self.progress(torch.stack(finals)).nanmean().item()
        return scores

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
        if self.table is not None:
            self._trainer.logger.log_rows(self.table, [{field: row[field] for field in self.fields}])
        logger.info("eval at %d steps: success %.2f", frames, row["success_rate"])
        if self.reached_stop():
            self._trainer.request_stop(f"success rate {row['success_rate']:.2f} at {frames} env steps")
        scalars = {f"eval/{field}": row[field] for field in self.fields[1:] if field != "wall_clock_s"}
        return {**scalars, "log_pbar": True}

    def reached_stop(self) -> bool:
        """Whether ``stop_margin_steps`` have passed since an evaluation reached ``stop_at_success``."""
        if self.stop_at_success is None or not self.history:
            return False
        first_hit = steps_to_success(self.history, self.stop_at_success)
        return first_hit is not None and self.history[-1]["env_steps"] >= first_hit + self.stop_margin_steps

    def state_dict(self) -> dict[str, Any]:
        return {"history": list(self.history), "last": self._period.last, "wall_clock": self.wall_clock()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.history = list(state_dict["history"])
        self._period.last = int(state_dict["last"])
        self.wall_clock_offset = float(state_dict["wall_clock"])
        self._start = time.perf_counter()
        if self.table is not None and self._trainer is not None:
            # a crash after the checkpoint left rows that the resumed run will write again
            last = self.history[-1]["env_steps"] if self.history else -1
            self._trainer.logger.truncate(self.table, lambda row: float(row["env_steps"]) <= last)

    def register(self, trainer: Trainer, name: str = "evaluation") -> None:
        self._trainer = trainer
        trainer.register_op("post_steps_log", self)
        trainer.register_module(name, self)
