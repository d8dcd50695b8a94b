"""DiCuRL's curriculum in a plain TorchRL SAC loop, on gymnasium-robotics' ``PointMaze_UMaze-v3``.

What it shows: the library's pieces are ordinary TorchRL parts that drop into a hand-written
loop (no ``torchrl.trainers.Trainer``, no hooks) on an environment the library knows nothing
about. The only DiCuRL-specific lines are

* ``CurriculumGoalTransform`` appended to the env (collection side: curriculum goals at reset);
* the AIM reward on the HER replay buffer, and an ``AIMLoss`` step every few env steps (Eq. 4);
* a ``DiffusionGoalLoss`` step every few finished episodes, followed by
  ``proposer.refresh(trajectory states, desired goals)`` (Eq. 11-12).

Everything else reads like TorchRL's sota SAC script: build env, collector, replay buffer,
loss, optimiser, then loop over collected batches. Evaluation runs on a second env built
the same way, inside ``curriculum.disabled()``: the policy is conditioned on the env's own
desired goal and acts deterministically.

Run it from the repository root (the defaults take about a minute on one CPU core)::

    python examples/sac_curriculum_loop.py
    python examples/sac_curriculum_loop.py --total-steps 100000 --hidden-dim 256 --num-layers 3 \\
        --batch-size 256 --updates-per-step 1 --max-episode-steps 300   # a longer run

The env is gymnasium-robotics' point maze, not the paper's: 1 m cells, a force-driven ball,
4-D observations ``[x, y, vx, vy]``, goals anywhere in the 7 free cells and a 0.45 success
radius. ``continuing_task=False`` makes the env end an episode on its own goal, which the
evaluation relies on; while training the transform decides termination (on the curriculum
goal).
"""
from __future__ import annotations

import argparse
import logging
import math
import time
from collections import defaultdict, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium_robotics  # noqa: F401  (importing it registers PointMaze_* with gymnasium)
import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    EnvBase,
    ExplorationType,
    GymEnv,
    StepCounter,
    TransformedEnv,
    set_exploration_type,
)
from torchrl.objectives import LossModule

from torchrl_dicurl import AIMLoss, AIMRewardTransform, CurriculumGoalTransform, DiffusionGoalLoss
from torchrl_dicurl.curriculum import DiffusionGoalProposer
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.trainers import TrajectoryPool, optimizer_step, sample_stored
from torchrl_dicurl.trainers.builders import make_her_replay_buffer, make_sac_loss, make_sac_networks

logger = logging.getLogger("sac_curriculum_loop")

ENV_NAME = "PointMaze_UMaze-v3"
SUCCESS_RADIUS = 0.45  # gymnasium-robotics' MazeEnv: success and termination at <= 0.45


# ---------------------------------------------------------------------------- configuration
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line settings; the defaults are a short demo, not a converged run."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add = p.add_argument
    add("--seed", type=int, default=0)
    add("--total-steps", type=int, default=3000, help="env steps to collect")
    add("--frames-per-batch", type=int, default=100, help="env steps per collector batch")
    add("--init-random-steps", type=int, default=500, help="uniform-random steps before SAC")
    add("--max-episode-steps", type=int, default=100, help="episode length (the env's own: 300)")
    # SAC (authors: 3 x 512, batch 512, one update per step)
    add("--hidden-dim", type=int, default=64)
    add("--num-layers", type=int, default=2)
    add("--batch-size", type=int, default=128)
    add("--updates-per-step", type=float, default=0.5, help="SAC updates per env step")
    add("--lr", type=float, default=3e-4)
    add("--buffer-capacity", type=int, default=100_000)
    # AIM potential (Eq. 4)
    add("--aim-every-steps", type=int, default=500)
    add("--aim-iterations", type=int, default=10)
    add("--aim-batch-size", type=int, default=128)
    add("--aim-lr", type=float, default=1e-4)
    # goal diffusion (Eq. 11) and curriculum selection (Eq. 12)
    add("--denoiser-hidden-dim", type=int, default=64)
    add("--diffusion-lr", type=float, default=3e-4)
    add("--curriculum-every-episodes", type=int, default=5)
    add("--curriculum-iterations", type=int, default=20)
    add("--curriculum-batch-size", type=int, default=256)
    add("--pool-trajectories", type=int, default=50, help="episodes the diffusion conditions on")
    add("--n-desired-goals", type=int, default=100,
        help="K of Eq. 12: the most recent desired goals the env drew at reset")
    add("--curriculum-goal-noise", type=float, default=0.5)
    # evaluation
    add("--eval-every-steps", type=int, default=1000)
    add("--eval-episodes", type=int, default=5)
    return p.parse_args(argv)


