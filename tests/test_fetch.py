"""Fetch tasks (Supp. E): harder goal area, goal setter, DDPG + HER, HGG and DiCuRL smoke runs."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium_robotics.envs.fetch.pick_and_place import MujocoFetchPickAndPlaceEnv
from torchrl.checkpoint import Checkpoint
from torchrl.collectors import Collector
from torchrl.data import Unbounded
from torchrl.envs import Compose, DoubleToFloat, StepCounter, TransformedEnv, default_info_dict_reader
from torchrl.envs.libs.gym import GymEnv
from torchrl.envs.utils import check_env_specs

from torchrl_dicurl.curriculum import HGGGoalProposer, PassThroughGoalProposer, RefreshContext
from torchrl_dicurl.envs import gym_envs, gym_unwrapped, make_env
from torchrl_dicurl.envs.fetch import (
    GOAL_CENTRE, GOAL_HALF_WIDTH, LIFT_HEIGHT, OBJECT_X_RANGE, OBJECT_Y_OFFSET, FetchGoalAreaMixin,
)
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion, RunningNormalizer
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.data import TrajectoryPool, make_her_replay_buffer, trajectory_energy
from torchrl_dicurl.trainers import build_run, compose_config, train
from torchrl_dicurl.trainers.builders import make_ddpg_exploration, make_ddpg_loss, make_ddpg_networks, make_trainer
from torchrl_dicurl.trainers.runner import resume_if_possible
from torchrl_dicurl.trainers.hooks import AIMHook, EvaluationHook, NormalizerHook
from torchrl_dicurl.transforms import CurriculumGoalTransform
from torchrl_dicurl.transforms.curriculum import sparse_goal_reward

TASKS = ["FetchPush", "FetchPickAndPlace"]
IDS = {"FetchPush": "DiCuRLFetchPush-v0", "FetchPickAndPlace": "DiCuRLFetchPickAndPlace-v0"}

@pytest.fixture
def fetch_config(tiny_config):
    """A tiny Fetch run config: ``fetch_config(*overrides)``."""
    return lambda *overrides: tiny_config(*overrides, script="train_fetch")


def _scalars(output_dir: str, name: str) -> list[float]:
    with Path(output_dir, "logs", "scalars", f"{name}.csv").open() as f:
        return [float(row[-1]) for row in csv.reader(f)]


# --------------------------------------------------------------------------- environments
@pytest.mark.parametrize("task", TASKS)
def test_goal_area_sampling_stays_inside_the_stated_regions(task):
    env = gym.make(IDS[task])
    inner = env.unwrapped
    gripper, table_z = inner.initial_gripper_xpos, inner.height_offset
    starts, goals = [], []
    for seed in range(40):
        obs, _ = env.reset(seed=seed)
        starts.append(obs["achieved_goal"])
        goals.append(obs["desired_goal"])
    starts, goals = np.array(starts), np.array(goals)
    # object: the near edge, a segment at y = gripper_y - 0.15, x within +-0.15
    np.testing.assert_allclose(starts[:, 1], gripper[1] + OBJECT_Y_OFFSET, atol=1e-3)
    assert np.all(np.abs(starts[:, 0] - gripper[0]) <= OBJECT_X_RANGE + 1e-3)
    assert starts[:, 0].std() > 0.03  # x really is random
    np.testing.assert_allclose(starts[:, 2], table_z, atol=5e-3)
    # goal: the 0.2 x 0.2 square around (1.3, 1.0) at the far edge
    many = np.concatenate([goals, inner.sample_desired_goals(2000)])
    assert np.all(np.abs(many[:, :2] - np.array(GOAL_CENTRE)) <= GOAL_HALF_WIDTH + 1e-9)
    assert np.all(many[:, :2].max(0) > np.array(GOAL_CENTRE) + 0.09)  # it fills the square
    lift = many[:, 2] - table_z
    if task == "FetchPush":
        np.testing.assert_allclose(lift, 0.0, atol=1e-9)
    else:  # half lifted by U(0, 0.45), half on the table
        assert np.all((lift >= -1e-9) & (lift <= LIFT_HEIGHT + 1e-9))
        assert 0.4 < (lift > 1e-9).mean() < 0.6
        assert lift.max() > 0.4
    # every sampled goal is a valid goal
    assert np.all((many >= inner.goal_low) & (many <= inner.goal_high))


@pytest.mark.parametrize("task", TASKS)
def test_standard_goal_area_is_gymnasium_robotics_own(task):
    env = gym.make(IDS[task], goal_area="standard")
    inner = env.unwrapped
    gripper, table_z = inner.initial_gripper_xpos, inner.height_offset
    resets = [env.reset(seed=seed)[0] for seed in range(40)]
    starts = np.concatenate([[obs["achieved_goal"] for obs in resets], inner.sample_initial_achieved_goals(2000)])
    goals = np.concatenate([[obs["desired_goal"] for obs in resets], inner.sample_desired_goals(2000)])
    # object and goal within +-0.15 of the gripper's start; the object at least 0.1 from it
    for points in (starts, goals):
        assert np.all(np.abs(points[:, :2] - gripper[:2]) <= 0.15 + 1e-3)
        assert np.all(points[:, :2].max(0) > gripper[:2] + 0.13)  # the whole square, not the hard segment
    assert np.linalg.norm(starts[:, :2] - gripper[:2], axis=-1).min() >= 0.1 - 1e-3
    np.testing.assert_allclose(starts[:, 2], table_z, atol=5e-3)
    lifted = (goals[:, 2] - table_z) > 1e-9
    assert lifted.mean() == 0.0 if task == "FetchPush" else 0.4 < lifted.mean() < 0.6
    # the same goal setter and goal box
    obs, _ = env.reset(seed=0, options={"goal": [1.3, 1.0, table_z]})
    assert obs["desired_goal"].tolist() == pytest.approx([1.3, 1.0, table_z])
    with pytest.raises(ValueError, match="goal_area must be one of"):
        gym.make(IDS[task], goal_area="far")


@pytest.mark.parametrize("task", TASKS)
def test_goal_setter_changes_desired_goal_and_sparse_reward_consistently(task):
    env = make_env(task, seed=0)
    inner = gym_unwrapped(env)
    start = env.reset()["achieved_goal"]
    # a goal at the resting object (same seed, same object start): reached, reward 0
    env.set_seed(0)
    td = env.reset(options={"goal": start.tolist()})
    torch.testing.assert_close(td["desired_goal"], start)
    td = env.step(td.set("action", torch.zeros(4)))
    assert td["next", "reward"].item() == 0.0 and td["next", "is_success"].item()
    torch.testing.assert_close(td["next", "desired_goal"], start)
    # a goal 6 cm away (just past the 5 cm threshold): not reached, reward -1
    far = start + torch.tensor([0.0, 0.06, 0.0])
    env.set_seed(0)
    td = env.reset(options={"goal": far.tolist()})
    td = env.step(td.set("action", torch.zeros(4)))
    assert td["next", "reward"].item() == -1.0 and not td["next", "is_success"].item()
    torch.testing.assert_close(td["next", "desired_goal"], far)
    assert inner.goal.tolist() == pytest.approx(far.tolist())
    # without the option the next episode samples from the goal square again
    assert abs(env.reset()["desired_goal"][1].item() - GOAL_CENTRE[1]) <= GOAL_HALF_WIDTH + 1e-6


@pytest.mark.parametrize("task", TASKS)
def test_check_env_specs_with_and_without_curriculum(task):
    check_env_specs(make_env(task, seed=0))
    transform = CurriculumGoalTransform(PassThroughGoalProposer(), distance_threshold=0.05, terminate_on_success=False)
    env = make_env(task, seed=0).append_transform(transform)
    check_env_specs(env)
    rollout = env.rollout(50)
    assert rollout["next", "truncated"][-1].item() and not rollout["next", "terminated"].any()


def test_bad_goals_give_clear_errors():
    env = gym.make("DiCuRLFetchPush-v0")
    z = env.unwrapped.height_offset
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.reset(options={"goal": [1.3, 1.0]})
    with pytest.raises(ValueError, match="outside the table"):
        env.reset(options={"goal": [2.0, 1.0, z]})  # beyond the table's far x edge
    with pytest.raises(ValueError, match="outside the table"):
        env.reset(options={"goal": [1.3, 1.0, z + 0.3]})  # FetchPush goals stay on the table
    with pytest.raises(ValueError, match="finite"):
        env.reset(options={"goal": [1.3, float("nan"), z]})
    with pytest.raises(ValueError, match="Unknown reset options"):
        env.reset(options={"start": [0.0, 0.0]})
    # the lifted goal is fine for PickAndPlace, and the TorchRL env passes the error on
    pick = make_env("FetchPickAndPlace")
    assert pick.reset(options={"goal": [1.3, 1.0, z + 0.3]})["desired_goal"][2].item() == pytest.approx(z + 0.3)
    with pytest.raises(ValueError, match="outside the table"):
        pick.reset(options={"goal": [1.3, 1.5, z]})


def _object_height_after(env, gripper_action: float, steps: int = 10) -> tuple[float, float]:
    """The object's height above the table and its distance from the grip after ``steps`` steps
    that raise the gripper with the given finger action."""
    for _ in range(steps):
        obs, *_ = env.step(np.array([0.0, 0.0, 0.5, gripper_action]))
    grip = env.unwrapped._utils.get_site_xpos(env.unwrapped.model, env.unwrapped.data, "robot0:grip")
    return obs["achieved_goal"][2] - env.unwrapped.height_offset, float(np.linalg.norm(obs["achieved_goal"] - grip))


def test_a_grasped_start_holds_the_object_while_the_fingers_close():
    env = gym.make("DiCuRLFetchPickAndPlace-v0", grasp_start=1.0)
    obs, _ = env.reset(seed=0)
    utils, model, data = env.unwrapped._utils, env.unwrapped.model, env.unwrapped.data
    assert np.allclose(obs["achieved_goal"], utils.get_site_xpos(model, data, "robot0:grip"), atol=1e-6)
    assert obs["achieved_goal"][2] - env.unwrapped.height_offset > 0.1  # where the gripper starts
    height, from_grip = _object_height_after(env, gripper_action=-1.0)
    assert height > 0.15 and from_grip < 0.01  # carried up with the gripper
    env.reset(seed=0)
    height, from_grip = _object_height_after(env, gripper_action=1.0)
    assert height < 0.01 and from_grip > 0.1  # opened: it falls onto the table


class _PickAndPlaceWithoutGraspStarts(FetchGoalAreaMixin, MujocoFetchPickAndPlaceEnv):
    lift_goals = True


def test_grasp_start_is_a_share_of_episodes_and_off_by_default():
    before, off = _PickAndPlaceWithoutGraspStarts(), gym.make("DiCuRLFetchPickAndPlace-v0").unwrapped
    half = gym.make("DiCuRLFetchPickAndPlace-v0", grasp_start=0.5)
    before.reset(seed=3), off.reset(seed=3), half.reset(seed=3)
    lifted = []
    for _ in range(100):
        a, b, c = before.reset()[0], off.reset()[0], half.reset()[0]
        # off (the default): the same episodes as before the option, not even a random draw more
        assert all(np.array_equal(a[key], b[key]) for key in a)
        assert a["achieved_goal"][2] == pytest.approx(before.height_offset, abs=1e-3)
        lifted.append(c["achieved_goal"][2] > half.unwrapped.height_offset + 0.05)
    assert 0.35 < np.mean(lifted) < 0.65
    with pytest.raises(ValueError, match=r"grasp_start must be in \[0, 1\]"):
        gym.make("DiCuRLFetchPickAndPlace-v0", grasp_start=1.5)


def test_the_teachers_task_starts_are_on_the_table_unless_grasped_task_starts():
    """HGG's initial-state term compares pooled episodes' starts with the tasks': by default the
    tasks start on the table as the test episodes do; with ``grasped_task_starts`` a share
    ``grasp_start`` of them start in the gripper, as the env's resets do."""
    before, off = _PickAndPlaceWithoutGraspStarts(), gym.make("DiCuRLFetchPickAndPlace-v0").unwrapped
    table = gym.make("DiCuRLFetchPickAndPlace-v0", grasp_start=0.5).unwrapped
    half = gym.make("DiCuRLFetchPickAndPlace-v0", grasp_start=0.5, grasped_task_starts=True).unwrapped
    for env in (before, off, table, half):
        env.reset()
        env.np_random = np.random.default_rng(5)  # the same draws: a grasp_start reset draws once more
    expected = before.sample_initial_achieved_goals(500)
    np.testing.assert_array_equal(off.sample_initial_achieved_goals(500), expected)
    np.testing.assert_array_equal(table.sample_initial_achieved_goals(500), expected)
    starts = half.sample_initial_achieved_goals(2000)
    held = starts[:, 2] > half.height_offset + 0.05
    assert 0.45 < held.mean() < 0.55
    grasped_reset = next(obs for obs in (half.reset()[0] for _ in range(50))
                         if obs["achieved_goal"][2] > half.height_offset + 0.05)["achieved_goal"]
    np.testing.assert_allclose(starts[held], np.broadcast_to(grasped_reset, starts[held].shape), atol=1e-5)
    np.testing.assert_allclose(starts[~held, 2], half.height_offset)
    # the resets still put the object on the near edge when they do not grasp it
    on_table = [obs["achieved_goal"] for obs in (half.reset()[0] for _ in range(40))
                if obs["achieved_goal"][2] < half.height_offset + 0.05]
    gripper_y = half.initial_gripper_xpos[1]
    np.testing.assert_allclose(np.asarray(on_table)[:, 1], gripper_y + OBJECT_Y_OFFSET, atol=1e-3)


