"""The plain-loop example (examples/sac_curriculum_loop.py) on gymnasium-robotics' PointMaze.

One tiny run (a few hundred env steps, tiny networks) is shared by the tests: it must finish
with finite losses, refresh the curriculum, condition the training env on curriculum goals
and evaluate on the env's own goals.
"""
from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sac_curriculum_loop.py"

TINY_ARGS = [
    "--total-steps", "400", "--frames-per-batch", "50", "--init-random-steps", "100",
    "--max-episode-steps", "40", "--hidden-dim", "16", "--batch-size", "32",
    "--updates-per-step", "0.2", "--aim-every-steps", "100", "--aim-iterations", "2",
    "--aim-batch-size", "32", "--denoiser-hidden-dim", "16", "--curriculum-every-episodes", "2",
    "--curriculum-iterations", "2", "--curriculum-batch-size", "64", "--pool-trajectories", "10",
    "--n-desired-goals", "10", "--eval-every-steps", "200", "--eval-episodes", "2",
    "--buffer-capacity", "1000",
]


def _load_example() -> ModuleType:
    """Imports the script as a module (examples/ is not a package)."""
    spec = importlib.util.spec_from_file_location("sac_curriculum_loop", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up by name
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def example() -> ModuleType:
    return _load_example()


@pytest.fixture(scope="module")
def result(example):
    torch.manual_seed(0)
    return example.main(TINY_ARGS)


def test_defaults_are_a_short_demo(example):
    args = example.parse_args([])
    assert args.total_steps == 3000 and args.hidden_dim <= 64


def test_run_finishes_with_finite_losses(result):
    assert result.frames >= 400
    for key in ("sac/loss_qvalue", "sac/loss_actor", "aim/loss_aim", "diffusion/loss_diffusion"):
        assert result.metrics[key], f"no {key} recorded"
    for key, values in result.metrics.items():
        assert all(math.isfinite(v) for v in values), f"{key} is not finite"
    assert [e["env_steps"] for e in result.evaluations] == [200, 400]
    assert all(0.0 <= e["success_rate"] <= 1.0 for e in result.evaluations)


def test_curriculum_was_refreshed_and_drives_training_goals(result, example):
    assert result.refreshes >= 1
    assert int(result.proposer.pool_size) > 0
    low, high = example.free_space_bounds(result.train_env)
    assert torch.allclose(low, torch.tensor([-1.5, -1.5])) and torch.allclose(high, torch.tensor([1.5, 1.5]))
    for _ in range(3):  # a curriculum goal (pool goal + noise), not the env's own goal
        td = result.train_env.reset()
        assert not torch.allclose(td["desired_goal"], td["task_goal"])
        assert ((td["desired_goal"] >= low) & (td["desired_goal"] <= high)).all()


def test_evaluation_uses_the_envs_own_goal(result):
    assert result.eval_curriculum.enabled  # disabled() only during evaluation
    assert result.last_eval_rollouts
    for rollout in result.last_eval_rollouts:
        assert torch.equal(rollout["desired_goal"], rollout["task_goal"])
        assert torch.equal(rollout["next", "desired_goal"], rollout["next", "task_goal"])
    # the last rollout's goal is the one the gymnasium env holds now
    env_goal = torch.as_tensor(result.eval_env.base_env._env.unwrapped.goal, dtype=torch.float32)
    assert torch.allclose(result.last_eval_rollouts[-1]["desired_goal"][-1], env_goal)
