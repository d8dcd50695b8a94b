"""Configuration of a training run (paper Algorithm 2), nested by concern.

:class:`TrainConfig` holds the run settings at its top level (``seed=``, ``total_steps=``,
``output_dir=``, ``method=`` ...) and one node per concern: :class:`EnvConfig` (``env.*``),
:class:`AgentConfig` (``agent.*``: SAC or DDPG + HER, replay, HER) and
:class:`CurriculumConfig` (``curriculum.*``: the teacher, the goal diffusion, Eq. 11-12, the
AIM potential, residual goals). The dataclass defaults are DiCuRL's on the point mazes with
the authors' sizes; the Hydra config groups in ``torchrl_dicurl/configs/`` (``env=``,
``agent=``, ``curriculum=``) hold the differences of each maze and of the Fetch tasks as data,
and :func:`compose_config` composes them for code, as the example scripts do for the
command line.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from torchrl.data.replay_buffers.her import HindsightStrategy

from torchrl_dicurl.curriculum.selection import PICKS
from torchrl_dicurl.curriculum.teachers.dicurl import DIFFUSION_DATA
from torchrl_dicurl.curriculum.teachers.pool import POOL_ORDERS
from torchrl_dicurl.data.her import REPLAY_PRIORITIES
from torchrl_dicurl.envs.registration import FETCH_GOAL_AREAS
from torchrl_dicurl.modules.diffusion import REVERSE_VARIANCES
from torchrl_dicurl.objectives.aim import AIM_FITS, AIM_SCALES
from torchrl_dicurl.objectives.diffusion_goal import DENOISE_TARGETS
from torchrl_dicurl.objectives.common import Q_REDUCTIONS

TASK_GOAL_METHODS = ("sac", "sac_random_start", "plain_sac", "ddpg_her")
"""The methods without a curriculum: every episode trains on the task's own goal."""

METHODS = ("dicurl", "dicurl_st", "hgg", "uniform", "alp_gmm", "acl", "currot", "plr", "goal_gan", "vds", "gradient", "outpace", *TASK_GOAL_METHODS)
"""Training variants, each a teacher (see :data:`~torchrl_dicurl.trainers.assemble.METHOD_TEACHERS`):
DiCuRL, its s_T strategy (Supp. B), HGG (Fetch), uniform goals over the feasible goal space
(``uniform``, the floor a curriculum must beat), ALP-GMM (``alp_gmm``, Portelas et al. 2019, with
the CURROT repository's settings), ACL (``acl``, Graves et al. 2017: Exp3.S over goal cells), CURROT
(``currot``, Klink et al. 2022: goal particles moved by optimal transport under a success bound),
PLR (``plr``, Jiang et al. 2021: goals replayed by positive value loss and staleness), GoalGAN
(``goal_gan``, Florensa et al. 2018: a GAN of goals of intermediate success), VDS (``vds``, Zhang et
al. 2020: goals where a Q ensemble disagrees), GRADIENT (``gradient``, Huang et al. 2022: stages
along the Wasserstein geodesic from the start to the task's goals, advanced on returns), OUTPACE
(``outpace``, Cho et al. 2023: pooled achieved goals ranked by a meta-NML classifier's uncertainty
and the AIM temporal distance), and
no curriculum -- ``sac`` / ``ddpg_her``
from the fixed start and ``sac_random_start`` from a random feasible start, both with the
maze recipe's HER, AIM reward and residual goals; ``plain_sac`` is the paper's Fig. 5 SAC
(sparse reward, no HER, no residual goals: :data:`PLAIN_SAC_SETTINGS`, set by
``preset=plain_sac``). The
ablations of Fig. 4 are ``method=dicurl curriculum.xi_q=0`` (no Q) and ``curriculum.xi_r=0``
(no AIM)."""

PLAIN_SAC_SETTINGS = {"agent.reward": "sparse", "agent.her_ratio": 0.0, "curriculum.residual_goals": False}
"""What ``method=plain_sac`` stands for; a run with other values is refused rather than mislabelled."""

CURRICULUM_AIM_GOALS = {"pursued": "desired_goal", "task": "task_goal"}
"""A goal choice for the AIM -> its replay key: ``curriculum.aim_goal`` (the goal Eq. 11's AIM term
scores against) and ``curriculum.aim_train_goal`` (the goal Eq. 4 fits the potential towards)."""

