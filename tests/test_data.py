"""The data layer: the trajectory pool and episode feedback, stitched from collector batches.

Batches are laid out as a collector gives them: ``[T]`` for one env, ``[n_envs, T]`` for a
batched env, time last.
"""
from __future__ import annotations

import io
import re

import pytest
import torch
from tensordict import TensorDict

from torchrl_dicurl.curriculum import NO_GOAL_ID, HGGGoalProposer
from torchrl_dicurl.data import EpisodeFeedbackTracker, TrajectoryPool


def flags(values, *, trailing: bool = True) -> torch.Tensor:
    """Bool flags shaped like a collector's ``done`` (``(..., 1)``) or ``is_success`` (``(...)``)."""
    tensor = torch.tensor(values, dtype=torch.bool)
    return tensor.unsqueeze(-1) if trailing else tensor


# ---------------------------------------------------------------- TrajectoryPool


def test_trajectory_pool_stitches_episodes_across_batches():
    pool = TrajectoryPool(capacity=3)
    states = torch.arange(10.0).unsqueeze(-1)
    done = torch.zeros(10, 1, dtype=torch.bool)
    done[[2, 8]] = True
    for part in (slice(0, 5), slice(5, 10)):
        pool.extend(TensorDict({"observation": states[part], "next": {"done": done[part]}}, [5]))
    assert [ep["observation"].squeeze(-1).tolist() for ep in pool.episodes] == [[0, 1, 2], [3, 4, 5, 6, 7, 8]]
    assert pool.episodes_finished == 2
    assert pool.padded_states().shape == (2, 6, 1)
    assert pool.padded_states()[0].squeeze(-1).tolist() == [0, 1, 2, 2, 2, 2]  # padded with its last state
    restored = TrajectoryPool(capacity=3)
    restored.load_state_dict(pool.state_dict())  # mid-episode: step 9 is still open
    restored.extend(TensorDict({"observation": torch.tensor([[10.0]]), "next": {"done": torch.tensor([[True]])}}, [1]))
    assert restored.episodes[-1]["observation"].squeeze(-1).tolist() == [9, 10]


def test_trajectory_pool_keeps_the_last_capacity_episodes_of_each_env():
    # two envs, [n_envs, T]: env 0 ends at steps 1 and 3, env 1 at step 2
    states = torch.arange(8.0).reshape(2, 4, 1)
    done = flags([[False, True, False, True], [False, False, True, False]])
    pool = TrajectoryPool(capacity=2)
    pool.extend(TensorDict({"observation": states, "next": {"done": done}}, [2, 4]))
    assert pool.episodes_finished == 3
    # the oldest finished episode (env 0's first) left the pool; env 1's step 7 is still open
    assert [ep["observation"].squeeze(-1).tolist() for ep in pool.episodes] == [[2, 3], [4, 5, 6]]
    next_step = torch.tensor([[[10.0]], [[20.0]]])
    pool.extend(TensorDict({"observation": next_step, "next": {"done": flags([[False], [True]])}}, [2, 1]))
    assert pool.episodes[-1]["observation"].squeeze(-1).tolist() == [7, 20]  # env 1 stitched, env 0 untouched


def test_trajectory_pool_keeps_extra_keys_aligned_with_the_states():
    def batch(start: int, done):
        steps = torch.arange(start, start + len(done), dtype=torch.float32)
        return TensorDict({"observation": steps[:, None].expand(-1, 3), "achieved_goal": -steps[:, None].expand(-1, 2),
                           "next": {"done": flags(done)}}, [len(done)])

    pool = TrajectoryPool(capacity=5, extra_keys=("achieved_goal", "observation"))
    assert pool.keys == ("observation", "achieved_goal")  # the state key is not kept twice
    pool.extend(batch(0, [False, True, False]))
    restored = TrajectoryPool(capacity=5, extra_keys=("achieved_goal",))
    restored.load_state_dict(pool.state_dict())  # the open episode keeps both keys
    for p in (pool, restored):
        p.extend(batch(3, [False, True]))
        assert set(p.episodes[-1]) == {"observation", "achieved_goal"}
        achieved, observations = p.padded_states("achieved_goal"), p.padded_states()
        assert achieved.shape == (2, 3, 2) and observations.shape == (2, 3, 3)
        # the same steps, the same padding (episode 1 ended after 2 steps)
        assert achieved[..., 0].tolist() == [[-0.0, -1.0, -1.0], [-2.0, -3.0, -4.0]]
        torch.testing.assert_close(achieved[..., 0], -observations[..., 0])
        torch.testing.assert_close(p.final_states(key="achieved_goal"), torch.tensor([[-1.0, -1.0], [-4.0, -4.0]]))
        torch.testing.assert_close(p.final_states(last=1), torch.tensor([[4.0, 4.0, 4.0]]))
    with pytest.raises(KeyError, match=r"not 'desired_goal'; pass it in extra_keys"):
        pool.padded_states("desired_goal")
    with pytest.raises(KeyError, match=r"TrajectoryPool needs 'achieved_goal'"):
        TrajectoryPool(extra_keys=("achieved_goal",)).extend(
            TensorDict({"observation": torch.zeros(2, 3), "next": {"done": flags([False, True])}}, [2]))
    with pytest.raises(RuntimeError, match="empty"):
        TrajectoryPool(extra_keys=("achieved_goal",)).padded_states("achieved_goal")