def test_grasp_start_reaches_the_training_env_only(fetch_config, tmp_path):
    run = build_run(fetch_config("env=FetchPickAndPlace", "env.grasp_start=0.5"))
    assert gym_unwrapped(run.train_env).grasp_start == 0.5
    assert all(env.grasp_start == 0.0 for env in gym_envs(run.eval_env))  # the task's own starts
    bar = gym_unwrapped(run.train_env).height_offset + 0.05
    task_starts = run.trainer._modules["curriculum"].initial_goal_sampler(1000)[:, 2]
    assert (task_starts < bar).all()  # the teachers' tasks start where the test episodes do
    run = build_run(fetch_config("env=FetchPickAndPlace", "env.grasp_start=0.5", "env.grasped_task_starts=true",
                                 f"output_dir={tmp_path / 'grasped_task_starts'}"))
    task_starts = run.trainer._modules["curriculum"].initial_goal_sampler(1000)[:, 2]
    assert 0.4 < (task_starts > bar).float().mean() < 0.6
    with pytest.raises(ValueError, match="env.grasped_task_starts .* set env.grasp_start > 0"):
        fetch_config("env=FetchPickAndPlace", "env.grasped_task_starts=true")
    with pytest.raises(ValueError, match="env.grasp_start .* needs env=FetchPickAndPlace"):
        fetch_config("env=FetchPush", "env.grasp_start=0.5")
    with pytest.raises(ValueError, match=r"env.grasp_start must be in \[0, 1\]"):
        fetch_config("env=FetchPickAndPlace", "env.grasp_start=-0.1")