RESIDUAL_GOAL_CHOICES = ("uniform", "nml")
"""``curriculum.residual_goal_choice``: one uniform residual goal, or OUTPACE's choice among 10 by ``p_NML``."""

AGENTS = ("sac", "ddpg")
EVAL_SUCCESS = ("any", "final")


@dataclass
class EnvConfig:
    """The task: which env, how it is built and how its success is judged.

    Attributes:
        name: a :func:`~torchrl_dicurl.envs.make_env` name (``PointUMaze``, ``FetchPush``, ...).
        kwargs: further ``make_env`` arguments.
        goal_area: Fetch only: ``"hard"`` (the paper's) or ``"standard"`` (gymnasium-robotics').
        eval_success: ``"any"`` (mazes: the goal reached at any step) or ``"final"`` (Fetch,
            as HER / HGG report it: the object at the goal at the last step).
        terminate_on_success: the task ends an episode at its goal (the mazes; the replay
            buffer then re-derives termination for relabelled goals). Fetch tasks are
            continuing: only the time limit ends an episode.
        grasp_start: FetchPickAndPlace only: the share of *training* episodes that start with
            the object held in the gripper (:class:`~torchrl_dicurl.envs.fetch.FetchPickAndPlaceHardEnv`),
            the HER paper's exploration aid, not the task's and not the DiCuRL authors'. The
            evaluation env always starts on the table. Defaults to 0 (no grasped starts).
        grasped_task_starts: with ``grasp_start > 0``, the teachers' task samples start in the
            gripper in the same share (HGG's initial-state term then matches a pooled episode
            that started grasped to tasks that do so too; commits cd1ffed to c8d2088 did this
            always). Defaults to False: they start on the table, as the test episodes do.
    """

    name: str = "PointUMaze"
    kwargs: dict[str, Any] = field(default_factory=dict)
    goal_area: str = "hard"
    eval_success: str = "any"
    terminate_on_success: bool = True
    grasp_start: float = 0.0
    grasped_task_starts: bool = False

    @property
    def is_fetch(self) -> bool:
        """Whether this is one of the Fetch tasks (they take ``goal_area``)."""
        return self.name.startswith("Fetch")

    def make_kwargs(self) -> dict[str, Any]:
        """The ``make_env`` keyword arguments."""
        return {**self.kwargs, "goal_area": self.goal_area} if self.is_fetch else dict(self.kwargs)


@dataclass
class AgentConfig:
    """The learner: SAC (mazes, the authors' 3 x 512) or DDPG + HER (Fetch, HER / HGG's 3 x 256).

    Attributes:
        algorithm: ``"sac"`` or ``"ddpg"``.
        hidden_dim, num_layers: the actor's and critics' ReLU MLPs.
        batch_size, lr, gamma: the agent's optimisation.
        tau: SAC's soft target rate (per update).
        polyak: DDPG's target decay (once per collected batch, ``target_update="batch"``).
        target_update: ``"step"`` (after each update) or ``"batch"`` (after each batch's updates).
        alpha_init, alpha_min, alpha_max: SAC's temperature, clamped as the authors'.
        scale_inputs: SAC sees positions and goals scaled by the goal box, as the authors.
        init_random_steps: uniform-random steps before the policy acts.
        frames_per_batch: env steps per collected batch.
        updates_per_step: agent updates per env step.
        buffer_capacity, her_ratio: the HER replay buffer.
        replay_priority: which transitions a batch draws, ``"uniform"`` (ours) or ``"energy"``
            (episodes by the energy their object gained: HGG's and the authors' Fetch replay;
            Fetch only).
        reward: SAC's replay reward, ``"aim"`` (Sec. 3.3) or ``"sparse"``.
        noise_std, random_eps: DDPG's exploration (HER's Gaussian noise and random actions).
        normalizer_clip: DDPG's running input normalisation clip.
        clip_target: DDPG's critic targets clipped to ``[-1 / (1 - gamma), 0]``.
        action_l2: DDPG's penalty on the actor's squared actions (HER / HGG: 1).
    """

    algorithm: str = "sac"
    hidden_dim: int = 512
    num_layers: int = 3
    batch_size: int = 512
    lr: float = 1e-4
    gamma: float = 0.99
    tau: float = 0.01
    polyak: float = 0.95
    target_update: str = "step"
    alpha_init: float = 0.3
    alpha_min: float = 0.001
    alpha_max: float = 0.5
    scale_inputs: bool = True
    init_random_steps: int = 2_000
    frames_per_batch: int = 100
    updates_per_step: float = 1.0
    buffer_capacity: int = 1_000_000
    her_ratio: float = 0.8
    replay_priority: str = "uniform"
    reward: str = "aim"
    noise_std: float = 0.2
    random_eps: float = 0.3
    normalizer_clip: float = 5.0
    clip_target: bool = True
    action_l2: float = 1.0