def test_trajectory_pool_keeps_only_episodes_whose_object_moved():
    def batch(achieved, next_achieved, done):  # one goal coordinate per step
        ag, next_ag = torch.tensor(achieved).unsqueeze(-1), torch.tensor(next_achieved).unsqueeze(-1)
        return TensorDict({"observation": ag.clone(), "achieved_goal": ag,
                           "next": {"achieved_goal": next_ag, "done": flags(done)}}, [len(done)])

    pool = TrajectoryPool(capacity=5, min_displacement=0.01)
    # episode 1: 0.0 -> 0.005 (untouched); episode 2: 1.0 -> 1.05, split across two batches
    pool.extend(batch([0.0, 0.002, 1.0], [0.002, 0.005, 1.02], [False, True, False]))
    restored = TrajectoryPool(capacity=5, min_displacement=0.01)
    restored.load_state_dict(pool.state_dict())
    for p in (pool, restored):
        p.extend(batch([1.02, 1.05], [1.05, 1.05], [True, False]))
        assert p.episodes_finished == 2  # both count for the curriculum period
        assert [ep["observation"].squeeze(-1).tolist() for ep in p.episodes] == [pytest.approx([1.0, 1.02])]
    with pytest.raises(KeyError, match="achieved_goal"):
        TrajectoryPool(min_displacement=0.01).extend(
            TensorDict({"observation": torch.zeros(2, 1), "next": {"done": torch.zeros(2, 1, dtype=torch.bool)}}, [2]))
    with pytest.raises(ValueError, match="min_displacement"):
        TrajectoryPool(min_displacement=-1.0)


def test_pool_min_state_std_keeps_only_episodes_that_vary():
    def batch(path, done):  # (x, y) achieved goals, one row per step
        ag = torch.tensor(path)
        return TensorDict({"observation": ag.clone(), "achieved_goal": ag,
                           "next": {"achieved_goal": ag.clone(), "done": flags(done)}}, [len(done)])

    pool = TrajectoryPool(capacity=5, min_state_std=3.0)
    # episode 1 stays near its start (std about 0.6); episode 2 sweeps x from 0 to 10 (std 5),
    # split across two batches; episode 3 is one step (no spread)
    pool.extend(batch([[0.0, 0.0], [1.0, 0.5], [0.0, 1.0], [0.0, 0.0], [5.0, 0.0]],
                      [False, False, True, False, False]))
    restored = TrajectoryPool(capacity=5, min_state_std=3.0)
    restored.load_state_dict(pool.state_dict())
    for p in (pool, restored):
        p.extend(batch([[10.0, 0.0], [3.0, 3.0]], [True, True]))
        assert p.episodes_finished == 3
        assert [ep["achieved_goal"][:, 0].tolist() for ep in p.episodes] == [[0.0, 5.0, 10.0]]
    for threshold, kept in ((4.9, 1), (5.1, 0)):  # the sweep's std is 5.0
        strict = TrajectoryPool(capacity=5, min_state_std=threshold)
        strict.extend(batch([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]], [False, False, True]))
        assert len(strict) == kept
    with pytest.raises(ValueError, match="min_state_std"):
        TrajectoryPool(min_state_std=-1.0)


def test_trajectory_pool_repeats_a_small_pool_up_to_capacity_for_the_matching():
    pool = TrajectoryPool(capacity=5, state_key="achieved_goal", repeat_to_capacity=True)
    goals = torch.tensor([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0], [2.0, 0.0]])  # two episodes: up, then right
    done = flags([False, True, False, True])
    pool.extend(TensorDict({"achieved_goal": goals, "next": {"done": done}}, [4]))
    states = pool.padded_states()
    assert states.shape == (5, 2, 2) and len(pool) == 2  # repeated for the matching, not stored twice
    torch.testing.assert_close(states, goals.reshape(2, 2, 2)[[0, 1, 0, 1, 0]])
    # four tasks, all best served by the "right" episode: HGG's padded pool matches all four
    proposer = HGGGoalProposer(2, goal_low=[-3.0, -3.0], goal_high=[3.0, 3.0], max_distance=3.0)
    desired = torch.tensor([[2.0, 0.0], [1.5, 0.0], [1.0, 0.0], [0.5, 0.0]])
    selection = proposer.select(states, torch.zeros(5, 2), desired, torch.zeros(4, 2))
    assert len(proposer.pool) == 4 and sorted(selection.desired_index.tolist()) == [0, 1, 2, 3]


