"""Teachers: pass-through, diffusion + selection (Eq. 7, 12), the s_T strategy, HGG.

``select(...)`` refills a teacher's pool from given tensors; ``refresh(ctx)`` first reads a
:class:`RefreshContext` (trajectory pool, replay buffer, goal samplers, the agent's critic).
"""
from __future__ import annotations

import pytest
import torch

from tensordict import TensorDict
from torchrl.objectives import LossModule

from torchrl_dicurl.curriculum import (
    DiffusionGoalProposer,
    DiffusionTraining,
    FinalStateGoalProposer,
    HGGGoalProposer,
    PassThroughGoalProposer,
    RefreshContext,
    select_curriculum_goals,
)
from torchrl_dicurl.data import TrajectoryPool, make_her_replay_buffer, stored_reward
from torchrl_dicurl.envs import make_env
from torchrl_dicurl.modules import AIMPotential
from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.objectives.common import agent_q_value
from torchrl_dicurl.trainers.builders import make_ddpg_loss, make_ddpg_networks, make_sac_loss, make_sac_networks
from torchrl_dicurl.transforms import CurriculumGoalTransform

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


def test_diffusion_select_samples_then_selects():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, cost="distance")
    states = torch.randn(9, 12, STATE_DIM) * 3
    desired = torch.tensor([[0.0, 8.0]]) + torch.rand(5, 2) - 0.5
    torch.manual_seed(1)
    selection = proposer.select(states, desired)
    # the same draw, done by hand: diffusion on every state, clip, Eq. 12 selection
    torch.manual_seed(1)
    candidates = proposer.diffusion.sample(states).clamp(LOW, HIGH)
    assert candidates.shape == (9, 12, 2)
    expected = select_curriculum_goals(candidates, desired, cost="distance", pick="last")  # the teacher default
    torch.testing.assert_close(selection.goals, expected.goals)
    torch.testing.assert_close(proposer.pool, expected.goals)
    assert proposer.pool.shape == (5, 2) and in_bounds(proposer.pool)


def test_diffusion_propose_picks_from_pool():
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, noise_std=0.0)
    proposer.select(torch.randn(6, 5, STATE_DIM), TASK_GOAL)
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
    pool = proposer.select(final_states)
    torch.manual_seed(3)
    expected = proposer.diffusion.sample(final_states).clamp(LOW, HIGH)
    assert pool.shape == (7, 2)
    torch.testing.assert_close(pool, expected)
    goals = proposer.propose(torch.zeros(50, 2))
    assert is_row_of(goals, pool).all()
    with pytest.raises(ValueError, match=r"final_states must be \(B, state_dim\)"):
        proposer.select(torch.randn(2, 3, STATE_DIM))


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


