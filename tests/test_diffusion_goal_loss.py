"""Tests of the diffusion curriculum-goal loss (paper Eq. 11)."""
from __future__ import annotations


import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import DDPGLoss, SACLoss

from torchrl_dicurl.envs import make_env
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.objectives.common import agent_q_value
from torchrl_dicurl.trainers.builders import make_ddpg_networks

OBS_DIM, GOAL_DIM, ACT_DIM, BATCH, N_STEPS = 6, 2, 2, 32, 10
TARGET = torch.tensor([1.5, -1.0])


class ToyQ(nn.Module):
    """A fixed critic: Q(s, g, a) = -scale ||g - target||^2."""

    def __init__(self, target: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("target", target)
        self.scale = nn.Parameter(torch.ones(()))

    def forward(self, observation, goal, action):
        return -self.scale * (goal - self.target).pow(2).sum(-1, keepdim=True)


def make_actor(obs_key: str = "observation") -> ProbabilisticActor:
    mlp = MLP(in_features=OBS_DIM + GOAL_DIM, out_features=2 * ACT_DIM, num_cells=[32])
    return ProbabilisticActor(
        TensorDictSequential(
            TensorDictModule(mlp, in_keys=[obs_key, "desired_goal"], out_keys=["param"]),
            TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        return_log_prob=True,
    )


def make_sac(critic: nn.Module | None = None, obs_key: str = "observation") -> SACLoss:
    if critic is None:
        critic = MLP(in_features=OBS_DIM + GOAL_DIM + ACT_DIM, out_features=1, num_cells=[32])
    qvalue = ValueOperator(critic, in_keys=[obs_key, "desired_goal", "action"])
    return SACLoss(make_actor(obs_key), qvalue, num_qvalue_nets=2)


def make_loss(
    sac: SACLoss | None = None, bounds: float | None = None, **weights
) -> DiffusionGoalLoss:
    torch.manual_seed(0)
    low, high = (None, None) if bounds is None else (-bounds, bounds)
    diffusion = GoalDiffusion(
        GoalDenoiser(GOAL_DIM, OBS_DIM, hidden_dim=64),
        n_steps=N_STEPS,
        goal_low=low,
        goal_high=high,
    )
    aim_loss = AIMLoss(AIMPotential(GOAL_DIM))
    return DiffusionGoalLoss(diffusion, sac if sac is not None else make_sac(), aim_loss, **weights)


def make_batch(n: int = BATCH) -> TensorDict:
    return TensorDict(
        {
            "observation": torch.randn(n, OBS_DIM),
            "achieved_goal": torch.randn(n, GOAL_DIM),
            "desired_goal": torch.randn(n, GOAL_DIM),
            "task_goal": torch.tensor([3.0, 3.0]).expand(n, GOAL_DIM).clone(),
            "action": torch.rand(n, ACT_DIM) * 2 - 1,
        },
        [n],
    )


def sac_and_aim_params(loss_fn: DiffusionGoalLoss) -> list[torch.Tensor]:
    return [*loss_fn.sac_loss.parameters(), *loss_fn.aim_loss.parameters()]


def test_outputs_are_finite_and_sum_to_eq11():
    loss_fn = make_loss()
    out = loss_fn(make_batch())
    expected_keys = {
        "loss_diffusion", "loss_q", "loss_aim", "total_loss",
        "diffusion_loss", "q_value", "aim_reward", "goal_mean", "goal_std",
    }
    assert expected_keys <= set(out.keys())
    assert all(torch.isfinite(value).all() for value in out.values())
    # what TorchRL trainers sum (keys starting with "loss") is Eq. 11, counted once
    trainer_sum = sum(value for key, value in out.items() if key.startswith("loss"))
    torch.testing.assert_close(trainer_sum, out["total_loss"])
    torch.testing.assert_close(out["loss_diffusion"], 1.0 * out["diffusion_loss"])
    torch.testing.assert_close(out["loss_q"], -10.0 * out["q_value"])
    torch.testing.assert_close(out["loss_aim"], -1.0 * out["aim_reward"])
    assert out["goal_mean"].shape == (GOAL_DIM,)


def test_parameters_are_the_diffusion_models_only():
    loss_fn = make_loss()
    assert {id(p) for p in loss_fn.parameters()} == {id(p) for p in loss_fn.diffusion.parameters()}


@pytest.mark.parametrize("term", ["q", "aim"])
def test_term_gradients_reach_the_first_layer_through_all_steps(term):
    weights = {"xi_d": 0.0, "xi_q": float(term == "q"), "xi_r": float(term == "aim")}
    loss_fn = make_loss(**weights)
    loss_fn.aim_loss(make_batch().set(("next", "achieved_goal"), torch.randn(BATCH, GOAL_DIM)))
    batch = make_batch()
    hits = []

    def forward_hook(module, args, output):
        output.register_hook(lambda grad: hits.append(bool(grad.abs().sum() > 0)))

    handle = loss_fn.diffusion.denoiser.register_forward_hook(forward_hook)
    out = loss_fn(batch)
    handle.remove()
    out["total_loss"].backward()
    # every one of the N reverse steps passes gradient back to the denoiser
    assert sum(hits) == N_STEPS
    first = loss_fn.diffusion.denoiser.net[0].weight.grad
    assert first is not None and first.abs().sum() > 0
    assert all(p.grad is None for p in sac_and_aim_params(loss_fn))
    other = out["loss_aim"] if term == "q" else out["loss_q"]
    assert other.item() == 0.0


def test_diffusion_term_alone_leaves_critic_and_potential_untouched():
    loss_fn = make_loss(xi_d=1.0, xi_q=0.0, xi_r=0.0)
    out = loss_fn(make_batch().exclude("task_goal"))
    assert out["loss_q"].item() == 0.0 and out["loss_aim"].item() == 0.0
    assert torch.isfinite(out["q_value"]) and torch.isnan(out["aim_reward"])
    out["total_loss"].backward()
    assert loss_fn.diffusion.denoiser.net[0].weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in sac_and_aim_params(loss_fn))


@pytest.mark.parametrize("action_mode", ["deterministic", "random"])
def test_q_term_moves_goals_towards_higher_q(action_mode):
    # goals clamped to a maze-like box, as the authors run it
    loss_fn = make_loss(sac=make_sac(ToyQ(TARGET)), bounds=4.0, xi_d=0.0, xi_q=1.0, xi_r=0.0,
                        action_mode=action_mode)
    optimizer = torch.optim.Adam(loss_fn.parameters(), lr=3e-3)
    batch = make_batch(64)

    def mean_distance() -> float:
        generator = torch.Generator().manual_seed(0)
        goals = loss_fn.diffusion.sample(batch["observation"], generator=generator)
        return (goals - TARGET).norm(dim=-1).mean().item()

    before = mean_distance()
    for _ in range(40):
        out = loss_fn(batch)
        optimizer.zero_grad()
        out["total_loss"].backward()
        optimizer.step()
    after = mean_distance()
    # measured: 4.29 -> 0.40
    assert after < 0.3 * before, f"mean distance to the Q maximum: {before:.3f} -> {after:.3f}"
    assert loss_fn.sac_loss.qvalue_network_params["module", "scale"].grad is None


def test_q_reduction_min_and_mean():
    sac = make_sac()
    batch = make_batch()
    goal = torch.randn(BATCH, GOAL_DIM)
    q_min = make_loss(sac=sac, q_reduction="min").q_value(batch, batch["observation"], goal)
    q_mean = make_loss(sac=sac, q_reduction="mean").q_value(batch, batch["observation"], goal)
    assert q_min.shape == (BATCH, 1)
    assert (q_min <= q_mean + 1e-6).all() and (q_min < q_mean - 1e-6).any()


class ActionQ(nn.Module):
    """Q(s, g, a) = -scale ||a - 0.3||^2: which action (and which critic) Eq. 11 reads shows."""

    def __init__(self) -> None:
        super().__init__()
        self.scale = nn.Parameter(torch.ones(()))

    def forward(self, observation, goal, action):
        return -self.scale * (action - 0.3).pow(2).sum(-1, keepdim=True)


def test_q_term_is_the_smaller_critic_at_the_actors_deterministic_action():
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    sac = make_sac(ActionQ())
    sac.qvalue_network_params["module", "scale"].data.copy_(torch.tensor([1.0, 3.0]))  # two different critics
    batch, goal = make_batch(), torch.randn(BATCH, GOAL_DIM)
    q = make_loss(sac=sac).q_value(batch, batch["observation"], goal)
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        action = sac.actor_network(TensorDict({"observation": batch["observation"], "desired_goal": goal},
                                              [BATCH]))["action"]
    per_critic = torch.stack([-scale * (action - 0.3).pow(2).sum(-1, keepdim=True) for scale in (1.0, 3.0)])
    torch.testing.assert_close(q, per_critic.min(0).values)  # not the stored action, a sample, nor the mean
    first = make_loss(sac=sac, q_reduction="first").q_value(batch, batch["observation"], goal)
    torch.testing.assert_close(first, per_critic[0])  # the authors' Q1


def test_set_keys():
    loss_fn = make_loss(sac=make_sac(obs_key="state"))
    loss_fn.set_keys(observation="state", achieved_goal="ag", task_goal="g_d")
    batch = make_batch()
    renamed = TensorDict(
        {"state": batch["observation"], "ag": batch["achieved_goal"], "g_d": batch["task_goal"]},
        [BATCH],
    )
    out = loss_fn(renamed)
    assert torch.isfinite(out["total_loss"])
    with pytest.raises(ValueError, match="'ag'"):
        loss_fn(renamed.exclude("ag"))


@pytest.mark.parametrize("missing", ["observation", "achieved_goal", "task_goal"])
def test_missing_key_raises(missing):
    loss_fn = make_loss()
    with pytest.raises(ValueError, match=f"'{missing}'"):
        loss_fn(make_batch().exclude(missing))


def test_goal_dim_mismatch_raises_with_shapes():
    loss_fn = make_loss()
    batch = make_batch()
    batch["achieved_goal"] = torch.randn(BATCH, 3)
    with pytest.raises(ValueError, match=r"\(32, 3\).*\(32, 2\)"):
        loss_fn(batch)
    batch = make_batch()
    batch["task_goal"] = torch.randn(BATCH, 3)
    with pytest.raises(ValueError, match=r"task_goal.*\(32, 3\)"):
        loss_fn(batch)
    batch = make_batch()
    batch["observation"] = torch.randn(BATCH, OBS_DIM + 1)
    with pytest.raises(ValueError, match=r"observation.*\(32, 7\)"):
        loss_fn(batch)


def test_invalid_weights():
    with pytest.raises(ValueError, match="at least one"):
        make_loss(xi_d=0.0, xi_q=0.0, xi_r=0.0)
    with pytest.raises(ValueError, match="xi_q"):
        make_loss(xi_q=-1.0)


def test_random_action_mode_reads_q_at_a_sampled_action():
    sac = make_sac(ActionQ())
    batch, goal = make_batch(), torch.randn(BATCH, GOAL_DIM)
    deterministic = make_loss(sac=sac).q_value(batch, batch["observation"], goal)
    random_mode = make_loss(sac=sac, action_mode="random")
    torch.manual_seed(1)
    first = random_mode.q_value(batch, batch["observation"], goal)
    torch.manual_seed(2)
    second = random_mode.q_value(batch, batch["observation"], goal)
    assert not torch.allclose(first, deterministic)  # not the actor's mode
    assert not torch.allclose(first, second)  # a fresh sample per call


@pytest.mark.parametrize("aim_scale", ["2sigma", "variance"])
def test_the_aim_term_uses_the_losss_aim_scale(aim_scale):
    loss_fn = make_loss(aim_scale=aim_scale)
    batch, goal = make_batch(), torch.randn(BATCH, GOAL_DIM)
    reward = loss_fn._aim_reward(batch, batch["observation"], goal)
    expected = loss_fn.aim_loss.reward(goal, batch["task_goal"], scale=aim_scale)
    other = loss_fn.aim_loss.reward(goal, batch["task_goal"], scale=({"2sigma", "variance"} - {aim_scale}).pop())
    torch.testing.assert_close(reward, expected)
    assert not torch.allclose(reward, other)


def test_the_samples_target_denoises_the_models_own_detached_goals():
    """denoise_target="samples" (the authors' maze code): L_d is Eq. 10 on this step's own
    reverse-chain goals, as a detached target, and the batch needs no achieved goal. The Q and
    AIM terms are on, so the chain keeps its graph and only the detach keeps L_d off it."""
    batch = make_batch().exclude("achieved_goal")
    loss_fn = make_loss(denoise_target="samples")
    state, params = batch["observation"], list(loss_fn.diffusion.parameters())
    torch.manual_seed(3)
    out = loss_fn(batch)
    got_grads = torch.autograd.grad(out["loss_diffusion"], params)
    torch.manual_seed(3)
    goal = loss_fn.diffusion.sample(state, keep_graph=True)
    detached = loss_fn.diffusion.p_losses(goal.detach(), state)
    torch.testing.assert_close(out["diffusion_loss"], detached.detach())
    torch.testing.assert_close(out["goal_mean"], goal.detach().mean(0))
    torch.testing.assert_close(got_grads, torch.autograd.grad(detached, params, retain_graph=True))
    torch.manual_seed(3)
    goal = loss_fn.diffusion.sample(state, keep_graph=True)  # a target that kept its graph
    through_target = torch.autograd.grad(loss_fn.diffusion.p_losses(goal, state), params)
    assert not all(torch.allclose(a, b) for a, b in zip(got_grads, through_target))


def test_the_achieved_target_denoises_the_batchs_achieved_goals():
    batch = make_batch()
    loss_fn = make_loss()
    torch.manual_seed(3)
    out = loss_fn(batch)
    torch.manual_seed(3)
    expected = loss_fn.diffusion.p_losses(batch["achieved_goal"], batch["observation"])
    torch.testing.assert_close(out["diffusion_loss"], expected.detach())
    with pytest.raises(ValueError, match="denoise_target"):
        make_loss(denoise_target="buffer")


# ------------------------------------------------------------ agent_q_value: Eq. 11's Q(s, g, pi(s, g))
def q_by_hand(sac, state, goal, **inputs) -> torch.Tensor:
    """Each critic at the actor's deterministic action, ``(n_critics, *B, 1)``."""
    td = TensorDict({"observation": state, "desired_goal": goal, **inputs}, batch_size=state.shape[:-1])
    with set_exploration_type(ExplorationType.DETERMINISTIC), sac.actor_network_params.to_module(sac.actor_network):
        td = sac.actor_network(td)
    values = []
    for params in sac.qvalue_network_params.unbind(0):
        with params.to_module(sac.qvalue_network):
            values.append(sac.qvalue_network(td.clone())["state_action_value"])
    return torch.stack(values)


def test_agent_q_value_is_the_critics_at_the_deterministic_action_reduced_as_asked():
    torch.manual_seed(0)
    sac = make_sac()
    with torch.no_grad():  # two different critics, so that the reductions differ
        sac.qvalue_network_params.apply_(lambda p: p.add_(torch.randn_like(p)))
    state, goal = torch.randn(16, OBS_DIM), torch.randn(16, GOAL_DIM)
    by_hand = q_by_hand(sac, state, goal)
    assert not torch.allclose(by_hand[0], by_hand[1])
    torch.testing.assert_close(agent_q_value(sac, state, goal), by_hand.min(0).values)
    torch.testing.assert_close(agent_q_value(sac, state, goal, reduction="mean"), by_hand.mean(0))
    torch.testing.assert_close(agent_q_value(sac, state, goal, reduction="first"), by_hand[0])


def test_agent_q_value_reads_state_and_goal_over_the_contexts_and_other_inputs_from_it():
    torch.manual_seed(0)
    critic = MLP(in_features=OBS_DIM + GOAL_DIM + ACT_DIM + 1, out_features=1, num_cells=[32])
    qvalue = ValueOperator(critic, in_keys=["observation", "desired_goal", "action", ("extra", "x")])
    sac = SACLoss(make_actor(), qvalue, num_qvalue_nets=2)
    state, goal, extra = torch.randn(8, OBS_DIM), torch.randn(8, GOAL_DIM), torch.randn(8, 1)
    context = TensorDict({"observation": torch.randn(8, OBS_DIM), "desired_goal": torch.randn(8, GOAL_DIM),
                          "extra": {"x": extra}}, [8])
    value = agent_q_value(sac, state, goal, context=context)
    torch.testing.assert_close(value, q_by_hand(sac, state, goal, extra={"x": extra}).min(0).values)
    context["extra", "x"] = extra + 1.0
    assert not torch.allclose(agent_q_value(sac, state, goal, context=context), value)


def test_agent_q_value_of_a_ddpg_agent_is_its_one_critic():
    # TorchRL's own DDPGLoss, which has no action key (the library's Fetch loss adds one)
    loss = DDPGLoss(*make_ddpg_networks(make_env("PointUMaze"), hidden_dim=16, num_layers=1))
    state, goal = torch.randn(5, 6), torch.randn(5, 2)
    td = TensorDict({"observation": state, "desired_goal": goal}, [5])
    with loss.actor_network_params.to_module(loss.actor_network):
        td = loss.actor_network(td)
    with loss.value_network_params.to_module(loss.value_network):
        expected = loss.value_network(td)["state_action_value"]
    torch.testing.assert_close(agent_q_value(loss, state, goal), expected)
