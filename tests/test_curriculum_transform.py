"""CurriculumGoalTransform on single, batched (serial / parallel, on top / inside) envs.

Covers the goal id it carries, and the defaults it reads from the env under it: the
gymnasium env's own ``distance_threshold`` and ``compute_reward`` (this library's mazes,
gymnasium-robotics' FetchReach and PointMaze), an explicit value always winning.
"""
from __future__ import annotations

import multiprocessing
import warnings
from collections import deque

import gymnasium_robotics  # noqa: F401  (registers FetchReach-v4 and PointMaze_* with gymnasium)
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import Compose, DoubleToFloat, EnvBase, GymEnv, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_dicurl.curriculum import FinalStateGoalProposer, GoalProposer, PassThroughGoalProposer, PoolGoalProposer
from torchrl_dicurl.envs import gym_unwrapped
from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion
from torchrl_dicurl.transforms import CurriculumGoalTransform, sparse_goal_reward
from torchrl_dicurl.transforms.curriculum import _tensor_reward, finite_goal_bounds, goal_reached

ENV_GOAL = (3.0, 3.0)
FAR = (-4.0, 4.0)
# Spawned workers take ~30 s to import torch on 2 cores, forked ones under a second; shared
# memory reaches both the same way. One test keeps the default start (pickled arguments).
FAST_START = "fork" if "fork" in multiprocessing.get_all_start_methods() else None


class TinyGoalEnv(EnvBase):
    """A 2-D point, ``pos += 0.5 * action`` from the origin, with its own fixed goal.

    Like the mazes it rewards ``-(d > 0.5)`` and terminates on *its own* goal; unlike them
    it has no ``is_success`` key, so the transform must add one.
    """

    def __init__(self, goal: tuple[float, float] = ENV_GOAL) -> None:
        super().__init__(batch_size=torch.Size([]))
        self.goal = torch.tensor(goal)
        self.pos = torch.zeros(2)
        box = {"low": -5.0, "high": 5.0, "shape": (2,)}
        self.observation_spec = Composite(
            observation=Unbounded(shape=(2,)), achieved_goal=Bounded(**box), desired_goal=Bounded(**box)
        )
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(2,))
        self.reward_spec = Unbounded(shape=(1,))

    def _obs(self) -> dict:
        return {"observation": self.pos.clone(), "achieved_goal": self.pos.clone(), "desired_goal": self.goal.clone()}

    def _reset(self, tensordict):
        self.pos = torch.zeros(2)
        return TensorDict(self._obs(), batch_size=[])

    def _step(self, tensordict):
        self.pos = (self.pos + 0.5 * tensordict["action"]).clamp(-5.0, 5.0)
        success = ((self.pos - self.goal).norm() <= 0.5).reshape(1)
        out = TensorDict(self._obs(), batch_size=[])
        out.update({"reward": torch.where(success, 0.0, -1.0), "terminated": success, "done": success.clone()})
        return out

    def _set_seed(self, seed):
        return seed


class QueueProposer(GoalProposer):
    """Hands out the given goals in order and records the task goals it was asked about."""

    def __init__(self, goals) -> None:
        super().__init__()
        self.goals = deque(torch.as_tensor(goals, dtype=torch.float32))
        self.calls: list[torch.Tensor] = []

    def propose(self, task_goal, achieved_goal=None):
        self.calls.append(task_goal.clone())
        return torch.stack([self.goals.popleft() for _ in range(len(task_goal))])


class FixedProposer(GoalProposer):
    def __init__(self, goal) -> None:
        super().__init__()
        self.goal = torch.tensor(goal)

    def propose(self, task_goal, achieved_goal=None):
        return self.goal.expand_as(task_goal).clone()


class AtStart(GoalProposer):
    """The achieved goal at reset: reached at once."""

    def propose(self, task_goal, achieved_goal=None):
        return achieved_goal.clone()


def make_curriculum_env(proposer: GoalProposer, **kwargs) -> TransformedEnv:
    """Module-level so that ParallelEnv workers can build it.

    TinyGoalEnv is no gymnasium env, so it has no success radius to read: give the mazes' 0.5.
    """
    kwargs.setdefault("distance_threshold", 0.5)
    return TransformedEnv(TinyGoalEnv(), CurriculumGoalTransform(proposer, **kwargs))


def make_maze_curriculum_env(proposer: GoalProposer) -> TransformedEnv:
    """A library maze with the transform's defaults (module-level, for ParallelEnv workers)."""
    from torchrl_dicurl.envs import make_env

    return make_env("PointUMaze").append_transform(CurriculumGoalTransform(proposer))