@dataclass
class CurriculumConfig:
    """The teacher's settings: schedule and pool, goal diffusion (Eq. 5-11), selection (Eq. 12),
    HGG's cost, the AIM potential (Eq. 4) and residual goals.

    Attributes:
        every_episodes: finished episodes between refreshes (authors: 25; HGG: 50).
        iterations, batch_size: Eq. 11 steps per refresh and stored transitions per step
            (authors: 300 and 700).
        train_every_refreshes: DiCuRL trains (Eq. 11) at every this-many-th refresh and selects
            (Eq. 12) at each; the authors' schedule is ``every_episodes=1`` with 25 here.
        pool_trajectories: finished episodes the pool keeps (authors: 700; HGG: 1,000).
        pool_min_displacement: pool only episodes whose achieved goal moved by more (Fetch: 1 cm).
        pool_min_state_std: pool only episodes whose achieved goal varies by a std above this in
            some coordinate (the authors' maze filter, "std > 3"; 0: off, ours).
        pool_repeat_to_capacity: HGG's ``pad()`` of a small pool.
        n_desired_goals: ``K``, desired goals matched per refresh (authors: 100; HGG: 50).
        goal_noise: std of the noise added to picked pool goals (authors: 0.5; Fetch: 0).
        pool_order: how a reset picks its pool goal, ``"uniform"`` (ours) or ``"cyclic"``
            (the authors' code: episode ``n`` takes slot ``n mod K``).
        selection_cost: ``"spread"`` (Eq. 12) or ``"distance"`` (the authors' Fetch code).
        selection_pick: the goal of a matched set that enters the pool, ``"last"`` (authors)
            or ``"nearest"``.
        start_weight: weight of the tasks' initial-state term in DiCuRL's selection (Fetch: 3).
        aim_goal: the goal of the AIM term in Eq. 11, ``"pursued"`` (authors) or ``"task"``.
        aim_train_goal: the goal Eq. 4 fits the AIM potential towards, ``"pursued"`` (the
            stored goal: a curriculum or relabelled goal; the authors' maze code) or ``"task"``
            (the env's own goal, as the authors' Fetch code fits it).
        q_action: the action Eq. 11's Q term reads, ``"deterministic"`` (the actor's mean
            action, ours) or ``"sampled"`` (a policy sample, the authors' code).
        q_critic: the critics' reduction in Eq. 11's Q term, ``"min"`` (ours), ``"mean"`` or
            ``"first"`` (Q1 alone, the authors' code).
        aim_term_scale: the AIM term of Eq. 11 divided by ``2 sigma`` (``"2sigma"``, the
            paper's reward) or by ``sigma^2`` (``"variance"``, the authors' code).
        aim_fit: what Eq. 4 fits, the ensemble ``"mean"`` (ours) or its ``"members"``
            (the authors' code).
        xi_d, xi_q, xi_r: Eq. 11's weights (mazes 1 / 10 / 1; Fetch 5 / 1 / 1).
        denoise_target: what Eq. 10's ``L_d`` denoises, the replay batch's ``"achieved"`` goals
            (the paper, ours) or the model's own ``"samples"`` (the authors' maze code).
        diffusion_data: what Eq. 11's batches are drawn from, stored ``"replay"`` transitions
            (ours) or the ``"pool_final"`` steps of the pooled episodes (the authors' Fetch code).
        diffusion_steps, denoiser_hidden_dim, diffusion_lr: the goal diffusion model.
        reverse_variance: Eq. 9's ``sigma_k^2``, ``"beta"`` (the paper) or ``"posterior"``
            (the authors' sampler).
        hgg_c, hgg_L: HGG's initial-state weight and Lipschitz constant.
        aim_every_steps, aim_iterations, aim_batch_size, aim_lr: the AIM schedule (Alg. 2, l. 14).
        aim_lambda: the AIM smoothness weight (25; 50 on PointSpiralMaze).
        aim_reward_normalization: ``"max"`` (authors) or ``"mean"``.
        aim_her_strategy: where the AIM's relabelled goals come from.
        aim_buffer_capacity: recent transitions the AIM trains on (10k; 20k Spiral; 0: the
            agent's buffer).
        aim_goal_noise, aim_smoothness_margin: ``AIMLoss``'s goal jitter and smoothness margin.
        residual_goals: the authors' residual goals (from OUTPACE; not in the paper): a reached
            training goal is replaced by one within ``residual_goal_noise`` of where the agent
            stands, redrawn every ``residual_goal_every`` steps, and the episode runs on.
        residual_goal_choice: ``"uniform"`` (one draw) or ``"nml"`` (OUTPACE's residual walk:
            the choice among 10 draws by its classifier's ``p_NML``; ``method=outpace`` only).
    """

    every_episodes: int = 25
    iterations: int = 300
    train_every_refreshes: int = 1
    batch_size: int = 700
    pool_trajectories: int = 700
    pool_min_displacement: float = 0.0
    pool_min_state_std: float = 0.0
    pool_repeat_to_capacity: bool = False
    n_desired_goals: int = 100
    goal_noise: float = 0.5
    pool_order: str = "uniform"
    selection_cost: str = "spread"
    selection_pick: str = "last"
    start_weight: float = 0.0
    aim_goal: str = "pursued"
    aim_train_goal: str = "pursued"
    q_action: str = "deterministic"
    q_critic: str = "min"
    aim_term_scale: str = "2sigma"
    aim_fit: str = "mean"
    xi_d: float = 1.0
    xi_q: float = 10.0
    xi_r: float = 1.0
    denoise_target: str = "achieved"
    diffusion_data: str = "replay"
    diffusion_steps: int = 10
    denoiser_hidden_dim: int = 256
    diffusion_lr: float = 3e-4
    reverse_variance: str = "beta"
    hgg_c: float = 3.0
    hgg_L: float = 5.0
    aim_every_steps: int = 1_000
    aim_iterations: int = 10
    aim_batch_size: int = 512
    aim_lr: float = 1e-4
    aim_lambda: float = 25.0
    aim_reward_normalization: str = "max"
    aim_her_strategy: str = "future"
    aim_buffer_capacity: int = 10_000
    aim_goal_noise: float = 0.1
    aim_smoothness_margin: float = 0.1
    residual_goals: bool = True
    residual_goal_noise: float = 2.5
    residual_goal_every: int = 10
    residual_goal_choice: str = "uniform"


