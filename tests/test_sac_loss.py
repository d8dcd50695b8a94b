"""StackedCriticSACLoss: TorchRL's SACLoss with the twin critics in one batched call per layer."""
from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP, ValueOperator
from torchrl.objectives import SACLoss

from torchrl_dicurl.envs import make_env
from torchrl_dicurl.objectives import StackedCriticSACLoss, StackedCritics
from torchrl_dicurl.trainers.builders import make_sac_loss, make_sac_networks

SAC_SETTINGS = dict(num_qvalue_nets=2, loss_function="l2", alpha_init=0.3, min_alpha=0.001, max_alpha=0.5,
                    target_entropy="auto", delay_qvalue=True)


@pytest.fixture(scope="module")
def maze_sac():
    """The maze SAC networks with scaled inputs (so a skipped normaliser shows) and a replay-like batch."""
    env = make_env("PointUMaze")
    obs_dim = env.observation_spec["observation"].shape[-1]
    actor, qvalue = make_sac_networks(env, hidden_dim=32, num_layers=2,
                                      observation_scale=(torch.full((obs_dim,), 0.5), torch.full((obs_dim,), 3.0)),
                                      goal_scale=(torch.ones(2), torch.full((2,), 4.0)))
    torch.manual_seed(0)
    batch = env.rollout(64, break_when_any_done=False)
    return actor, qvalue, batch


def losses_and_grads(loss, batch):
    torch.manual_seed(1)
    out = loss(batch.clone(False))
    total = out["loss_actor"] + out["loss_qvalue"] + out["loss_alpha"]
    params = [p for p in loss.parameters() if p.requires_grad]
    return out, torch.autograd.grad(total, params)


@pytest.mark.filterwarnings("ignore:No target network updater")  # losses only: no target update
def test_stacked_critics_give_sac_losses_and_gradients(maze_sac):
    actor, qvalue, batch = maze_sac
    reference = SACLoss(actor, qvalue, deactivate_vmap=True, **SAC_SETTINGS)
    stacked = StackedCriticSACLoss(actor, qvalue, **SAC_SETTINGS)
    for loss in (reference, stacked):
        loss.make_value_estimator(gamma=0.99)
    # distinct critics and targets, so that a critic read with the other's parameters shows
    with torch.no_grad():
        for p in reference.parameters():
            p.add_(0.05 * torch.randn_like(p))
        for p in reference.target_qvalue_network_params.values(True, True):
            p.add_(0.05 * torch.randn_like(p))
    stacked.load_state_dict(reference.state_dict())
    (out_ref, grads_ref), (out, grads) = losses_and_grads(reference, batch), losses_and_grads(stacked, batch)
    for key in ("loss_actor", "loss_qvalue", "loss_alpha"):
        torch.testing.assert_close(out[key], out_ref[key], rtol=1e-5, atol=1e-6)
    assert len(grads) == len(grads_ref)
    for g, g_ref in zip(grads, grads_ref):
        torch.testing.assert_close(g, g_ref, rtol=1e-4, atol=1e-6)


def test_make_sac_loss_builds_the_stacked_loss():
    loss, _ = make_sac_loss(*make_sac_networks(make_env("PointUMaze"), hidden_dim=8, num_layers=1))
    assert isinstance(loss, StackedCriticSACLoss)
    assert isinstance(loss._vmap_qnetworkN0, StackedCritics)


def test_stacked_critics_apply_each_critics_own_parameters_and_activation():
    qvalue = ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8, 8], activation_class=nn.Tanh),
                           in_keys=["obs", "action"])
    params = TensorDict.from_module(qvalue).expand(3).clone()
    params.apply_(lambda p: p.add_(torch.randn_like(p)))
    td = TensorDict({"obs": torch.randn(2, 4, 3), "action": torch.randn(2, 4, 2)}, [2, 4])
    values = StackedCritics(qvalue)(td, params)["state_action_value"]
    assert values.shape == (3, 2, 4, 1)
    for i in range(3):
        with params[i].to_module(qvalue):
            torch.testing.assert_close(values[i], qvalue(td.clone())["state_action_value"])


@pytest.mark.parametrize("net, message", [
    (nn.Sequential(nn.Linear(5, 8), nn.LayerNorm(8), nn.Linear(8, 1)), "layer 1 is LayerNorm"),
    (nn.Sequential(nn.Linear(5, 8), nn.ReLU()), "ends in a nn.Linear"),
    (nn.Sequential(nn.Linear(5, 1, bias=False)), "layer 0 is Linear"),
    (nn.Identity(), "needs an MLP or nn.Sequential"),
])
def test_critics_it_cannot_stack_are_refused_by_name(net, message):
    module = TensorDictModule(net, in_keys=["x"], out_keys=["state_action_value"])
    with pytest.raises(TypeError, match=message):
        StackedCritics(module)