def make_gym_goal_env(name: str, max_steps: int = 20, **kwargs) -> TransformedEnv:
    """A gymnasium-robotics goal env as a user would wrap it (no library code)."""
    return TransformedEnv(GymEnv(name, **kwargs), Compose(DoubleToFloat(), StepCounter(max_steps)))


def constant_policy(action):
    action = torch.tensor(action)

    def policy(td):
        return td.set("action", action.expand(*td.batch_size, 2).clone())

    return policy


def make_maze(**kwargs):
    from torchrl_dicurl.envs import make_env

    return make_env("PointUMaze", seed=0, **kwargs)


# ----------------------------------------------------------------------------- single env
@pytest.mark.parametrize("base", ["tiny", "maze"])
def test_check_env_specs_single(base):
    # a curriculum goal inside the env's desired-goal box (the mazes': [-2, 10]^2)
    goal = FAR if base == "tiny" else (8.0, 0.0)
    transform = CurriculumGoalTransform(FixedProposer(goal), distance_threshold=0.5 if base == "tiny" else None)
    env = TransformedEnv(TinyGoalEnv(), transform) if base == "tiny" else make_maze().append_transform(transform)
    check_env_specs(env)
    assert env.observation_spec["task_goal"] == env.observation_spec["desired_goal"]
    assert "desired_goal" in env.full_state_spec.keys()
    assert "is_success" in env.observation_spec.keys()


def test_reset_writes_curriculum_goal_and_task_goal():
    proposer = QueueProposer([[1.0, -1.0]])
    td = make_curriculum_env(proposer).reset()
    torch.testing.assert_close(td["desired_goal"], torch.tensor([1.0, -1.0]))
    torch.testing.assert_close(td["task_goal"], torch.tensor(ENV_GOAL))
    assert len(proposer.calls) == 1
    torch.testing.assert_close(proposer.calls[0], torch.tensor([ENV_GOAL]))  # (n, d) task goals
    assert td["is_success"].shape == (1,) and not td["is_success"].any()


def test_rollout_keeps_curriculum_goal_and_recomputes_reward():
    env = make_curriculum_env(FixedProposer(FAR))
    td = env.rollout(6, constant_policy([1.0, 1.0]), break_when_any_done=False)
    # the agent walks onto the env's own goal (3, 3) at step 6 -- not the curriculum goal
    assert (td["next", "achieved_goal"][-1] == torch.tensor(ENV_GOAL)).all()
    torch.testing.assert_close(td["next", "desired_goal"], torch.tensor(FAR).expand(6, 2))
    torch.testing.assert_close(td["next", "task_goal"], torch.tensor(ENV_GOAL).expand(6, 2))
    assert (td["next", "reward"] == -1.0).all()
    assert not td["next", "is_success"].any()
    assert not td["next", "terminated"].any() and not td["next", "done"].any()  # env's own end overridden


def test_success_and_termination_on_curriculum_goal():
    env = make_curriculum_env(FixedProposer([1.0, 0.0]))
    td = env.rollout(10, constant_policy([1.0, 0.0]))
    # steps to x = 0.5 (within 0.5 of the goal): success and the episode ends there
    assert td.shape == (1,)
    assert td["next", "reward"].item() == 0.0
    assert td["next", "is_success"].all() and td["next", "terminated"].all() and td["next", "done"].all()


def test_no_termination_when_disabled_by_flag():
    env = make_curriculum_env(FixedProposer([0.0, 0.0]), terminate_on_success=False)
    td = env.rollout(4, constant_policy([0.0, 0.0]))
    assert td.shape == (4,)
    assert td["next", "is_success"].all() and (td["next", "reward"] == 0).all()
    assert not td["next", "terminated"].any() and not td["next", "done"].any()


def test_custom_reward_fn():
    def dense(ag, g):
        return -(ag - g).norm(dim=-1, keepdim=True)

    env = make_curriculum_env(FixedProposer(FAR), reward_fn=dense)
    td = env.rollout(3, constant_policy([1.0, 0.0]))
    expected = -(td["next", "achieved_goal"] - torch.tensor(FAR)).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(td["next", "reward"], expected)


