"""The goal-conditioned HER buffer (torchrl_dicurl.data): AIM reward, success termination, strategies,
energy priority."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, PrioritizedSampler

from torchrl_dicurl import AIMLoss, AIMRewardTransform
from torchrl_dicurl.data import GoalReplayBuffer, make_her_replay_buffer, trajectory_energy
from torchrl_dicurl.modules import AIMPotential


def test_her_buffer_with_aim_reward_relabels_every_sampled_reward():
    aim_loss = AIMLoss(AIMPotential(2))
    rb = make_her_replay_buffer(AIMRewardTransform(aim_loss), capacity=100, her_ratio=0.5)
    n = 40
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[9::10] = True
    rb.extend(TensorDict({
        "observation": torch.randn(n, 6), "achieved_goal": torch.randn(n, 2),
        "desired_goal": torch.full((n, 2), 8.0),
        "next": {"achieved_goal": torch.randn(n, 2), "desired_goal": torch.full((n, 2), 8.0),
                 "reward": torch.full((n, 1), 123.0), "done": done, "terminated": done},
    }, [n]))
    batch = rb.sample(32)
    expected = aim_loss.reward(batch["next", "achieved_goal"], batch["desired_goal"])
    torch.testing.assert_close(batch["next", "reward"], expected)  # relabelled and not
    assert (batch["desired_goal"] != 8.0).any()  # HER did relabel part of the batch


def test_her_buffer_terminates_transitions_that_reach_their_relabelled_goal():
    # episodes of 10 steps along a line, never reaching their stored goal (100, 100)
    n = 100
    achieved = torch.stack([torch.arange(n, dtype=torch.float32), torch.zeros(n)], -1)
    truncated = torch.zeros(n, 1, dtype=torch.bool)
    truncated[9::10] = True
    data = TensorDict({
        "observation": torch.randn(n, 6), "achieved_goal": achieved - torch.tensor([1.0, 0.0]),
        "desired_goal": torch.full((n, 2), 100.0),
        "next": {"achieved_goal": achieved, "reward": torch.zeros(n, 1), "done": truncated.clone(),
                 "terminated": torch.zeros(n, 1, dtype=torch.bool), "truncated": truncated},
    }, [n])
    for success_distance, expect_any in ((None, False), (0.5, True)):
        rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=n, her_ratio=0.8,
                                    success_distance=success_distance)
        rb.extend(data)
        batch = rb.sample(500)
        reached = (batch["next", "achieved_goal"] - batch["desired_goal"]).norm(dim=-1, keepdim=True) <= 0.5
        assert bool(batch["next", "terminated"].any()) == expect_any
        if success_distance is not None:
            assert reached.any() and not reached.all()
            assert torch.equal(batch["next", "terminated"], reached)
            assert torch.equal(batch["next", "done"], reached | batch["next", "truncated"])


def test_sample_stored_applies_the_buffers_success_rule_only_when_asked():
    """Residual goals store terminated=False all along; a TD learner on stored transitions asks
    for the task's rule, which the stored (unrelabelled) goals then follow."""
    from torchrl_dicurl.data.her import sample_stored

    n = 20
    reached = torch.zeros(n, 1, dtype=torch.bool)
    reached[::2] = True  # every other transition ends on its goal
    data = TensorDict({
        "observation": torch.randn(n, 6), "achieved_goal": torch.zeros(n, 2),
        "desired_goal": torch.where(reached, 0.2, 3.0).expand(n, 2).clone(),
        "next": {"achieved_goal": torch.zeros(n, 2), "reward": torch.zeros(n, 1),
                 "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool),
                 "truncated": torch.zeros(n, 1, dtype=torch.bool)},
    }, [n])
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=n, success_distance=0.5)
    rb.extend(data)
    as_stored = sample_stored(rb, 200)
    assert not as_stored["next", "terminated"].any()
    ruled = sample_stored(rb, 200, terminate_on_success=True)
    expected = (ruled["next", "achieved_goal"] - ruled["desired_goal"]).norm(dim=-1, keepdim=True) <= 0.5
    assert expected.any() and not expected.all()
    assert torch.equal(ruled["next", "terminated"], expected) and torch.equal(ruled["next", "done"], expected)
    no_rule = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=n)
    no_rule.extend(data)
    assert not sample_stored(no_rule, 50, terminate_on_success=True)["next", "terminated"].any()