def test_select_writes_in_place_for_shared_memory():
    proposer = FinalStateGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH)
    proposer.share_memory()
    pool_ptr, size_ptr = proposer._pool.data_ptr(), proposer.pool_size.data_ptr()
    proposer.select(torch.randn(4, STATE_DIM))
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
        proposer.select(torch.randn(5, 4, STATE_DIM), torch.zeros(4, 2))
    with pytest.raises(ValueError, match=r"trajectory_states must be \(M, T, state_dim\)"):
        proposer.select(torch.randn(5, STATE_DIM), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="non-finite"):
        proposer.set_pool(torch.tensor([[float("nan"), 0.0]]))
    with pytest.raises(ValueError, match="both goal_low and goal_high"):
        FinalStateGoalProposer(make_diffusion(), goal_low=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        FinalStateGoalProposer(make_diffusion(), noise_std=-1.0)


# ---------------------------------------------------------------- refresh(ctx)
# A refresh reads a RefreshContext: the trajectory pool, the replay buffer, goal samplers and
# the agent's critic. These tests build one from real rollouts (the mazes) or from a small
# pool and a real DDPG critic (HGG on Fetch).

MAZE_GOALS = torch.tensor([[0.0, 8.0], [4.0, 8.0], [8.0, 8.0], [8.0, 0.0]])


@pytest.fixture(scope="module")
def maze_batch():
    """350 random steps on the U-maze under a pass-through curriculum: 3 finished episodes."""
    env = make_env("PointUMaze", seed=0).append_transform(CurriculumGoalTransform(PassThroughGoalProposer()))
    torch.manual_seed(0)
    batch = env.rollout(350, break_when_any_done=False)
    assert int(batch["next", "done"].sum()) == 3
    return batch


class Sampler:
    """A goal sampler that records the sizes asked for and returns the first ``n`` goals."""

    def __init__(self, goals: torch.Tensor) -> None:
        self.goals, self.calls = goals, []

    def __call__(self, n: int) -> torch.Tensor:
        self.calls.append(n)
        return self.goals[:n]


def maze_context(batch, *, initial_goal_sampler=None, buffer: bool = True) -> RefreshContext:
    pool = TrajectoryPool(10)
    pool.extend(batch)
    replay_buffer = make_her_replay_buffer(stored_reward, capacity=1_000)
    if buffer:
        replay_buffer.extend(batch.reshape(-1))
    return RefreshContext(replay_buffer, pool, Sampler(MAZE_GOALS), initial_goal_sampler=initial_goal_sampler)


def test_diffusion_refresh_selects_on_the_pooled_trajectories_and_sampled_desired_goals(maze_batch):
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, n_desired_goals=2)
    ctx = maze_context(maze_batch)
    assert proposer.ready(ctx)
    torch.manual_seed(4)
    assert proposer.refresh(ctx) == {}  # no training step: nothing to report
    assert ctx.desired_goal_sampler.calls == [2]  # K desired goals, no initial goal
    refreshed = proposer.pool.clone()
    torch.manual_seed(4)
    expected = proposer.select(ctx.pool.padded_states(), MAZE_GOALS[:2])
    assert refreshed.shape == (2, 2)
    torch.testing.assert_close(refreshed, expected.goals)


class RecordingLoss(LossModule):
    """The real Eq. 11 loss, recording every batch it is given."""

    def __init__(self, loss: DiffusionGoalLoss) -> None:
        super().__init__()
        self.loss, self.batches = loss, []

    def forward(self, tensordict):
        self.batches.append(tensordict)
        return self.loss(tensordict)


def diffusion_training(diffusion: GoalDiffusion, iterations: int = 3, batch_size: int = 32) -> DiffusionTraining:
    actor, qvalue = make_sac_networks(make_env("PointUMaze"), hidden_dim=16, num_layers=1)
    sac_loss, _ = make_sac_loss(actor, qvalue)
    loss = RecordingLoss(DiffusionGoalLoss(diffusion, sac_loss, AIMLoss(AIMPotential(2))))
    return DiffusionTraining(loss, torch.optim.Adam(diffusion.parameters(), lr=1e-3), iterations, batch_size)


def test_diffusion_refresh_trains_on_stored_transitions_before_refilling(maze_batch, monkeypatch):
    diffusion = make_diffusion()
    training = diffusion_training(diffusion, iterations=3, batch_size=32)
    proposer = DiffusionGoalProposer(diffusion, training=training, goal_low=LOW, goal_high=HIGH, n_desired_goals=2)
    assert not proposer.ready(maze_context(maze_batch, buffer=False))  # pooled episodes, but no training batch
    ctx = maze_context(maze_batch)
    assert proposer.ready(ctx)
    before = [p.detach().clone() for p in diffusion.parameters()]
    steps_at_select, select = [], proposer.select

    def recording_select(*args, **kwargs):
        steps_at_select.append(len(training.loss.batches))  # training steps done so far
        return select(*args, **kwargs)

    monkeypatch.setattr(proposer, "select", recording_select)
    metrics = proposer.refresh(ctx)
    assert steps_at_select == [3]  # the pool is refilled once, by the trained model
    assert {"curriculum/loss_diffusion", "curriculum/loss_q", "curriculum/loss_aim"} <= set(metrics)
    assert all(float(s["step"]) == 3 for s in training.optimizer.state.values())
    assert all(not torch.equal(a, b) for a, b in zip(before, diffusion.parameters()))
    # Eq. 10's data: transitions as stored, not HER-relabelled (the stored goal beside its state)
    stored = torch.cat([maze_batch["observation"], maze_batch["desired_goal"]], -1)
    for batch in training.loss.batches:
        assert batch.batch_size == (32,)
        rows = torch.cat([batch["observation"], batch["desired_goal"]], -1)
        assert is_row_of(rows, stored).all()
    assert len(proposer.pool) == 2 and in_bounds(proposer.pool)


