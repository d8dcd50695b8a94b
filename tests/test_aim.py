"""Tests of the AIM potential, the AIM loss (paper Eq. 4) and the replay-buffer reward."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_dicurl.modules import AIMPotential
from torchrl_dicurl.objectives import AIMLoss
from torchrl_dicurl.transforms import AIMRewardTransform

GOAL_DIM = 2
START, GOAL = torch.tensor([0.0, 0.0]), torch.tensor([2.0, 1.0])
STEP = 0.1


def transitions(n: int) -> TensorDict:
    """Transitions of an agent moving towards GOAL along the segment START -> GOAL."""
    direction = (GOAL - START) / (GOAL - START).norm()
    travelled = torch.rand(n, 1) * ((GOAL - START).norm() - STEP)
    achieved = START + travelled * direction + 0.05 * torch.randn(n, GOAL_DIM)
    return TensorDict(
        {
            "achieved_goal": achieved,
            "desired_goal": GOAL.expand(n, GOAL_DIM),
            "next": {
                "achieved_goal": achieved + STEP * direction,
                "reward": torch.zeros(n, 1),
            },
        },
        [n],
    )


def make_loss(**kwargs) -> AIMLoss:
    torch.manual_seed(0)
    return AIMLoss(AIMPotential(GOAL_DIM), **kwargs)


def test_potential_is_the_ensemble_mean():
    potential = AIMPotential(GOAL_DIM, ensemble_size=5)
    ag, g = torch.randn(7, GOAL_DIM), torch.randn(7, GOAL_DIM)
    members = potential.forward_ensemble(ag, g)
    assert members.shape == (5, 7, 1)
    assert members.std(0).mean() > 0  # independent members
    torch.testing.assert_close(potential(ag, g), members.mean(0))
    torch.testing.assert_close(potential(ag, g[0]), potential(ag, g[0].expand(7, GOAL_DIM)))
    with pytest.raises(ValueError, match="goal_dim=2"):
        potential(torch.randn(7, 3), g)


def test_loss_is_eq4_in_the_authors_form():
    loss_fn = make_loss(lambda_=25.0, goal_noise_std=0.0, smoothness_margin=0.1)
    batch = transitions(64)
    f = loss_fn.potential
    ag, ag_next, g = batch["achieved_goal"], batch["next", "achieved_goal"], batch["desired_goal"]
    penalty = ((f(ag_next, g) - f(ag, g)).abs() - 0.1).clamp_min(0).pow(2).mean()
    expected = f(ag_next, g).mean() - f(g, g).mean() + 25.0 * penalty
    out = loss_fn(batch)
    torch.testing.assert_close(out["loss_aim"], expected)
    torch.testing.assert_close(out["smoothness_penalty"], penalty.detach())
    assert all(not value.requires_grad for key, value in out.items() if key != "loss_aim")


def test_max_normalisation_makes_visited_and_goal_rewards_negative():
    # the authors' normalisation: mu = max + 0.1, sigma = std + 0.1 over f(g~, g) and f(ag, g)
    loss_fn = make_loss()
    batch = transitions(128)
    torch.manual_seed(1)
    loss_fn(batch)
    with torch.no_grad():
        goal = batch["desired_goal"]
        f_now = loss_fn.potential(batch["achieved_goal"], goal)
        torch.manual_seed(1)
        f_goal = loss_fn.potential(goal + 0.1 * torch.randn_like(goal), goal)
    values = torch.cat([f_goal, f_now]).reshape(-1)
    torch.testing.assert_close(loss_fn.reward_mean, values.max() + 0.1)
    torch.testing.assert_close(loss_fn.reward_std, values.std(correction=0) + 0.1)
    # every reward the batch can produce is negative: ending the episode at the goal pays
    for achieved in (batch["achieved_goal"], goal):
        assert (loss_fn.reward(achieved, goal) < 0).all()


def test_unknown_reward_normalisation_is_refused():
    with pytest.raises(ValueError, match="reward_normalization"):
        make_loss(reward_normalization="median")


def test_reward_normalisation_buffers_update():
    loss_fn = make_loss(reward_normalization="mean")
    assert loss_fn.reward_mean.item() == 0.0 and loss_fn.reward_std.item() == 1.0
    batch = transitions(128)
    loss_fn(batch)
    with torch.no_grad():
        f_next = loss_fn.potential(batch["next", "achieved_goal"], batch["desired_goal"])
    torch.testing.assert_close(loss_fn.reward_mean, f_next.mean())
    torch.testing.assert_close(loss_fn.reward_std, f_next.std(correction=0))
    assert not loss_fn.reward_mean.requires_grad
    expected = (f_next - f_next.mean()) / (2 * f_next.std(correction=0))
    reward = loss_fn.reward(batch["next", "achieved_goal"], batch["desired_goal"])
    torch.testing.assert_close(reward, expected)
    assert reward.shape == (128, 1)
    # statistics are frozen in eval mode
    loss_fn.eval()
    mean_before = loss_fn.reward_mean.clone()
    loss_fn(transitions(128))
    torch.testing.assert_close(loss_fn.reward_mean, mean_before)
    assert "reward_mean" in loss_fn.state_dict()


def test_gradients_only_into_the_potential():
    loss_fn = make_loss()
    # the loss trains the potential
    loss_fn(transitions(32))["loss_aim"].backward()
    grads = [p.grad for p in loss_fn.potential.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
    loss_fn.potential.zero_grad(set_to_none=True)
    # the reward is differentiable in its inputs only
    achieved = torch.randn(32, GOAL_DIM, requires_grad=True)
    loss_fn.reward(achieved, GOAL.expand(32, GOAL_DIM)).sum().backward()
    assert achieved.grad is not None and achieved.grad.abs().sum() > 0
    assert all(p.grad is None for p in loss_fn.potential.parameters())


def test_trained_potential_increases_towards_the_goal():
    loss_fn = make_loss()
    optimizer = torch.optim.Adam(loss_fn.potential.parameters(), lr=1e-3)
    for _ in range(300):
        out = loss_fn(transitions(128))
        optimizer.zero_grad()
        out["loss_aim"].backward()
        optimizer.step()
    along_chain = START + torch.linspace(0, 1, 11)[:, None] * (GOAL - START)
    with torch.no_grad():
        f = loss_fn.potential(along_chain, GOAL).squeeze(-1)
    increments = f[1:] - f[:-1]
    assert (increments > 0).all(), f"potential along the chain: {f.tolist()}"
    assert f[-1] - f[0] > 1.0
    assert out["wasserstein_estimate"] > 1.0
    # the normalised reward ranks states the same way
    reward = loss_fn.reward(along_chain, GOAL).squeeze(-1)
    assert (reward[1:] > reward[:-1]).all()


def test_set_keys():
    loss_fn = make_loss()
    loss_fn.set_keys(achieved_goal="ag", next_achieved_goal=("next", "ag"), goal="g")
    batch = transitions(16)
    renamed = TensorDict(
        {"ag": batch["achieved_goal"], "g": batch["desired_goal"],
         "next": {"ag": batch["next", "achieved_goal"]}},
        [16],
    )
    assert torch.isfinite(loss_fn(renamed)["loss_aim"])
    with pytest.raises(ValueError, match="'g'"):
        loss_fn(renamed.exclude("g"))


# ---------------------------------------------------------------- transform
def make_buffer(loss_fn: AIMLoss) -> ReplayBuffer:
    rb = ReplayBuffer(storage=LazyTensorStorage(200), batch_size=32)
    rb.append_transform(AIMRewardTransform(loss_fn))
    rb.extend(transitions(100))
    return rb


def test_transform_rewrites_reward_with_the_current_potential():
    loss_fn = make_loss()
    loss_fn(transitions(128))  # set mu, sigma
    rb = make_buffer(loss_fn)
    batch = rb.sample()
    expected = loss_fn.reward(batch["next", "achieved_goal"], batch["desired_goal"])
    assert batch["next", "reward"].shape == (32, 1)
    assert not batch["next", "reward"].requires_grad
    torch.testing.assert_close(batch["next", "reward"], expected)
    assert batch["next", "reward"].abs().sum() > 0
    # the storage keeps what was collected
    assert rb.storage[:]["next", "reward"].abs().sum() == 0

    # after an AIM update the same transitions get a different reward
    optimizer = torch.optim.Adam(loss_fn.potential.parameters(), lr=1e-2)
    out = loss_fn(transitions(128))
    optimizer.zero_grad()
    out["loss_aim"].backward()
    optimizer.step()
    index = torch.arange(32)
    stored = rb.storage[index]
    before = expected
    after_expected = loss_fn.reward(batch["next", "achieved_goal"], batch["desired_goal"])
    assert not torch.allclose(before, after_expected)
    resampled = rb[index]  # indexing a replay buffer also applies its transforms
    torch.testing.assert_close(
        resampled["next", "reward"],
        loss_fn.reward(stored["next", "achieved_goal"], stored["desired_goal"]),
    )


def test_transform_keeps_reward_shape_and_reports_missing_keys():
    loss_fn = make_loss()
    transform = AIMRewardTransform(loss_fn)
    batch = transitions(8)
    batch["next", "reward"] = torch.zeros(8)
    assert transform(batch)["next", "reward"].shape == (8,)
    with pytest.raises(KeyError, match="desired_goal"):
        transform(transitions(8).exclude("desired_goal"))
    with pytest.raises(ValueError):
        AIMRewardTransform(loss_fn, in_keys=("a",))


def test_goal_scale_feeds_the_members_scaled_goals():
    loc, scale = torch.tensor([4.0, 8.0]), torch.tensor([6.0, 10.0])
    torch.manual_seed(0)
    scaled = AIMPotential(GOAL_DIM, goal_scale=(loc, scale))
    torch.manual_seed(0)
    plain = AIMPotential(GOAL_DIM)  # same member weights
    achieved, goal = torch.randn(16, 2) * 8, torch.tensor([0.0, 16.0])
    torch.testing.assert_close(scaled(achieved, goal), plain((achieved - loc) / scale, (goal - loc) / scale))
    assert "goal_normalizer.loc" in scaled.state_dict()
    with pytest.raises(ValueError, match="positive"):
        AIMPotential(GOAL_DIM, goal_scale=(loc, torch.tensor([1.0, 0.0])))


def test_fit_members_penalises_each_member_and_the_transport_is_the_same():
    torch.manual_seed(0)
    potential = AIMPotential(2, ensemble_size=3)
    batch = TensorDict({"achieved_goal": torch.randn(64, 2), "desired_goal": torch.randn(64, 2),
                        "next": {"achieved_goal": torch.randn(64, 2)}}, [64])
    out = {}
    for fit in ("mean", "members"):
        torch.manual_seed(1)  # the same goal jitter
        out[fit] = AIMLoss(potential, fit=fit, smoothness_margin=0.0)(batch)
    members = potential.forward_ensemble(batch["next", "achieved_goal"], batch["desired_goal"])
    now = potential.forward_ensemble(batch["achieved_goal"], batch["desired_goal"])
    torch.testing.assert_close(out["members"]["smoothness_penalty"], (members - now).pow(2).mean())
    torch.testing.assert_close(out["mean"]["smoothness_penalty"], (members.mean(0) - now.mean(0)).pow(2).mean())
    assert out["members"]["smoothness_penalty"] > out["mean"]["smoothness_penalty"]  # Jensen: the mean is smoother
    torch.testing.assert_close(out["members"]["wasserstein_estimate"], out["mean"]["wasserstein_estimate"])
    with pytest.raises(ValueError, match="fit must be one of"):
        AIMLoss(potential, fit="median")


def test_reward_scale_variance_divides_by_sigma_squared():
    loss = AIMLoss(AIMPotential(2))
    loss.reward_mean.fill_(0.5)
    loss.reward_std.fill_(0.2)
    ag, g = torch.randn(5, 2), torch.randn(5, 2)
    f = loss.potential(ag, g).detach()
    torch.testing.assert_close(loss.reward(ag, g), (f - 0.5) / 0.4)
    torch.testing.assert_close(loss.reward(ag, g, scale="variance"), (f - 0.5) / 0.04)


def test_defaults_are_the_authors_eq4_settings():
    loss_fn = make_loss()  # REFERENCE: lambda 25, goal noise N(0, 0.1), smoothness margin 0.1
    assert (loss_fn.lambda_, loss_fn.goal_noise_std, loss_fn.smoothness_margin) == (25.0, 0.1, 0.1)


@pytest.mark.parametrize("name, value", [("lambda_", -1.0), ("goal_noise_std", -0.1),
                                         ("smoothness_margin", -0.1), ("reward_offset", -0.1), ("reward_eps", 0.0)])
def test_out_of_range_settings_are_refused_by_name(name, value):
    with pytest.raises(ValueError, match=f"AIMLoss: {name} must be"):
        make_loss(**{name: value})