def test_her_strategy_episode_also_relabels_with_goals_reached_before_the_step():
    n = 100  # episodes of 10 steps along the x axis: a goal behind a step has a smaller x
    x = torch.arange(n, dtype=torch.float32)
    done = torch.zeros(n, 1, dtype=torch.bool)
    done[9::10] = True
    data = TensorDict({
        "observation": torch.randn(n, 6), "achieved_goal": torch.stack([x - 1, torch.zeros(n)], -1),
        "desired_goal": torch.full((n, 2), 1000.0),
        "next": {"achieved_goal": torch.stack([x, torch.zeros(n)], -1), "reward": torch.zeros(n, 1),
                 "done": done, "terminated": done},
    }, [n])
    behind = {}
    for strategy in ("future", "episode"):
        rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=n, her_ratio=1.0, strategy=strategy)
        rb.extend(data)
        batch = rb.sample(400)
        behind[strategy] = (batch["desired_goal"][:, 0] < batch["next", "achieved_goal"][:, 0]).float().mean()
    assert behind["future"] == 0 and behind["episode"] > 0.2


def test_her_buffer_keeps_sampling_once_its_storage_is_full():
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=150)
    for _ in range(4):  # fills the storage, then wraps around it twice
        done = torch.zeros(100, 1, dtype=torch.bool)
        done[9::10] = True
        rb.extend(TensorDict({
            "observation": torch.randn(100, 6), "achieved_goal": torch.randn(100, 2),
            "desired_goal": torch.randn(100, 2),
            "next": {"achieved_goal": torch.randn(100, 2), "reward": torch.zeros(100, 1),
                     "done": done, "terminated": done},
        }, [100]))
        assert rb.sample(32).shape == (32,)
    assert len(rb) == 150


# ---------------------------------------------------------------------------- energy priority
TABLE_Z = 0.42  # the object rests on a table: heights count from where it starts, not from 0


