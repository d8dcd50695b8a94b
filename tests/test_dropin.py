"""DiCuRLCurriculum on three gymnasium-robotics goal envs the library has never seen.

``PointMaze_Medium-v3``, ``AntMaze_UMaze-v5`` and ``FetchReach-v4``, each wrapped as a user
would (``GymEnv`` + ``DoubleToFloat`` + ``StepCounter``), with a plain TorchRL SAC loss.
One tiny run per env (a few hundred random steps, tiny networks, a forced refresh) is shared
by the tests: it must run, keep the env's own reward and success radius, and change the
training goals once refreshed.
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import gymnasium_robotics  # noqa: F401  (registers the envs with gymnasium)
import numpy as np
import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.envs import Compose, DoubleToFloat, GymEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import RandomPolicy
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_dicurl import DiCuRLCurriculum
from torchrl_dicurl.envs import make_env

STEPS, FRAMES_PER_BATCH, EPISODE_STEPS = 300, 50, 50
TINY = {
    "refresh_every": 3, "pool_trajectories": 10, "n_desired_goals": 8, "diffusion_steps": 3,
    "denoiser_hidden_dim": 16, "diffusion_iterations": 2, "diffusion_batch_size": 64,
    "aim_every_steps": 100, "aim_iterations": 2, "aim_batch_size": 32, "buffer_capacity": 1000,
}
ENVS = {
    # gymnasium-robotics' mazes hard-code their 0.45 radius: the user passes it. PointMaze
    # gets no goal bounds (its goal spec has none either: goals are left unclipped).
    "PointMaze_Medium-v3": {"distance_threshold": 0.45},
    "AntMaze_UMaze-v5": {"distance_threshold": 0.45, "goal_low": -6.0, "goal_high": 6.0},
    # Fetch has its own 0.05 and runs on after success; the authors' Fetch goals have no noise
    "FetchReach-v4": {"terminate_on_success": False, "goal_noise": 0.0,
                      "goal_low": [1.05, 0.4, 0.3], "goal_high": [1.65, 1.1, 0.9]},
}


def goal_env(name: str) -> TransformedEnv:
    return TransformedEnv(GymEnv(name), Compose(DoubleToFloat(), StepCounter(max_steps=EPISODE_STEPS)))


def gym_of(env: TransformedEnv):
    return env.base_env._env.unwrapped


def sac_loss(env: TransformedEnv) -> SACLoss:
    """A tiny goal-conditioned SAC, plain TorchRL."""
    spec = env.observation_spec
    in_dim = spec["observation"].shape[-1] + spec["desired_goal"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    actor = ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(MLP(in_features=in_dim, out_features=2 * act_dim, num_cells=[16]),
                             in_keys=["observation", "desired_goal"], out_keys=["param"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"], spec=env.action_spec, distribution_class=TanhNormal,
        distribution_kwargs={"low": env.action_spec.space.low, "high": env.action_spec.space.high},
        return_log_prob=True,
    )
    qvalue = ValueOperator(MLP(in_features=in_dim + act_dim, out_features=1, num_cells=[16]),
                           in_keys=["observation", "desired_goal", "action"])
    loss = SACLoss(actor, qvalue)
    SoftUpdate(loss, tau=0.005)  # registers with the loss (the tiny loop makes no target steps)
    return loss


@dataclass
class TinyRun:
    env: TransformedEnv
    loss: SACLoss
    curriculum: DiCuRLCurriculum
    batches: list[TensorDictBase]
    metrics: dict[str, float]


def tiny_run(name: str) -> TinyRun:
    """The plain loop: store, observe, one SAC step per batch on the curriculum's buffer."""
    torch.manual_seed(0)
    env = goal_env(name)
    env.set_seed(0)
    loss = sac_loss(env)
    optimizer = torch.optim.Adam(loss.parameters(), lr=1e-3)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "the env's 'desired_goal' spec has no finite bounds")
        curriculum = DiCuRLCurriculum(env, loss, **TINY, **ENVS[name])
    collector = Collector(env, loss.actor_network, frames_per_batch=FRAMES_PER_BATCH, total_frames=STEPS,
                          init_random_frames=STEPS, auto_register_policy_transforms=False)
    batches, metrics, frames = [], {}, 0
    for batch in collector:
        frames += batch.numel()
        curriculum.replay_buffer.extend(batch.reshape(-1))
        metrics.update(curriculum.observe(batch, frames))
        losses = loss(curriculum.replay_buffer.sample(32))
        optimizer.zero_grad()
        sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
        optimizer.step()
        batches.append(batch)
    collector.shutdown(close_env=False)
    metrics.update(curriculum.refresh())  # forced, whatever the schedule did
    return TinyRun(env, loss, curriculum, batches, metrics)