def test_diffusion_training_runs_at_every_kth_refresh_only(maze_batch):
    # the authors' schedule: select (Eq. 12) at every refresh, train (Eq. 11) at every 3rd here
    diffusion = make_diffusion()
    training = diffusion_training(diffusion, iterations=2, batch_size=16)
    training.every_refreshes = 3
    proposer = DiffusionGoalProposer(diffusion, training=training, goal_low=LOW, goal_high=HIGH, n_desired_goals=2)
    ctx = maze_context(maze_batch)
    trained, pools = [], []
    for refreshes in range(7):
        ctx.refreshes = refreshes
        metrics = proposer.refresh(ctx)
        trained.append(bool(metrics))
        pools.append(proposer.pool.clone())
    assert trained == [True, False, False, True, False, False, True]
    assert len(training.loss.batches) == 3 * 2
    assert all(len(pool) == 2 for pool in pools)  # every refresh selects
    with pytest.raises(ValueError, match="every_refreshes > 0"):
        DiffusionTraining(training.loss, training.optimizer, every_refreshes=0)


def test_diffusion_training_on_the_pooled_final_steps_reads_the_loss_in_keys(maze_batch):
    diffusion = make_diffusion()
    sac_loss = diffusion_training(diffusion).loss.loss.sac_loss
    loss = DiffusionGoalLoss(diffusion, sac_loss, AIMLoss(AIMPotential(2)))
    assert loss.in_keys == ["observation", "achieved_goal", "task_goal"]
    assert DiffusionGoalLoss(diffusion, sac_loss, AIMLoss(AIMPotential(2)), xi_r=0.0,
                             denoise_target="samples").in_keys == ["observation"]
    training = DiffusionTraining(loss, torch.optim.Adam(diffusion.parameters(), lr=1e-3), 1, 8, data="pool_final")
    with pytest.raises(KeyError, match="pass it in extra_keys"):  # the pool keeps only observations
        training.run(maze_context(maze_batch))
    pool = TrajectoryPool(10, extra_keys=[("next", key) for key in loss.in_keys])
    pool.extend(maze_batch)
    assert training.run(RefreshContext(maze_context(maze_batch).replay_buffer, pool, Sampler(MAZE_GOALS)))
    saved = pool.state_dict()
    with pytest.raises(KeyError, match="curriculum.diffusion_data"):  # a pool saved without the final steps
        TrajectoryPool(10, extra_keys=[("next", key) for key in loss.in_keys]).load_state_dict(
            maze_context(maze_batch).pool.state_dict())
    TrajectoryPool(10, extra_keys=[("next", key) for key in loss.in_keys]).load_state_dict(saved)
    with pytest.raises(ValueError, match="data must be one of"):
        DiffusionTraining(loss, training.optimizer, data="pool")


def test_diffusion_refresh_reads_the_initial_goals_only_with_a_start_weight(maze_batch):
    proposer = DiffusionGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, n_desired_goals=2,
                                     start_weight=1.0)
    with pytest.raises(ValueError, match="initial achieved goals"):
        proposer.refresh(maze_context(maze_batch))
    initial = Sampler(torch.zeros(4, 2))
    proposer.refresh(maze_context(maze_batch, initial_goal_sampler=initial))
    assert initial.calls == [2] and len(proposer.pool) == 2


