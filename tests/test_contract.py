"""The curriculum contract: checkpoints of every teacher, goal ids end to end, the generic hook.

A teacher proposes at reset (collection side), learns from :class:`EpisodeFeedback` in
``update`` and retrains in ``refresh(ctx)`` (training side); ``CurriculumHook`` drives any of
them, with or without a TorchRL ``Trainer``.
"""
from __future__ import annotations

import io

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import SerialEnv, TransformedEnv

from torchrl_dicurl.curriculum import (
    DiffusionGoalProposer,
    DiffusionTraining,
    FinalStateGoalProposer,
    GoalProposer,
    HGGGoalProposer,
    PassThroughGoalProposer,
    PoolGoalProposer,
    RefreshContext,
)
from torchrl_dicurl.data import EpisodeFeedbackTracker, TrajectoryPool, make_her_replay_buffer, stored_reward
from torchrl_dicurl.envs import make_env
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.objectives.common import agent_q_value
from torchrl_dicurl.trainers import CurriculumHook
from torchrl_dicurl.trainers.builders import make_sac_loss, make_sac_networks
from torchrl_dicurl.transforms import CurriculumGoalTransform

LOW, HIGH = -2.0, 10.0
TASK_GOAL = torch.tensor([[0.0, 8.0], [0.5, 7.5], [0.0, 8.2]])


def checkpoint(state: dict) -> dict:
    """``state`` written to bytes and read back, as a checkpoint file would hold it."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    buffer.seek(0)
    return torch.load(buffer)


@pytest.fixture(scope="module")
def maze_batch():
    """350 random steps on the U-maze under a pass-through curriculum (3 finished episodes)."""
    env = make_env("PointUMaze", seed=0).append_transform(CurriculumGoalTransform(PassThroughGoalProposer()))
    torch.manual_seed(0)
    return env.rollout(350, break_when_any_done=False)


@pytest.fixture(scope="module")
def sac_loss():
    torch.manual_seed(0)
    return make_sac_loss(*make_sac_networks(make_env("PointUMaze"), hidden_dim=16, num_layers=1))[0]


@pytest.fixture(scope="module")
def aim_loss():
    torch.manual_seed(0)
    return AIMLoss(AIMPotential(2))


def maze_context(batch) -> RefreshContext:
    pool = TrajectoryPool(10)
    pool.extend(batch)
    replay_buffer = make_her_replay_buffer(stored_reward, capacity=1_000)
    replay_buffer.extend(batch.reshape(-1))
    return RefreshContext(replay_buffer, pool, lambda n: TASK_GOAL[:1].expand(n, 2))


# ---------------------------------------------------------------- checkpoints


def diffusion_teacher(cls, seed: int, sac_loss, aim_loss) -> GoalProposer:
    """A diffusion teacher with its Eq. 11 training; the agent and the AIM are their owners' to restore."""
    torch.manual_seed(seed)
    diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=6, hidden_dim=16), n_steps=3)
    loss = DiffusionGoalLoss(diffusion, sac_loss, aim_loss)
    training = DiffusionTraining(loss, torch.optim.Adam(diffusion.parameters(), lr=1e-2), iterations=2, batch_size=16)
    extra = {"n_desired_goals": 2} if cls is DiffusionGoalProposer else {}
    return cls(diffusion, training=training, goal_low=LOW, goal_high=HIGH, capacity=8, **extra)


@pytest.mark.parametrize("cls", [DiffusionGoalProposer, FinalStateGoalProposer])
def test_diffusion_teacher_checkpoint_keeps_pool_model_and_optimiser(cls, maze_batch, sac_loss, aim_loss):
    teacher, restored = diffusion_teacher(cls, 0, sac_loss, aim_loss), diffusion_teacher(cls, 1, sac_loss, aim_loss)
    ctx = maze_context(maze_batch)
    teacher.refresh(ctx)  # two Adam steps: the optimiser now has moments
    state = checkpoint(teacher.state_dict())
    assert {"_pool", "pool_size", "_extra_state"} <= set(state)
    restored.load_state_dict(state)
    torch.testing.assert_close(restored.pool, teacher.pool)
    for a, b in zip(restored.diffusion.parameters(), teacher.diffusion.parameters()):
        torch.testing.assert_close(a, b)
    moments = [s["exp_avg"] for s in restored.training_step.optimizer.state.values()]
    assert len(moments) == len(list(teacher.diffusion.parameters())) and all(m.abs().sum() > 0 for m in moments)
    # the restored teacher goes on training exactly as the original: same Adam moments and step
    torch.manual_seed(7)
    teacher.refresh(ctx)
    torch.manual_seed(7)
    restored.refresh(ctx)
    for a, b in zip(restored.diffusion.parameters(), teacher.diffusion.parameters()):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(restored.pool, teacher.pool)