def test_compose_with_step_counter_truncation():
    transform = CurriculumGoalTransform(FixedProposer(FAR), distance_threshold=0.5)
    env = TransformedEnv(TinyGoalEnv(), Compose(StepCounter(max_steps=3), transform))
    check_env_specs(env)
    td = env.rollout(10, constant_policy([0.0, 0.0]))
    assert td.shape == (3,)
    assert td["next", "truncated"][-1].all() and td["next", "done"][-1].all()
    assert not td["next", "terminated"].any()


def test_disabled_leaves_env_goal_and_reward():
    proposer = QueueProposer([])
    # a reward and radius unlike the env's, so that applying them would show
    transform = CurriculumGoalTransform(proposer, reward_fn=lambda ag, g: ag[..., :1] + 5, distance_threshold=0.1)
    env = TransformedEnv(TinyGoalEnv(goal=(0.7, 0.0)), transform)
    plain = TinyGoalEnv(goal=(0.7, 0.0))
    with transform.disabled():
        assert not transform.enabled
        td = env.rollout(5, constant_policy([1.0, 0.0]))
    assert transform.enabled
    ref = plain.rollout(5, constant_policy([1.0, 0.0]))
    assert proposer.calls == []
    assert td.shape == ref.shape == (1,)  # the env's own termination
    for key in ["desired_goal", ("next", "desired_goal"), ("next", "reward"), ("next", "done"), ("next", "terminated")]:
        torch.testing.assert_close(td[key], ref[key])
    torch.testing.assert_close(td["task_goal"], td["desired_goal"])
    torch.testing.assert_close(td["next", "task_goal"], td["next", "desired_goal"])
    # the env has no success key: it is computed against the env's goal, with the transform's radius
    assert td["next", "is_success"].tolist() == [[False]]


def test_disabled_on_maze_matches_plain_maze():
    transform = CurriculumGoalTransform(FixedProposer([0.0, 0.0]), reward_fn=lambda ag, g: ag[..., :1] + 5)
    env = make_maze().append_transform(transform)
    torch.manual_seed(0)
    actions = torch.rand(8, 2) * 2 - 1

    def policy_from(actions):
        it = iter(actions)
        return lambda td: td.set("action", next(it))

    with transform.disabled():
        env.set_seed(0)
        td = env.rollout(8, policy_from(actions), break_when_any_done=False)
    plain = make_maze()
    plain.set_seed(0)
    ref = plain.rollout(8, policy_from(actions), break_when_any_done=False)
    for key in [("next", "desired_goal"), ("next", "reward"), ("next", "is_success"), ("next", "done")]:
        torch.testing.assert_close(td[key], ref[key])
    # enabled: a curriculum goal at the maze start is reached at once, in the env's dtype/shape
    td = env.reset()
    assert td["is_success"].shape == () and td["is_success"].dtype == torch.bool and td["is_success"]
    td = env.step(td.set("action", torch.zeros(2)))
    assert td["next", "terminated"].all() and td["next", "is_success"]
    assert td["next", "reward"].item() == pytest.approx(td["next", "achieved_goal"][0].item() + 5)


# ----------------------------------------------------------------------------- goal ids
POOL = [[1.0, 1.0], [2.0, -2.0], [-3.0, 0.5], [4.0, 4.0]]


def pool_proposer(pool=POOL) -> PoolGoalProposer:
    proposer = PoolGoalProposer(2, goal_low=-5.0, goal_high=5.0, noise_std=0.0)
    if pool is not None:
        proposer.set_pool(torch.tensor(pool))
    return proposer


def assert_ids_name_pool_goals(td, pool) -> None:
    """Each step's goal id (root and next) is the pool slot of that step's curriculum goal."""
    pool = torch.tensor(pool)
    for prefix in ((), ("next",)) if "next" in td.keys() else ((),):
        ids = td[(*prefix, "curriculum_goal_id")]
        assert ids.dtype == torch.int64 and ids.shape == (*td.batch_size, 1)
        assert ((ids >= 0) & (ids < len(pool))).all()
        torch.testing.assert_close(td[(*prefix, "desired_goal")], pool[ids.squeeze(-1)])


def test_goal_id_spec_is_int64_per_env():
    env = make_curriculum_env(pool_proposer())
    spec = env.observation_spec["curriculum_goal_id"]
    assert spec.dtype == torch.int64 and spec.shape == (1,)
    assert env.full_state_spec["curriculum_goal_id"].dtype == torch.int64
    transform = CurriculumGoalTransform(pool_proposer(), distance_threshold=0.5)
    batched = TransformedEnv(SerialEnv(3, TinyGoalEnv), transform)
    assert batched.observation_spec["curriculum_goal_id"].shape == (3, 1)


