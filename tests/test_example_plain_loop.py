"""The plain-loop example (examples/sac_curriculum_loop.py) on gymnasium-robotics' PointMaze.

One tiny run (a few hundred env steps, tiny networks) is shared by the tests: it must finish
with finite losses, refresh the curriculum, condition the training env on curriculum goals
and evaluate on the env's own goals. The curriculum takes at most ten marked lines.
"""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch

from torchrl_dicurl import CurriculumGoalTransform

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "sac_curriculum_loop.py"

TINY_CURRICULUM = {
    "refresh_every": 2, "diffusion_iterations": 2, "diffusion_batch_size": 64, "denoiser_hidden_dim": 16,
    "pool_trajectories": 10, "n_desired_goals": 10, "aim_every_steps": 100, "aim_iterations": 2,
    "aim_batch_size": 32,
}
TINY_ARGS = [
    "--total-steps", "400", "--frames-per-batch", "50", "--init-random-steps", "100",
    "--max-episode-steps", "40", "--hidden-dim", "16", "--batch-size", "32",
    "--updates-per-step", "0.2", "--eval-every-steps", "200", "--eval-episodes", "2",
    "--buffer-capacity", "1000", "--curriculum", json.dumps(TINY_CURRICULUM),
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
    assert args.total_steps == 3000 and args.hidden_dim <= 64 and args.curriculum == {}


def test_curriculum_takes_at_most_ten_marked_lines():
    source = EXAMPLE.read_text().splitlines()
    marked = [line for line in source if "# + curriculum" in line and not line.lstrip().startswith(("#", "``"))]
    assert 0 < len(marked) <= 10
    # every line that names the curriculum is marked (the module docstring aside)
    code = [line.replace("sac_curriculum_loop", "the example")  # its logger's name
            for line in source[next(i for i, line in enumerate(source) if line.startswith("from __future__")):]]
    unmarked = [line for line in code if ("curriculum" in line.lower() or "dicurl" in line.lower())
                and "# + curriculum" not in line and not line.lstrip().startswith(("#", '"""'))]
    assert unmarked == []
    # public names only: no trainer internals
    assert not [line for line in source if "torchrl_dicurl." in line and "import" in line]


def test_run_finishes_with_finite_losses(result):
    assert result.frames >= 400
    for key in ("sac/loss_qvalue", "sac/loss_actor", "aim/loss_aim", "curriculum/loss_diffusion"):
        assert result.metrics[key], f"no {key} recorded"
    for key, values in result.metrics.items():
        assert all(math.isfinite(v) for v in values), f"{key} is not finite"
    assert [e["env_steps"] for e in result.evaluations] == [200, 400]
    assert all(0.0 <= e["success_rate"] <= 1.0 for e in result.evaluations)


def curriculum_of(env) -> CurriculumGoalTransform:
    (transform,) = [t for t in env.transform if isinstance(t, CurriculumGoalTransform)]
    return transform


def test_curriculum_was_refreshed_and_drives_training_goals(result):
    curriculum = curriculum_of(result.train_env)
    assert curriculum.distance_threshold == 0.45  # PointMaze hard-codes it: the example gives it
    proposer = curriculum.proposer
    assert int(proposer.pool_size) > 0  # refreshed: the pool is the diffusion model's goals
    low, high = torch.full((2,), -1.5), torch.full((2,), 1.5)
    assert torch.equal(proposer.goal_low, low) and torch.equal(proposer.goal_high, high)
    for _ in range(3):  # a curriculum goal (pool goal + noise), not the env's own goal
        td = result.train_env.reset()
        assert not torch.allclose(td["desired_goal"], td["task_goal"])
        assert ((td["desired_goal"] >= low) & (td["desired_goal"] <= high)).all()
        assert 0 <= int(td["curriculum_goal_id"]) < int(proposer.pool_size)


def test_evaluation_uses_the_envs_own_goal(result):
    assert not any(isinstance(t, CurriculumGoalTransform) for t in result.eval_env.transform)
    assert result.last_eval_rollouts
    for rollout in result.last_eval_rollouts:  # one goal per episode, the env's
        assert (rollout["desired_goal"] == rollout["desired_goal"][0]).all()
        assert torch.equal(rollout["next", "desired_goal"], rollout["desired_goal"])
    # the last rollout's goal is the one the gymnasium env holds now
    env_goal = torch.as_tensor(result.eval_env.base_env._env.unwrapped.goal, dtype=torch.float32)
    assert torch.allclose(result.last_eval_rollouts[-1]["desired_goal"][-1], env_goal)