@dataclass
class TrainConfig:
    """All settings of one run: the run's own at the top level, one node per concern.

    Every attribute is a Hydra override (``seed=3``, ``agent.hidden_dim=256``,
    ``curriculum.xi_q=0``); ``env=``, ``agent=`` and ``curriculum=`` select a config group
    option. The run is refused with every bad setting named before anything is built.

    Attributes:
        method: the teacher (:data:`METHODS`).
        seed, total_steps, output_dir, device: the run.
        num_threads: torch intra-op threads (1 lets seeds run side by side).
        progress_bar, logger: ``logger`` is ``"csv"``, ``"tensorboard"`` or ``"wandb"``.
        checkpoint_every_steps, resume: checkpointing.
        eval_every_steps, eval_episodes: deterministic test episodes on the true desired goal.
        batched_eval: run the ``eval_episodes`` episodes at once, in a serial env of that many
            envs (one policy call per step for all; their start states are other draws than
            those of episodes run one after another). ``False`` (the behaviour before this
            setting existed, so that older runs resume as they ran) runs them one after
            another; the Hydra configs ``train_dicurl`` and ``train_fetch`` set ``True``.
        stop_at_success, stop_margin_steps: end the run ``stop_margin_steps`` env steps after
            the first evaluation reaching ``stop_at_success`` (e.g. 1.0 and 5,000: five more
            evaluations show whether the success holds).

    Examples:
        >>> cfg = TrainConfig(seed=3)
        >>> cfg.env.name, cfg.agent.algorithm, cfg.curriculum.xi_q
        ('PointUMaze', 'sac', 10.0)
        >>> TrainConfig(eval_episodes=0)
        Traceback (most recent call last):
            ...
        ValueError: eval_episodes must be positive, got 0
    """

    method: str = "dicurl"
    seed: int = 0
    total_steps: int = 100_000
    output_dir: str = "outputs/dicurl"
    device: str = "cpu"
    num_threads: int | None = None
    progress_bar: bool = True
    logger: str = "csv"
    checkpoint_every_steps: int = 5_000
    resume: bool = True
    eval_every_steps: int = 1_000
    eval_episodes: int = 10
    batched_eval: bool = False
    stop_at_success: float | None = None
    stop_margin_steps: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)

    def __post_init__(self) -> None:
        for name, node in (("env", EnvConfig), ("agent", AgentConfig), ("curriculum", CurriculumConfig)):
            if isinstance(getattr(self, name), dict):  # e.g. TrainConfig(**json.load(...)["config"])
                setattr(self, name, node(**getattr(self, name)))
        validate(self)

    @property
    def uses_curriculum(self) -> bool:
        """Whether a teacher other than the task goal rewrites the training goals."""
        return self.method not in TASK_GOAL_METHODS

    @property
    def uses_diffusion(self) -> bool:
        """Whether the teacher is DiCuRL's (a goal diffusion model and the AIM potential)."""
        return self.method in ("dicurl", "dicurl_st")

    def to_dict(self) -> dict[str, Any]:
        """The settings as plain nested dicts (``summary.json``'s ``config``)."""
        return dataclasses.asdict(self)