def _lifting_episode(lift: float, steps: int = 50) -> TensorDict:
    """One episode whose object, resting on the table, rises steadily by ``lift`` metres."""
    positions = torch.full((steps + 1, 3), TABLE_Z)
    positions[1:, 2] += torch.linspace(lift / steps, lift, steps)
    done = torch.zeros(steps, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict({
        "observation": torch.zeros(steps, 4), "achieved_goal": positions[:-1], "desired_goal": torch.ones(steps, 3),
        "next": {"achieved_goal": positions[1:], "reward": torch.zeros(steps, 1), "done": done,
                 "terminated": torch.zeros(steps, 1, dtype=torch.bool), "truncated": done},
    }, [steps])


def _positions(episode: TensorDict) -> torch.Tensor:
    return torch.cat([episode["achieved_goal"][:1], episode["next", "achieved_goal"]])


def _draws(rb, n: int = 6000, steps: int = 50) -> torch.Tensor:
    """How often each 50-step block of storage is drawn (the CPU sampler draws with numpy)."""
    np.random.seed(0)
    return torch.bincount(rb.sample(n)["index"] // steps, minlength=len(rb) // steps + 1)


def test_trajectory_energy_is_the_clipped_gain_of_potential_and_kinetic_energy():
    still = torch.full((51, 3), TABLE_Z)
    pushed = still.clone()
    pushed[1:, 0] += torch.arange(1, 51) * 0.004  # 0.1 m/s along the table
    lifted = _positions(_lifting_episode(0.2))
    energy = trajectory_energy(torch.stack([still, pushed, lifted]))
    # pushing: only the first step gains, 0.5 * 0.1^2; lifting: m g h over the rise (each step's
    # gain under the clip) plus the first step's kinetic energy, 0.5 * (0.004 / 0.04)^2
    torch.testing.assert_close(energy, torch.tensor([0.0, 0.005, 9.81 * 0.2 + 0.005]))
    assert trajectory_energy(lifted, clip=0.01) == pytest.approx(0.5)  # 50 steps, each gain clipped
    with pytest.raises(ValueError, match="object positions"):
        trajectory_energy(torch.zeros(10, 2))


def test_energy_priority_replays_episodes_in_proportion_to_their_energy():
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    lifts = [0.0, 0.0, 0.2, 0.0, 0.1, 0.0]
    for lift in lifts:
        rb.extend(_lifting_episode(lift))
    whole = _lifting_episode(0.3)
    unfinished = whole[:25].clone()
    unfinished["next", "done"].zero_()
    rb.extend(unfinished)

    drawn = _draws(rb)
    assert drawn[[0, 1, 3, 5, 6]].sum() == 0  # untouched objects, and the episode still running
    assert drawn[2] / drawn[4] == pytest.approx(1.96 / 0.985, rel=0.1)  # the energies' ratio

    rb.extend(whole[25:])  # the episode ends: all 50 of its steps, stored in two batches, are one episode
    tree = rb.sampler._sum_tree
    priorities = torch.tensor([tree[i] for i in range(300, 350)])
    torch.testing.assert_close(priorities, (trajectory_energy(_positions(whole)) / 50).expand(50))
    drawn = _draws(rb)
    assert drawn[6] > drawn[2] > drawn[4] > 0


def test_energy_priority_weighs_episodes_not_steps():
    """A 25-step episode that lifts as high as a 50-step one is drawn as often, each of its steps twice as often."""
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    rb.extend(_lifting_episode(0.2, steps=50))
    rb.extend(_lifting_episode(0.2, steps=25))
    np.random.seed(0)
    index = rb.sample(6000)["index"]
    assert (index < 50).float().mean() == pytest.approx(0.5, abs=0.05)


def test_a_cut_episode_is_scored_when_it_is_closed():
    """What a resumed run does with the episode its checkpoint cut (``end_newest_episode``)."""
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    rb.extend(_lifting_episode(0.1))
    cut = _lifting_episode(0.3)[:30].clone()
    cut["next", "done"].zero_()
    rb.extend(cut)
    assert rb.sampler._sum_tree[60] < 1e-6
    assert rb.end_newest_episode()
    torch.testing.assert_close(torch.tensor(rb.sampler._sum_tree[60]), trajectory_energy(_positions(cut)) / 30)


def test_uniform_priority_draws_every_episode_and_bad_priorities_are_refused():
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0)
    for lift in (0.0, 0.2):
        rb.extend(_lifting_episode(lift))
    assert (_draws(rb, 2000)[:2] > 800).all()
    with pytest.raises(ValueError, match="priority must be one of"):
        make_her_replay_buffer(lambda td: td["next", "reward"], priority="td_error")
    with pytest.raises(ValueError, match="needs a PrioritizedSampler"):
        GoalReplayBuffer(lambda td: td["next", "reward"], storage=LazyTensorStorage(10),
                         episode_priority=trajectory_energy)
    with pytest.raises(ValueError, match="achieved_goal_key"):
        GoalReplayBuffer(lambda td: td["next", "reward"], storage=LazyTensorStorage(10),
                         sampler=PrioritizedSampler(10, 1.0, 0.0), episode_priority=trajectory_energy)
    negative = GoalReplayBuffer(lambda td: td["next", "reward"], storage=LazyTensorStorage(100),
                                sampler=PrioritizedSampler(100, 1.0, 0.0), achieved_goal_key=("next", "achieved_goal"),
                                episode_priority=lambda positions: -trajectory_energy(positions))
    with pytest.raises(ValueError, match="finite score >= 0"):
        negative.extend(_lifting_episode(0.2))


def test_energy_priorities_survive_a_dump_and_load(tmp_path):
    """How a run's checkpoint saves the buffer: the lifted episode still draws, the still one not."""
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    for lift in (0.0, 0.2):
        rb.extend(_lifting_episode(lift))
    rb.dumps(tmp_path / "rb")
    loaded = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    loaded.loads(tmp_path / "rb")
    assert [loaded.sampler._sum_tree[i] for i in range(100)] == [rb.sampler._sum_tree[i] for i in range(100)]
    assert _draws(loaded)[0] == 0 and _draws(loaded)[1] == 6000


def test_energy_priority_add_stores_one_transition_as_a_batch_of_one():
    rb = make_her_replay_buffer(lambda td: td["next", "reward"], capacity=1000, her_ratio=0.0, priority="energy")
    episode = _lifting_episode(0.2)
    for step in range(50):
        assert rb.add(episode[step]) == step
    tree = rb.sampler._sum_tree
    torch.testing.assert_close(torch.tensor([tree[i] for i in range(50)]),
                               (trajectory_energy(_positions(episode)) / 50).expand(50))
