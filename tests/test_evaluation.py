"""Test episodes all at once: a batched evaluation is the same episodes run one after another."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict.nn import TensorDictModule

from torchrl_dicurl.envs import get_maze, gym_envs, gym_unwrapped, make_env, make_serial_env
from torchrl_dicurl.trainers import EnvRandomState, EvaluationHook, TrainConfig, build_run, rollout_episodes
from torchrl_dicurl.trainers.assemble import make_task
from torchrl_dicurl.trainers.run_dir import RunDirError

SEED = 3


def _pursuit(observation: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
    # full speed, turning toward the goal: it slides along walls and reaches the goal from some
    # starts only, each after its own number of steps
    to_goal = desired_goal - observation[..., :2]
    heading = torch.atan2(to_goal[..., 1], to_goal[..., 0])
    turn = torch.remainder(heading - observation[..., 2] + math.pi, 2 * math.pi) - math.pi
    return torch.stack([torch.ones_like(turn), turn], -1)


PURSUIT = TensorDictModule(_pursuit, in_keys=["observation", "desired_goal"], out_keys=["action"])


def _one_by_one(n_envs: int, episodes_each: list[int], max_steps: int) -> list:
    """The episodes of ``make_serial_env(..., n_envs, seed=SEED)``'s envs, each env alone."""
    seeds = np.random.SeedSequence(SEED).generate_state(n_envs)
    episodes = []
    for seed, count in zip(seeds, episodes_each):
        env = make_env("PointUMaze", seed=int(seed), random_start=True)
        episodes.append([env.rollout(max_steps, PURSUIT, break_when_any_done=True) for _ in range(count)])
    return episodes


def test_a_batched_rollout_gives_each_env_its_own_episode_cut_at_its_end():
    batched = make_serial_env("PointUMaze", 6, seed=SEED, random_start=True)
    episodes = rollout_episodes(batched, PURSUIT, 6, max_steps=100)
    alone = [runs[0] for runs in _one_by_one(6, [1] * 6, 100)]
    lengths = [len(ep) for ep in episodes]
    assert lengths == [len(ep) for ep in alone]
    assert min(lengths) < 50 and max(lengths) == 100  # episodes that end early and one that runs out
    for ep, one in zip(episodes, alone):
        torch.testing.assert_close(ep["next", "achieved_goal"], one["next", "achieved_goal"], atol=1e-4, rtol=0)
        assert ep["next", "is_success"].tolist() == one["next", "is_success"].tolist()


def test_more_episodes_than_envs_run_in_rounds():
    batched = make_serial_env("PointUMaze", 2, seed=SEED, random_start=True)
    episodes = rollout_episodes(batched, PURSUIT, 5, max_steps=60)
    first, second = _one_by_one(2, [3, 2], 60)
    expected = [first[0], second[0], first[1], second[1], first[2]]  # round by round, env by env
    assert [len(ep) for ep in episodes] == [len(ep) for ep in expected]
    for ep, one in zip(episodes, expected):
        torch.testing.assert_close(ep[-1]["next", "achieved_goal"], one[-1]["next", "achieved_goal"], atol=1e-4, rtol=0)


@pytest.mark.parametrize("success_at", ["any", "final"])
def test_the_batched_evaluation_scores_what_the_sequential_one_scores(success_at):
    kwargs = {"random_start": True}
    batched = make_serial_env("PointUMaze", 8, seed=SEED, **kwargs)
    seeds = np.random.SeedSequence(SEED).generate_state(8)
    scores = [EvaluationHook(make_env("PointUMaze", seed=int(s), **kwargs), PURSUIT, episodes=1, max_steps=100,
                             success_at=success_at).evaluate() for s in seeds]
    result = EvaluationHook(batched, PURSUIT, episodes=8, max_steps=100, success_at=success_at).evaluate()
    rates = [score["success_rate"] for score in scores]
    assert 0 < sum(rates) < 8
    assert result["success_rate"] == pytest.approx(sum(rates) / 8)
    assert result["mean_final_distance"] == pytest.approx(sum(s["mean_final_distance"] for s in scores) / 8, abs=1e-4)


def test_final_progress_is_how_far_along_the_maze_each_test_episode_ended():
    maze = get_maze("PointUMaze")
    hook = EvaluationHook(make_serial_env("PointUMaze", 6, seed=SEED, random_start=True), PURSUIT, episodes=6,
                          max_steps=100, progress=lambda goals: torch.as_tensor(maze.path_progress(goals.numpy())))
    result = hook.evaluate()
    ends = np.stack([runs[0][-1]["next", "achieved_goal"].numpy() for runs in _one_by_one(6, [1] * 6, 100)])
    assert result["mean_final_progress"] == pytest.approx(maze.path_progress(ends).mean(), abs=1e-4)
    assert 0.0 < result["mean_final_progress"] < 1.0  # some random starts get round the bend, some do not
    assert hook.fields[-1] == "mean_final_progress" and "mean_final_progress" not in EvaluationHook(
        make_env("PointUMaze"), PURSUIT).fields