# ---------------------------------------------------------------- EpisodeFeedbackTracker


def env_batch(done, success, *, goal=None, goal_id=None, task_goal=None, start: float = 0.0) -> TensorDict:
    """A collected batch, ``[T]`` or ``[n_envs, T]``: step t observes ``start + t``.

    ``achieved_goal`` is ``(t, t)`` and ``next achieved_goal`` ``(t + 1, t + 1)`` (global step t).
    """
    done_t, success_t = flags(done), flags(success, trailing=False)
    shape = success_t.shape
    steps = start + torch.arange(shape[-1], dtype=torch.float32).expand(shape)
    data = {
        "observation": steps[..., None].expand(*shape, 3).clone(),
        "achieved_goal": steps[..., None].expand(*shape, 2).clone(),
        "desired_goal": torch.full((*shape, 2), 9.0) if goal is None else goal,
        "next": {"achieved_goal": (steps + 1)[..., None].expand(*shape, 2).clone(), "done": done_t,
                 "is_success": success_t},
    }
    if goal_id is not None:
        data["curriculum_goal_id"] = goal_id
    if task_goal is not None:
        data["task_goal"] = task_goal
    return TensorDict(data, list(shape))


def test_feedback_stitches_an_episode_across_batches():
    tracker = EpisodeFeedbackTracker(gamma=0.9)
    first = tracker.extend(env_batch([False, False, False], [False, False, False]))
    assert len(first) == 0 and first.goals.shape == (0, 2) and first.initial_observations.shape == (0, 3)
    fb = tracker.extend(env_batch([False, True, False], [False, False, False], start=3.0))
    assert len(fb) == 1  # the episode of steps 0-4; step 5 opens the next one
    assert fb.lengths.tolist() == [5] and fb.env_ids.tolist() == [0]
    torch.testing.assert_close(fb.initial_observations, torch.zeros(1, 3))  # from the first batch
    torch.testing.assert_close(fb.initial_achieved, torch.zeros(1, 2))
    torch.testing.assert_close(fb.final_achieved, torch.full((1, 2), 5.0))  # next achieved goal of step 4
    fb = tracker.extend(env_batch([True], [True], start=6.0))
    assert fb.lengths.tolist() == [2]
    torch.testing.assert_close(fb.initial_observations, torch.full((1, 3), 5.0))


def test_feedback_keeps_every_steps_observation_across_batches_padded_with_zeros():
    tracker = EpisodeFeedbackTracker(keep_observations=True)
    assert tracker.extend(env_batch([False, False], [False, False])).observations is None  # nothing finished
    fb = tracker.extend(env_batch([False, True, True], [False] * 3, start=2.0))
    assert fb.lengths.tolist() == [4, 1]  # steps 0-3 (across both batches) and step 4
    assert fb.observations.shape == (2, 4, 3)
    torch.testing.assert_close(fb.observations[0, :, 0], torch.arange(4.0))
    torch.testing.assert_close(fb.observations[1, :, 0], torch.tensor([4.0, 0.0, 0.0, 0.0]))
    assert EpisodeFeedbackTracker().extend(env_batch([True], [False])).observations is None  # off by default


def test_feedback_follows_each_env_of_a_batched_env():
    # [n_envs, T]: env 0 ends at steps 1 and 3 (success on its 2nd step), env 1 runs on
    done = [[False, True, False, True], [False, False, False, False]]
    success = [[False, True, False, False], [False, False, False, False]]
    tracker = EpisodeFeedbackTracker(gamma=1.0)
    fb = tracker.extend(env_batch(done, success))
    assert fb.env_ids.tolist() == [0, 0] and fb.lengths.tolist() == [2, 2]
    assert fb.success.tolist() == [True, False] and fb.returns.tolist() == [-1.0, -2.0]
    fb = tracker.extend(env_batch([[True, False], [False, True]], [[False, False], [True, True]], start=4.0))
    assert fb.env_ids.tolist() == [0, 1] and fb.lengths.tolist() == [1, 6]
    assert fb.success.tolist() == [False, True] and fb.returns.tolist() == [-1.0, -4.0]
    torch.testing.assert_close(fb.initial_observations[:, 0], torch.tensor([4.0, 0.0]))


def test_feedback_goal_is_the_first_steps_even_when_desired_goal_changes():
    # residual goals rewrite desired_goal mid-episode; the curriculum goal is the first step's
    goal = torch.tensor([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])
    task_goal = torch.tensor([[0.0, 8.0]]).expand(4, 2)
    fb = EpisodeFeedbackTracker().extend(env_batch([False, True, False, True], [False] * 4, goal=goal,
                                                   task_goal=task_goal))
    torch.testing.assert_close(fb.goals, torch.tensor([[1.0, 1.0], [3.0, 3.0]]))
    torch.testing.assert_close(fb.task_goals, torch.tensor([[0.0, 8.0], [0.0, 8.0]]))


