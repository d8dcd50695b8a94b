"""The goal-conditioned HER buffer (torchrl_dicurl.data): AIM reward, success termination, strategies."""
from __future__ import annotations

import torch
from tensordict import TensorDict

from torchrl_dicurl import AIMLoss, AIMRewardTransform
from torchrl_dicurl.data import make_her_replay_buffer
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