def test_final_state_refresh_uses_the_episodes_since_the_last_refresh(maze_batch):
    proposer = FinalStateGoalProposer(make_diffusion(), goal_low=LOW, goal_high=HIGH, noise_std=0.0, refresh_every=2)
    ctx = maze_context(maze_batch)
    assert len(ctx.pool) == 3
    torch.manual_seed(2)
    proposer.refresh(ctx)
    torch.manual_seed(2)
    expected = proposer.diffusion.sample(ctx.pool.final_states()[-2:]).clamp(LOW, HIGH)
    torch.testing.assert_close(proposer.pool, expected)
    empty = RefreshContext(ctx.replay_buffer, TrajectoryPool(10), ctx.desired_goal_sampler)
    assert not proposer.ready(empty)


# ---------------------------------------------------------------- HGG


@pytest.fixture(scope="module")
def fetch_ddpg_loss():
    """A DDPG loss on FetchPush whose critic's values spread over HGG's value range."""
    torch.manual_seed(0)
    loss, _ = make_ddpg_loss(*make_ddpg_networks(make_env("FetchPush"), hidden_dim=16, num_layers=1), gamma=0.98)
    last = loss.value_network_params["module", "2"]
    with torch.no_grad():  # an untrained critic answers ~0 everywhere: spread it over [-58, -40]
        last["weight"].mul_(60.0)
        last["bias"].fill_(-60.0)
    return loss


def fetch_pool(n_episodes: int = 6, horizon: int = 5, extra_keys=("achieved_goal",)) -> TrajectoryPool:
    """``n_episodes`` synthetic Fetch episodes, batched as ``[n_envs, T]``."""
    torch.manual_seed(1)
    achieved = torch.tensor([1.3, 0.75, 0.42]) + (0.05 * torch.randn(n_episodes, horizon, 3)).cumsum(1)
    done = torch.zeros(n_episodes, horizon, 1, dtype=torch.bool)
    done[:, -1] = True
    batch = TensorDict({"observation": torch.randn(n_episodes, horizon, 25), "achieved_goal": achieved,
                        "next": {"done": done}}, [n_episodes, horizon])
    pool = TrajectoryPool(10, extra_keys=extra_keys)
    pool.extend(batch)
    return pool


FETCH_DESIRED = torch.tensor([[1.40, 0.80, 0.42], [1.20, 0.70, 0.42], [1.35, 0.60, 0.42], [1.25, 0.90, 0.42]])
FETCH_INITIAL = torch.tensor([[1.30, 0.75, 0.42]]).repeat(4, 1)


def test_hgg_refresh_values_each_trajectory_from_its_initial_state_with_the_critic(fetch_ddpg_loss):
    proposer = HGGGoalProposer(3, c=3.0, L=0.05, gamma=0.98, max_distance=1.0, n_desired_goals=4)
    pool = fetch_pool()
    ctx = RefreshContext(make_her_replay_buffer(stored_reward, capacity=10), pool, Sampler(FETCH_DESIRED),
                         initial_goal_sampler=Sampler(FETCH_INITIAL), agent_loss=fetch_ddpg_loss)
    metrics = proposer.refresh(ctx)
    # by hand: V_it = Q(s_i0, a_it, pi(s_i0, a_it)), clipped to [-1 / (1 - gamma), 0]
    achieved, observations = pool.padded_states("achieved_goal"), pool.padded_states()
    with torch.no_grad():
        raw = agent_q_value(fetch_ddpg_loss, observations[:, :1].expand(-1, achieved.shape[1], -1), achieved)
    raw = raw.squeeze(-1)
    assert (raw < -50).any() and (raw > -50).any()  # the clip matters here
    values = raw.clamp(-50.0, 0.0)
    assert metrics["curriculum/hgg_value_mean"] == pytest.approx(float(values.mean()), rel=1e-5)
    refreshed = proposer.pool.clone()
    expected = proposer.select(achieved, values, FETCH_DESIRED, FETCH_INITIAL).goals
    torch.testing.assert_close(refreshed, expected)
    ignoring_values = proposer.select(achieved, torch.zeros_like(values), FETCH_DESIRED, FETCH_INITIAL).goals
    assert not torch.equal(refreshed, ignoring_values)  # the critic changed the matching