# ---------------------------------------------------------------------------- environment
def make_env(max_episode_steps: int, seed: int) -> TransformedEnv:
    """PointMaze as TorchRL sees it; the curriculum transform is appended afterwards.

    ``DoubleToFloat``: the maze observes in float64, the networks are float32.
    ``StepCounter``: the episode length, and ``step_count == 0`` marks reset steps.
    """
    env = TransformedEnv(
        GymEnv(ENV_NAME, continuing_task=False),
        Compose(DoubleToFloat(), StepCounter(max_steps=max_episode_steps)),
    )
    env.set_seed(seed)
    return env


def free_space_bounds(env: TransformedEnv) -> tuple[torch.Tensor, torch.Tensor]:
    """The box around the maze's free cells: the goal space the diffusion model samples in.

    Read from gymnasium-robotics' ``Maze`` (``maze_map``, ``cell_rowcol_to_xy``,
    ``maze_size_scaling``): free-cell centres +- half a cell; ``[-1.5, 1.5]^2`` for the U-maze.
    """
    maze = env.base_env._env.unwrapped.maze  # GymEnv keeps the gymnasium env as ``_env``
    centres = np.stack([
        maze.cell_rowcol_to_xy(np.array([i, j]))
        for i, row in enumerate(maze.maze_map)
        for j, cell in enumerate(row)
        if cell != 1  # 1 is a wall; 0, "g", "r", "c" are free
    ])
    half = 0.5 * maze.maze_size_scaling
    low, high = centres.min(0) - half, centres.max(0) + half
    return torch.as_tensor(low, dtype=torch.float32), torch.as_tensor(high, dtype=torch.float32)


def make_proposer(args: argparse.Namespace, env: TransformedEnv) -> DiffusionGoalProposer:
    """The goal diffusion model and the proposer that samples it, sized from the env's specs."""
    spec = env.observation_spec
    state_dim, goal_dim = spec["observation"].shape[-1], spec["desired_goal"].shape[-1]
    low, high = free_space_bounds(env)
    diffusion = GoalDiffusion(
        GoalDenoiser(goal_dim, state_dim, hidden_dim=args.denoiser_hidden_dim),
        goal_low=low, goal_high=high,  # the reverse chain clamps its g_0 to the maze
    )
    # the proposer clips its noisy picks to the diffusion model's bounds
    return DiffusionGoalProposer(diffusion, noise_std=args.curriculum_goal_noise)


def add_curriculum(env: TransformedEnv, proposer: DiffusionGoalProposer) -> CurriculumGoalTransform:
    """Appends the curriculum transform last, so it sees (and rewrites) the final done flags."""
    curriculum = CurriculumGoalTransform(proposer, distance_threshold=SUCCESS_RADIUS)
    env.append_transform(curriculum)
    return curriculum


# ---------------------------------------------------------------------------- training steps
def optimise(loss: LossModule, optimizer: torch.optim.Optimizer, batch: TensorDictBase) -> dict[str, float]:
    """One gradient step; every scalar the loss module reports, as floats for the log."""
    return {k: float(v) for k, v in optimizer_step(loss, optimizer, batch).items() if v.numel() == 1}


def reset_goals(batch: TensorDictBase) -> torch.Tensor:
    """The env's own desired goals drawn at the resets inside a collected batch, ``(n, d)``."""
    first_steps = batch["step_count"].reshape(-1) == 0
    return batch["task_goal"].reshape(-1, batch["task_goal"].shape[-1])[first_steps]