# --------------------------------------------------------------------------- parts
def test_normalisation_lives_in_the_networks_and_is_shared_with_the_targets():
    env = make_env("FetchPush", seed=0)
    norms = RunningNormalizer(25), RunningNormalizer(3)
    actor, qvalue = make_ddpg_networks(env, hidden_dim=16, observation_normalizer=norms[0], goal_normalizer=norms[1])
    loss, _ = make_ddpg_loss(actor, qvalue)
    td = env.reset()
    raw = td["observation"].clone()
    before = qvalue(actor(td.clone()))["state_action_value"]
    batch = env.rollout(50)
    NormalizerHook(*norms)(batch)
    assert norms[0].count == 50 and norms[1].count == 100  # desired and achieved goals
    after = qvalue(actor(td.clone()))["state_action_value"]
    assert not torch.allclose(before, after)  # the networks read the new statistics
    torch.testing.assert_close(td["observation"], raw)  # the data stays raw
    # the statistics are not copied into the loss's (target) parameters
    names = [".".join(k) for k in loss.target_value_network_params.keys(True, True)]
    assert names and not any("count" in n or "sum" in n for n in names)
    normed = norms[0](batch["observation"])
    assert normed.abs().max() <= 5.0


@pytest.mark.parametrize("clip", [True, False])
def test_critic_targets_are_clipped_to_the_sparse_return_range(clip):
    env = make_env("FetchPush", seed=0)
    actor, qvalue = make_ddpg_networks(env, hidden_dim=16)
    with torch.no_grad():  # an over-optimistic critic: Q about +10 everywhere
        qvalue.module[-1].bias.fill_(10.0)
    loss, _ = make_ddpg_loss(actor, qvalue, gamma=0.98, clip_target=(-50.0, 0.0) if clip else None)
    out = loss(env.rollout(20))
    if clip:
        assert out["target_value_max"].item() <= 0.0 and out["target_value"].min().item() >= -50.0
    else:  # what HER's clip_return prevents
        assert out["target_value_max"].item() > 5.0


