"""Does a Fetch policy reach and move the object? Deterministic test episodes from runs' checkpoints.

A success rate of 0 does not say whether the agent learned nothing or learned to reach the
object but not yet to push it where asked. This script loads each run's newest checkpoint
(:func:`torchrl_dicurl.viz.runs.load_run`, nothing in the run dir is written), plays
``--episodes`` deterministic episodes on the task's own goals and reports, per run: how often
the object moved by more than 1 cm and how often it was lifted by more than 2 cm (picked up,
which PickAndPlace's goals in the air need), the median over episodes of the closest the
gripper came to the object, how often it was in the air at the last step (more than the
success radius above the table: held, as a lifted goal needs), the median final object-goal
distance and the success rate. ``--grasp-start P`` starts a share ``P`` of the test episodes with
the object in the gripper (``env.grasp_start``, FetchPickAndPlace only): does the policy hold and
carry what it is handed?
Runs are named by the path given, so give the grid's ``<env>/<method>/seed<k>`` dirs
(``benchmarks/sample_efficiency.py run --envs FetchPush ...``). Runs written before the config
was nested (their ``summary.json`` holds a flat config) cannot be rebuilt and are refused.

    python benchmarks/fetch_contact.py outputs/fig16/FetchPush/ddpg_her/seed0 outputs/fig16/FetchPush/dicurl/seed0 --episodes 20
    python benchmarks/fetch_contact.py outputs/fig16/FetchPickAndPlace/dicurl/seed0 --grasp-start 1.0
"""
from __future__ import annotations

import argparse
import logging
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_dicurl.envs import gym_envs
from torchrl_dicurl.envs.registration import FETCH_HORIZON
from torchrl_dicurl.trainers import rollout_episodes
from torchrl_dicurl.viz.runs import NotARunDirError, load_run, load_summary

OBJECT_REL_POS = slice(6, 9)
"""The object's position relative to the gripper in gymnasium-robotics' 25-D Fetch observation."""

MOVED = 0.01
"""An object that moved by more than this (metres) was touched (HGG's pool filter)."""

LIFTED = 0.02
"""An object that rose by more than this (metres) above its start was picked up, not pushed."""


def episode_stats(rollout: TensorDictBase, distance_threshold: float, table_z: float | None = None) -> dict[str, float]:
    """What one Fetch episode did with the object.

    Args:
        rollout: one episode, as ``env.rollout`` gives it (``achieved_goal``, ``desired_goal``,
            ``observation`` and their ``"next"`` entries, time first).
        distance_threshold: success is the object within this of the goal at the last step.
        table_z: the table surface's z (the env's ``height_offset``), for ``held``.

    Returns:
        ``moved`` and ``lifted`` (1.0 when the object moved > 1 cm, rose > 2 cm above its
        start), ``held`` (1.0 when it is more than ``distance_threshold`` above the table
        after the last step; NaN without ``table_z``), ``closest`` (closest gripper-object
        distance), ``final_distance`` (final object-goal distance) and ``success``.
    """
    achieved = rollout["next", "achieved_goal"]
    start = rollout["achieved_goal"][0]
    distance = (achieved[-1] - rollout["desired_goal"][-1]).norm().item()
    held = float("nan") if table_z is None else float(achieved[-1, 2] - table_z > distance_threshold)
    return {"moved": float((achieved - start).norm(dim=-1).max() > MOVED),
            "lifted": float((achieved[:, 2] - start[2]).max() > LIFTED), "held": held,
            "closest": rollout["next", "observation"][:, OBJECT_REL_POS].norm(dim=-1).min().item(),
            "final_distance": distance, "success": float(distance < distance_threshold)}


