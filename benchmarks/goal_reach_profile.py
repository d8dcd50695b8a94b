"""How far along a maze a trained policy reaches: test success by the goal's place on the path.

A run's evaluation asks only for the task's own goal, so while its success is 0 it says nothing
about the goals short of it. This loads one checkpoint of a maze run and runs the same
deterministic test episodes (from the task's start, the maze horizon, success when the goal is
reached at any step) on goals drawn uniformly over the free space and grouped by
:meth:`~torchrl_dicurl.envs.layouts.MazeSpec.path_progress` (0 at the start, 1 at the task's
goal), and on the task's goal itself. Beside a run's curriculum (``curriculum_progress.csv``:
how far along its training goals lie) it shows whether the policy reaches the goals it trained
on, and where between those and the task's goal its reach ends.

    python benchmarks/goal_reach_profile.py RUN_DIR --checkpoint RUN_DIR/checkpoints/checkpoint-000000160000 \\
        --episodes 10 --out profile.json

The run is read, never written (:func:`~torchrl_dicurl.viz.runs.load_run`: rebuilt in a scratch
folder), so it may still be going.
"""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dicurl.envs import MAZES, gym_unwrapped, make_env
from torchrl_dicurl.trainers import TrainConfig
from torchrl_dicurl.viz.runs import load_run, load_summary

logger = logging.getLogger("goal_reach_profile")


def goals_by_progress(maze_env: Any, bins: int, per_bin: int) -> list[tuple[float, float, np.ndarray]]:
    """``per_bin`` free-space goals in each of ``bins`` equal bands of path progress over [0, 1]."""
    points = maze_env.sample_feasible_points(200 * bins * per_bin)
    progress = maze_env.maze.path_progress(points)
    edges = np.linspace(0.0, 1.0, bins + 1)
    found = []
    for low, high in zip(edges[:-1], edges[1:]):
        band = points[(progress >= low) & (progress < high)]
        if len(band) < per_bin:
            raise RuntimeError(f"only {len(band)} free points with progress in [{low:.2f}, {high:.2f})")
        found.append((float(low), float(high), band[:per_bin]))
    return found


@torch.no_grad()
def reach(actor: TensorDictModuleBase, cfg: TrainConfig, goals: np.ndarray, seed: int) -> dict[str, float]:
    """Success rate and mean final path progress of one test episode per goal, from the task's start."""
    env = make_env(cfg.env.name, seed=seed, **cfg.env.make_kwargs())
    maze_env, horizon = gym_unwrapped(env), env.base_env._env.spec.max_episode_steps  # the TimeLimit's
    successes, finals = [], []
    try:
        for goal in goals:
            # the task's start and start noise, this episode's goal (the env's reset option)
            start = env.reset(options={"goal": goal})
            with set_exploration_type(ExplorationType.DETERMINISTIC):
                episode = env.rollout(horizon, actor, auto_reset=False, tensordict=start, break_when_any_done=True)
            successes.append(bool(episode["next", "is_success"].any()))
            finals.append(episode[-1]["next", "achieved_goal"].numpy())
    finally:
        env.close()
    final_progress = maze_env.maze.path_progress(np.stack(finals))
    return {"success_rate": float(np.mean(successes)), "mean_final_progress": float(np.nanmean(final_progress)),
            "episodes": len(goals)}


def profile(run_dir: Path, checkpoint: Path | None = None, *, bins: int = 10, episodes: int = 10,
            seed: int = 20_000) -> dict[str, Any]:
    """Test success on ``episodes`` goals in each progress band, and on the task's goal.

    Args:
        run_dir: a maze run's output dir (finished or still going).
        checkpoint: one of its checkpoint folders; defaults to its newest.
        bins: progress bands over [0, 1].
        episodes: goals, one episode each, per band and for the task's goal.
        seed: seeds the probe's goals and its test envs.

    Raises:
        ValueError: the run is not on a maze (Fetch has no path to measure progress along).
    """
    env_name = load_summary(run_dir)["env"]
    if env_name not in MAZES:
        raise ValueError(f"the goal-reach profile measures progress along a maze's path; {run_dir} "
                         f"is a run on {env_name}")
    with load_run(run_dir, checkpoint=checkpoint) as run:
        actor, cfg, steps = run.evaluation.policy, run.cfg, run.trainer.collected_frames
        goal_env = make_env(cfg.env.name, seed=seed, **cfg.env.make_kwargs())  # draws the probe's goals
        probe = gym_unwrapped(goal_env)
        rows = []
        for low, high, goals in goals_by_progress(probe, bins, episodes):
            rows.append({"progress_low": low, "progress_high": high, **reach(actor, cfg, goals, seed)})
            logger.info("progress %.1f-%.1f: success %.2f", low, high, rows[-1]["success_rate"])
        task = reach(actor, cfg, probe.sample_desired_goals(episodes), seed)
        goal_env.close()
    logger.info("the task's goal: success %.2f", task["success_rate"])
    return {"env_steps": steps, "env": cfg.env.name, "method": cfg.method, "seed": cfg.seed,
            "probe_seed": seed, "bands": rows, "task_goal": task}


def markdown(result: dict[str, Any]) -> str:
    """The profile as a table: one row per progress band, then the task's goal."""
    lines = ["| goals' path progress | episodes | success | mean final progress |", "|---|---:|---:|---:|"]
    for row in result["bands"]:
        lines.append(f"| {row['progress_low']:.1f}-{row['progress_high']:.1f} | {row['episodes']} | "
                     f"{row['success_rate']:.1f} | {row['mean_final_progress']:.2f} |")
    task = result["task_goal"]
    lines.append(f"| the task's goal | {task['episodes']} | {task['success_rate']:.1f} | "
                 f"{task['mean_final_progress']:.2f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dir", type=Path, help="a maze run's output dir")
    parser.add_argument("--checkpoint", type=Path, help="one of its checkpoint folders (default: the newest)")
    parser.add_argument("--bins", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=10, help="goals (one episode each) per band")
    parser.add_argument("--seed", type=int, default=20_000, help="seeds the probe's goals and episodes")
    parser.add_argument("--out", type=Path, help="write the profile here as JSON (and a .md table beside it)")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    result = profile(args.run_dir, args.checkpoint, bins=args.bins, episodes=args.episodes, seed=args.seed)
    table = markdown(result)
    logger.info("\n%s", table)
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        args.out.with_suffix(".md").write_text(table + "\n")


if __name__ == "__main__":
    main()
