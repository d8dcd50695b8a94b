"""One assembler for every recipe: a :class:`~torchrl_dicurl.trainers.TrainConfig` in, a
:class:`Run` out (mazes and Fetch alike; their differences are the config's data).

:func:`build_run` reads top to bottom as the list of parts of Algorithm 2: the task, the
teacher (:data:`METHOD_TEACHERS`), the training env with its curriculum transform, the
agent (:data:`AGENT_BUILDERS`: SAC or DDPG + HER), the AIM potential, the HER replay buffer,
the ``Trainer``, and the hooks in the order :func:`~torchrl_dicurl.trainers.algorithm.register_algorithm2`
runs them.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.checkpoint import Checkpoint, GlobalRNGState
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.objectives import LossModule, SoftUpdate
from torchrl.trainers import Trainer, TrainerHookBase

from torchrl_dicurl.curriculum import (
    ACLGoalProposer,
    ALPGMMGoalProposer,
    CURROTGoalProposer,
    DiffusionGoalProposer,
    DiffusionTraining,
    FinalStateGoalProposer,
    GoalGANGoalProposer,
    GRADIENTGoalProposer,
    GoalProposer,
    HGGGoalProposer,
    OUTPACEGoalProposer,
    PassThroughGoalProposer,
    PLRGoalProposer,
    UniformGoalProposer,
    VDSGoalProposer,
)
from torchrl_dicurl.curriculum.teachers.currot import CURROT_PARTICLES
from torchrl_dicurl.curriculum.teachers.gradient import GRADIENT_POINTS
from torchrl_dicurl.curriculum.teachers.vds import VDS_REFRESH_STEPS
from torchrl_dicurl.data import EpisodeFeedbackTracker, TrajectoryPool, make_her_replay_buffer, stored_reward
from torchrl_dicurl.envs import gym_envs, gym_unwrapped, make_env, make_serial_env
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion, RunningNormalizer
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.trainers.algorithm import Algorithm2Hooks, register_algorithm2
from torchrl_dicurl.trainers.builders import (
    make_adam,
    make_ddpg_exploration,
    make_ddpg_loss,
    make_ddpg_networks,
    make_sac_loss,
    make_sac_networks,
    make_trainer,
)
from torchrl_dicurl.trainers.config import CURRICULUM_AIM_GOALS, TASK_GOAL_METHODS, TrainConfig, portable_config
from torchrl_dicurl.trainers.hooks import (
    AIMHook, CurriculumHook, EnvRandomState, EpisodeInProgress, EvaluationHook, NormalizerHook,
)
from torchrl_dicurl.trainers.run_dir import claim_output_dir
from torchrl_dicurl.trainers.run_logger import EPISODES_TABLE, GOALS_TABLE, METRICS_TABLE
from torchrl_dicurl.transforms import AIMRewardTransform, CurriculumGoalTransform, ResidualGoalTransform
from torchrl_dicurl.transforms.curriculum import sparse_goal_reward

__all__ = ["AGENT_BUILDERS", "METHOD_TEACHERS", "Run", "Task", "build_run", "curriculum_goal_box",
           "max_initial_distance", "prepare_run"]


@dataclass
class Task:
    """The env a run trains on and the facts about it that the recipe reads.

    Attributes:
        env: the base training env (no curriculum transform yet).
        eval_env: the evaluation env (the task's own goals).
        gym: the gymnasium env behind ``env`` (goal box, goal samplers).
        goal_dim, obs_dim: sizes.
        horizon: episode length (the env's ``TimeLimit``).
        distance_threshold: the task's success radius.
    """

    env: EnvBase
    eval_env: EnvBase
    gym: Any
    goal_dim: int
    obs_dim: int
    horizon: int
    distance_threshold: float

    def close(self) -> None:
        """Closes both envs; a batched eval env that never ran is closed already and left alone."""
        for env in (self.env, self.eval_env):
            if not env.is_closed:
                env.close()

    def desired_goals(self, n: int) -> torch.Tensor:
        """``(n, d)`` float32 samples of the task's desired goals."""
        return torch.as_tensor(self.gym.sample_desired_goals(n), dtype=torch.float32)

    @property
    def initial_goal_sampler(self) -> Callable[[int], torch.Tensor] | None:
        """``n -> (n, d)`` the tasks' initial achieved goals (Fetch: the object's start), if known."""
        sample = getattr(self.gym, "sample_initial_achieved_goals", None)
        return None if sample is None else (lambda n: torch.as_tensor(sample(n), dtype=torch.float32))

    @property
    def progress(self) -> Callable[[torch.Tensor], torch.Tensor] | None:
        """``(n, d) -> (n,)`` how far along the task achieved goals lie: a maze's
        ``MazeSpec.path_progress`` (0 at the start, 1 at the goal); ``None`` without a maze (Fetch)."""
        maze = getattr(self.gym, "maze", None)
        return None if maze is None else (lambda goals: torch.as_tensor(maze.path_progress(goals.cpu().numpy())))


@dataclass
class Agent:
    """The learner's parts: what the collector runs, what the ``Trainer`` optimises."""

    actor: TensorDictModuleBase  # deterministic, for evaluation
    policy: TensorDictModuleBase  # what the collector runs (with exploration noise)
    loss: LossModule
    target_updater: SoftUpdate
    hooks: list[TrainerHookBase] = field(default_factory=list)
    normalizers: tuple[RunningNormalizer, RunningNormalizer] | None = None


@dataclass
class Run:
    """Everything one run is made of, so tests and plots can reach each part."""

    cfg: TrainConfig
    trainer: Trainer
    train_env: TransformedEnv
    eval_env: EnvBase
    curriculum: CurriculumGoalTransform
    proposer: GoalProposer
    agent_loss: LossModule
    replay_buffer: ReplayBuffer
    evaluation: EvaluationHook
    checkpoint_dir: Path
    diffusion: GoalDiffusion | None = None
    aim_loss: AIMLoss | None = None
    normalizers: tuple[RunningNormalizer, RunningNormalizer] | None = None
    episode: EpisodeInProgress | None = None  # the checkpointed episode in progress


def prepare_run(cfg: TrainConfig) -> Path:
    """Claims the output dir for this run (refusing another run's, see
    :func:`~torchrl_dicurl.trainers.run_dir.claim_output_dir`), sets torch's threads and seeds
    torch and numpy from ``cfg``."""
    output_dir = claim_output_dir(cfg.output_dir, portable_config(cfg), resume=cfg.resume,
                                  defaults=portable_config(TrainConfig()))
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    return output_dir


# ---------------------------------------------------------------------------- the task
def make_task(cfg: TrainConfig) -> Task:
    """The base training env (with the method's and residual goals' env settings) and the eval env."""
    kwargs = cfg.env.make_kwargs()
    train_kwargs = {**kwargs, **METHOD_ENV_KWARGS.get(cfg.method, {})}
    if cfg.curriculum.residual_goals:
        train_kwargs["terminate_on_success"] = False  # the episode goes on past any goal
    if cfg.env.grasp_start > 0:
        train_kwargs["grasp_start"] = cfg.env.grasp_start  # an exploration aid: the eval env has none
        train_kwargs["grasped_task_starts"] = cfg.env.grasped_task_starts
    env = make_env(cfg.env.name, seed=cfg.seed, device=cfg.device, **train_kwargs)
    if cfg.batched_eval:
        eval_env = make_serial_env(cfg.env.name, cfg.eval_episodes, seed=cfg.seed + 10_000, device=cfg.device, **kwargs)
    else:
        eval_env = make_env(cfg.env.name, seed=cfg.seed + 10_000, device=cfg.device, **kwargs)
    gym = gym_unwrapped(env)
    spec = env.observation_spec
    return Task(
        env=env, eval_env=eval_env, gym=gym,
        goal_dim=spec["desired_goal"].shape[-1], obs_dim=spec["observation"].shape[-1],
        horizon=int(env.base_env._env.spec.max_episode_steps), distance_threshold=float(gym.distance_threshold),
    )


def eval_generators(eval_env: EnvBase) -> dict[str, Any]:
    """The eval env's gymnasium envs by the names :class:`EnvRandomState` checkpoints them under:
    ``eval`` for one env, ``eval/<i>`` for each env of a batched one."""
    envs = gym_envs(eval_env)
    return {"eval": envs[0]} if not eval_env.batch_size else {f"eval/{i}": env for i, env in enumerate(envs)}


def curriculum_goal_box(task: Any) -> tuple[np.ndarray, np.ndarray]:
    """The box curriculum goals are clipped to: the task's goal box, with z pinned to the
    table surface where no goal is lifted (FetchPush), as the authors' Fetch code, which
    generates only x, y there and copies z from the desired goal.

    Examples:
        >>> from torchrl_dicurl.envs import gym_unwrapped, make_env
        >>> low, high = curriculum_goal_box(gym_unwrapped(make_env("FetchPush")))
        >>> bool(low[2] == high[2]), bool(low[1] < high[1])
        (True, True)
    """
    low, high = task.goal_low, task.goal_high
    if getattr(task, "lift_goals", True) is False:
        low[2] = high[2] = task.height_offset
    return low, high


def max_initial_distance(task: Any, n: int = 1000) -> float:
    """HGG's and OUTPACE's ``D``: the largest distance between a task's initial achieved goal (the
    object, or a maze's start) and its goal, over ``n`` draws.

    Examples:
        >>> from torchrl_dicurl.envs import gym_unwrapped, make_env
        >>> d = max_initial_distance(gym_unwrapped(make_env("FetchPush", seed=0)))
        >>> 0.2 < d < 0.7
        True
        >>> round(max_initial_distance(gym_unwrapped(make_env("PointUMaze", seed=0))))
        8
    """
    sample_initial = getattr(task, "sample_initial_achieved_goals", None)
    initial = sample_initial(n) if sample_initial is not None else np.asarray(task.maze.start)
    distance = np.linalg.norm(initial - task.sample_desired_goals(n), axis=-1)
    return float(distance.max())


# ---------------------------------------------------------------------------- teachers
def _diffusion_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    c = cfg.curriculum
    low, high = curriculum_goal_box(task.gym)
    return DiffusionGoalProposer(
        diffusion, goal_low=low, goal_high=high, noise_std=c.goal_noise, cost=c.selection_cost, pick=c.selection_pick,
        start_weight=c.start_weight, n_desired_goals=c.n_desired_goals, refresh_every=c.every_episodes,
        order=c.pool_order,
    )


def _final_state_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    low, high = curriculum_goal_box(task.gym)
    return FinalStateGoalProposer(diffusion, goal_low=low, goal_high=high, noise_std=cfg.curriculum.goal_noise,
                                  refresh_every=cfg.curriculum.every_episodes, order=cfg.curriculum.pool_order)


def _hgg_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    c = cfg.curriculum
    low, high = curriculum_goal_box(task.gym)
    return HGGGoalProposer(
        task.goal_dim, goal_low=low, goal_high=high, c=c.hgg_c, L=c.hgg_L, gamma=cfg.agent.gamma,
        max_distance=max_initial_distance(task.gym), noise_std=c.goal_noise, n_desired_goals=c.n_desired_goals,
        refresh_every=c.every_episodes,
    )


def _uniform_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """Free maze cells (the maze's own sampler), or Fetch's goal box, from the env's RNG."""
    gym = task.gym
    if hasattr(gym, "sample_feasible_points"):
        sample = gym.sample_feasible_points
    else:
        low, high = curriculum_goal_box(gym)

        def sample(n: int) -> np.ndarray:
            return gym.np_random.uniform(low, high, size=(n, len(low)))

    return UniformGoalProposer(sample, task.goal_dim)  # propose casts to the task goal's dtype


def _alp_gmm_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """ALP-GMM over the curriculum goal box, with the CURROT repository's maze settings."""
    return ALPGMMGoalProposer(*curriculum_goal_box(task.gym))


def _acl_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """ACL over the curriculum goal box, with the CURROT repository's maze settings."""
    return ACLGoalProposer(*curriculum_goal_box(task.gym))


def _easy_goals(task: Task, n: int, spread: str) -> torch.Tensor:
    """``(n, d)`` goals where the task is easy (BASELINES.md section 3.2): around a maze's start
    (``spread="cell"``: uniform in its cell; ``"normal"``: ``N(start, I)``), or Fetch's object starts."""
    maze = getattr(task.gym, "maze", None)
    if maze is None:
        return task.initial_goal_sampler(n)
    start, rng = np.asarray(maze.start), task.gym.np_random
    if spread == "cell":
        goals = rng.uniform(start - maze.cell_size / 2, start + maze.cell_size / 2, size=(n, len(start)))
    else:
        goals = rng.normal(start, 1.0, size=(n, len(start)))
    return torch.as_tensor(goals, dtype=torch.float32)


def _currot_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """CURROT with the CURROT repository's maze settings, its particles uniform in the start cell."""
    return CURROTGoalProposer(*curriculum_goal_box(task.gym), _easy_goals(task, CURROT_PARTICLES, "cell"))


def _gradient_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """GRADIENT with its repository's defaults: in a maze from ``N(start, I)`` to ``N(goal, I)`` (its
    U-maze clouds; one desired goal would make every stage's cloud shrink onto it), on Fetch from
    the object's starts to the desired goals."""
    source, target = _easy_goals(task, GRADIENT_POINTS, "normal"), task.desired_goals(GRADIENT_POINTS)
    if getattr(task.gym, "maze", None) is not None:
        noise = task.gym.np_random.normal(0.0, 1.0, size=tuple(target.shape))
        target = target + torch.as_tensor(noise, dtype=target.dtype)
    return GRADIENTGoalProposer(*curriculum_goal_box(task.gym), source, target)


def _plr_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """PLR over the curriculum goal box, with the CURROT repository's maze settings."""
    return PLRGoalProposer(*curriculum_goal_box(task.gym), obs_dim=task.obs_dim, gamma=cfg.agent.gamma)


def _goal_gan_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """GoalGAN over the curriculum goal box, with the CURROT repository's maze settings."""
    return GoalGANGoalProposer(*curriculum_goal_box(task.gym))


def _vds_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """VDS over the curriculum goal box, with the CURROT repository's maze settings: a refresh
    every 10,000 env steps, counted in whole episodes (100 on U and N, 50 on Spiral's 200 steps)."""
    action_dim = task.env.action_spec.shape[-1]
    return VDSGoalProposer(*curriculum_goal_box(task.gym), obs_dim=task.obs_dim, action_dim=action_dim,
                           gamma=cfg.agent.gamma, refresh_every=max(1, VDS_REFRESH_STEPS // task.horizon))


def _outpace_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    """OUTPACE with its maze settings; its cost reads the run's AIM potential (the hook hands it over)."""
    low, high = curriculum_goal_box(task.gym)
    return OUTPACEGoalProposer(task.goal_dim, goal_low=low, goal_high=high, max_distance=max_initial_distance(task.gym),
                               distance_threshold=task.distance_threshold, gamma=cfg.agent.gamma)


def _task_goal_teacher(cfg: TrainConfig, task: Task, diffusion: GoalDiffusion | None) -> GoalProposer:
    return PassThroughGoalProposer()


METHOD_TEACHERS: dict[str, Callable[[TrainConfig, Task, GoalDiffusion | None], GoalProposer]] = {
    "dicurl": _diffusion_teacher,
    "dicurl_st": _final_state_teacher,
    "hgg": _hgg_teacher,
    "uniform": _uniform_teacher,
    "alp_gmm": _alp_gmm_teacher,
    "acl": _acl_teacher,
    "currot": _currot_teacher,
    "plr": _plr_teacher,
    "goal_gan": _goal_gan_teacher,
    "vds": _vds_teacher,
    "gradient": _gradient_teacher,
    "outpace": _outpace_teacher,
    **{method: _task_goal_teacher for method in TASK_GOAL_METHODS},
}
"""``method`` -> the builder of its teacher; a new teacher is one entry here."""

METHOD_ENV_KWARGS: dict[str, dict[str, Any]] = {"sac_random_start": {"random_start": True}}
"""``method`` -> training-env settings the method stands for (Fig. 5's random start)."""


def make_diffusion(cfg: TrainConfig, task: Task) -> GoalDiffusion:
    """The goal diffusion model (Eq. 5-9), clamped to the task's goal box."""
    c = cfg.curriculum
    return GoalDiffusion(
        GoalDenoiser(task.goal_dim, task.obs_dim, hidden_dim=c.denoiser_hidden_dim),
        n_steps=c.diffusion_steps, goal_low=task.gym.goal_low, goal_high=task.gym.goal_high,
        reverse_variance=c.reverse_variance,
    ).to(cfg.device)


def make_train_env(
    cfg: TrainConfig, task: Task, teacher: GoalProposer, diffusion: GoalDiffusion | None
) -> tuple[TransformedEnv, CurriculumGoalTransform]:
    """The base env with the curriculum transform and, if on, the residual goals."""
    terminate = cfg.env.terminate_on_success and not cfg.curriculum.residual_goals
    curriculum = CurriculumGoalTransform(
        teacher, distance_threshold=task.distance_threshold, terminate_on_success=terminate
    )
    train_env = task.env.append_transform(curriculum)
    if cfg.curriculum.residual_goals:
        train_env.append_transform(_residual_goals(cfg, task, teacher, diffusion))
    return train_env, curriculum


def _residual_goals(
    cfg: TrainConfig, task: Task, teacher: GoalProposer, diffusion: GoalDiffusion | None
) -> ResidualGoalTransform:
    """Residual goals around the diffusion model's goal for the current state once the
    curriculum has been refreshed (the authors switch after 2,048 steps), around the
    achieved goal before that and for the methods without a diffusion model."""

    def diffusion_centre(next_td):
        if int(teacher.pool_size) == 0:
            return next_td["achieved_goal"]
        return diffusion.sample(next_td["observation"])

    c = cfg.curriculum
    return ResidualGoalTransform(
        task.gym.goal_low, task.gym.goal_high, noise=c.residual_goal_noise, every=c.residual_goal_every,
        centre_fn=diffusion_centre if diffusion is not None else None,
        choose_fn=teacher.choose_residual_goal if c.residual_goal_choice == "nml" else None,
    )


# ---------------------------------------------------------------------------- agents
def _input_scales(task: Task) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Maps the goal box to [-1, 1] for the SAC networks and the AIM potential: goals, and the
    position (the first state entries); heading and velocities are already of order one."""
    low, high = (torch.as_tensor(x, dtype=torch.float32) for x in (task.gym.goal_low, task.gym.goal_high))
    centre, half = (high + low) / 2, (high - low) / 2
    obs_loc, obs_scale = torch.zeros(task.obs_dim), torch.ones(task.obs_dim)
    obs_loc[: centre.numel()], obs_scale[: half.numel()] = centre, half
    return {"observation_scale": (obs_loc, obs_scale), "goal_scale": (centre, half)}


def make_sac_agent(cfg: TrainConfig, task: Task, train_env: EnvBase) -> Agent:
    """SAC as the authors ran it on the mazes (twin critics, clamped learned temperature)."""
    a = cfg.agent
    scales = _input_scales(task) if a.scale_inputs else {}
    actor, qvalue = make_sac_networks(train_env, hidden_dim=a.hidden_dim, num_layers=a.num_layers, device=cfg.device,
                                      **scales)
    loss, target_updater = make_sac_loss(actor, qvalue, gamma=a.gamma, tau=a.tau, alpha_init=a.alpha_init,
                                         alpha_range=(a.alpha_min, a.alpha_max))
    return Agent(actor, actor, loss, target_updater)


def make_ddpg_agent(cfg: TrainConfig, task: Task, train_env: EnvBase) -> Agent:
    """DDPG + HER as HER / HGG run it on Fetch (running input normalisers, clipped targets)."""
    a = cfg.agent
    normalizers = (RunningNormalizer(task.obs_dim, clip=a.normalizer_clip),
                   RunningNormalizer(task.goal_dim, clip=a.normalizer_clip))
    actor, qvalue = make_ddpg_networks(
        train_env, hidden_dim=a.hidden_dim, num_layers=a.num_layers, device=cfg.device,
        observation_normalizer=normalizers[0], goal_normalizer=normalizers[1],
    )
    loss, target_updater = make_ddpg_loss(
        actor, qvalue, gamma=a.gamma, polyak=a.polyak,
        clip_target=(-1.0 / (1.0 - a.gamma), 0.0) if a.clip_target else None, action_l2=a.action_l2,
    )
    policy = make_ddpg_exploration(actor, train_env.action_spec, noise_std=a.noise_std, random_eps=a.random_eps)
    return Agent(actor, policy, loss, target_updater, hooks=[NormalizerHook(*normalizers)], normalizers=normalizers)


AGENT_BUILDERS: dict[str, Callable[[TrainConfig, Task, EnvBase], Agent]] = {
    "sac": make_sac_agent,
    "ddpg": make_ddpg_agent,
}
"""``agent.algorithm`` -> the builder of the agent."""


# ---------------------------------------------------------------------------- AIM and replay
def make_aim_loss(cfg: TrainConfig, task: Task) -> AIMLoss:
    """The AIM potential and its Wasserstein loss (Eq. 4)."""
    c = cfg.curriculum
    goal_scale = _input_scales(task)["goal_scale"] if cfg.agent.scale_inputs else None
    loss = AIMLoss(AIMPotential(task.goal_dim, goal_scale=goal_scale), lambda_=c.aim_lambda,
                   goal_noise_std=c.aim_goal_noise, smoothness_margin=c.aim_smoothness_margin,
                   reward_normalization=c.aim_reward_normalization, fit=c.aim_fit).to(cfg.device)
    loss.set_keys(goal=CURRICULUM_AIM_GOALS[c.aim_train_goal])
    return loss


def make_replay_buffer(cfg: TrainConfig, task: Task, aim_loss: AIMLoss | None) -> ReplayBuffer:
    """The agent's HER buffer: the AIM reward (Sec. 3.3) or the task's sparse reward."""
    threshold = task.distance_threshold

    def sparse_reward(td):
        return sparse_goal_reward(td["next", "achieved_goal"], td["desired_goal"], threshold)

    reward = AIMRewardTransform(aim_loss) if cfg.agent.reward == "aim" else sparse_reward
    return make_her_replay_buffer(
        reward, capacity=cfg.agent.buffer_capacity, her_ratio=cfg.agent.her_ratio,
        success_distance=threshold if cfg.env.terminate_on_success else None,
        priority=cfg.agent.replay_priority, device=cfg.device,
    )


def make_aim_hook(cfg: TrainConfig, aim_loss: AIMLoss, replay_buffer: ReplayBuffer) -> AIMHook:
    """Eq. 4 every ``aim_every_steps``: on the last ``aim_buffer_capacity`` transitions,
    HER-relabelled like the agent's (Eq. 4 reads no reward), or on the agent's buffer (0)."""
    c = cfg.curriculum
    own = c.aim_buffer_capacity > 0
    buffer = make_her_replay_buffer(stored_reward, capacity=c.aim_buffer_capacity, her_ratio=cfg.agent.her_ratio,
                                    strategy=c.aim_her_strategy, device=cfg.device) if own else replay_buffer
    return AIMHook(aim_loss, make_adam(aim_loss.parameters(), c.aim_lr), buffer,
                   every_steps=c.aim_every_steps, iterations=c.aim_iterations, batch_size=c.aim_batch_size,
                   fills_buffer=own)


def attach_diffusion_training(cfg: TrainConfig, teacher: GoalProposer, diffusion: GoalDiffusion,
                              agent_loss: LossModule, aim_loss: AIMLoss) -> None:
    """Gives DiCuRL's teacher its Eq. 11 steps (the loss reads the agent's critic and the AIM)."""
    c = cfg.curriculum
    loss = DiffusionGoalLoss(diffusion, agent_loss, aim_loss, xi_d=c.xi_d, xi_q=c.xi_q, xi_r=c.xi_r,
                             action_mode="random" if c.q_action == "sampled" else "deterministic",
                             q_reduction=c.q_critic, aim_scale=c.aim_term_scale,
                             denoise_target=c.denoise_target)
    loss.set_keys(task_goal=CURRICULUM_AIM_GOALS[c.aim_goal])
    teacher.training_step = DiffusionTraining(loss, make_adam(diffusion.parameters(), c.diffusion_lr),
                                              iterations=c.iterations, batch_size=c.batch_size,
                                              every_refreshes=c.train_every_refreshes, data=c.diffusion_data)


# ---------------------------------------------------------------------------- the run
def build_run(cfg: TrainConfig) -> Run:
    """Builds every part of a run from its config (nothing is trained yet).

    Args:
        cfg: the run's settings.

    Returns:
        The assembled run; :func:`~torchrl_dicurl.trainers.train_run` (or
        ``run.trainer.train()``) trains it.

    Examples:
        >>> from torchrl_dicurl.trainers import compose_config
        >>> cfg = compose_config("train_fetch", ["method=hgg", "agent.hidden_dim=16", "output_dir=fetch-doc",
        ...                                      "progress_bar=false"])
        >>> run = build_run(cfg)
        >>> type(run.proposer).__name__, run.curriculum.distance_threshold
        ('HGGGoalProposer', 0.05)
    """
    output_dir = prepare_run(cfg)
    task = make_task(cfg)
    diffusion = make_diffusion(cfg, task) if cfg.uses_diffusion else None
    teacher = METHOD_TEACHERS[cfg.method](cfg, task, diffusion).to(cfg.device)
    train_env, curriculum = make_train_env(cfg, task, teacher, diffusion)
    agent = AGENT_BUILDERS[cfg.agent.algorithm](cfg, task, train_env)
    # the AIM potential trains for the reward, DiCuRL's Eq. 11, or a teacher that reads it (OUTPACE)
    uses_aim = cfg.agent.reward == "aim" or cfg.uses_diffusion or teacher.needs_aim_potential
    aim_loss = make_aim_loss(cfg, task) if uses_aim else None
    replay_buffer = make_replay_buffer(cfg, task, aim_loss)
    collector = Collector(
        train_env, agent.policy, frames_per_batch=cfg.agent.frames_per_batch,
        total_frames=-1,  # the Trainer stops at cfg.total_steps, also after a resume
        init_random_frames=cfg.agent.init_random_steps or None,
        auto_register_policy_transforms=False,  # the MLP policy needs no extra transform
    )
    modules = {"diffusion": diffusion, "aim": aim_loss}
    checkpoint = Checkpoint(rng=GlobalRNGState(), **{k: v for k, v in modules.items() if v is not None})
    trainer = make_trainer(cfg, collector, agent.loss, agent.target_updater, replay_buffer, output_dir, checkpoint)
    if diffusion is not None:
        attach_diffusion_training(cfg, teacher, diffusion, agent.loss, aim_loss)
    hooks = Algorithm2Hooks(
        agent=agent.hooks,
        aim=make_aim_hook(cfg, aim_loss, replay_buffer) if aim_loss is not None else None,
        curriculum=_curriculum_hook(cfg, task, teacher, replay_buffer, agent.loss, aim_loss),
        evaluation=EvaluationHook(
            task.eval_env, agent.actor, every_steps=cfg.eval_every_steps, episodes=cfg.eval_episodes,
            max_steps=task.horizon, table=METRICS_TABLE, stop_at_success=cfg.stop_at_success,
            stop_margin_steps=cfg.stop_margin_steps,
            success_at=cfg.env.eval_success, progress=task.progress,
        ),
    )
    register_algorithm2(trainer, hooks)
    EnvRandomState({"train": task.gym, **eval_generators(task.eval_env)}).register(trainer)
    cuts = [replay_buffer.end_newest_episode, hooks.curriculum.drop_open_episodes]
    if hooks.aim is not None:
        cuts.append(hooks.aim.end_newest_episode)
    episode = EpisodeInProgress(collector, train_env.base_env._env, on_cut=cuts)
    episode.register(trainer)  # loaded after the collector, buffers and hooks (name order)
    return Run(cfg, trainer, train_env, task.eval_env, curriculum, teacher, agent.loss, replay_buffer,
               hooks.evaluation, output_dir / "checkpoints", diffusion, aim_loss, agent.normalizers, episode)


def _curriculum_hook(cfg: TrainConfig, task: Task, teacher: GoalProposer, replay_buffer: ReplayBuffer,
                     agent_loss: LossModule, aim_loss: AIMLoss | None) -> CurriculumHook:
    """The teacher's hook: the trajectory pool, episode feedback and the refresh schedule."""
    c = cfg.curriculum
    # Eq. 11 on where the pooled episodes ended: keep ("next", key) of each key its loss reads
    # (attach_diffusion_training has given the teacher its training step by now)
    training = getattr(teacher, "training_step", None)
    pool_final = training is not None and training.data == "pool_final"
    ends = tuple(("next", key) for key in training.loss.in_keys) if pool_final else ()
    pool = TrajectoryPool(c.pool_trajectories, extra_keys=("achieved_goal", *ends),
                          min_displacement=c.pool_min_displacement,
                          min_state_std=c.pool_min_state_std, repeat_to_capacity=c.pool_repeat_to_capacity)
    return CurriculumHook(teacher, replay_buffer, pool, task.desired_goals, initial_goal_sampler=task.initial_goal_sampler,
                          agent_loss=agent_loss, aim_potential=None if aim_loss is None else aim_loss.potential,
                          feedback=EpisodeFeedbackTracker(gamma=cfg.agent.gamma),
                          goals_table=GOALS_TABLE, episodes_table=EPISODES_TABLE)