def test_the_maze_recipe_reports_final_progress_and_fetch_does_not(tiny_config):
    run = build_run(tiny_config())
    assert run.evaluation.progress is not None
    ends = torch.tensor([[0.0, 0.0], [0.0, 8.0]])
    torch.testing.assert_close(run.evaluation.progress(ends), torch.tensor([0.0, 1.0], dtype=torch.float64))
    run.trainer.collector.shutdown()
    fetch = make_task(tiny_config(script="train_fetch"))
    assert fetch.progress is None
    fetch.close()


def test_rollout_episodes_refuses_a_two_dimensional_batch():
    class TwoD:
        batch_size = torch.Size([2, 3])

    with pytest.raises(ValueError, match=r"batch size \[\] or \[n\], got \[2, 3\]"):
        rollout_episodes(TwoD(), PURSUIT, 1, 10)


def test_serial_env_seeds_are_independent_and_the_gym_envs_are_reachable():
    envs = make_serial_env("PointUMaze", 3, seed=SEED, random_start=True)
    starts = envs.reset()["achieved_goal"]
    assert len({tuple(s.tolist()) for s in starts}) == 3
    assert [type(g).__name__ for g in gym_envs(envs)] == ["PointMazeEnv"] * 3
    with pytest.raises(TypeError, match="use gym_envs"):
        gym_unwrapped(envs)
    with pytest.raises(ValueError, match="num_envs must be positive"):
        make_serial_env("PointUMaze", 0)


def test_the_run_evaluates_in_a_serial_env_and_checkpoints_each_of_its_generators(tiny_config):
    assert TrainConfig().batched_eval is False  # what a run from before the setting did
    run = build_run(tiny_config("eval_episodes=3"))
    assert run.cfg.batched_eval and tuple(run.eval_env.batch_size) == (3,)
    rng = run.trainer._modules["env_rng"]
    assert sorted(rng.envs) == ["eval/0", "eval/1", "eval/2", "train"]
    saved = rng.state_dict()
    before = [g.np_random.uniform() for g in gym_envs(run.eval_env)]
    rng.load_state_dict(saved)
    assert [g.np_random.uniform() for g in gym_envs(run.eval_env)] == before
    assert len(set(before)) == 3
    one_by_one = build_run(tiny_config("batched_eval=false", "output_dir=" + str(Path(run.cfg.output_dir) / "seq")))
    assert not one_by_one.eval_env.batch_size and sorted(one_by_one.trainer._modules["env_rng"].envs) == ["eval", "train"]


def test_a_task_closes_both_envs_whether_or_not_its_serial_env_ever_ran(tiny_config):
    cfg = tiny_config("eval_episodes=2")
    never_ran, ran = make_task(cfg), make_task(cfg)
    ran.eval_env.reset()
    for task in (never_ran, ran):
        task.close()  # a SerialEnv that never started counts as closed: closing it again would raise
        assert task.env.is_closed and task.eval_env.is_closed
        task.close()


def test_a_checkpoint_without_an_envs_generator_is_refused_by_name():
    rng = EnvRandomState({"train": gym_unwrapped(make_env("PointUMaze", seed=0)),
                          "eval/0": gym_unwrapped(make_env("PointUMaze", seed=1))})
    with pytest.raises(KeyError, match=r"no generator for the envs \['eval/0'\].*batched_eval"):
        rng.load_state_dict({"train": rng.state_dict()["train"], "eval": {}})


def test_a_run_from_before_batched_evaluation_resumes_only_one_by_one(tiny_config):
    from torchrl_dicurl.trainers import train
    from torchrl_dicurl.trainers.runner import resume_if_possible

    train(tiny_config("total_steps=100", "batched_eval=false"))
    identity = Path(tiny_config().output_dir) / "run.json"
    stored = json.loads(identity.read_text())
    del stored["config"]["batched_eval"]  # a run.json written before the setting existed
    identity.write_text(json.dumps(stored))
    with pytest.raises(RunDirError, match="batched_eval: None there, True asked"):
        build_run(tiny_config("total_steps=200"))
    assert resume_if_possible(build_run(tiny_config("total_steps=200", "batched_eval=false")))
