"""Every bad setting is refused up front, by name, with a clear message (no silent wrong result).

Fast cases only: configs are composed as the scripts compose them, library objects are
built on tiny inputs. Each case names the setting the message must contain.
"""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from torchrl_dicurl import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.curriculum import DiffusionGoalProposer, HGGGoalProposer, PoolGoalProposer
from torchrl_dicurl.data import EpisodeFeedbackTracker, GoalReplayBuffer, TrajectoryPool, make_her_replay_buffer
from torchrl_dicurl.envs import make_env
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.trainers import compose_config
from torchrl_dicurl.trainers.builders import make_sac_loss, make_sac_networks

CONFIG_CASES = [
    ("train_dicurl", "agent.hidden_dim=0", "agent.hidden_dim must be positive"),
    ("train_dicurl", "agent.num_layers=0", "agent.num_layers must be positive"),
    ("train_dicurl", "agent.buffer_capacity=0", "agent.buffer_capacity must be positive"),
    ("train_dicurl", "agent.tau=5", r"agent.tau must be in \[0, 1\]"),
    ("train_dicurl", "agent.gamma=2", r"agent.gamma must be in \[0, 1\]"),
    ("train_dicurl", "agent.her_ratio=1.5", r"agent.her_ratio must be in \[0, 1\]"),
    ("train_dicurl", "agent.updates_per_step=-1", "agent.updates_per_step must be positive"),
    ("train_dicurl", "agent.lr=0", "agent.lr must be positive"),
    ("train_dicurl", "agent.alpha_min=0", "agent.alpha_min"),
    ("train_dicurl", "agent.reward=dense", "agent.reward must be one of"),
    ("train_dicurl", "stop_at_success=2", r"stop_at_success must be in \[0, 1\]"),
    ("train_dicurl", "total_steps=0", "total_steps must be positive"),
    ("train_dicurl", "eval_every_steps=0", "eval_every_steps must be positive"),
    ("train_dicurl", "checkpoint_every_steps=0", "checkpoint_every_steps must be positive"),
    ("train_dicurl", "curriculum.aim_lambda=-1", "curriculum.aim_lambda must be >= 0"),
    ("train_dicurl", "curriculum.every_episodes=0", "curriculum.every_episodes must be positive"),
    ("train_dicurl", "curriculum.aim_every_steps=0", "curriculum.aim_every_steps must be positive"),
    ("train_dicurl", "curriculum.n_desired_goals=0", "curriculum.n_desired_goals must be positive"),
    ("train_dicurl", "curriculum.batch_size=0", "curriculum.batch_size must be positive"),
    ("train_dicurl", "curriculum.iterations=-3", "curriculum.iterations must be >= 0"),
    ("train_dicurl", "curriculum.goal_noise=-0.1", "curriculum.goal_noise must be >= 0"),
    ("train_dicurl", "curriculum.pool_min_state_std=-1", "curriculum.pool_min_state_std must be >= 0"),
    ("train_dicurl", "curriculum.train_every_refreshes=0", "curriculum.train_every_refreshes must be positive"),
    ("train_dicurl", "curriculum.selection_cost=foo", "curriculum.selection_cost must be one of"),
    ("train_dicurl", "curriculum.aim_her_strategy=past", "curriculum.aim_her_strategy must be one of"),
    ("train_dicurl", "method=ppo", "method must be one of"),
    ("train_dicurl", "method=hgg", "method=hgg values trajectories with DDPG"),
    ("train_dicurl", "logger=mlflow", "logger must be one of"),
    ("train_dicurl", "env=FetchPush", "is a Fetch task: train it with examples/train_fetch.py"),
    ("train_fetch", "env.goal_area=easy", "env.goal_area must be one of"),
    ("train_fetch", "agent.random_eps=-1", r"agent.random_eps must be in \[0, 1\]"),
    ("train_fetch", "agent.target_update=never", "agent.target_update must be one of"),
]


@pytest.mark.parametrize("script, override, message", CONFIG_CASES, ids=[c[1] for c in CONFIG_CASES])
def test_bad_setting_is_refused_by_name(script, override, message):
    with pytest.raises(ValueError, match=message):
        compose_config(script, [override])