def test_feedback_goal_ids_are_the_first_steps():
    # ids as CurriculumGoalTransform writes them: (T, 1) long, carried through the episode
    goal_id = torch.tensor([[3], [3], [0], [0], [5]])
    tracker = EpisodeFeedbackTracker()
    fb = tracker.extend(env_batch([False, True, False, True, False], [False] * 5, goal_id=goal_id))
    assert fb.goal_ids.dtype == torch.long and fb.goal_ids.tolist() == [3, 0]
    fb = tracker.extend(env_batch([True], [False], goal_id=torch.tensor([[7]])))
    assert fb.goal_ids.tolist() == [5]  # the id the episode started with
    # no id key (no curriculum transform): -1; no task goal: the goal itself
    fb = EpisodeFeedbackTracker().extend(env_batch([True], [False]))
    assert fb.goal_ids.tolist() == [NO_GOAL_ID]
    torch.testing.assert_close(fb.task_goals, fb.goals)


def test_feedback_returns_come_from_the_success_flags():
    gamma = 0.9
    # episodes of 4 steps: success first at step 2 (0-based) and then lost; never; at the last step
    success = [False, False, True, False] + [False] * 4 + [False, False, False, True]
    done = ([False] * 3 + [True]) * 3
    batch = env_batch(done, success)
    batch["next", "reward"] = torch.full((12, 1), 123.0)  # the AIM reward, which returns must not read
    fb = EpisodeFeedbackTracker(gamma=gamma).extend(batch)
    assert fb.success.tolist() == [True, False, True]
    assert fb.final_success.tolist() == [False, False, True]
    assert fb.returns.tolist() == [-2.0, -4.0, -3.0]  # -(steps before the first success)
    expected = [-(1 + gamma), -(1 + gamma + gamma ** 2 + gamma ** 3), -(1 + gamma + gamma ** 2)]
    torch.testing.assert_close(fb.discounted_returns, torch.tensor(expected))
    undiscounted = EpisodeFeedbackTracker(gamma=1.0).extend(batch)
    torch.testing.assert_close(undiscounted.discounted_returns, undiscounted.returns)
    with pytest.raises(ValueError, match="gamma"):
        EpisodeFeedbackTracker(gamma=1.5)


def test_feedback_tracker_state_dict_round_trip_mid_episode():
    tracker = EpisodeFeedbackTracker(gamma=0.5)
    goal_id = torch.tensor([[[4], [4]], [[1], [1]]])
    tracker.extend(env_batch([[False, False], [True, False]], [[True, False], [False, False]], goal_id=goal_id))
    buffer = io.BytesIO()
    torch.save(tracker.state_dict(), buffer)  # a checkpoint, written and read back
    buffer.seek(0)
    restored = EpisodeFeedbackTracker(gamma=0.5)
    restored.load_state_dict(torch.load(buffer))
    last = env_batch([[True], [True]], [[False], [False]], goal_id=torch.full((2, 1, 1), 9), start=2.0)
    fb, fb_restored = tracker.extend(last), restored.extend(last)
    for name in ("goal_ids", "lengths", "success", "returns", "discounted_returns", "env_ids", "initial_observations"):
        torch.testing.assert_close(getattr(fb_restored, name), getattr(fb, name))
    # env 0's episode began two batches ago and succeeded at its first step; env 1's began at step 1
    assert fb.goal_ids.tolist() == [4, 1] and fb.lengths.tolist() == [3, 2]
    assert fb.success.tolist() == [True, False] and fb.returns.tolist() == [0.0, -2.0]


@pytest.mark.parametrize("missing", ["observation", "achieved_goal", "desired_goal", ("next", "is_success"),
                                     ("next", "done"), ("next", "achieved_goal")])
def test_feedback_tracker_names_a_missing_key(missing):
    batch = env_batch([False, True], [False, False])
    del batch[missing]
    with pytest.raises(KeyError, match=re.escape(f"EpisodeFeedbackTracker needs {missing!r}")):
        EpisodeFeedbackTracker().extend(batch)


def test_feedback_tracker_reads_renamed_keys():
    batch = env_batch([False, True], [False, True]).rename_key_("desired_goal", "goal")
    batch.rename_key_(("next", "is_success"), ("next", "success"))
    tracker = EpisodeFeedbackTracker(goal_key="goal", success_key=("next", "success"))
    fb = tracker.extend(batch)
    assert fb.success.tolist() == [True] and fb.returns.tolist() == [-1.0]