def test_goal_id_is_the_pool_slot_carried_through_every_step():
    torch.manual_seed(0)
    transform = CurriculumGoalTransform(pool_proposer(), distance_threshold=0.5)
    env = TransformedEnv(TinyGoalEnv(), Compose(StepCounter(max_steps=3), transform))
    td = env.rollout(12, constant_policy([0.0, 0.0]), break_when_any_done=False)  # 4 episodes
    assert_ids_name_pool_goals(td, POOL)
    torch.testing.assert_close(td["next", "curriculum_goal_id"], td["curriculum_goal_id"])
    episode_ids = td["curriculum_goal_id"].reshape(4, 3)
    assert (episode_ids == episode_ids[:, :1]).all()  # one id per episode, from its reset
    assert len(episode_ids[:, 0].unique()) > 1  # and a new draw at each reset


def test_goal_id_is_minus_one_for_task_goals_and_when_disabled():
    proposer = pool_proposer(pool=None)  # empty pool: the task goal (Algorithm 2, line 3)
    env = make_curriculum_env(proposer)
    td = env.rollout(3, constant_policy([0.0, 0.0]))
    assert (td["curriculum_goal_id"] == -1).all() and (td["next", "curriculum_goal_id"] == -1).all()
    proposer.set_pool(torch.tensor(POOL))
    with env.transform.disabled():
        td = env.rollout(3, constant_policy([0.0, 0.0]))
    assert (td["curriculum_goal_id"] == -1).all() and (td["next", "curriculum_goal_id"] == -1).all()
    torch.testing.assert_close(td["desired_goal"], torch.tensor(ENV_GOAL).expand(3, 2))
    assert (make_curriculum_env(FixedProposer(FAR)).reset()["curriculum_goal_id"] == -1).all()  # no ids


def test_goal_id_partial_reset_in_batched_env():
    torch.manual_seed(0)
    env = TransformedEnv(SerialEnv(3, TinyGoalEnv), CurriculumGoalTransform(pool_proposer(), distance_threshold=0.5))
    td = env.reset()
    assert_ids_name_pool_goals(td, POOL)
    kept = td["curriculum_goal_id"].clone()
    for _ in range(10):  # until env 1 draws another slot
        td["_reset"] = torch.tensor([[False], [True], [False]])
        td = env.reset(td)
        assert_ids_name_pool_goals(td, POOL)
        assert td["curriculum_goal_id"][[0, 2]].tolist() == kept[[0, 2]].tolist()
        if td["curriculum_goal_id"][1] != kept[1]:
            break
    else:
        pytest.fail("env 1 never drew another pool slot")
    td = env.rollout(2, constant_policy([0.0, 0.0]), break_when_any_done=False, tensordict=td, auto_reset=False)
    assert_ids_name_pool_goals(td, POOL)


# ----------------------------------------------------------------------------- batched envs
GOALS = [[1.0, 1.0], [2.0, 2.0], [-1.0, -2.0], [4.0, -4.0], [0.0, 3.0]]


def make_batched(where: str, proposer: GoalProposer) -> EnvBase:
    if where == "on_top":
        return TransformedEnv(SerialEnv(3, TinyGoalEnv), CurriculumGoalTransform(proposer, distance_threshold=0.5))
    return SerialEnv(3, lambda: make_curriculum_env(proposer))


@pytest.mark.parametrize("where", ["on_top", "inside"])
def test_serial_env_specs_and_partial_reset(where):
    check_env_specs(make_batched(where, PassThroughGoalProposer()))
    proposer = QueueProposer(GOALS)
    env = make_batched(where, proposer)
    td = env.reset()
    torch.testing.assert_close(td["desired_goal"], torch.tensor(GOALS[:3]))
    td["_reset"] = torch.tensor([[False], [True], [False]])
    td = env.reset(td)
    torch.testing.assert_close(td["desired_goal"], torch.tensor([GOALS[0], GOALS[3], GOALS[2]]))
    torch.testing.assert_close(td["task_goal"], torch.tensor(ENV_GOAL).expand(3, 2))
    # the proposer was asked only about the env being reset
    assert [len(c) for c in proposer.calls][-1] == 1