@torch.no_grad()
def evaluate(env: EnvBase, curriculum: CurriculumGoalTransform, actor: Callable,
             episodes: int, max_steps: int) -> tuple[dict[str, float], list[TensorDictBase]]:
    """Deterministic rollouts on the env's own goal (Algorithm 2, lines 15-21).

    Success: the ball came within 0.45 of the goal at some step (the env also terminates
    there, as ``continuing_task=False``).
    """
    with curriculum.disabled(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollouts = [env.rollout(max_steps, actor, break_when_any_done=True) for _ in range(episodes)]
    success = [bool(r["next", "is_success"].any()) for r in rollouts]
    distance = [float((r[-1]["next", "achieved_goal"] - r[-1]["next", "desired_goal"]).norm())
                for r in rollouts]
    return {"success_rate": float(np.mean(success)), "final_distance": float(np.mean(distance))}, rollouts


def record(metrics: dict[str, list[float]], prefix: str, values: dict[str, float]) -> None:
    """Appends one step's scalars under ``prefix/name``."""
    for name, value in values.items():
        metrics[f"{prefix}/{name}"].append(value)


def log_progress(evaluation: dict[str, float], metrics: dict[str, list[float]], refreshes: int,
                 proposer: DiffusionGoalProposer, seconds: float) -> None:
    """One line per evaluation: success, the latest losses, and where the curriculum is."""
    def last(key: str) -> float:
        return metrics[key][-1] if metrics.get(key) else float("nan")

    pool = proposer.pool
    centre = pool.mean(0).tolist() if len(pool) else [float("nan")] * proposer.goal_dim
    logger.info(
        "steps %5d | eval success %.2f, final distance %.2f | SAC q-loss %.3f, alpha %.3f | "
        "AIM W1 %.3f | diffusion L_d %.3f, Q %.2f | %d refreshes, %d pool goals around (%s) | %.0f s",
        evaluation["env_steps"], evaluation["success_rate"], evaluation["final_distance"],
        last("sac/loss_qvalue"), last("sac/alpha"), last("aim/wasserstein_estimate"),
        last("diffusion/diffusion_loss"), last("diffusion/q_value"), refreshes, len(pool),
        ", ".join(f"{c:.2f}" for c in centre), seconds,
    )


# ---------------------------------------------------------------------------- the loop
@dataclass
class RunResult:
    """What a run leaves behind, for the caller (and the test) to inspect; the envs are open."""

    frames: int
    seconds: float
    refreshes: int
    metrics: dict[str, list[float]]
    evaluations: list[dict[str, float]]
    last_eval_rollouts: list[TensorDictBase]
    proposer: DiffusionGoalProposer
    train_env: TransformedEnv
    eval_env: TransformedEnv
    eval_curriculum: CurriculumGoalTransform


def run(args: argparse.Namespace) -> RunResult:
    """Trains SAC on PointMaze with a DiCuRL curriculum in a flat loop; see the module doc."""
    torch.manual_seed(args.seed)
    start = time.perf_counter()

    # --- env and curriculum (collection side)
    train_env = make_env(args.max_episode_steps, args.seed)
    eval_env = make_env(args.max_episode_steps, args.seed + 1)
    proposer = make_proposer(args, train_env)
    add_curriculum(train_env, proposer)
    # Same transform on the eval env, switched off there: identical keys and specs, but the
    # policy sees the env's own goal.
    eval_curriculum = add_curriculum(eval_env, proposer)

    # --- SAC, AIM and diffusion losses; each owns its optimiser
    actor, qvalue = make_sac_networks(train_env, hidden_dim=args.hidden_dim, num_layers=args.num_layers)
    sac_loss, target_updater = make_sac_loss(actor, qvalue)
    sac_optim = torch.optim.Adam(sac_loss.parameters(), lr=args.lr)
    aim_loss = AIMLoss(AIMPotential(proposer.goal_dim))
    aim_optim = torch.optim.Adam(aim_loss.parameters(), lr=args.aim_lr)
    diffusion_loss = DiffusionGoalLoss(proposer.diffusion, sac_loss, aim_loss)
    diffusion_optim = torch.optim.Adam(diffusion_loss.parameters(), lr=args.diffusion_lr)

    # --- data: HER buffer with the AIM reward, recomputed at every sample
    replay_buffer = make_her_replay_buffer(AIMRewardTransform(aim_loss), capacity=args.buffer_capacity)
    trajectories = TrajectoryPool(args.pool_trajectories)  # recent episodes' states, for refresh()
    desired_goals: deque[torch.Tensor] = deque(maxlen=args.n_desired_goals)
    collector = Collector(
        train_env, actor, frames_per_batch=args.frames_per_batch, total_frames=args.total_steps,
        init_random_frames=args.init_random_steps,
        auto_register_policy_transforms=False,  # the MLP policy needs no InitTracker
    )

    metrics: dict[str, list[float]] = defaultdict(list)  # "sac/loss_qvalue" -> one per update
    evaluations: list[dict[str, float]] = []
    rollouts: list[TensorDictBase] = []
    frames, refreshes, refreshed_at_episode = 0, 0, 0
    next_aim, next_eval = args.aim_every_steps, args.eval_every_steps

    for batch in collector:
        frames += batch.numel()
        replay_buffer.extend(batch.reshape(-1))
        trajectories.extend(batch)
        desired_goals.extend(reset_goals(batch))

        # SAC (Algorithm 2, line 13)
        if frames >= args.init_random_steps and len(replay_buffer) >= args.batch_size:
            for _ in range(math.ceil(batch.numel() * args.updates_per_step)):
                record(metrics, "sac", optimise(sac_loss, sac_optim, replay_buffer.sample(args.batch_size)))
                target_updater.step()

        # AIM potential (line 14): relabelled samples, so it learns about reached goals
        if frames >= next_aim and len(replay_buffer) >= args.aim_batch_size:
            next_aim += args.aim_every_steps
            for _ in range(args.aim_iterations):
                record(metrics, "aim", optimise(aim_loss, aim_optim, replay_buffer.sample(args.aim_batch_size)))

        # Goal diffusion and curriculum refresh (lines 10-12), every few finished episodes
        due = trajectories.episodes_finished - refreshed_at_episode >= args.curriculum_every_episodes
        if due and len(replay_buffer) >= args.curriculum_batch_size:
            refreshed_at_episode = trajectories.episodes_finished
            for _ in range(args.curriculum_iterations):
                batch_d = sample_stored(replay_buffer, args.curriculum_batch_size)
                record(metrics, "diffusion", optimise(diffusion_loss, diffusion_optim, batch_d))
            proposer.refresh(trajectories.padded_states(), torch.stack(list(desired_goals)))
            refreshes += 1

        # Evaluation on the env's own goals (lines 15-21)
        if frames >= next_eval:
            next_eval += args.eval_every_steps
            scores, rollouts = evaluate(eval_env, eval_curriculum, actor, args.eval_episodes,
                                        args.max_episode_steps)
            evaluations.append({"env_steps": frames, **scores})
            log_progress(evaluations[-1], metrics, refreshes, proposer, time.perf_counter() - start)

    collector.shutdown(close_env=False)  # the envs go back to the caller in RunResult
    return RunResult(
        frames, time.perf_counter() - start, refreshes, dict(metrics), evaluations, rollouts,
        proposer, train_env, eval_env, eval_curriculum,
    )


def main(argv: Sequence[str] | None = None) -> RunResult:
    """Parses the command line, runs, and prints a one-line summary."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)  # small networks: one thread beats several fighting for cores
    args = parse_args(argv)
    result = run(args)
    final = result.evaluations[-1]["success_rate"] if result.evaluations else float("nan")
    logger.info("done: %d env steps in %.0f s, %d curriculum refreshes, final eval success %.2f",
                result.frames, result.seconds, result.refreshes, final)
    return result


if __name__ == "__main__":
    main()
