"""``benchmarks/goal_reach_profile.py``: a checkpoint's test success by the goal's place along the maze."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # benchmarks/ holds scripts, not a package

import goal_reach_profile as grp  # noqa: E402
from torchrl_dicurl.envs import gym_unwrapped, make_env  # noqa: E402
from torchrl_dicurl.trainers import compose_config, train  # noqa: E402
from torchrl_dicurl.viz.runs import NotARunDirError  # noqa: E402


def _standing_still() -> TensorDictModule:
    return TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 2), in_keys=["observation"], out_keys=["action"])


def test_goals_lie_in_their_progress_bands_and_in_free_space():
    maze_env = gym_unwrapped(make_env("PointSpiralMaze", seed=0))
    bands = grp.goals_by_progress(maze_env, bins=5, per_bin=4)
    edges = [edge for low, high, _ in bands for edge in (low, high)]
    assert edges == pytest.approx([0.0, 0.2, 0.2, 0.4, 0.4, 0.6, 0.6, 0.8, 0.8, 1.0])
    for low, high, goals in bands:
        assert goals.shape == (4, 2) and maze_env.is_feasible(goals).all()
        progress = maze_env.maze.path_progress(goals)
        assert ((progress >= low) & (progress < high)).all()


def test_reach_scores_each_goal_from_the_tasks_start():
    cfg = compose_config("train_dicurl", ["env=PointUMaze"])
    maze = gym_unwrapped(make_env("PointUMaze")).maze
    at_start = grp.reach(_standing_still(), cfg, np.array([maze.start]), seed=0)
    far = grp.reach(_standing_still(), cfg, np.array([maze.goal, maze.goal]), seed=0)
    assert at_start == {"success_rate": 1.0, "mean_final_progress": at_start["mean_final_progress"], "episodes": 1}
    assert far["success_rate"] == 0.0 and far["episodes"] == 2
    assert abs(far["mean_final_progress"]) < 0.05  # standing still ends where it started


def test_profile_reads_the_chosen_checkpoint_and_leaves_the_run_alone(tiny_config):
    cfg = tiny_config("method=sac", "total_steps=200")
    train(cfg)
    run_dir = Path(cfg.output_dir)
    before = {path: path.stat().st_mtime_ns for path in run_dir.rglob("*")}
    first, newest = sorted((run_dir / "checkpoints").iterdir())
    result = grp.profile(run_dir, first, bins=2, episodes=1)
    assert result["env_steps"] == int(first.name.split("-")[-1])  # not the newest
    assert grp.profile(run_dir, bins=2, episodes=1)["env_steps"] == int(newest.name.split("-")[-1]) == 200
    assert {path: path.stat().st_mtime_ns for path in run_dir.rglob("*")} == before
    with pytest.raises(NotARunDirError, match="is not a folder"):
        grp.profile(run_dir, run_dir / "checkpoints" / "checkpoint-000000999999")
    assert [band["episodes"] for band in result["bands"]] == [1, 1] and result["task_goal"]["episodes"] == 1
    table = grp.markdown(result)
    assert table.count("\n") == 4 and "| the task's goal | 1 |" in table


def test_profile_refuses_a_run_without_a_maze(tmp_path):
    (tmp_path / "run.json").write_text(json.dumps({"config": {"env": {"name": "FetchPush"}, "method": "hgg",
                                                              "seed": 0}}))
    (tmp_path / "metrics.csv").write_text("env_steps,success_rate\n")
    with pytest.raises(ValueError, match="progress along a maze's path.*FetchPush"):
        grp.profile(tmp_path)