@pytest.mark.filterwarnings("ignore:No target network updater")  # losses only: no target update
def test_action_penalty_pulls_the_actor_off_the_action_bounds():
    from torchrl_dicurl.objectives import ActionPenaltyDDPGLoss

    env = make_env("FetchPush", seed=0)
    torch.manual_seed(0)
    actor, qvalue = make_ddpg_networks(env, hidden_dim=16)
    with torch.no_grad():  # an actor pinned near the action bounds
        actor.module[0].module[-1].bias.fill_(3.0)
    batch = env.rollout(50)
    loss = ActionPenaltyDDPGLoss(actor, qvalue, action_l2=1.0)
    action = actor(batch.clone())["action"]
    out = loss(batch)
    torch.testing.assert_close(out["loss_action_l2"], action.pow(2).mean())
    actor_params = list(loss.actor_network_params.flatten_keys().values(True, True))
    optim = torch.optim.Adam(actor_params, lr=1e-2)
    for _ in range(100):  # the penalty alone: the actions shrink towards 0
        optim.zero_grad()
        loss.action_penalty(batch).backward()
        optim.step()
    assert loss.action_penalty(batch).item() < 0.1 * out["loss_action_l2"].item()
    assert "loss_action_l2" not in ActionPenaltyDDPGLoss(actor, qvalue, action_l2=0.0)(batch).keys()
    with pytest.raises(ValueError, match="action_l2"):
        ActionPenaltyDDPGLoss(actor, qvalue, action_l2=-1.0)