def portable_config(cfg: TrainConfig) -> dict[str, Any]:
    """The config as stored with a run: ``output_dir`` relative to the run's own folder (``"."``),
    so a summary or ``run.json`` says nothing about the machine that wrote it and stays true
    when the run folder is moved or committed.

    Examples:
        >>> portable_config(TrainConfig(output_dir="/tmp/runs/u0"))["output_dir"]
        '.'
    """
    return {**cfg.to_dict(), "output_dir": "."}


def _positive(cfg: TrainConfig) -> dict[str, float]:
    a, c = cfg.agent, cfg.curriculum
    return {
        "total_steps": cfg.total_steps, "eval_every_steps": cfg.eval_every_steps, "eval_episodes": cfg.eval_episodes,
        "checkpoint_every_steps": cfg.checkpoint_every_steps, "agent.hidden_dim": a.hidden_dim,
        "agent.num_layers": a.num_layers, "agent.batch_size": a.batch_size, "agent.lr": a.lr,
        "agent.frames_per_batch": a.frames_per_batch, "agent.updates_per_step": a.updates_per_step,
        "agent.buffer_capacity": a.buffer_capacity, "curriculum.every_episodes": c.every_episodes,
        "curriculum.train_every_refreshes": c.train_every_refreshes,
        "curriculum.batch_size": c.batch_size, "curriculum.pool_trajectories": c.pool_trajectories,
        "curriculum.n_desired_goals": c.n_desired_goals, "curriculum.diffusion_steps": c.diffusion_steps,
        "curriculum.denoiser_hidden_dim": c.denoiser_hidden_dim, "curriculum.diffusion_lr": c.diffusion_lr,
        "curriculum.aim_every_steps": c.aim_every_steps, "curriculum.aim_batch_size": c.aim_batch_size,
        "curriculum.aim_lr": c.aim_lr, "curriculum.residual_goal_every": c.residual_goal_every,
        "curriculum.hgg_L": c.hgg_L,
    }