@pytest.mark.parametrize("override", ["env=PointLMaze", "agent.hiddn_dim=3", "curriculum=spiral"])
def test_unknown_option_or_key_is_refused_by_hydra_naming_it(override):
    from hydra.errors import ConfigCompositionException
    from omegaconf.errors import ConfigKeyError

    with pytest.raises((ConfigCompositionException, ConfigKeyError), match=override.split("=")[0].split(".")[-1]):
        compose_config("train_dicurl", [override])


def _diffusion() -> GoalDiffusion:
    return GoalDiffusion(GoalDenoiser(2, 6, hidden_dim=8), goal_low=-1.0, goal_high=1.0)


def _aim_batch(n: int) -> TensorDict:
    goals = torch.zeros(n, 2)
    return TensorDict({"achieved_goal": goals, "desired_goal": goals, "next": {"achieved_goal": goals}}, [n])


API_CASES = [
    (lambda: AIMLoss(AIMPotential(2), lambda_=-1.0), "lambda_ must be >= 0"),
    (lambda: AIMLoss(AIMPotential(2))(_aim_batch(0)), "is empty"),
    (lambda: AIMLoss(AIMPotential(2))(_aim_batch(3).apply(lambda x: x * float("nan"))), "non-finite"),
    (lambda: PoolGoalProposer(2, noise_std=-1.0), "noise_std must be >= 0"),
    (lambda: PoolGoalProposer(2, capacity=0), "capacity must be >= 1"),
    (lambda: PoolGoalProposer(2, refresh_every=0), "refresh_every must be positive"),
    (lambda: PoolGoalProposer(2).set_pool(torch.zeros(0, 2)), "no goal"),
    (lambda: PoolGoalProposer(2).set_pool(torch.full((1, 2), float("nan"))), "non-finite"),
    (lambda: PoolGoalProposer(2).propose(torch.zeros(3, 5)), r"task_goal must be \(n, 2\)"),
    (lambda: DiffusionGoalProposer(_diffusion()).select(torch.zeros(0, 5, 6), torch.zeros(3, 2)), "M > 0"),
    (lambda: DiffusionGoalProposer(_diffusion(), pick="first"), "pick must be one of"),
    (lambda: DiffusionGoalProposer(_diffusion(), n_desired_goals=0), "n_desired_goals must be positive"),
    (lambda: HGGGoalProposer(3, gamma=1.0), r"gamma must be in \[0, 1\)"),
    (lambda: HGGGoalProposer(3, L=0.0), "need L > 0"),
    (lambda: TrajectoryPool(capacity=0), "capacity must be positive"),
    (lambda: TrajectoryPool(min_displacement=-1.0), "min_displacement must be >= 0"),
    (lambda: TrajectoryPool().padded_states(), "TrajectoryPool is empty"),
    (lambda: make_her_replay_buffer(lambda td: td["next", "reward"], capacity=0), "capacity must be positive"),
    (lambda: GoalReplayBuffer(lambda td: td, success_distance=-1.0), "success_distance must be >= 0"),
    (lambda: EpisodeFeedbackTracker(gamma=2.0), r"gamma must be in \[0, 1\]"),
]


@pytest.mark.parametrize("call, message", API_CASES, ids=[c[1] for c in API_CASES])
def test_bad_library_input_gives_a_clear_error(call, message):
    with pytest.raises((ValueError, RuntimeError), match=message):
        call()


def test_nan_observations_into_the_diffusion_loss_are_refused_by_key():
    env = make_env("PointUMaze")
    sac_loss, _ = make_sac_loss(*make_sac_networks(env, hidden_dim=8, num_layers=1))
    loss = DiffusionGoalLoss(_diffusion(), sac_loss, AIMLoss(AIMPotential(2)))
    batch = TensorDict({"observation": torch.full((4, 6), float("nan")), "achieved_goal": torch.zeros(4, 2),
                        "task_goal": torch.zeros(4, 2)}, [4])
    with pytest.raises(ValueError, match="'observation' .* non-finite"):
        loss(batch)