@pytest.fixture(scope="module", params=list(ENVS))
def run(request) -> TinyRun:
    return tiny_run(request.param)


def random_rollout(env: TransformedEnv, steps: int = 20) -> TensorDictBase:
    return env.rollout(steps, lambda td: td.set("action", env.action_spec.rand()), break_when_any_done=False)


def env_reward(env: TransformedEnv, achieved: torch.Tensor, goal: torch.Tensor) -> np.ndarray:
    """The gymnasium env's own ``compute_reward`` (batched over steps)."""
    return np.asarray(gym_of(env).compute_reward(achieved.numpy(), goal.numpy(), {}))


# ----------------------------------------------------------------------------- it runs
def test_runs_with_finite_losses_and_a_refresh(run):
    for key in ("curriculum/loss_diffusion", "curriculum/loss_q", "aim/loss_aim"):
        assert key in run.metrics and math.isfinite(run.metrics[key]), key
    assert run.curriculum.refreshes >= 2  # the schedule's (6 episodes, every 3) and the forced one
    assert int(run.curriculum.proposer.pool_size) > 0
    assert len(run.curriculum.replay_buffer) == STEPS


def test_goals_change_after_the_refresh(run):
    td = random_rollout(run.env)
    proposer = run.curriculum.proposer
    ids = td["curriculum_goal_id"].squeeze(-1)
    assert ((ids >= 0) & (ids < int(proposer.pool_size))).all()  # every goal from the pool
    assert ((td["desired_goal"] - td["task_goal"]).norm(dim=-1) > 1e-3).all()  # not the env's
    assert torch.equal(td["next", "desired_goal"], td["desired_goal"])
    if proposer.noise_std == 0:  # Fetch: exactly the pool's goals
        assert torch.equal(td["desired_goal"], proposer.pool[ids])


def test_keeps_the_envs_own_reward_and_threshold(run):
    name = gym_of(run.env).spec.id
    expected = 0.05 if name.startswith("Fetch") else 0.45  # Fetch's own; the mazes' given
    transform = run.curriculum.transform
    assert transform.distance_threshold == expected
    td = random_rollout(run.env)
    achieved, goal = td["next", "achieved_goal"], td["next", "desired_goal"]
    np.testing.assert_array_equal(td["next", "reward"].squeeze(-1).numpy(), env_reward(run.env, achieved, goal))
    assert td["next", "is_success"].squeeze(-1).tolist() == ((achieved - goal).norm(dim=-1) <= expected).tolist()
    terminates = ENVS[name].get("terminate_on_success", True)
    assert run.curriculum.replay_buffer.success_distance == (expected if terminates else None)


def test_disabled_gives_the_envs_own_goal_and_reward(run):
    with run.curriculum.disabled():
        td = random_rollout(run.env, steps=10)
    assert run.curriculum.transform.enabled
    assert torch.equal(td["desired_goal"], td["task_goal"]) and (td["curriculum_goal_id"] == -1).all()
    env_goal = torch.as_tensor(gym_of(run.env).goal, dtype=torch.float32)  # the goal of the last episode
    torch.testing.assert_close(td["desired_goal"][-1], env_goal)
    expected = env_reward(run.env, td["next", "achieved_goal"], td["next", "task_goal"])
    np.testing.assert_array_equal(td["next", "reward"].squeeze(-1).numpy(), expected)


def test_desired_goals_are_the_envs_goals_at_resets(run):
    starts = []
    previous_done = torch.tensor(True)
    for batch in run.batches:  # first steps: the collector's first, and those after a done
        done = batch["next", "done"].squeeze(-1)
        first = torch.cat([previous_done.reshape(1), done[:-1]])
        starts.append(batch["task_goal"][first])
        previous_done = done[-1]
    starts = torch.cat(starts)[-TINY["n_desired_goals"]:]
    sampled = run.curriculum.sample_desired_goals(5)
    assert sampled.shape == (5, starts.shape[-1])
    assert (sampled[:, None] == starts[None]).all(-1).any(-1).all()
    assert run.curriculum.sample_desired_goals(20).shape == (20, starts.shape[-1])  # repeats beyond K


# ----------------------------------------------------------------------------- checkpoints, bounds, errors
def test_state_dict_round_trip():
    trained = tiny_run("FetchReach-v4")
    env = goal_env("FetchReach-v4")
    fresh = DiCuRLCurriculum(env, sac_loss(env), **TINY, **ENVS["FetchReach-v4"])
    fresh.load_state_dict(trained.curriculum.state_dict())
    torch.testing.assert_close(fresh.proposer.pool, trained.curriculum.proposer.pool)
    for (name, a), b in zip(fresh.diffusion.state_dict().items(), trained.curriculum.diffusion.state_dict().values()):
        torch.testing.assert_close(a, b, msg=name)
    for a, b in zip(fresh.aim_loss.state_dict().values(), trained.curriculum.aim_loss.state_dict().values()):
        torch.testing.assert_close(a, b)
    assert fresh.refreshes == trained.curriculum.refreshes
    assert len(fresh.replay_buffer) == len(trained.curriculum.replay_buffer) == STEPS
    assert len(fresh.pool) == len(trained.curriculum.pool)
    torch.testing.assert_close(fresh.sample_desired_goals(100).unique(dim=0),
                               trained.curriculum.sample_desired_goals(100).unique(dim=0))
    state = fresh.proposer.training_step.optimizer.state_dict()["state"]
    assert state  # the diffusion optimiser's moments came along