def _choices(cfg: TrainConfig) -> dict[str, tuple[Any, Sequence[Any]]]:
    return {
        "method": (cfg.method, METHODS),
        "logger": (cfg.logger, ("csv", "tensorboard", "wandb")),
        "env.goal_area": (cfg.env.goal_area, FETCH_GOAL_AREAS),
        "env.eval_success": (cfg.env.eval_success, EVAL_SUCCESS),
        "agent.algorithm": (cfg.agent.algorithm, AGENTS),
        "agent.target_update": (cfg.agent.target_update, ("step", "batch")),
        "agent.reward": (cfg.agent.reward, ("aim", "sparse")),
        "agent.replay_priority": (cfg.agent.replay_priority, REPLAY_PRIORITIES),
        "curriculum.selection_cost": (cfg.curriculum.selection_cost, ("spread", "distance")),
        "curriculum.selection_pick": (cfg.curriculum.selection_pick, PICKS),
        "curriculum.pool_order": (cfg.curriculum.pool_order, POOL_ORDERS),
        "curriculum.aim_goal": (cfg.curriculum.aim_goal, tuple(CURRICULUM_AIM_GOALS)),
        "curriculum.aim_train_goal": (cfg.curriculum.aim_train_goal, tuple(CURRICULUM_AIM_GOALS)),
        "curriculum.q_action": (cfg.curriculum.q_action, ("deterministic", "sampled")),
        "curriculum.q_critic": (cfg.curriculum.q_critic, tuple(Q_REDUCTIONS)),
        "curriculum.reverse_variance": (cfg.curriculum.reverse_variance, REVERSE_VARIANCES),
        "curriculum.aim_term_scale": (cfg.curriculum.aim_term_scale, AIM_SCALES),
        "curriculum.aim_fit": (cfg.curriculum.aim_fit, AIM_FITS),
        "curriculum.denoise_target": (cfg.curriculum.denoise_target, DENOISE_TARGETS),
        "curriculum.diffusion_data": (cfg.curriculum.diffusion_data, DIFFUSION_DATA),
        "curriculum.aim_reward_normalization": (cfg.curriculum.aim_reward_normalization, ("max", "mean")),
        "curriculum.aim_her_strategy": (cfg.curriculum.aim_her_strategy, tuple(s.value for s in HindsightStrategy)),
    }


def _unit_interval(cfg: TrainConfig) -> dict[str, float]:
    a = cfg.agent
    return {"agent.gamma": a.gamma, "agent.tau": a.tau, "agent.polyak": a.polyak, "agent.her_ratio": a.her_ratio,
            "agent.random_eps": a.random_eps, "env.grasp_start": cfg.env.grasp_start,
            **({} if cfg.stop_at_success is None else {"stop_at_success": cfg.stop_at_success})}


def _non_negative(cfg: TrainConfig) -> dict[str, float]:
    a, c = cfg.agent, cfg.curriculum
    return {
        "stop_margin_steps": cfg.stop_margin_steps,
        "agent.init_random_steps": a.init_random_steps, "agent.noise_std": a.noise_std, "agent.action_l2": a.action_l2,
        "curriculum.iterations": c.iterations, "curriculum.goal_noise": c.goal_noise,
        "curriculum.pool_min_displacement": c.pool_min_displacement, "curriculum.pool_min_state_std": c.pool_min_state_std,
        "curriculum.start_weight": c.start_weight,
        "curriculum.xi_d": c.xi_d, "curriculum.xi_q": c.xi_q, "curriculum.xi_r": c.xi_r, "curriculum.hgg_c": c.hgg_c,
        "curriculum.aim_iterations": c.aim_iterations, "curriculum.aim_lambda": c.aim_lambda,
        "curriculum.aim_buffer_capacity": c.aim_buffer_capacity, "curriculum.aim_goal_noise": c.aim_goal_noise,
        "curriculum.aim_smoothness_margin": c.aim_smoothness_margin,
        "curriculum.residual_goal_noise": c.residual_goal_noise,
    }