def test_auto_reset_in_batched_env_only_renews_finished_env():
    # env 0's curriculum goal is at the start: it succeeds at step 1 and auto-resets
    proposer = QueueProposer([[0.0, 0.0], FAR, GOALS[4]])
    env = TransformedEnv(SerialEnv(2, TinyGoalEnv), CurriculumGoalTransform(proposer, distance_threshold=0.5))
    td = env.reset()
    td, td_next = env.step_and_maybe_reset(constant_policy([0.0, 0.0])(td))
    assert td["next", "done"].squeeze(-1).tolist() == [True, False]
    torch.testing.assert_close(td["next", "desired_goal"], torch.tensor([[0.0, 0.0], FAR]))
    torch.testing.assert_close(td_next["desired_goal"], torch.tensor([GOALS[4], FAR]))
    assert [len(c) for c in proposer.calls] == [2, 1]


def test_parallel_env_on_top_partial_and_auto_reset():
    proposer = QueueProposer([[0.0, 0.0], FAR, GOALS[4], GOALS[3]])
    transform = CurriculumGoalTransform(  # the workers' envs are out of reach: give both
        proposer, distance_threshold=0.5, reward_fn=lambda ag, g: sparse_goal_reward(ag, g, 0.5)
    )
    env = TransformedEnv(ParallelEnv(2, TinyGoalEnv, mp_start_method=FAST_START), transform)
    try:
        td = env.reset()
        torch.testing.assert_close(td["desired_goal"], torch.tensor([[0.0, 0.0], FAR]))
        # env 0 reaches its curriculum goal at once: the collector path renews env 0 only
        td, td_next = env.step_and_maybe_reset(constant_policy([0.0, 0.0])(td))
        assert td["next", "done"].squeeze(-1).tolist() == [True, False]
        torch.testing.assert_close(td_next["desired_goal"], torch.tensor([GOALS[4], FAR]))
        td_next["_reset"] = torch.tensor([[False], [True]])
        td_next = env.reset(td_next)
        torch.testing.assert_close(td_next["desired_goal"], torch.tensor([GOALS[4], GOALS[3]]))
        assert [len(c) for c in proposer.calls] == [2, 1, 1]
        env.transform.proposer = PassThroughGoalProposer()
        check_env_specs(env)
    finally:
        env.close()


def test_parallel_env_workers_see_refreshed_pool():
    torch.manual_seed(0)
    diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=2, hidden_dim=8), n_steps=3)
    proposer = FinalStateGoalProposer(diffusion, goal_low=-5.0, goal_high=5.0, noise_std=0.0)
    proposer.share_memory()
    # a list of kwargs: ParallelEnv deep-copies a single dict, which would unshare the pool
    env = ParallelEnv(2, make_curriculum_env, create_env_kwargs=[{"proposer": proposer}] * 2)
    try:
        env.set_seed(0)
        check_env_specs(env)
        td = env.reset()
        torch.testing.assert_close(td["desired_goal"], torch.tensor(ENV_GOAL).expand(2, 2))  # empty pool
        proposer.select(torch.randn(3, 2))  # training side, main process: refills the pool in place
        td = env.reset()
        goals = td["desired_goal"]
        assert ((goals[:, None] == proposer.pool[None]).all(-1).any(-1)).all()
        rollout = env.rollout(3, constant_policy([0.0, 0.0]), break_when_any_done=False)
        # each step carries its curriculum goal into next (an env may succeed and renew it)
        torch.testing.assert_close(rollout["next", "desired_goal"], rollout["desired_goal"])
        assert ((rollout["desired_goal"][..., None, :] == proposer.pool).all(-1).any(-1)).all()
        # partial reset: only worker 1 draws a new goal, worker 0 keeps its own
        proposer.set_pool(torch.tensor([[-3.0, -3.0]]))
        td = rollout[:, -1]["next"].clone()
        kept = td["desired_goal"][0].clone()
        td["_reset"] = torch.tensor([[False], [True]])
        td = env.reset(td)
        torch.testing.assert_close(td["desired_goal"][0], kept)
        torch.testing.assert_close(td["desired_goal"][1], torch.tensor([-3.0, -3.0]))
    finally:
        env.close()