def test_unbounded_goal_spec_warns_and_bounds_come_from_the_spec():
    env = goal_env("PointMaze_Medium-v3")
    with pytest.warns(UserWarning, match="no finite bounds"):
        curriculum = DiCuRLCurriculum(env, sac_loss(env), distance_threshold=0.45)
    assert curriculum.proposer.goal_low is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = goal_env("PointMaze_Medium-v3")
        curriculum = DiCuRLCurriculum(env, sac_loss(env), distance_threshold=0.45, goal_low=-3.0, goal_high=3.0)
        assert curriculum.proposer.goal_low.tolist() == [-3.0, -3.0]
        maze = make_env("PointUMaze")  # the library's maze: a bounded goal spec
        curriculum = DiCuRLCurriculum(maze, sac_loss(maze))
    assert curriculum.proposer.goal_low.tolist() == [-2.0, -2.0]
    assert curriculum.proposer.goal_high.tolist() == [10.0, 10.0]
    assert curriculum.transform.distance_threshold == 0.5


def test_clear_errors():
    env = goal_env("PointMaze_Medium-v3")
    loss = sac_loss(env)
    with pytest.raises(ValueError, match=r"PointMaze_Medium-v3 .*distance_threshold=\.\.\."):
        DiCuRLCurriculum(env, loss, goal_low=-3.0, goal_high=3.0)
    with pytest.raises(TypeError, match="must be a TransformedEnv"):
        DiCuRLCurriculum(GymEnv("PointMaze_Medium-v3"), loss, distance_threshold=0.45)
    with pytest.raises(TypeError, match="agent_loss must be"):
        DiCuRLCurriculum(goal_env("PointMaze_Medium-v3"), loss.actor_network, distance_threshold=0.45)
    with pytest.raises(ValueError, match="give both goal_low and goal_high"):
        DiCuRLCurriculum(goal_env("PointMaze_Medium-v3"), loss, distance_threshold=0.45, goal_low=-3.0)
    with pytest.raises(ValueError, match="aim_goal must be one of"):
        DiCuRLCurriculum(goal_env("PointMaze_Medium-v3"), loss, distance_threshold=0.45, goal_low=-3.0,
                         goal_high=3.0, aim_goal="reached")
    env = goal_env("PointMaze_Medium-v3")
    curriculum = DiCuRLCurriculum(env, loss, distance_threshold=0.45, goal_low=-3.0, goal_high=3.0)
    with pytest.raises(RuntimeError, match="cannot refresh yet"):
        curriculum.refresh()
    with pytest.raises(RuntimeError, match="no desired goal seen yet"):
        curriculum.sample_desired_goals(3)
    with pytest.raises(KeyError, match="task_goal"):
        curriculum.observe(goal_env("PointMaze_Medium-v3").rollout(3), 3)


def test_batched_env_on_top():
    torch.manual_seed(0)
    env = TransformedEnv(SerialEnv(2, lambda: goal_env("PointMaze_Medium-v3")))
    curriculum = DiCuRLCurriculum(env, sac_loss(goal_env("PointMaze_Medium-v3")), distance_threshold=0.45,
                                  goal_low=-3.0, goal_high=3.0, **TINY)
    env.set_seed(0)
    collector = Collector(env, RandomPolicy(env.action_spec), frames_per_batch=100, total_frames=400)
    ended = 0
    for frames, batch in enumerate(collector, start=1):
        assert batch.shape == (2, 50)
        curriculum.replay_buffer.extend(batch.reshape(-1))
        curriculum.observe(batch, 100 * frames)
        ended += int(batch["next", "done"].sum())
    collector.shutdown(close_env=False)
    # 8 episodes run to the 50-step limit; one that reaches its curriculum goal early ends sooner
    # and adds one: the pool must hold every episode that ended.
    assert ended >= 8 and curriculum.pool.episodes_finished == ended
    assert len(curriculum.sample_desired_goals(8).unique(dim=0)) == 8
    curriculum.refresh()
    td = env.reset()
    assert (td["curriculum_goal_id"] >= 0).all() and ((td["desired_goal"] - td["task_goal"]).norm(dim=-1) > 1e-3).all()
    env.close()