def hgg_teacher() -> HGGGoalProposer:
    teacher = HGGGoalProposer(2, goal_low=LOW, goal_high=HIGH, max_distance=3.0, noise_std=0.1, capacity=8)
    achieved = torch.tensor([[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.0, 3.0]]])
    teacher.select(achieved, torch.zeros(2, 2), torch.tensor([[2.0, 0.0], [0.0, 4.0]]), torch.zeros(2, 2))
    return teacher


def pool_teacher() -> PoolGoalProposer:
    teacher = PoolGoalProposer(2, goal_low=LOW, goal_high=HIGH, capacity=8)
    teacher.set_pool(torch.tensor([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]))
    teacher.noise_std = 0.2
    return teacher


CHECKPOINTED = {  # a teacher with state, and a fresh one of the same kind to load it into
    "hgg": (hgg_teacher, lambda: HGGGoalProposer(2, goal_low=LOW, goal_high=HIGH, max_distance=3.0, capacity=8)),
    "pool": (pool_teacher, lambda: PoolGoalProposer(2, goal_low=LOW, goal_high=HIGH, capacity=8)),
    "passthrough": (PassThroughGoalProposer, PassThroughGoalProposer),
}


@pytest.mark.parametrize("name", CHECKPOINTED)
def test_teacher_checkpoint_proposes_as_the_original(name):
    make, make_fresh = CHECKPOINTED[name]
    teacher, fresh = make(), make_fresh()
    fresh.load_state_dict(checkpoint(teacher.state_dict()))
    if isinstance(teacher, PoolGoalProposer):
        assert len(teacher.pool) > 0
        torch.testing.assert_close(fresh.pool, teacher.pool)
        assert fresh.noise_std == teacher.noise_std > 0  # the noise is a buffer: it is checkpointed
    torch.manual_seed(3)
    expected = teacher.propose_with_ids(TASK_GOAL)
    torch.manual_seed(3)
    for a, b in zip(fresh.propose_with_ids(TASK_GOAL), expected):
        torch.testing.assert_close(a, b)


# ---------------------------------------------------------------- goal ids, end to end


class RecordingPool(PoolGoalProposer):
    """A pool teacher that remembers the ids it handed out, one tensor per reset."""

    def __init__(self, goals: torch.Tensor) -> None:
        super().__init__(2, goal_low=LOW, goal_high=HIGH, noise_std=0.0)
        self.set_pool(goals)
        self.handed_out: list[torch.Tensor] = []

    def propose_with_ids(self, task_goal, achieved_goal=None):
        goals, ids = super().propose_with_ids(task_goal, achieved_goal)
        self.handed_out.append(ids.clone())
        return goals, ids


# slot 0 is at the start (reached at once), slots 1-2 are out of reach of a random walk
POOL_GOALS = torch.tensor([[0.0, 0.0], [8.0, 8.0], [8.0, 0.0]])


def short_maze(**kwargs):
    return make_env("PointUMaze", max_episode_steps=20, **kwargs)  # many episodes per rollout


def test_feedback_names_the_pool_slot_each_episode_trained_on():
    teacher = RecordingPool(POOL_GOALS)
    env = short_maze(seed=0).append_transform(CurriculumGoalTransform(teacher))
    torch.manual_seed(0)
    rollout = env.rollout(200, break_when_any_done=False)
    fb = EpisodeFeedbackTracker().extend(rollout)
    handed_out = torch.cat(teacher.handed_out)
    # one id per reset: the finished episodes, then the one still running (rollout ends without a reset)
    assert len(fb) >= 8 and len(handed_out) == len(fb) + int(~rollout["next", "done"][-1])
    torch.testing.assert_close(fb.goal_ids, handed_out[: len(fb)])
    assert set(fb.goal_ids.tolist()) == {0, 1, 2}
    torch.testing.assert_close(fb.goals, POOL_GOALS[fb.goal_ids])
    assert fb.success.tolist() == (fb.goal_ids == 0).tolist()
    torch.testing.assert_close(fb.task_goals, TASK_GOAL[:1].expand(len(fb), 2))  # the env's own goal


def test_feedback_goal_ids_through_a_batched_env():
    teacher = RecordingPool(POOL_GOALS)
    env = TransformedEnv(SerialEnv(2, short_maze), CurriculumGoalTransform(teacher))
    env.set_seed(0)
    torch.manual_seed(1)
    rollout = env.rollout(100, break_when_any_done=False)
    assert rollout.batch_size == (2, 100)
    fb = EpisodeFeedbackTracker().extend(rollout)
    assert set(fb.env_ids.tolist()) == {0, 1}
    torch.testing.assert_close(fb.goals, POOL_GOALS[fb.goal_ids])  # each env's id names its own goal
    assert fb.success.tolist() == (fb.goal_ids == 0).tolist()
    # every id handed out belongs to one episode: finished, or still running in an env
    assert len(torch.cat(teacher.handed_out)) == len(fb) + int((~rollout["next", "done"][:, -1]).sum())