def test_parallel_env_workers_see_noise_std_changes():
    # proposers live in the workers; the main process sets the pool and the noise in place
    proposer = PoolGoalProposer(2, goal_low=-2.0, goal_high=10.0, noise_std=0.5)
    proposer.share_memory()
    env = ParallelEnv(2, make_maze_curriculum_env, create_env_kwargs=[{"proposer": proposer}] * 2,
                      mp_start_method=FAST_START)
    try:
        env.set_seed(0)
        td = env.reset()  # the workers have started
        torch.testing.assert_close(td["desired_goal"], torch.tensor([[0.0, 8.0]] * 2))  # empty pool: task goal
        assert (td["curriculum_goal_id"] == -1).all()
        pool = torch.tensor([[4.0, 0.0], [8.0, 0.0]])
        proposer.set_pool(pool)
        proposer.noise_std = 0.0
        for _ in range(3):
            td = env.reset()
            ids = td["curriculum_goal_id"].squeeze(-1)
            assert torch.equal(td["desired_goal"], pool[ids])  # exactly pool goals
        proposer.noise_std = 0.5
        td = env.reset()
        ids = td["curriculum_goal_id"].squeeze(-1)
        assert ((td["desired_goal"] - pool[ids]).abs() > 1e-4).all()  # noisy again
    finally:
        env.close()


# ----------------------------------------------------------------------------- the env's own defaults
def test_library_maze_defaults_are_its_own_sparse_reward_and_radius():
    # the same numbers as the mazes' reward -(d > 0.5) and success d <= 0.5, in float32
    class Beside(GoalProposer):  # goals 0.45, 0.55, 0.3, 0.8 beside the start, in turn
        offsets = deque([0.45, 0.55, 0.3, 0.8])

        def propose(self, task_goal, achieved_goal=None):
            self.offsets.rotate(-1)
            return achieved_goal + torch.tensor([self.offsets[-1], 0.0])

    def run(**kwargs):
        transform = CurriculumGoalTransform(Beside(), **kwargs)
        env = make_maze(terminate_on_success=False).append_transform(transform)
        return transform, env.rollout(120, lambda td: td.set("action", torch.zeros(2)), break_when_any_done=False)

    transform, td = run()  # the point stands still: success at once, or never in the episode
    assert transform.distance_threshold == 0.5
    distance = (td["next", "achieved_goal"] - td["next", "desired_goal"]).norm(dim=-1)
    assert td["next", "reward"].dtype == torch.float32
    torch.testing.assert_close(td["next", "reward"], -(distance > 0.5).float().unsqueeze(-1), rtol=0, atol=0)
    assert td["next", "is_success"].tolist() == (distance <= 0.5).tolist()
    assert td["next", "is_success"].sum() == 2 and td["next", "terminated"].sum() == 2  # the 0.45 and 0.3 goals
    # identical, bit for bit, to the explicit mazes' settings
    _, explicit = run(distance_threshold=0.5, reward_fn=lambda ag, g: sparse_goal_reward(ag, g, 0.5))
    for key in [("next", "reward"), ("next", "is_success"), ("next", "done"), ("next", "desired_goal")]:
        assert torch.equal(td[key], explicit[key]), key


def test_library_maze_dense_reward_is_the_envs_own():
    env = make_maze(reward_type="dense").append_transform(CurriculumGoalTransform(FixedProposer([1.0, 1.0])))
    td = env.rollout(3, lambda td: td.set("action", torch.tensor([0.5, 0.1])))
    distance = (td["next", "achieved_goal"] - torch.tensor([1.0, 1.0])).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(td["next", "reward"], -distance)


def test_serial_env_on_top_reads_the_first_envs_radius():
    from torchrl_dicurl.envs import make_env

    transform = CurriculumGoalTransform(FixedProposer([0.0, 0.0]))
    env = TransformedEnv(SerialEnv(2, lambda: make_env("PointUMaze")), transform)
    td = env.rollout(2, lambda td: td.set("action", torch.zeros(2, 2)))
    assert transform.distance_threshold == 0.5
    assert td["next", "is_success"].all() and (td["next", "reward"] == 0).all()


def test_fetch_reach_keeps_its_own_reward_and_threshold():
    env = make_gym_goal_env("FetchReach-v4")
    transform = CurriculumGoalTransform(PassThroughGoalProposer(), terminate_on_success=False)
    env.append_transform(transform)
    env.set_seed(0)
    start = env.reset()["achieved_goal"]
    # a curriculum goal 3 cm from the gripper: within Fetch's 0.05, outside the mazes' 0.5 it
    # would also count, so also one 8 cm away, which only Fetch's radius refuses
    for offset, success in ((0.03, True), (0.08, False)):
        transform.proposer = FixedProposer((start + torch.tensor([offset, 0.0, 0.0])).tolist())
        td = env.rollout(5, lambda td: td.set("action", torch.zeros(4)))
        assert transform.distance_threshold == 0.05
        expected = gym_unwrapped(env).compute_reward(
            td["next", "achieved_goal"].numpy(), td["next", "desired_goal"].numpy(), {})
        np.testing.assert_array_equal(td["next", "reward"].squeeze(-1).numpy(), expected)
        assert td["next", "is_success"].all() == success and td["next", "reward"].eq(0).all() == success


