"""Goal proposers: pass-through, diffusion + selection (Eq. 7, 12), the s_T strategy."""
from __future__ import annotations

import pytest
import torch

from torchrl_dicurl.curriculum import (
    DiffusionGoalProposer,
    FinalStateGoalProposer,
    PassThroughGoalProposer,
    select_curriculum_goals,
)
from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion

LOW, HIGH = -2.0, 10.0
STATE_DIM = 6


def make_diffusion(seed: int = 0) -> GoalDiffusion:
    torch.manual_seed(seed)
    return GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=STATE_DIM, hidden_dim=16), n_steps=4)


def is_row_of(goals: torch.Tensor, pool: torch.Tensor) -> torch.Tensor:
    """Whether each goal equals some pool row."""
    return (goals[:, None] == pool[None]).all(-1).any(-1)


def in_bounds(goals: torch.Tensor) -> bool:
    return bool(((goals >= LOW) & (goals <= HIGH)).all())


TASK_GOAL = torch.tensor([[0.0, 8.0], [0.5, 7.5], [0.0, 8.2]])


def test_pass_through_is_identity():
    out = PassThroughGoalProposer().propose(TASK_GOAL)
    torch.testing.assert_close(out, TASK_GOAL)
    out[0, 0] = 123.0  # a copy: the env's goal is not aliased
    assert TASK_GOAL[0, 0] == 0.0
    with pytest.raises(ValueError, match=r"task_goal must be \(n, d\), got shape \(2,\)"):
        PassThroughGoalProposer().propose(torch.zeros(2))


@pytest.mark.parametrize("cls", [DiffusionGoalProposer, FinalStateGoalProposer])
def test_before_refresh_returns_task_goal(cls):
    proposer = cls(make_diffusion(), goal_low=LOW, goal_high=HIGH)
    torch.testing.assert_close(proposer.propose(TASK_GOAL), TASK_GOAL)
    assert proposer.pool.shape == (0, 2)


def test_diffusion_refresh_samples_then_selects():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, cost="distance")
    states = torch.randn(9, 12, STATE_DIM) * 3
    desired = torch.tensor([[0.0, 8.0]]) + torch.rand(5, 2) - 0.5
    torch.manual_seed(1)
    selection = proposer.refresh(states, desired)
    # the same draw, done by hand: diffusion on every state, clip, Eq. 12 selection
    torch.manual_seed(1)
    candidates = proposer.diffusion.sample(states).clamp(LOW, HIGH)
    assert candidates.shape == (9, 12, 2)
    expected = select_curriculum_goals(candidates, desired, cost="distance")
    torch.testing.assert_close(selection.goals, expected.goals)
    torch.testing.assert_close(proposer.pool, expected.goals)
    assert proposer.pool.shape == (5, 2) and in_bounds(proposer.pool)


def test_diffusion_propose_picks_from_pool():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, noise_std=0.0)
    proposer.refresh(torch.randn(6, 5, STATE_DIM), TASK_GOAL)
    goals = proposer.propose(torch.zeros(200, 2))
    assert goals.shape == (200, 2) and is_row_of(goals, proposer.pool).all()
    # uniform picks: every pool goal shows up
    assert is_row_of(proposer.pool, goals).all()


def test_diffusion_propose_noise_within_bounds():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, noise_std=0.5)
    proposer.set_pool(torch.tensor([[LOW, HIGH], [4.0, 4.0]]))  # one pool goal on a corner
    goals = proposer.propose(torch.zeros(2000, 2))
    assert in_bounds(goals)
    assert not is_row_of(goals, proposer.pool).all()  # noise was added
    near_center = goals[(goals - 4.0).norm(dim=-1) < 3.0]
    assert 0.4 < (near_center - 4.0).std().item() < 0.6  # N(0, 0.5) around the pool goal
    # the corner goal's noise is clipped onto the bounds, never beyond
    assert (goals == LOW).any() and (goals == HIGH).any()


def test_final_state_proposer_one_goal_per_final_state():
    proposer = FinalStateGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, noise_std=0.0)
    final_states = torch.randn(7, STATE_DIM)
    torch.manual_seed(3)
    pool = proposer.refresh(final_states)
    torch.manual_seed(3)
    expected = proposer.diffusion.sample(final_states).clamp(LOW, HIGH)
    assert pool.shape == (7, 2)
    torch.testing.assert_close(pool, expected)
    goals = proposer.propose(torch.zeros(50, 2))
    assert is_row_of(goals, pool).all()
    with pytest.raises(ValueError, match=r"final_states must be \(B, state_dim\)"):
        proposer.refresh(torch.randn(2, 3, STATE_DIM))


@pytest.mark.parametrize("cls", [DiffusionGoalProposer, FinalStateGoalProposer])
def test_state_dict_round_trip(cls):
    proposer = cls(make_diffusion(0), goal_low=LOW, goal_high=HIGH, capacity=16)
    proposer.set_pool(torch.rand(5, 2) * 8)
    restored = cls(make_diffusion(1), goal_low=LOW, goal_high=HIGH, capacity=16)
    state = proposer.state_dict()
    assert {"_pool", "pool_size", "goal_low", "goal_high"} <= set(state)
    restored.load_state_dict(state)
    torch.testing.assert_close(restored.pool, proposer.pool)
    for a, b in zip(restored.diffusion.parameters(), proposer.diffusion.parameters()):
        torch.testing.assert_close(a, b)
    torch.manual_seed(0)
    expected = proposer.propose(TASK_GOAL)
    torch.manual_seed(0)
    torch.testing.assert_close(restored.propose(TASK_GOAL), expected)


def test_refresh_writes_in_place_for_shared_memory():
    proposer = FinalStateGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH)
    proposer.share_memory()
    pool_ptr, size_ptr = proposer._pool.data_ptr(), proposer.pool_size.data_ptr()
    proposer.refresh(torch.randn(4, STATE_DIM))
    assert proposer._pool.is_shared() and proposer.pool_size.is_shared()
    assert (proposer._pool.data_ptr(), proposer.pool_size.data_ptr()) == (pool_ptr, size_ptr)
    assert int(proposer.pool_size) == 4


def test_bounds_default_to_the_diffusion_model():
    diffusion = GoalDiffusion(GoalDenoiser(2, STATE_DIM, hidden_dim=8), goal_low=[0.0, 1.0], goal_high=[2.0, 3.0])
    proposer = FinalStateGoalProposer(diffusion, noise_std=5.0)
    proposer.set_pool(torch.tensor([[1.0, 2.0]]))
    goals = proposer.propose(torch.zeros(100, 2))
    assert (goals[:, 0] >= 0).all() and (goals[:, 0] <= 2).all()
    assert (goals[:, 1] >= 1).all() and (goals[:, 1] <= 3).all()


def test_proposer_errors():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, capacity=3)
    with pytest.raises(ValueError, match=r"task_goal must be \(n, 2\), got shape \(4, 3\)"):
        proposer.propose(torch.zeros(4, 3))
    with pytest.raises(ValueError, match="exceed the pool capacity 3"):
        proposer.refresh(torch.randn(5, 4, STATE_DIM), torch.zeros(4, 2))
    with pytest.raises(ValueError, match=r"trajectory_states must be \(M, T, state_dim\)"):
        proposer.refresh(torch.randn(5, STATE_DIM), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="non-finite"):
        proposer.set_pool(torch.tensor([[float("nan"), 0.0]]))
    with pytest.raises(ValueError, match="both goal_low and goal_high"):
        FinalStateGoalProposer(make_diffusion(), goal_low=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        FinalStateGoalProposer(make_diffusion(), noise_std=-1.0)
