"""``DiCuRLCurriculum``: DiCuRL's curriculum as a drop-in for a hand-written TorchRL loop.

One object builds, from the library's public pieces, everything Algorithm 2 adds to an
off-policy goal-conditioned agent (SAC, DDPG) on a goal env with ``observation``,
``achieved_goal`` and ``desired_goal`` keys:

* **collection side** -- a :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform`,
  appended to the training env, whose
  :class:`~torchrl_dicurl.curriculum.DiffusionGoalProposer` hands out curriculum goals at
  each reset (lines 5-7);
* **data** -- the HER replay buffer with the AIM reward (:attr:`DiCuRLCurriculum.replay_buffer`),
  which the agent stores into and samples from (line 9, Sec. 3.3);
* **training side** -- a :class:`~torchrl_dicurl.trainers.CurriculumHook` (trajectory pool,
  episode feedback, and every ``refresh_every`` finished episodes Eq. 11's diffusion training
  and Eq. 12's selection, lines 10-12) and an :class:`~torchrl_dicurl.trainers.AIMHook`
  (Eq. 4 every ``aim_every_steps`` env steps, line 14), both driven by
  :meth:`DiCuRLCurriculum.observe`.

What stays the user's: the agent (its networks, loss, optimiser, target updates), the
collector and the loop. The desired goals Eq. 12 matches against are the env's own, those it
drew at its recent resets (the ``task_goal`` of each episode's first step), so the env needs
no goal sampler either.
"""
from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from typing import Any, Literal

import torch
from tensordict import TensorDictBase
from torch import Tensor
from torchrl.envs import TransformedEnv
from torchrl.objectives import LossModule

from torchrl_dicurl.curriculum import DiffusionGoalProposer, DiffusionTraining
from torchrl_dicurl.curriculum.teachers.pool import Bound
from torchrl_dicurl.data import GoalReplayBuffer, TrajectoryPool, make_her_replay_buffer, stored_reward
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.modules.diffusion import goal_bounds
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.trainers.config import CURRICULUM_AIM_GOALS
from torchrl_dicurl.trainers.hooks import AIMHook, CurriculumHook
from torchrl_dicurl.transforms import AIMRewardTransform, CurriculumGoalTransform
from torchrl_dicurl.transforms.curriculum import RewardFn, finite_goal_bounds

logger = logging.getLogger(__name__)

__all__ = ["DiCuRLCurriculum"]

_ENV_KEYS = ("observation", "achieved_goal", "desired_goal")