def test_explicit_threshold_and_reward_win_over_the_envs():
    env = make_gym_goal_env("FetchReach-v4")
    env.set_seed(0)
    start = env.reset()["achieved_goal"]
    goal = (start + torch.tensor([0.08, 0.0, 0.0])).tolist()
    transform = CurriculumGoalTransform(
        FixedProposer(goal), distance_threshold=0.1, reward_fn=lambda ag, g: torch.full((*ag.shape[:-1], 1), 7.0)
    )
    env.append_transform(transform)
    td = env.rollout(3, lambda td: td.set("action", torch.zeros(4)))
    assert transform.distance_threshold == 0.1
    assert td["next", "is_success"].all() and (td["next", "reward"] == 7).all()


def test_gymnasium_point_maze_without_radius_raises_then_keeps_its_reward():
    transform = CurriculumGoalTransform(PassThroughGoalProposer())
    env = make_gym_goal_env("PointMaze_UMaze-v3").append_transform(transform)
    with pytest.raises(ValueError, match=r"PointMaze_UMaze-v3 .*no `distance_threshold`.*distance_threshold=\.\.\."):
        env.reset()
    transform.distance_threshold = 0.45
    transform.proposer = AtStart()  # reached at once
    td = env.rollout(2, lambda td: td.set("action", torch.zeros(2)), break_when_any_done=False)
    assert (td["next", "reward"] == 1).all()  # gymnasium-robotics' maze reward: 1 on success, not 0
    assert td["next", "is_success"].all()


def test_no_radius_anywhere_raises_at_first_use():
    transform = CurriculumGoalTransform(FixedProposer(FAR))
    env = TransformedEnv(TinyGoalEnv(), transform)  # building it is fine
    with pytest.raises(ValueError, match=r"the TinyGoalEnv .*distance_threshold=\.\.\."):
        env.reset()
    env = TransformedEnv(ParallelEnv(2, TinyGoalEnv, mp_start_method=FAST_START))
    env.append_transform(CurriculumGoalTransform(FixedProposer(FAR)))
    try:
        with pytest.raises(ValueError, match=r"the ParallelEnv .*distance_threshold="):
            env.reset()
        # given a radius it runs, but warns that the workers' own rewards are out of reach
        env.transform[-1].distance_threshold = 0.5
        with pytest.warns(UserWarning, match="cannot read the reward .* pass reward_fn="):
            env.rollout(2, constant_policy([0.0, 0.0]))
    finally:
        env.close()
    with pytest.raises(ValueError, match="distance_threshold must be >= 0"):
        CurriculumGoalTransform(FixedProposer(FAR), distance_threshold=-1.0)


def test_unbounded_goal_spec_and_proposer_warn_once():
    env = make_gym_goal_env("FetchReach-v4")  # desired_goal: Box(-inf, inf)
    with pytest.warns(UserWarning, match="no finite bounds .* PoolGoalProposer has no goal_low"):
        env.append_transform(CurriculumGoalTransform(PoolGoalProposer(3), terminate_on_success=False))
        env.observation_spec
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env.rollout(2)  # once per transform
        # bounds on either side: nothing to say
        bounded = PoolGoalProposer(3, goal_low=0.0, goal_high=2.0)
        make_gym_goal_env("FetchReach-v4").append_transform(CurriculumGoalTransform(bounded)).observation_spec
        make_maze().append_transform(CurriculumGoalTransform(PoolGoalProposer(2))).observation_spec
        not_a_pool = CurriculumGoalTransform(FixedProposer([0.0] * 3))
        make_gym_goal_env("FetchReach-v4").append_transform(not_a_pool).observation_spec


# ----------------------------------------------------------------------------- errors
class BadProposer(GoalProposer):
    def __init__(self, out) -> None:
        super().__init__()
        self.out = out

    def propose(self, task_goal, achieved_goal=None):
        return self.out


@pytest.mark.parametrize(
    ("out", "match"),
    [
        (torch.zeros(2, 2), r"BadProposer.propose returned shape \(2, 2\), expected \(1, 2\)"),
        (torch.zeros(1, 3), r"returned shape \(1, 3\), expected \(1, 2\)"),
        (torch.tensor([[float("nan"), 0.0]]), "non-finite"),
    ],
)
def test_bad_proposer_output_raises(out, match):
    with pytest.raises(ValueError, match=match):
        make_curriculum_env(BadProposer(out)).reset()