def test_target_networks_move_once_per_episode(fetch_config):
    """HGG's DDPG: 20 updates per episode, then one polyak step of the targets."""
    cfg = fetch_config("total_steps=100", "agent.updates_per_step=0.1")  # 2 episodes, 5 updates each
    run = build_run(cfg)
    loss = run.agent_loss
    online, target = loss.value_network_params, loss.target_value_network_params
    steps = []
    run.trainer.register_op("post_steps", lambda: steps.append((online.clone(), target.clone())))
    run.trainer.train()
    (online_1, target_1), (online_2, target_2) = steps
    assert (online_1 != online_2).any()  # the critic trained in between
    polyak = cfg.agent.polyak
    expected = target_1.apply(lambda t, o: polyak * t + (1 - polyak) * o, online_2)
    torch.testing.assert_close(target_2, expected)  # one soft update, after the episode's updates


def test_hgg_proposer_matches_trajectories_to_tasks_within_bounds():
    proposer = HGGGoalProposer(2, goal_low=[0.0, 0.0], goal_high=[3.0, 3.0], max_distance=4.0)
    achieved = torch.tensor([[[0.0, 0.0], [2.5, 0.0]], [[0.0, 0.0], [0.0, 5.0]]])  # 5.0 is clipped to 3
    desired = torch.tensor([[0.0, 3.0], [3.0, 0.0]])
    selection = proposer.select(achieved, torch.zeros(2, 2), desired, torch.zeros(2, 2))
    pairs = dict(zip(selection.candidate_index.tolist(), selection.desired_index.tolist()))
    assert pairs == {0: 1, 1: 0}
    torch.testing.assert_close(proposer.pool, torch.tensor([[2.5, 0.0], [0.0, 3.0]]))
    goals = proposer.propose(torch.zeros(64, 2))
    assert {tuple(g) for g in goals.tolist()} <= {(2.5, 0.0), (0.0, 3.0)}


def test_diffusion_goal_loss_accepts_a_ddpg_loss():
    env = make_env("FetchPush", seed=0)
    actor, qvalue = make_ddpg_networks(env, hidden_dim=16)
    ddpg, _ = make_ddpg_loss(actor, qvalue)
    diffusion = GoalDiffusion(GoalDenoiser(3, 25, hidden_dim=16), goal_low=[1.05, 0.4, 0.4], goal_high=[1.55, 1.1, 0.9])
    loss = DiffusionGoalLoss(diffusion, ddpg, AIMLoss(AIMPotential(3)), xi_d=5.0, xi_q=1.0, xi_r=1.0)
    batch = env.rollout(8)
    batch["task_goal"] = batch["desired_goal"]
    out = loss(batch)
    out["total_loss"].backward()
    assert all(math.isfinite(out[k].item()) for k in ("loss_diffusion", "loss_q", "loss_aim"))
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in diffusion.parameters())
    assert all(p.grad is None for p in ddpg.parameters())  # the agent is read, not trained


# --------------------------------------------------------------------------- learning
def _fetch_reach_env(seed: int) -> TransformedEnv:
    # gymnasium-robotics' own FetchReach: HER's DDPG is known to solve it in about 2,000 steps
    base = GymEnv("FetchReach-v4")
    base.set_info_dict_reader(default_info_dict_reader(["is_success"], spec=[Unbounded(shape=(), dtype=torch.float32)]))
    env = TransformedEnv(base, Compose(DoubleToFloat(), StepCounter()))
    env.set_seed(seed)
    return env


def test_ddpg_her_learns_fetch_reach_through_the_trainer(tmp_path):
    """The Fetch learner's parts and trainer wiring (HER buffer, running normalisers, DDPG with
    clipped targets, action penalty, one target step per episode) learn gymnasium-robotics'
    FetchReach from the sparse reward: the test success of the deterministic policy goes from
    under 0.3 before training to at least 0.8 after 2,000 env steps."""
    torch.manual_seed(0)
    cfg = compose_config("train_fetch", ["total_steps=2000", f"output_dir={tmp_path}", "progress_bar=false",
                                         "checkpoint_every_steps=10000"])
    agent = cfg.agent
    train_env = _fetch_reach_env(0)
    normalizers = RunningNormalizer(10, clip=agent.normalizer_clip), RunningNormalizer(3, clip=agent.normalizer_clip)
    actor, qvalue = make_ddpg_networks(train_env, observation_normalizer=normalizers[0],
                                       goal_normalizer=normalizers[1])
    loss, updater = make_ddpg_loss(actor, qvalue, gamma=agent.gamma, polyak=agent.polyak, clip_target=(-50.0, 0.0),
                                   action_l2=agent.action_l2)
    replay_buffer = make_her_replay_buffer(
        lambda td: sparse_goal_reward(td["next", "achieved_goal"], td["desired_goal"], 0.05))
    collector = Collector(train_env, make_ddpg_exploration(actor, train_env.action_spec),
                          frames_per_batch=agent.frames_per_batch, total_frames=-1,
                          auto_register_policy_transforms=False)  # as the library's: the MLP needs none
    assert agent.target_update == "batch"
    trainer = make_trainer(cfg, collector, loss, updater, replay_buffer, tmp_path, Checkpoint())
    NormalizerHook(*normalizers).register(trainer)
    evaluation = EvaluationHook(_fetch_reach_env(1), actor, episodes=10, max_steps=50, success_at="final")

    before = evaluation.evaluate()["success_rate"]
    trainer.train()
    after = evaluation.evaluate()
    assert before < 0.3 and after["success_rate"] >= 0.8, (before, after)