# ---------------------------------------------------------------- CurriculumHook, no Trainer


class RecordingTeacher(GoalProposer):
    """Proposes the task goal; records what the hook hands it."""

    refresh_every = 2

    def __init__(self) -> None:
        super().__init__()
        self.feedback, self.contexts, self.is_ready = [], [], False

    def propose(self, task_goal, achieved_goal=None):
        return task_goal.clone()

    def update(self, feedback):
        self.feedback.append(feedback)
        return {"curriculum/episodes_seen": float(len(feedback))}

    def ready(self, ctx):
        return self.is_ready

    def refresh(self, ctx):
        self.contexts.append(ctx)
        return {"curriculum/refreshed": 1.0}


def batch(done, start: float = 0.0) -> TensorDict:
    """A ``[T]`` maze-shaped batch (6-d observation, 2-d goals); step t observes ``start + t``."""
    steps = start + torch.arange(len(done), dtype=torch.float32)
    return TensorDict({
        "observation": steps[:, None].expand(-1, 6).clone(), "achieved_goal": torch.zeros(len(done), 2),
        "desired_goal": steps[:, None].expand(-1, 2).clone(),
        "next": {"achieved_goal": torch.zeros(len(done), 2), "done": torch.tensor(done)[:, None],
                 "is_success": torch.zeros(len(done), dtype=torch.bool)},
    }, [len(done)])


def hook_for(teacher: GoalProposer, **kwargs) -> CurriculumHook:
    rb = make_her_replay_buffer(stored_reward, capacity=100)
    return CurriculumHook(teacher, rb, TrajectoryPool(10), lambda n: torch.zeros(n, 2), **kwargs)


def test_hook_gives_each_finished_episode_once_and_refreshes_on_schedule_when_ready():
    teacher = RecordingTeacher()
    hook = hook_for(teacher)
    hook.extend(batch([False, True, False, False]))
    hook.step(4)
    hook.extend(batch([True, False, True, False], start=4.0))  # 3 episodes finished, but not ready
    hook.step(8)
    assert [fb.lengths.tolist() for fb in teacher.feedback] == [[2], [3, 2]]
    assert [fb.goals[:, 0].tolist() for fb in teacher.feedback] == [[0.0], [2.0, 5.0]]  # first steps' goals
    assert all(fb.value_estimates is None for fb in teacher.feedback) and teacher.contexts == []
    teacher.is_ready = True
    hook.step(8)  # due since episode 2: refreshes now, with what the hook has
    hook.extend(batch([False, False, False, False], start=8.0))  # nothing finished: no update
    hook.step(12)  # 3 episodes, 1 since the refresh: not due
    hook.extend(batch([True, False, False, False], start=12.0))
    hook.step(16)  # 4 episodes: due
    hook.step(16)  # and not twice
    assert [fb.lengths.tolist() for fb in teacher.feedback] == [[2], [3, 2], [6]]
    assert [(c.episodes, c.env_steps, c.refreshes) for c in teacher.contexts] == [(3, 8, 0), (4, 16, 1)]
    assert all(c.pool is hook.pool and c.replay_buffer is hook.replay_buffer for c in teacher.contexts)
    metrics = hook.log(None)
    assert metrics["curriculum/refreshed"] == 1.0 and metrics["curriculum/episodes_seen"] == 1.0
    assert "curriculum/update_seconds" in metrics and hook.log(None) is None  # reported once


class ValueTeacher(RecordingTeacher):
    needs_values = True


def test_hook_refuses_a_teacher_that_needs_values_without_the_agent_loss():
    with pytest.raises(ValueError, match="ValueTeacher needs value estimates: give CurriculumHook the agent_loss"):
        hook_for(ValueTeacher())


class AIMTeacher(RecordingTeacher):
    needs_aim_potential = True


def test_hook_refuses_a_teacher_that_reads_the_aim_potential_without_it():
    from torchrl_dicurl.modules import AIMPotential

    with pytest.raises(ValueError, match="AIMTeacher reads the AIM potential: give CurriculumHook the aim_potential"):
        hook_for(AIMTeacher())
    potential = AIMPotential(2)
    assert hook_for(AIMTeacher(), aim_potential=potential).context().aim_potential is potential


def test_hook_adds_the_agents_values_for_a_teacher_that_needs_them(sac_loss):
    teacher = ValueTeacher()
    hook_for(teacher, agent_loss=sac_loss).extend(batch([False, True, False, True]))
    (fb,) = teacher.feedback
    with torch.no_grad():
        expected = agent_q_value(sac_loss, fb.initial_observations, fb.goals).squeeze(-1)
    assert fb.value_estimates.shape == (2,)
    torch.testing.assert_close(fb.value_estimates, expected)