@torch.no_grad()
def contact_stats(run: Any, episodes: int = 20, grasp_start: float = 0.0) -> dict[str, float]:
    """Plays ``episodes`` deterministic test episodes of a loaded Fetch run.

    Args:
        run: a Fetch :class:`~torchrl_dicurl.trainers.Run` (e.g. from ``load_run``); a
            success is the object within its eval env's ``distance_threshold`` of the goal
            at the last step.
        episodes: number of test episodes.
        grasp_start: the share of them that start with the object in the gripper
            (:class:`~torchrl_dicurl.envs.fetch.FetchPickAndPlaceHardEnv`'s ``grasp_start``,
            set on the eval envs for these episodes only).

    Returns:
        ``moved`` (fraction of episodes whose object moved > 1 cm), ``lifted`` (fraction
        whose object rose > 2 cm above its start), ``held`` (fraction with the object more
        than ``distance_threshold`` above the table at the end), ``closest`` (median
        closest gripper-object distance), ``final_distance`` (median final object-goal
        distance) and ``success_rate``.

    Raises:
        ValueError: ``grasp_start > 0`` on a task without grasped starts (FetchPush).
    """
    envs = gym_envs(run.eval_env)
    if grasp_start > 0 and not all(hasattr(env, "grasp_start") for env in envs):
        raise ValueError(f"grasp_start={grasp_start} needs FetchPickAndPlace: {run.cfg.env.name} has no grasped starts")
    threshold, table_z = float(envs[0].distance_threshold), float(envs[0].height_offset)
    before = [getattr(env, "grasp_start", 0.0) for env in envs]
    if grasp_start > 0:
        for env in envs:
            env.grasp_start = grasp_start
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            stats = [episode_stats(episode, threshold, table_z)
                     for episode in rollout_episodes(run.eval_env, run.evaluation.policy, episodes, FETCH_HORIZON)]
    finally:
        if grasp_start > 0:
            for env, share in zip(envs, before):
                env.grasp_start = share
    column = {key: [episode[key] for episode in stats] for key in stats[0]}
    return {"moved": statistics.fmean(column["moved"]), "lifted": statistics.fmean(column["lifted"]),
            "held": statistics.fmean(column["held"]),
            "closest": statistics.median(column["closest"]),
            "final_distance": statistics.median(column["final_distance"]),
            "success_rate": statistics.fmean(column["success"])}


def report(run_dirs: Sequence[str | Path], episodes: int, grasp_start: float = 0.0) -> str:
    """A Markdown table of :func:`contact_stats` for each run dir's newest checkpoint."""
    lines = ["| run | env steps | object moved (> 1 cm) | object lifted (> 2 cm) | object up at the end "
             "| closest gripper-object (median, m) | final object-goal (median, m) | success |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for run_dir in run_dirs:
        with load_run(run_dir) as run:
            stats = contact_stats(run, episodes, grasp_start)
            steps = run.trainer.collected_frames
        lines.append(f"| {Path(run_dir).as_posix()} | {steps:,} | {stats['moved']:.2f} | {stats['lifted']:.2f} "
                     f"| {stats['held']:.2f} | {stats['closest']:.3f} | {stats['final_distance']:.3f} "
                     f"| {stats['success_rate']:.2f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Prints the table for the run dirs given on the command line."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dirs", nargs="+", type=Path, help="Fetch run dirs (summary.json and a checkpoint)")
    parser.add_argument("--episodes", type=int, default=20, help="test episodes per run (default: %(default)s)")
    parser.add_argument("--grasp-start", type=float, default=0.0,
                        help="share of the test episodes started with the object in the gripper (PickAndPlace)")
    args = parser.parse_args(argv)
    if not 0.0 <= args.grasp_start <= 1.0:
        parser.error(f"--grasp-start must be in [0, 1], got {args.grasp_start}")
    torch.set_num_threads(1)
    try:
        if args.grasp_start > 0 and any(load_summary(d)["env"] != "FetchPickAndPlace" for d in args.run_dirs):
            parser.error("--grasp-start needs FetchPickAndPlace runs: only its env starts with the object held")
        print(report(args.run_dirs, args.episodes, args.grasp_start))
    except NotARunDirError as error:  # not a run, no checkpoint, or a flat config of an older version
        parser.error(str(error))
    return 0


if __name__ == "__main__":
    sys.exit(main())