# --------------------------------------------------------------------------- smoke runs
@pytest.mark.parametrize("env", TASKS)
@pytest.mark.parametrize("learner", ["ddpg_her", "hgg", "dicurl"])
def test_smoke_run_of_each_learner(fetch_config, learner, env):
    cfg = fetch_config(f"method={learner}", f"env={env}")
    summary = train(cfg)
    out = Path(cfg.output_dir)
    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [100, 200, 300]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 and math.isfinite(float(r["mean_final_distance"])) for r in rows)
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["method"] == learner and on_disk["env"] == env and summary["env_steps"] >= 300
    for name in ("loss_actor", "loss_value"):
        values = _scalars(cfg.output_dir, name)
        assert values and all(math.isfinite(v) for v in values), name
    goals_csv = out / "curriculum_goals.csv"
    assert goals_csv.exists() == (learner != "ddpg_her")
    if learner == "ddpg_her":
        return
    run = build_run(cfg)  # a fresh build of the same config reads the goal bounds
    low, high = (torch.as_tensor(x, dtype=torch.float32) for x in (gym_envs(run.eval_env)[0].goal_low,
                                                                     gym_envs(run.eval_env)[0].goal_high))
    with goals_csv.open() as f:
        goals = torch.tensor([[float(r[f"goal_{i}"]) for i in range(3)] for r in csv.DictReader(f)])
    assert len(goals) and bool(((goals >= low - 1e-5) & (goals <= high + 1e-5)).all())
    if env == "FetchPush":  # Push goals lie on the table: z pinned to it, as the authors' code
        torch.testing.assert_close(goals[:, 2], torch.full((len(goals),), gym_envs(run.eval_env)[0].height_offset))
    if learner == "hgg":
        assert all(-50.0 <= v <= 0.0 for v in _scalars(cfg.output_dir, "curriculum/hgg_value_mean"))
    else:
        for name in ("curriculum/loss_diffusion", "curriculum/loss_q", "curriculum/loss_aim", "aim/loss_aim"):
            values = _scalars(cfg.output_dir, name)
            assert values and all(math.isfinite(v) for v in values), name


def test_dicurl_trains_ddpg_on_the_sparse_reward_and_resumes_normalisation(fetch_config):
    cfg = fetch_config("method=dicurl", "total_steps=200")
    train(cfg)
    run = build_run(fetch_config("method=dicurl", "total_steps=300"))

    assert resume_if_possible(run) and run.trainer.collected_frames == 200
    assert run.normalizers[0].count == 200  # the running statistics came back
    sample = run.replay_buffer.sample(64)
    # the agent's reward, relabelled or not, is the sparse one: AIM only shapes the curriculum
    assert set(sample["next", "reward"].unique().tolist()) <= {0.0, -1.0}
    distance = (sample["next", "achieved_goal"] - sample["desired_goal"]).norm(dim=-1, keepdim=True)
    torch.testing.assert_close(sample["next", "reward"], -(distance > 0.05).float())
    assert run.curriculum.proposer.diffusion is run.diffusion


@pytest.mark.parametrize("choice, key, other", [("pursued", "desired_goal", "task_goal"),
                                                ("task", "task_goal", "desired_goal")])
def test_aim_train_goal_is_the_goal_eq4_fits_the_potential_towards(fetch_config, choice, key, other):
    """``task``: the authors' Fetch code fits the AIM towards the task's goal (lifted half the
    time on PickAndPlace), not towards the pursued one (a curriculum or relabelled goal)."""
    run = build_run(fetch_config("method=dicurl", f"curriculum.aim_train_goal={choice}", "total_steps=100"))
    run.trainer.train()
    batch = run.replay_buffer.sample(64)
    assert not torch.equal(batch["desired_goal"], batch["task_goal"])

    def loss(td):
        torch.manual_seed(0)  # the same goal jitter each time
        return run.aim_loss(td)["loss_aim"]

    base = loss(batch)
    for name, read in ((key, True), (other, False)):
        moved = batch.clone()
        moved[name] = moved[name] + 0.1
        assert bool(loss(moved) != base) is read, name