def validate(cfg: TrainConfig) -> None:
    """Refuses every bad setting by name, with its allowed range, before anything is built.

    Raises:
        ValueError: naming each bad setting (several at once if there are several).
    """
    errors = [f"{name} must be positive, got {value}" for name, value in _positive(cfg).items() if not value > 0]
    errors += [f"{name} must be >= 0, got {value}" for name, value in _non_negative(cfg).items() if not value >= 0]
    errors += [f"{name} must be in [0, 1], got {value}" for name, value in _unit_interval(cfg).items()
               if not 0 <= value <= 1]
    errors += [f"{name} must be one of {tuple(allowed)}, got {value!r}" for name, (value, allowed) in _choices(cfg).items()
               if value not in allowed]
    if not 0 < cfg.agent.alpha_min <= cfg.agent.alpha_max:
        errors.append(f"need 0 < agent.alpha_min <= agent.alpha_max, got {cfg.agent.alpha_min} and {cfg.agent.alpha_max}")
    if cfg.method == "plain_sac":
        actual = {"agent.reward": cfg.agent.reward, "agent.her_ratio": cfg.agent.her_ratio,
                  "curriculum.residual_goals": cfg.curriculum.residual_goals}
        wrong = [f"{key}={actual[key]}" for key, value in PLAIN_SAC_SETTINGS.items() if actual[key] != value]
        if wrong:
            errors.append(f"method=plain_sac is SAC with {PLAIN_SAC_SETTINGS} (paper Fig. 5), got {', '.join(wrong)}: "
                          "use preset=plain_sac, or method=sac for SAC with the maze recipe")
    if cfg.curriculum.residual_goal_choice not in RESIDUAL_GOAL_CHOICES:
        errors.append(f"curriculum.residual_goal_choice must be one of {RESIDUAL_GOAL_CHOICES}, "
                      f"got {cfg.curriculum.residual_goal_choice!r}")
    elif cfg.curriculum.residual_goal_choice == "nml" and cfg.method != "outpace":
        errors.append("curriculum.residual_goal_choice=nml is OUTPACE's residual walk: it needs method=outpace")
    if cfg.method == "hgg" and cfg.agent.algorithm != "ddpg":
        errors.append("method=hgg values trajectories with DDPG's critic: use agent=ddpg_her (train_fetch.py)")
    if cfg.env.is_fetch and cfg.curriculum.residual_goals:
        errors.append(f"env={cfg.env.name} is a Fetch task: train it with examples/train_fetch.py (compose_config("
                      "'train_fetch')); residual goals and the maze curriculum need a maze")
    if cfg.agent.replay_priority == "energy" and not cfg.env.is_fetch:
        errors.append(f"agent.replay_priority=energy weighs an object's height and speed: it needs a Fetch task "
                      f"(3-D achieved goals), not env={cfg.env.name}")
    if cfg.curriculum.aim_train_goal == "task" and cfg.agent.reward == "aim":
        errors.append("curriculum.aim_train_goal=task fits the AIM towards the task goal only, so its reward for the "
                      "relabelled goals the agent trains on would mean nothing: use agent.reward=sparse (the Fetch "
                      "recipe) or curriculum.aim_train_goal=pursued")
    if cfg.env.grasp_start > 0 and cfg.env.name != "FetchPickAndPlace":
        errors.append(f"env.grasp_start starts episodes with the object in the gripper: it needs "
                      f"env=FetchPickAndPlace, not env={cfg.env.name}")
    if cfg.env.grasped_task_starts and cfg.env.grasp_start == 0:
        errors.append("env.grasped_task_starts starts the teachers' task samples in the gripper in the share "
                      "env.grasp_start, which is 0: set env.grasp_start > 0 (e.g. 0.5) too")
    if "goal_area" in cfg.env.kwargs:  # the field names the task in summaries and tables
        errors.append("set env.goal_area, not env.kwargs.goal_area")
    if errors:
        raise ValueError("; ".join(errors))


def compose_config(config_name: str = "train_dicurl", overrides: Sequence[str] = ()) -> TrainConfig:
    """The :class:`TrainConfig` an example script would run, from Hydra overrides.

    Composes ``torchrl_dicurl/configs/<config_name>.yaml`` with its config groups, exactly
    as ``examples/train_dicurl.py`` / ``examples/train_fetch.py`` do for their command line.

    Args:
        config_name: ``"train_dicurl"`` (the mazes) or ``"train_fetch"`` (the Fetch tasks).
        overrides: Hydra overrides, e.g. ``["env=PointSpiralMaze", "seed=3"]``.

    Returns:
        The validated config.

    Examples:
        >>> cfg = compose_config("train_dicurl", ["env=PointSpiralMaze", "curriculum.xi_q=0"])
        >>> cfg.env.name, cfg.curriculum.aim_lambda, cfg.curriculum.xi_q
        ('PointSpiralMaze', 50.0, 0.0)
        >>> compose_config("train_fetch").agent.algorithm
        'ddpg'
    """
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import OmegaConf

    register_schema()
    if GlobalHydra.instance().is_initialized():  # e.g. called inside a Hydra app
        cfg = compose(config_name=config_name, overrides=list(overrides))
    else:
        with initialize_config_module("torchrl_dicurl.configs", version_base=None):
            cfg = compose(config_name=config_name, overrides=list(overrides))
    values = OmegaConf.to_container(cfg, resolve=True)
    values.pop("hydra", None)
    return TrainConfig(**values)


def register_schema() -> None:
    """Registers :class:`TrainConfig` with Hydra's ConfigStore as ``train_schema``."""
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="train_schema", node=TrainConfig)