class DiCuRLCurriculum:
    """DiCuRL's curriculum (Algorithm 2) for a plain TorchRL loop, in one object.

    The constructor appends a :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform`
    to ``env`` (in place, so build the collector on ``env`` afterwards, and append any
    transform of your own before). Then, in the loop:

    .. code-block:: python

        replay_buffer = curriculum.replay_buffer  # HER + the AIM reward
        for batch in collector:
            replay_buffer.extend(batch.reshape(-1))
            curriculum.observe(batch, env_steps)  # pool, feedback, refresh, AIM when due
            ...  # the agent's updates on replay_buffer.sample(batch_size)

    :meth:`observe` stores nothing in :attr:`replay_buffer`: the loop's own
    ``replay_buffer.extend`` does, as it would for any buffer (call it before
    :meth:`observe`, so a refresh trains on the newest batch too). Evaluate on a second env
    built like ``env`` but without the curriculum, or on ``env`` inside
    ``with curriculum.disabled():`` (between episodes: a reset applies the mode).

    The parts, all attributes: :attr:`transform`, :attr:`proposer` (holds :attr:`diffusion`
    and its Eq. 11 training with :attr:`diffusion_loss`), :attr:`aim_loss` with
    :attr:`aim_optimizer`, :attr:`replay_buffer`, :attr:`pool`, :attr:`curriculum_hook`,
    :attr:`aim_hook`. The diffusion model conditions on ``observation``; goals are
    ``desired_goal``'s size. Modules go to the device of ``agent_loss``'s parameters.

    Args:
        env: the training env, a :class:`~torchrl.envs.TransformedEnv` with
            ``observation``, ``achieved_goal`` and ``desired_goal`` (e.g.
            ``TransformedEnv(GymEnv("FetchReach-v4"), DoubleToFloat())``).
        agent_loss: the agent's ``SACLoss`` / ``DDPGLoss``; its actor and critics (read,
            never trained here) give Eq. 11's Q term. Its actor reads
            ``[observation, desired_goal]``.

    Keyword Args:
        goal_low: lower bound of the goal space (a float or ``(d,)``): with ``goal_high``
            the diffusion model's clamp, where curriculum goals are clipped, and the AIM
            potential's input scale. Default: the ``desired_goal`` spec's bounds where
            finite; with none, goals are left unclipped (and the transform warns).
        goal_high: upper bound of the goal space.
        distance_threshold: success radius against curriculum goals; ``None``: the env's
            own (see :class:`~torchrl_dicurl.transforms.CurriculumGoalTransform`). Envs that
            have none, such as gymnasium-robotics' mazes (0.45), need it.
        reward_fn: reward against curriculum goals; ``None``: the env's own.
        terminate_on_success: end an episode when its curriculum goal is reached (the
            authors' mazes); ``False`` for tasks that run on (Fetch). Defaults to ``True``.
        refresh_every: finished episodes between refreshes (authors: 25). Defaults to 10.
        pool_trajectories: finished episodes whose states the refresh samples goals from
            (authors: 700). Defaults to 100.
        n_desired_goals: ``K``, desired goals matched per refresh (Eq. 12), also how many
            recent reset goals are kept to draw them from (authors: 100). Defaults to 100.
        goal_noise: std of the noise added to picked pool goals (authors: 0.5 mazes, 0
            Fetch). Defaults to 0.5.
        diffusion_steps: ``N`` (authors: 10). Defaults to 10.
        denoiser_hidden_dim: width of the denoiser (authors: 256). Defaults to 64.
        diffusion_iterations: Eq. 11 steps per refresh (authors: 300). Defaults to 50.
        diffusion_batch_size: stored transitions per Eq. 11 step (authors: 700); also what
            the replay buffer must hold before the first refresh. Defaults to 256.
        diffusion_lr: Adam's learning rate for the denoiser (authors: 3e-4).
        xi_d, xi_q, xi_r: Eq. 11's weights (authors: 1 / 10 / 1 on the mazes, 5 / 1 / 1 on
            Fetch). Default to 1 / 10 / 1.
        aim_goal: the goal the AIM term of Eq. 11 scores generated goals against:
            ``"pursued"`` (the stored transition's goal, the authors' code) or ``"task"``
            (the env's own, as the paper writes it). Defaults to ``"pursued"``.
        aim_every_steps: env steps between AIM updates (authors: 1000). Defaults to 1000.
        aim_iterations: Eq. 4 steps per update (authors: 10). Defaults to 10.
        aim_batch_size: transitions per Eq. 4 step (authors: 512). Defaults to 256.
        aim_lr: Adam's learning rate for the potential (authors: 1e-4).
        aim_lambda: the potential's smoothness weight (authors: 25; 50 on the spiral maze).
        aim_buffer_capacity: ``None``: the AIM trains on :attr:`replay_buffer`; a number:
            on a HER buffer of the last that many transitions of its own, which
            :meth:`observe` fills and :meth:`state_dict` keeps (the authors: 10,000).
            Defaults to ``None``.
        buffer_capacity: transitions :attr:`replay_buffer` keeps (authors: 1,000,000).
            Defaults to 100,000.
        her_ratio: fraction of sampled transitions relabelled by HER (authors: 0.8).

    Raises:
        TypeError: ``env`` is not a ``TransformedEnv`` or ``agent_loss`` not a loss module.
        ValueError: a key is missing from the env, the goal shapes disagree, a setting is
            out of range, or the env has no success radius and none is given.

    Examples:
        >>> import torch
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
        >>> from torchrl.collectors import Collector
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SACLoss
        >>> from torchrl_dicurl.envs import make_env
        >>> env = make_env("PointUMaze", seed=0)
        >>> actor = ProbabilisticActor(TensorDictSequential(
        ...     TensorDictModule(MLP(in_features=8, out_features=4, num_cells=[16]),
        ...                      in_keys=["observation", "desired_goal"], out_keys=["param"]),
        ...     TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"])),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal)
        >>> qvalue = ValueOperator(MLP(in_features=10, out_features=1, num_cells=[16]),
        ...                        in_keys=["observation", "desired_goal", "action"])
        >>> loss = SACLoss(actor, qvalue)
        >>> curriculum = DiCuRLCurriculum(env, loss, refresh_every=2, diffusion_iterations=1,
        ...                               diffusion_batch_size=16, denoiser_hidden_dim=16)
        >>> collector = Collector(env, actor, frames_per_batch=100, total_frames=200,
        ...                       auto_register_policy_transforms=False)
        >>> for i, batch in enumerate(collector):  # two 100-step episodes
        ...     _ = curriculum.replay_buffer.extend(batch.reshape(-1))
        ...     _ = curriculum.observe(batch, env_steps=100 * (i + 1))
        >>> curriculum.refreshes, curriculum.transform.distance_threshold  # refresh_every=2 episodes
        (1, 0.5)
        >>> td = env.reset()
        >>> bool((td["desired_goal"] != td["task_goal"]).any())  # a curriculum goal
        True
        >>> with curriculum.disabled():
        ...     env.reset()["desired_goal"]  # the maze's own goal
        tensor([0., 8.])
        >>> collector.shutdown()
    """

    def __init__(
        self,
        env: TransformedEnv,
        agent_loss: LossModule,
        *,
        goal_low: Bound = None,
        goal_high: Bound = None,
        distance_threshold: float | None = None,
        reward_fn: RewardFn | None = None,
        terminate_on_success: bool = True,
        refresh_every: int = 10,
        pool_trajectories: int = 100,
        n_desired_goals: int = 100,
        goal_noise: float = 0.5,
        diffusion_steps: int = 10,
        denoiser_hidden_dim: int = 64,
        diffusion_iterations: int = 50,
        diffusion_batch_size: int = 256,
        diffusion_lr: float = 3e-4,
        xi_d: float = 1.0,
        xi_q: float = 10.0,
        xi_r: float = 1.0,
        aim_goal: Literal["pursued", "task"] = "pursued",
        aim_every_steps: int = 1000,
        aim_iterations: int = 10,
        aim_batch_size: int = 256,
        aim_lr: float = 1e-4,
        aim_lambda: float = 25.0,
        aim_buffer_capacity: int | None = None,
        buffer_capacity: int = 100_000,
        her_ratio: float = 0.8,
    ) -> None:
        obs_dim, goal_dim = _check_env(env)
        _check_settings(agent_loss, aim_goal, n_desired_goals)
        device = next(agent_loss.parameters()).device
        low, high = _goal_box(env, goal_low, goal_high, goal_dim)
        self.n_desired_goals = int(n_desired_goals)

        # the goal diffusion model and the teacher that samples it (Eq. 7, 12)
        self.diffusion = GoalDiffusion(
            GoalDenoiser(goal_dim, obs_dim, hidden_dim=denoiser_hidden_dim),
            n_steps=diffusion_steps, goal_low=low, goal_high=high,
        ).to(device)
        self.proposer = DiffusionGoalProposer(
            self.diffusion, noise_std=goal_noise, n_desired_goals=n_desired_goals,
            capacity=n_desired_goals, refresh_every=refresh_every,
        )
        self.transform = CurriculumGoalTransform(
            self.proposer, distance_threshold=distance_threshold, reward_fn=reward_fn,
            terminate_on_success=terminate_on_success,
        )
        env.append_transform(self.transform)
        # read both now rather than at the first reset, so that a missing radius and the
        # warning on unclipped goals (given while the new specs are computed) come from here
        threshold = self.transform.distance_threshold
        _ = env.observation_spec

        # the AIM potential (Eq. 4; the goal box mapped to [-1, 1], as the authors scale it)
        # and the agent's buffer, rewarded by it (Sec. 3.3)
        goal_scale = None if low is None else ((high + low) / 2, (high - low) / 2)
        self.aim_loss = AIMLoss(AIMPotential(goal_dim, goal_scale=goal_scale), lambda_=aim_lambda).to(device)
        self.aim_optimizer = torch.optim.Adam(self.aim_loss.parameters(), lr=aim_lr)
        self.replay_buffer: GoalReplayBuffer = make_her_replay_buffer(
            AIMRewardTransform(self.aim_loss), capacity=buffer_capacity, her_ratio=her_ratio,
            success_distance=threshold if terminate_on_success else None,
        )

        # Eq. 11: the diffusion loss reads the agent's critic and the AIM reward
        self.diffusion_loss = DiffusionGoalLoss(
            self.diffusion, agent_loss, self.aim_loss, xi_d=xi_d, xi_q=xi_q, xi_r=xi_r
        )
        self.diffusion_loss.set_keys(task_goal=CURRICULUM_AIM_GOALS[aim_goal])
        self.proposer.training_step = DiffusionTraining(
            self.diffusion_loss, torch.optim.Adam(self.diffusion.parameters(), lr=diffusion_lr),
            iterations=diffusion_iterations, batch_size=diffusion_batch_size,
        )

        # the schedules: the library's hooks, driven by observe() instead of a Trainer
        self.pool = TrajectoryPool(pool_trajectories)
        self.curriculum_hook = CurriculumHook(
            self.proposer, self.replay_buffer, self.pool, self.sample_desired_goals, agent_loss=agent_loss,
        )
        own_buffer = aim_buffer_capacity is not None  # Eq. 4 reads no reward: the stored one will do
        aim_buffer = (make_her_replay_buffer(stored_reward, capacity=aim_buffer_capacity, her_ratio=her_ratio)
                      if own_buffer else self.replay_buffer)
        self.aim_hook = AIMHook(
            self.aim_loss, self.aim_optimizer, aim_buffer, every_steps=aim_every_steps,
            iterations=aim_iterations, batch_size=aim_batch_size, fills_buffer=own_buffer,
        )
        self._desired_goals = torch.zeros(0, goal_dim)  # the env's goals at recent resets, oldest first
        self._episode_starts: Tensor | None = None  # per env: does its next step start an episode?

    # ------------------------------------------------------------------ the loop's calls
    def observe(self, batch: TensorDictBase, env_steps: int) -> dict[str, float]:
        """Reads a collected batch; refreshes the curriculum and updates the AIM when due.

        Records the env's goals at the resets in ``batch``, pools its finished episodes and
        gives the teacher their feedback, then runs a refresh (every ``refresh_every``
        finished episodes, once the replay buffer holds ``diffusion_batch_size``
        transitions) and an AIM update (every ``aim_every_steps``) if due. Stores nothing
        in :attr:`replay_buffer` (the loop does).

        Args:
            batch: the collector's batch, ``[T]`` or ``[n_envs, T]``, of the env the
                curriculum was appended to.
            env_steps: env steps collected so far, this batch included.

        Returns:
            the scalars of the refresh and AIM update that ran, if any
            (``"curriculum/..."``, ``"aim/..."``); else an empty dict.
        """
        if "task_goal" not in batch.keys():
            raise KeyError(
                "observe() needs batches of the env the curriculum was appended to (no 'task_goal' in "
                f"this one; keys {sorted(map(str, batch.keys()))})."
            )
        self._record_desired_goals(batch)
        self.curriculum_hook.extend(batch)
        if self.aim_hook.fills_buffer:
            self.aim_hook.extend(batch)
        self.curriculum_hook.step(int(env_steps))
        self.aim_hook.step(int(env_steps))
        return {**(self.curriculum_hook.log(batch) or {}), **(self.aim_hook.log(batch) or {})}

    def refresh(self) -> dict[str, float]:
        """Refreshes the curriculum now, whatever the schedule (Eq. 11, then Eq. 12).

        Raises:
            RuntimeError: no episode has finished yet, or the replay buffer holds fewer
                than ``diffusion_batch_size`` transitions.
        """
        ctx = self.curriculum_hook.context()
        if not self.proposer.ready(ctx):
            raise RuntimeError(
                f"cannot refresh yet: {len(self.pool)} finished episodes pooled (need 1) and "
                f"{len(self.replay_buffer)} transitions stored (need "
                f"{self.proposer.training_step.batch_size}); observe() more batches first."
            )
        return dict(self.curriculum_hook.refresh(ctx))

    @property
    def refreshes(self) -> int:
        """Refreshes done so far."""
        return self.curriculum_hook.updates

    @contextlib.contextmanager
    def disabled(self) -> Iterator[DiCuRLCurriculum]:
        """The env's own goals, reward and termination inside the block (for evaluation)."""
        with self.transform.disabled():
            yield self

    # ------------------------------------------------------------------ desired goals
    def sample_desired_goals(self, n: int) -> Tensor:
        """``(n, d)`` desired goals the env drew at its recent resets (Eq. 12's targets).

        Without repetition while ``n`` is at most the number kept (``n_desired_goals``),
        with repetition beyond.

        Raises:
            RuntimeError: no batch was observed yet.
        """
        goals = self._desired_goals
        if not len(goals):
            raise RuntimeError("no desired goal seen yet: observe() a collected batch first.")
        index = torch.randperm(len(goals))[:n] if n <= len(goals) else torch.randint(len(goals), (n,))
        return goals[index]

    def _record_desired_goals(self, batch: TensorDictBase) -> None:
        """Keeps the ``task_goal`` of each episode's first step in ``batch`` (the last ``K``)."""
        if batch.ndim == 1:
            batch = batch.unsqueeze(0)
        done = batch.get(("next", "done")).reshape(batch.batch_size[:2])
        starts = self._episode_starts
        if starts is None or starts.shape[0] != done.shape[0]:
            starts = torch.ones(done.shape[0], dtype=torch.bool)  # the collector's first reset
        first = torch.cat([starts.unsqueeze(1), done[:, :-1].cpu()], dim=1)
        self._episode_starts = done[:, -1].cpu().clone()
        goals = batch.get("task_goal").detach().cpu().float()[first]
        self._desired_goals = torch.cat([self._desired_goals, goals])[-self.n_desired_goals:]

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything the curriculum owns: teacher (diffusion, pool, optimiser), AIM, buffers, counters."""
        return {
            "curriculum": self.curriculum_hook.state_dict(),
            "aim_loss": self.aim_loss.state_dict(),
            "aim": self.aim_hook.state_dict(),
            "replay_buffer": self.replay_buffer.state_dict(),
            "desired_goals": self._desired_goals.clone(),
            "episode_starts": None if self._episode_starts is None else self._episode_starts.clone(),
            "enabled": self.transform.enabled,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restores what :meth:`state_dict` saved, into a curriculum built with the same settings."""
        self.curriculum_hook.load_state_dict(state_dict["curriculum"])
        self.aim_loss.load_state_dict(state_dict["aim_loss"])
        self.aim_hook.load_state_dict(state_dict["aim"])
        self.replay_buffer.load_state_dict(state_dict["replay_buffer"])
        self._desired_goals = state_dict["desired_goals"].clone()
        starts = state_dict["episode_starts"]
        self._episode_starts = None if starts is None else starts.clone()
        self.transform.enabled = bool(state_dict["enabled"])

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(goal_dim={self.diffusion.goal_dim}, state_dim={self.diffusion.state_dim}, "
            f"refresh_every={self.proposer.refresh_every}, refreshes={self.refreshes}, "
            f"pool_goals={int(self.proposer.pool_size)})"
        )