def test_missing_keys_raise_naming_the_key():
    env = make_curriculum_env(FixedProposer(FAR), achieved_goal_key="ag")
    with pytest.raises(ValueError, match="'ag'"):
        env.reset()
    env = make_curriculum_env(FixedProposer(FAR))
    td = env.reset().exclude("desired_goal")
    with pytest.raises(ValueError, match=r"'desired_goal' in the root"):
        env.step(constant_policy([0.0, 0.0])(td))
    env = make_curriculum_env(FixedProposer(FAR), reward_fn=lambda ag, g: torch.zeros(3))
    with pytest.raises(ValueError, match=r"reward_fn returned shape \(3,\), expected .* \(1,\)"):
        env.rollout(2)
    with pytest.raises(ValueError, match="unknown keys"):
        CurriculumGoalTransform(FixedProposer(FAR)).set_keys(goal="g")


def test_not_a_replay_buffer_transform():
    transform = CurriculumGoalTransform(FixedProposer(FAR))
    td = TensorDict({"desired_goal": torch.zeros(4, 2), "achieved_goal": torch.ones(4, 2)}, batch_size=[4])
    with pytest.raises(NotImplementedError, match="only works inside an env"):
        transform(td)
    out = transform.inv(td)
    torch.testing.assert_close(out["desired_goal"], td["desired_goal"])


def test_transform_state_dict_holds_the_proposer_pool():
    diffusion = GoalDiffusion(GoalDenoiser(goal_dim=2, state_dim=2, hidden_dim=8), n_steps=2)
    proposer = FinalStateGoalProposer(diffusion, goal_low=-5.0, goal_high=5.0)
    proposer.set_pool(torch.ones(2, 2))
    env = make_curriculum_env(proposer)
    state = env.transform.state_dict()
    assert int(state["proposer.pool_size"]) == 2
    torch.testing.assert_close(state["proposer._pool"][:2], torch.ones(2, 2))


@pytest.mark.parametrize("low, high", [(-1.0, float("inf")), (-float("inf"), 1.0)])
def test_goal_bounds_are_used_only_when_both_are_finite(low, high):
    assert finite_goal_bounds(Bounded(low=low, high=high, shape=(2,))) is None
    low_, high_ = finite_goal_bounds(Bounded(low=-1.0, high=1.0, shape=(2,)))
    assert low_.tolist() == [-1.0, -1.0] and high_.tolist() == [1.0, 1.0]


@pytest.mark.parametrize("batch", [(), (5,), (2, 5)])
def test_an_envs_compute_reward_is_applied_per_transition_on_any_batch(batch):
    import gymnasium as gym

    env = gym.make("FetchReach-v4")
    reward = _tensor_reward(env.unwrapped.compute_reward)
    env.close()
    gen = torch.Generator().manual_seed(0)
    achieved = torch.rand(*batch, 3, generator=gen) * 0.1
    goal = torch.rand(*batch, 3, generator=gen) * 0.1
    expected = -((achieved - goal).norm(dim=-1, keepdim=True) > 0.05).float()  # FetchReach: 0.05
    torch.testing.assert_close(reward(achieved, goal).float(), expected)


def test_constructor_keys_are_the_keys_in_use():
    transform = CurriculumGoalTransform(FixedProposer(FAR), desired_goal_key="goal", achieved_goal_key="ag",
                                        task_goal_key="task", reward_key="r", success_key="ok")
    keys = transform.keys
    assert (keys.desired_goal, keys.achieved_goal, keys.task_goal, keys.reward, keys.success) == (
        "goal", "ag", "task", "r", "ok")
    assert transform.in_keys == ["ag", "goal"]
    assert transform.out_keys == ["goal", "task", "curriculum_goal_id"]


def test_set_keys_keeps_the_keys_set_before():
    transform = CurriculumGoalTransform(FixedProposer(FAR)).set_keys(desired_goal="goal")
    transform.set_keys(reward="r")
    assert (transform.keys.desired_goal, transform.keys.reward) == ("goal", "r")


def test_goal_reached_default_radius_is_half_a_unit():
    achieved = torch.tensor([[0.45, 0.0], [0.55, 0.0]])
    assert goal_reached(achieved, torch.zeros(2, 2)).squeeze(-1).tolist() == [True, False]