def test_hgg_refresh_needs_the_critic_and_the_pooled_achieved_goals(fetch_ddpg_loss):
    proposer = HGGGoalProposer(3, n_desired_goals=4)
    rb = make_her_replay_buffer(stored_reward, capacity=10)
    samplers = dict(desired_goal_sampler=Sampler(FETCH_DESIRED), initial_goal_sampler=Sampler(FETCH_INITIAL))
    with pytest.raises(ValueError, match="needs the agent's critic"):
        proposer.refresh(RefreshContext(rb, fetch_pool(), **samplers))
    with pytest.raises(KeyError, match="pass it in extra_keys"):
        proposer.refresh(RefreshContext(rb, fetch_pool(extra_keys=()), agent_loss=fetch_ddpg_loss, **samplers))
    assert len(proposer.pool) == 0  # a failed refresh leaves the curriculum as it was


def test_cyclic_pool_order_hands_out_slots_in_turn():
    """order="cyclic": the n-th goal handed out is slot n mod pool size, across calls and a reload."""
    from torchrl_dicurl.curriculum.teachers.pool import PoolGoalProposer

    proposer = PoolGoalProposer(2, noise_std=0.0, order="cyclic")
    proposer.set_pool(torch.arange(6.0).reshape(3, 2))
    _, first = proposer.propose_with_ids(torch.zeros(2, 2))
    _, second = proposer.propose_with_ids(torch.zeros(2, 2))
    assert first.tolist() == [0, 1] and second.tolist() == [2, 0]
    again = PoolGoalProposer(2, noise_std=0.0, order="cyclic")
    again.load_state_dict(proposer.state_dict())
    goals, ids = again.propose_with_ids(torch.zeros(1, 2))
    assert ids.tolist() == [1] and goals.tolist() == [[2.0, 3.0]]
    uniform = PoolGoalProposer(2, noise_std=0.0)
    uniform.set_pool(torch.arange(6.0).reshape(3, 2))
    torch.manual_seed(0)
    assert len(set(uniform.propose_with_ids(torch.zeros(64, 2))[1].tolist())) == 3  # not in turn
    with pytest.raises(ValueError, match="order must be one of"):
        PoolGoalProposer(2, order="random")


def test_uniform_teacher_trains_on_feasible_goals_all_over_the_maze(tiny_config):
    """method=uniform: every training episode's goal is a fresh free-cell goal, anywhere in the maze."""
    from torchrl_dicurl.curriculum import UniformGoalProposer
    from torchrl_dicurl.envs import gym_unwrapped
    from torchrl_dicurl.trainers import build_run

    run = build_run(tiny_config("method=uniform", "total_steps=300", "curriculum.residual_goals=false"))
    assert isinstance(run.proposer, UniformGoalProposer)
    run.trainer.train()
    stored = run.replay_buffer.storage[: len(run.replay_buffer)]
    goals = torch.unique(stored["desired_goal"], dim=0)
    gym = gym_unwrapped(run.train_env)
    assert len(goals) >= 3  # one per episode, not the task goal over and over
    assert gym.is_feasible(goals.numpy()).all()
    task_goal = stored["task_goal"][0]
    assert (goals - task_goal).norm(dim=-1).max() > 2.0  # spread over the maze, not around the task goal


def test_uniform_teacher_on_fetch_draws_from_the_goal_box(tiny_config):
    from torchrl_dicurl.trainers import build_run
    from torchrl_dicurl.envs import gym_unwrapped
    from torchrl_dicurl.trainers.assemble import curriculum_goal_box

    run = build_run(tiny_config("method=uniform", script="train_fetch"))
    run.train_env.reset()
    goals = run.proposer.propose(torch.zeros(200, 3))
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in curriculum_goal_box(gym_unwrapped(run.train_env)))
    assert ((goals >= low - 1e-6) & (goals <= high + 1e-6)).all()
    assert (goals.std(0)[:2] > 0.02).all()  # x and y spread over the box

def test_uniform_teacher_refuses_a_sampler_of_the_wrong_shape():
    from torchrl_dicurl.curriculum import UniformGoalProposer

    with pytest.raises(ValueError, match=r"gave \(3, 3\)"):
        UniformGoalProposer(lambda n: torch.zeros(n, 3), goal_dim=2).propose(torch.zeros(3, 2))