@pytest.mark.parametrize("data", ["replay", "pool_final"])
def test_diffusion_data_is_where_eq11_batches_come_from(fetch_config, monkeypatch, data):
    """``pool_final``: the authors' Fetch code trains the denoiser where the pooled episodes ended
    (the state after the last action, its achieved goal and the AIM term's task goal), not on replay."""
    calls = {"replay": 0, "pool": 0}
    sample_stored, final_steps = RefreshContext.sample_stored, TrajectoryPool.final_steps

    def count(name, method):
        def counted(*args, **kwargs):
            calls[name] += 1
            return method(*args, **kwargs)
        return counted

    monkeypatch.setattr(RefreshContext, "sample_stored", count("replay", sample_stored))
    monkeypatch.setattr(TrajectoryPool, "final_steps", count("pool", final_steps))
    run = build_run(fetch_config("method=dicurl", f"curriculum.diffusion_data={data}", "total_steps=200"))
    batches = []
    loss = run.proposer.training_step.loss
    monkeypatch.setattr(loss, "forward", lambda td, forward=loss.forward: batches.append(td) or forward(td))
    run.trainer.train()
    refreshes = run.trainer._modules["curriculum"].updates
    iterations = run.proposer.training_step.iterations
    assert refreshes >= 1 and len(batches) == refreshes * iterations
    if data == "replay":
        assert calls == {"replay": refreshes * iterations, "pool": 0}
        return
    assert calls == {"replay": 0, "pool": refreshes}  # the final steps are gathered once per refresh
    stored = run.replay_buffer.storage[:len(run.replay_buffer)]
    ends = stored[stored["next", "done"].squeeze(-1)]  # every episode is pooled here (no displacement filter)
    keys = ("observation", "achieved_goal", "task_goal")
    expected = torch.cat([ends["next", k] for k in keys], -1)
    assert not torch.equal(ends["next", "observation"], ends["observation"])
    for batch in batches:
        assert set(batch.keys()) == set(keys) and batch.batch_size == (64,)
        rows = torch.cat([batch[k] for k in keys], -1)
        assert (rows[:, None] == expected[None]).all(-1).any(-1).all()  # each where a stored episode ended
    with pytest.raises(ValueError, match="curriculum.diffusion_data"):
        fetch_config("method=dicurl", "curriculum.diffusion_data=pool")


def test_the_authors_fetch_preset_reaches_every_part_it_switches(fetch_config, tmp_path):
    """``preset=authors_fetch``: the authors' Fetch code's settings, each in the part it drives."""
    run = build_run(fetch_config("method=dicurl", "preset=authors_fetch"))
    hooks = run.trainer._modules
    aim_hook = next(h for h in hooks.values() if isinstance(h, AIMHook))
    got = (run.trainer.collector.init_random_frames, type(run.replay_buffer.sampler).__name__,
           run.aim_loss.tensor_keys.goal, run.proposer.training_step.data,
           ("next", "task_goal") in hooks["curriculum"].pool.keys, run.aim_loss.lambda_, run.aim_loss.smoothness_margin,
           aim_hook.iterations)
    assert got == (10000, "PrioritizedSampler", "task_goal", "pool_final", True, 10.0, 0.1, 1)
    preset = compose_config("train_fetch", ["method=dicurl", "preset=authors_fetch"])  # the sizes tiny runs shrink
    assert (preset.agent.buffer_capacity, preset.curriculum.aim_batch_size, preset.curriculum.aim_every_steps) == (
        500000, 256, 2500)
    plain = compose_config("train_fetch", ["method=dicurl"])
    assert (plain.agent.init_random_steps, plain.agent.replay_priority, plain.curriculum.diffusion_data) == (
        0, "uniform", "replay")  # the recipe itself is unchanged
    cfg = fetch_config("method=dicurl", "preset=authors_fetch", "agent.init_random_steps=100", "total_steps=200",
                       f"output_dir={tmp_path / 'trained'}")
    train(cfg)  # the switches run together
    for name in ("curriculum/loss_diffusion", "aim/loss_aim"):
        values = _scalars(cfg.output_dir, name)
        assert values and all(math.isfinite(v) for v in values), name


def test_the_pickandplace_lift_preset_sets_its_three_settings_and_needs_pickandplace(fetch_config):
    """``preset=pickandplace_lift``: grasped training starts, the AIM fitted to the task goals, Eq. 11's
    AIM weight 20; the test episodes and the teachers' task samples still start on the table."""
    run = build_run(fetch_config("env=FetchPickAndPlace", "method=dicurl", "preset=pickandplace_lift"))
    bar = gym_unwrapped(run.train_env).height_offset + 0.05
    got = (gym_unwrapped(run.train_env).grasp_start, run.aim_loss.tensor_keys.goal, run.proposer.training_step.loss.xi_r)
    assert got == (0.5, "task_goal", 20.0)
    assert all(env.grasp_start == 0.0 for env in gym_envs(run.eval_env))
    assert (run.trainer._modules["curriculum"].initial_goal_sampler(500)[:, 2] < bar).all()
    with pytest.raises(ValueError, match="env.grasp_start .* needs env=FetchPickAndPlace"):
        fetch_config("env=FetchPush", "method=dicurl", "preset=pickandplace_lift")


