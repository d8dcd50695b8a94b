"""ResidualGoalTransform: a reached goal is replaced by a nearby one and the episode goes on."""
from __future__ import annotations

import pytest
import torch
from torchrl.envs import SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_dicurl.transforms import CurriculumGoalTransform, ResidualGoalTransform

from test_curriculum_transform import FAR, FixedProposer, TinyGoalEnv, constant_policy


def make_residual_env(curriculum_goal=(0.0, 0.0), base=None, box=(-5.0, 5.0), **kwargs) -> TransformedEnv:
    base = TinyGoalEnv() if base is None else base
    env = base if isinstance(base, TransformedEnv) else TransformedEnv(base)
    env.append_transform(CurriculumGoalTransform(FixedProposer(curriculum_goal), distance_threshold=0.5,
                                                 terminate_on_success=False))
    env.append_transform(ResidualGoalTransform(*box, **kwargs))
    return env


def rollout(env, steps: int, action=(0.0, 0.0)):
    return env.rollout(steps, constant_policy(list(action)), break_when_any_done=False)


def test_specs_single_batched_and_on_the_maze():
    check_env_specs(make_residual_env())
    check_env_specs(make_residual_env(base=SerialEnv(2, TinyGoalEnv)))
    from torchrl_dicurl.envs import make_env

    maze = make_env("PointUMaze", seed=0, terminate_on_success=False)
    check_env_specs(make_residual_env(base=maze, box=(-2.0, 10.0)))


def test_reached_goal_is_replaced_nearby_and_the_episode_goes_on():
    env = make_residual_env(noise=1.0, every=100)
    td = rollout(env, 5)  # stays at the start, where the curriculum goal is
    assert not td["next", "done"].any()
    assert td["next", "residual_goal"].all()
    # the first transition is about the curriculum goal, the next ones about residual goals
    torch.testing.assert_close(td["desired_goal"][0], torch.zeros(2))
    residual = td["next", "desired_goal"]
    assert (residual - td["next", "achieved_goal"]).abs().max() <= 1.0
    assert not torch.allclose(residual[0], torch.zeros(2))
    # the root goal of each step is the goal handed out at the step before
    torch.testing.assert_close(td["desired_goal"][1:], td["next", "desired_goal"][:-1])


def test_unreached_residual_goal_is_redrawn_every_k_steps():
    far_centre = lambda next_td: torch.full_like(next_td["achieved_goal"], 4.0)  # noqa: E731
    env = make_residual_env(noise=0.5, every=3, centre_fn=far_centre)
    td = rollout(env, 8)
    assert td["next", "goal_age"].squeeze(-1).tolist() == [0, 1, 2, 0, 1, 2, 0, 1]
    goals = td["next", "desired_goal"]
    assert ((goals - 4.0).abs() <= 0.5).all()  # around the centre_fn's point
    torch.testing.assert_close(goals[0], goals[2])  # held between redraws
    assert not torch.allclose(goals[2], goals[3])  # redrawn when 3 steps old


def test_curriculum_goal_is_kept_until_reached():
    env = make_residual_env(curriculum_goal=FAR, noise=1.0, every=2)
    td = rollout(env, 6)  # never reaches FAR
    assert not td["next", "residual_goal"].any()
    assert (td["next", "goal_age"] == 0).all()
    torch.testing.assert_close(td["next", "desired_goal"], torch.tensor(FAR).expand(6, 2))


def test_reset_clears_residual_mode():
    env = make_residual_env(noise=1.0)
    td = rollout(env, 3)
    assert td["next", "residual_goal"][-1].item()
    td = env.reset()
    assert not td["residual_goal"].item() and td["goal_age"].item() == 0
    torch.testing.assert_close(td["desired_goal"], torch.zeros(2))


def test_new_goals_stay_inside_the_goal_box():
    env = make_residual_env(noise=50.0, every=1)
    goals = rollout(env, 20, action=(1.0, 1.0))["next", "desired_goal"]
    assert goals.min() >= -5.0 and goals.max() <= 5.0


def test_a_choose_fn_picks_the_goal_among_the_candidates():
    seen = []

    def rightmost(candidates):  # (*B, K, d) -> (*B, d)
        seen.append(candidates)
        return candidates.gather(-2, candidates[..., :1].argmax(-2, keepdim=True).expand_as(candidates[..., :1, :])).squeeze(-2)

    env = make_residual_env(noise=1.0, every=1, choose_fn=rightmost, candidates=7)
    td = rollout(env, 4)
    assert seen and all(c.shape[-2:] == (7, 2) for c in seen)
    assert all((c - td["next", "achieved_goal"][0]).abs().max() <= 1.0 for c in seen)  # around the agent
    goals = td["next", "desired_goal"]
    assert (goals[:, 0] > 0.5).all()  # the rightmost of 7 draws in [-1, 1]: above 0.5 with probability 1 - 0.75^7


@pytest.mark.parametrize("kwargs, match", [({"noise": -1.0}, "noise"), ({"every": 0}, "every"),
                                           ({"candidates": 0}, "candidates")])
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ResidualGoalTransform(-5.0, 5.0, **kwargs)


def test_her_buffer_samples_value_the_next_state_for_the_goal_pursued():
    from torchrl_dicurl.data import make_her_replay_buffer

    td = rollout(make_residual_env(noise=1.0, every=2), 20)
    assert not torch.equal(td["desired_goal"], td["next", "desired_goal"])  # goals change mid-episode
    td["next", "done"][-1] = True  # one episode
    rb = make_her_replay_buffer(lambda batch: batch["next", "reward"], capacity=100, her_ratio=0.5)
    rb.extend(td)
    batch = rb.sample(64)
    torch.testing.assert_close(batch["next", "desired_goal"], batch["desired_goal"])