def _check_env(env: Any) -> tuple[int, int]:
    """``(observation dim, goal dim)`` of a goal env the curriculum can be appended to."""
    if not isinstance(env, TransformedEnv):
        raise TypeError(
            f"env must be a TransformedEnv, to which the curriculum transform is appended in place; got "
            f"{type(env).__name__}: wrap it, e.g. TransformedEnv(GymEnv(...), DoubleToFloat())."
        )
    spec = env.observation_spec
    missing = [key for key in _ENV_KEYS if key not in spec.keys()]
    if missing:
        raise ValueError(
            f"DiCuRLCurriculum needs {missing} in the env's observation spec; it has {sorted(spec.keys())}."
        )
    goal_shape, achieved_shape = spec["desired_goal"].shape, spec["achieved_goal"].shape
    if goal_shape != achieved_shape:
        raise ValueError(
            f"desired_goal {tuple(goal_shape)} and achieved_goal {tuple(achieved_shape)} must have one shape."
        )
    return spec["observation"].shape[-1], goal_shape[-1]


def _check_settings(agent_loss: Any, aim_goal: str, n_desired_goals: int) -> None:
    if not isinstance(agent_loss, LossModule):
        raise TypeError(
            f"agent_loss must be the agent's TorchRL LossModule (SACLoss, DDPGLoss), got {type(agent_loss).__name__}."
        )
    if aim_goal not in CURRICULUM_AIM_GOALS:
        raise ValueError(f"aim_goal must be one of {sorted(CURRICULUM_AIM_GOALS)}, got {aim_goal!r}.")
    if n_desired_goals <= 0:
        raise ValueError(f"n_desired_goals must be positive, got {n_desired_goals}.")


def _goal_box(
    env: TransformedEnv, goal_low: Bound, goal_high: Bound, goal_dim: int
) -> tuple[Tensor | None, Tensor | None]:
    """The explicit bounds, else the desired-goal spec's finite ones, else none."""
    if goal_low is not None or goal_high is not None:
        return goal_bounds(goal_low, goal_high, goal_dim)
    box = finite_goal_bounds(env.observation_spec["desired_goal"])
    if box is None:
        return None, None
    # a batched env's spec is (n_envs, d): the box around all of them
    low, high = (bound.float().reshape(-1, goal_dim) for bound in box)
    return goal_bounds(low.amin(0), high.amax(0), goal_dim)