def test_energy_replay_priorities_are_the_episodes_energies_and_survive_a_resume(fetch_config, tiny_config):
    """``agent.replay_priority=energy``: HGG's and the authors' replay, its sum tree in the checkpoint."""
    train(fetch_config("method=dicurl", "agent.replay_priority=energy", "total_steps=200"))
    run = build_run(fetch_config("method=dicurl", "agent.replay_priority=energy", "total_steps=300"))
    assert resume_if_possible(run) and len(run.replay_buffer) == 200

    stored = run.replay_buffer.storage[:200].reshape(4, 50)  # four whole 50-step episodes
    positions = torch.cat([stored["achieved_goal"][:, :1], stored["next", "achieved_goal"]], dim=1)
    tree = run.replay_buffer.sampler._sum_tree
    priorities = torch.tensor([tree[i] for i in range(200)]).reshape(4, 50)
    energies = trajectory_energy(positions)
    assert (energies > 0).all()  # a resting object still settles a little in its first steps
    # the sampler's tree holds (priority + eps) ** alpha, with eps 1e-8 and alpha 1: an empty tree
    # (0), TorchRL's default for new data (1) or another energy would all differ
    expected = (energies / 50 + 1e-8).unsqueeze(-1).expand(4, 50)
    torch.testing.assert_close(priorities, expected, rtol=1e-3, atol=0.0)
    with pytest.raises(ValueError, match="replay_priority=energy weighs an object"):
        tiny_config("agent.replay_priority=energy")  # a maze: 2-D goals, no object


def test_the_fetch_recipe_runs_eq11_as_the_committed_fetch_runs():
    """50 Eq. 11 steps at batch 256 per refresh (``benchmarks/results/fetch_cpu``): at the mazes'
    authors' 300 at 700 the refresh takes most of a Fetch run's time."""
    c = compose_config("train_fetch", ["method=dicurl"]).curriculum
    assert (c.iterations, c.batch_size, c.every_episodes) == (50, 256, 50)


@pytest.mark.parametrize("selection_cost, start_weight", [("distance", 3.0), ("spread", 0.0)])
def test_dicurl_selection_cost_on_fetch(fetch_config, selection_cost, start_weight):
    """The authors' Fetch code: HGG's distance + 3 x start distance on generated goals."""
    run = build_run(fetch_config("method=dicurl", f"curriculum.selection_cost={selection_cost}",
                                 f"curriculum.start_weight={start_weight}", "curriculum.pool_min_displacement=0.02"))
    assert run.trainer._modules["curriculum"].pool.min_displacement == 0.02
    assert (run.proposer.cost, run.proposer.start_weight, run.proposer.pick) == (selection_cost, start_weight, "nearest")
    assert compose_config("train_fetch").curriculum.pool_min_displacement == 0.01  # HGG's and the authors' filter
    assert compose_config("train_fetch").curriculum.start_weight == 3.0
    assert run.trainer._modules["curriculum"].pool.repeat_to_capacity  # and HGG's pad()
    if start_weight:  # the smoke run above refreshes this proposer, which needs the tasks' starts
        with pytest.raises(ValueError, match="needs initial_goals"):
            run.proposer.select(torch.zeros(2, 3, 25), torch.zeros(2, 3))
    with pytest.raises(ValueError, match="selection_cost"):
        fetch_config("method=dicurl", "curriculum.selection_cost=wasserstein")


def test_goal_area_setting_reaches_both_envs(fetch_config, tmp_path):
    run = build_run(fetch_config("env.goal_area=standard"))
    assert gym_unwrapped(run.train_env).goal_area == gym_envs(run.eval_env)[0].goal_area == "standard"
    hard = build_run(fetch_config(f"output_dir={tmp_path / 'hard'}"))  # another task: another run dir
    assert gym_envs(hard.eval_env)[0].goal_area == "hard"  # the paper's default
    with pytest.raises(ValueError, match="goal_area"):
        fetch_config("env.goal_area=easy")
    with pytest.raises(ValueError, match="not env.kwargs.goal_area"):
        fetch_config("+env.kwargs.goal_area=standard")


def test_hgg_needs_ddpg_and_the_fetch_recipe_refuses_nothing_it_needs():
    with pytest.raises(ValueError, match="method=hgg"):
        compose_config("train_dicurl", ["method=hgg"])
    assert compose_config("train_fetch", ["method=hgg"]).agent.algorithm == "ddpg"
