"""Assembles Algorithm 2 from TorchRL parts and this library's modules, hooks and proposers.

:func:`build_run` wires the parts; :func:`train` runs them with checkpoint/resume and
writes ``metrics.csv`` and ``summary.json``. The Hydra script ``examples/train_dicurl.py``
is a thin shell around :func:`train`.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.checkpoint import Checkpoint, CheckpointRotation, GlobalRNGState
from torchrl.collectors import Collector
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.trainers import Trainer

from torchrl_dicurl.curriculum.proposers import (
    DiffusionGoalProposer,
    FinalStateGoalProposer,
    GoalProposer,
    PassThroughGoalProposer,
)
from torchrl_dicurl.envs import SUCCESS_DISTANCE, gym_unwrapped, make_env
from torchrl_dicurl.modules.aim import AIMPotential
from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
from torchrl_dicurl.objectives.aim import AIMLoss
from torchrl_dicurl.objectives.diffusion_goal import DiffusionGoalLoss
from torchrl_dicurl.trainers.builders import (
    make_her_replay_buffer,
    make_sac_loss,
    make_sac_networks,
    make_trainer,
    stored_reward,
)
from torchrl_dicurl.trainers.config import CURRICULUM_AIM_GOALS, DiCuRLConfig
from torchrl_dicurl.trainers.hooks import AIMHook, CurriculumHook, EvaluationHook
from torchrl_dicurl.trainers.trajectories import TrajectoryPool
from torchrl_dicurl.transforms.aim_reward import AIMRewardTransform
from torchrl_dicurl.transforms.curriculum import CurriculumGoalTransform, sparse_goal_reward
from torchrl_dicurl.transforms.residual import ResidualGoalTransform

logger = logging.getLogger(__name__)

SUCCESS_THRESHOLDS = (0.3, 1.0)


@dataclass
class DiCuRLRun:
    """Everything one run is made of, so tests and plots can reach each part."""

    cfg: DiCuRLConfig
    trainer: Trainer
    train_env: TransformedEnv
    eval_env: EnvBase
    curriculum: CurriculumGoalTransform
    proposer: GoalProposer
    diffusion: GoalDiffusion
    aim_loss: AIMLoss
    evaluation: EvaluationHook
    checkpoint_dir: Path


def _maze(env: EnvBase) -> Any:
    """The gymnasium maze behind a TorchRL env (for goal bounds and desired-goal samples)."""
    return gym_unwrapped(env)


def _make_proposer(cfg: DiCuRLConfig, diffusion: GoalDiffusion, maze: Any) -> GoalProposer:
    bounds = {"goal_low": maze.goal_low, "goal_high": maze.goal_high}
    if cfg.method == "dicurl":
        return DiffusionGoalProposer(
            diffusion, noise_std=cfg.curriculum_goal_noise, cost=cfg.selection_cost, pick=cfg.selection_pick,
            **bounds,
        )
    if cfg.method == "dicurl_st":
        return FinalStateGoalProposer(diffusion, noise_std=cfg.curriculum_goal_noise, **bounds)
    return PassThroughGoalProposer()


def _input_scales(maze: Any, state_dim: int) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """Maps the maze box to [-1, 1] for the SAC networks and the AIM potential: goals, and the
    position (the first two state entries); heading and velocities are already of order one."""
    low, high = (torch.as_tensor(x, dtype=torch.float32) for x in (maze.goal_low, maze.goal_high))
    centre, half = (high + low) / 2, (high - low) / 2
    obs_loc, obs_scale = torch.zeros(state_dim), torch.ones(state_dim)
    obs_loc[: centre.numel()], obs_scale[: half.numel()] = centre, half
    return {"observation_scale": (obs_loc, obs_scale), "goal_scale": (centre, half)}


def _recent_buffer(cfg: DiCuRLConfig, capacity: int):
    """The AIM's buffer of the last ``capacity`` transitions, HER-relabelled like SAC's (Eq. 4
    reads no reward, so relabelled transitions keep the stored one)."""
    return make_her_replay_buffer(stored_reward, capacity=capacity, her_ratio=cfg.her_ratio,
                                  strategy=cfg.aim_her_strategy)


def _env_kwargs(cfg: DiCuRLConfig) -> dict[str, Any]:
    kwargs = dict(cfg.env_kwargs)
    if cfg.method == "sac_random_start":
        kwargs["random_start"] = True
    if cfg.residual_goals:
        kwargs["terminate_on_success"] = False  # the episode goes on past any goal
    return kwargs


def _residual_goals(
    cfg: DiCuRLConfig, proposer: GoalProposer, diffusion: GoalDiffusion, maze: Any
) -> ResidualGoalTransform:
    """Residual goals around the diffusion model's goal for the current state once the
    curriculum has been refreshed (the authors switch after 2,048 steps), around the
    achieved goal before that and for the methods without a curriculum."""

    def diffusion_centre(next_td):
        if int(proposer.pool_size) == 0:
            return next_td["achieved_goal"]
        return diffusion.sample(next_td["observation"])

    return ResidualGoalTransform(
        maze.goal_low, maze.goal_high, noise=cfg.residual_goal_noise, every=cfg.residual_goal_every,
        centre_fn=diffusion_centre if cfg.uses_curriculum else None,
    )


def _replay_reward(cfg: DiCuRLConfig, aim_loss: AIMLoss):
    """SAC's reward of a replay transition: AIM (Sec. 3.3) or the maze's sparse reward."""
    if cfg.reward == "aim":
        return AIMRewardTransform(aim_loss)

    def sparse_reward(td):
        return sparse_goal_reward(td["next", "achieved_goal"], td["desired_goal"], SUCCESS_DISTANCE)

    return sparse_reward


def prepare_run(cfg: Any) -> Path:
    """Sets torch's threads and seeds torch and numpy from ``cfg``; creates its output dir.

    Returns:
        ``Path(cfg.output_dir)``.
    """
    if cfg.num_threads is not None:
        torch.set_num_threads(cfg.num_threads)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    output_dir = Path(cfg.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    return output_dir


def build_run(cfg: DiCuRLConfig) -> DiCuRLRun:
    """Builds every part of a run from its config (nothing is trained yet).

    Args:
        cfg: the run's settings.

    Returns:
        The assembled run; ``run.trainer.train()`` trains it.

    Examples:
        >>> cfg = DiCuRLConfig(total_steps=300, hidden_dim=32, init_random_steps=100,
        ...                    output_dir="/tmp/dicurl-doc")  # doctest: +SKIP
        >>> run = build_run(cfg)  # doctest: +SKIP
    """
    output_dir = prepare_run(cfg)
    base_env = make_env(cfg.env, seed=cfg.seed, device=cfg.device, **_env_kwargs(cfg))
    maze = _maze(base_env)
    goal_dim, state_dim = maze.goal_low.shape[0], base_env.observation_spec["observation"].shape[-1]
    diffusion = GoalDiffusion(
        GoalDenoiser(goal_dim, state_dim, hidden_dim=cfg.denoiser_hidden_dim),
        n_steps=cfg.diffusion_steps,
        goal_low=maze.goal_low,
        goal_high=maze.goal_high,
    )
    proposer = _make_proposer(cfg, diffusion, maze)
    curriculum = CurriculumGoalTransform(
        proposer, distance_threshold=SUCCESS_DISTANCE, terminate_on_success=not cfg.residual_goals
    )
    train_env = base_env.append_transform(curriculum)
    if cfg.residual_goals:
        train_env.append_transform(_residual_goals(cfg, proposer, diffusion, maze))
    eval_env = make_env(cfg.env, seed=cfg.seed + 10_000, device=cfg.device, **cfg.env_kwargs)

    scales = _input_scales(maze, state_dim) if cfg.scale_inputs else {}
    actor, qvalue = make_sac_networks(
        train_env, hidden_dim=cfg.hidden_dim, num_layers=cfg.num_layers, device=cfg.device, **scales
    )
    sac_loss, target_updater = make_sac_loss(actor, qvalue, gamma=cfg.gamma, tau=cfg.tau, alpha_init=cfg.alpha_init,
                                              alpha_range=(cfg.alpha_min, cfg.alpha_max))

    aim_loss = AIMLoss(AIMPotential(goal_dim, goal_scale=scales.get("goal_scale")), lambda_=cfg.resolved_aim_lambda,
                       reward_normalization=cfg.aim_reward_normalization)
    replay_buffer = make_her_replay_buffer(
        _replay_reward(cfg, aim_loss), capacity=cfg.buffer_capacity, her_ratio=cfg.her_ratio,
        success_distance=SUCCESS_DISTANCE,
    )

    collector = Collector(
        train_env,
        actor,
        frames_per_batch=cfg.frames_per_batch,
        total_frames=-1,  # the Trainer stops at cfg.total_steps, also after a resume
        init_random_frames=cfg.init_random_steps,
        auto_register_policy_transforms=False,  # the MLP policy needs no extra transform
    )
    checkpoint_dir = output_dir / "checkpoints"
    trainer = make_trainer(
        cfg, collector, sac_loss, target_updater, replay_buffer, output_dir,
        Checkpoint(rng=GlobalRNGState(), diffusion=diffusion, aim=aim_loss),
    )
    if cfg.reward == "aim" or cfg.uses_curriculum:
        aim_optimizer = torch.optim.Adam(aim_loss.parameters(), lr=cfg.aim_lr)
        capacity = cfg.resolved_aim_buffer_capacity
        aim_buffer = _recent_buffer(cfg, capacity) if capacity else replay_buffer
        AIMHook(aim_loss, aim_optimizer, aim_buffer, every_steps=cfg.aim_every_steps,
                iterations=cfg.aim_iterations, batch_size=cfg.aim_batch_size,
                fills_buffer=aim_buffer is not replay_buffer).register(trainer)
    if cfg.uses_curriculum:
        diffusion_loss = DiffusionGoalLoss(diffusion, sac_loss, aim_loss, xi_d=cfg.xi_d, xi_q=cfg.xi_q, xi_r=cfg.xi_r)
        diffusion_loss.set_keys(task_goal=CURRICULUM_AIM_GOALS[cfg.curriculum_aim_goal])
        CurriculumHook(
            diffusion_loss,
            torch.optim.Adam(diffusion.parameters(), lr=cfg.diffusion_lr),
            proposer,
            replay_buffer,
            TrajectoryPool(cfg.pool_trajectories),
            lambda n: torch.as_tensor(maze.sample_desired_goals(n), dtype=torch.float32),
            every_episodes=cfg.curriculum_every_episodes,
            iterations=cfg.curriculum_iterations,
            batch_size=cfg.curriculum_batch_size,
            n_desired_goals=cfg.n_desired_goals,
            goals_csv=output_dir / "curriculum_goals.csv",
        ).register(trainer)
    evaluation = EvaluationHook(
        eval_env, actor, every_steps=cfg.eval_every_steps, episodes=cfg.eval_episodes,
        max_steps=maze.maze.horizon, csv_path=output_dir / "metrics.csv", stop_at_success=cfg.stop_at_success,
    )
    evaluation.register(trainer)
    return DiCuRLRun(cfg, trainer, train_env, eval_env, curriculum, proposer, diffusion, aim_loss, evaluation, checkpoint_dir)


def steps_to_success(history: list[dict[str, float]], threshold: float) -> int | None:
    """Env steps of the first evaluation whose success rate reaches ``threshold`` (or None).

    Examples:
        >>> steps_to_success([{"env_steps": 1000, "success_rate": 0.2},
        ...                   {"env_steps": 2000, "success_rate": 0.3}], 0.3)
        2000
    """
    for row in history:
        if row["success_rate"] >= threshold - 1e-9:
            return int(row["env_steps"])
    return None


def summarize(run: Any) -> dict[str, Any]:
    """The run's ``summary.json`` content: steps to success 0.3 and 1.0, final success, time."""
    history = run.evaluation.history
    return {
        "env": run.cfg.env,
        "method": run.cfg.method,
        "seed": run.cfg.seed,
        "env_steps": run.trainer.collected_frames,
        "steps_to_success_0.3": steps_to_success(history, 0.3),
        "steps_to_success_1.0": steps_to_success(history, 1.0),
        "final_success_rate": history[-1]["success_rate"] if history else None,
        "wall_clock_s": run.evaluation.wall_clock(),
        "config": dataclasses.asdict(run.cfg),
    }


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def stop_on_signals(trainer: Trainer) -> Iterator[list[str]]:
    """Ctrl-C or ``kill`` asks the trainer to stop at the end of its current batch.

    TorchRL's ``Trainer`` then saves a forced checkpoint and leaves its loop. Raising
    KeyboardInterrupt from the signal handler instead would unwind through whatever runs at
    that instant (a context manager mid-``__exit__``, a half-written tensordict) and can
    end the process before any checkpoint is written. A second signal stops at once,
    without saving.

    Yields:
        The names of the signals received (empty if none came).

    Examples:
        >>> with stop_on_signals(run.trainer) as received:  # doctest: +SKIP
        ...     run.trainer.train()
    """
    received: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield received  # signal handlers can only be set from the main thread
        return

    def handler(signum, frame):
        if received:
            raise KeyboardInterrupt
        received.append(signal.Signals(signum).name)
        logger.warning("%s: stopping after the current batch and saving a checkpoint (again to abort)", received[0])
        trainer.request_stop(received[0])

    previous = {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def resume_if_possible(run: Any) -> bool:
    """Loads the newest checkpoint of the run's output dir, if there is one."""
    if not run.cfg.resume:
        return False
    latest = CheckpointRotation(run.checkpoint_dir, keep_last=1).latest()
    if latest is None:
        return False
    run.trainer.load_from_file(latest)
    logger.info("resumed from %s at %d env steps", latest, run.trainer.collected_frames)
    return True


def train(cfg: DiCuRLConfig) -> dict[str, Any]:
    """Trains one run to ``cfg.total_steps`` env steps, resuming from its last checkpoint.

    Ctrl-C or ``kill`` (SIGINT / SIGTERM) stops at the end of the current batch, saves a
    checkpoint and raises KeyboardInterrupt (no ``summary.json``: the run is unfinished);
    the next call with the same ``output_dir`` continues from it with the replay buffer,
    curriculum, optimisers and RNG state restored.

    Args:
        cfg: the run's settings.

    Returns:
        The summary also written to ``summary.json``.

    Examples:
        >>> summary = train(DiCuRLConfig(total_steps=2000, output_dir="/tmp/run"))  # doctest: +SKIP
        >>> summary["final_success_rate"]  # doctest: +SKIP
    """
    return train_run(build_run(cfg))


def train_run(run: Any) -> dict[str, Any]:
    """Resumes (if possible), trains and summarises an assembled run (see :func:`train`).

    ``run`` needs ``cfg`` (with ``total_steps``, ``output_dir``, ``resume``, ``env``,
    ``method``, ``seed``), ``trainer``, ``evaluation`` and ``checkpoint_dir``, as
    :class:`DiCuRLRun` and the Fetch trainer's run have.

    Examples:
        >>> summary = train_run(build_run(cfg))  # doctest: +SKIP
    """
    cfg = run.cfg
    resume_if_possible(run)
    # a finished run resumed again would otherwise collect one more batch
    if run.trainer.collected_frames < cfg.total_steps and not run.evaluation.reached_stop():
        with stop_on_signals(run.trainer) as received:
            run.trainer.train()
        if received:
            raise KeyboardInterrupt(f"{received[0]} at {run.trainer.collected_frames} env steps; checkpoint saved")
    summary = summarize(run)
    Path(cfg.output_dir, "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def config_from_hydra(config_class: type, cfg: Any) -> Any:
    """The run config of a Hydra job, from the example scripts' composed ``DictConfig``.

    In a multirun (``-m seed=0,1,2``) every job would otherwise get the same default
    ``output_dir`` and resume the previous job's checkpoint; a job whose ``output_dir`` was
    left at the default writes into its own job folder (``hydra.sweep.dir/subdir``) instead.
    An ``output_dir`` given on the command line (as ``benchmarks/sample_efficiency.py run``
    gives one per job) is kept.

    Args:
        config_class: :class:`~torchrl_dicurl.trainers.DiCuRLConfig` or
            :class:`~torchrl_dicurl.trainers.FetchConfig`.
        cfg: the composed Hydra config of the job.

    Returns:
        The ``config_class`` instance.

    Examples:
        >>> config_from_hydra(DiCuRLConfig, cfg)  # inside a @hydra.main function  # doctest: +SKIP
    """
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode
    from omegaconf import OmegaConf

    values = OmegaConf.to_container(cfg, resolve=True)
    default_dir = {f.name: f.default for f in dataclasses.fields(config_class)}["output_dir"]
    hydra_cfg = HydraConfig.get()
    if hydra_cfg.mode == RunMode.MULTIRUN and values["output_dir"] == default_dir:
        values["output_dir"] = hydra_cfg.runtime.output_dir
    return config_class(**values)


def main_from_cli(train_fn: Callable[[Any], dict[str, Any]], config: Any) -> None:
    """What the Hydra example scripts do with their config: train, log the outcome, and exit
    with status 130 after an interrupt (the checkpoint is saved; the same command resumes).

    Examples:
        >>> main_from_cli(train, DiCuRLConfig(**overrides))  # doctest: +SKIP
    """
    log = logging.getLogger("__main__")
    try:
        summary = train_fn(config)
    except KeyboardInterrupt as stop:
        log.warning("%s: run the same command again to resume", stop)
        sys.exit(130)
    log.info(
        "done: %d env steps, final success %.2f, steps to success 1.0: %s (summary in %s/summary.json)",
        summary["env_steps"], summary["final_success_rate"] or 0.0,
        summary["steps_to_success_1.0"], config.output_dir,
    )
