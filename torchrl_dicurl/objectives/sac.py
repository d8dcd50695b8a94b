"""TorchRL's ``SACLoss`` with its twin critics evaluated together, one batched matmul a layer.

``SACLoss`` keeps the critics' parameters stacked (a ``[num_qvalue_nets]`` TensorDict) and
evaluates them with ``torch.vmap``, or, with ``deactivate_vmap=True``, one plain call per critic
after swapping its parameters into the module. Both cost more than the maths on a CPU: at
3 x 256 and batch 256 the update took 1.41x a tensor-only one with the plain calls and 1.26x
with the call below (``benchmarks/results/throughput.md``). For critics that are an MLP of ``nn.Linear`` layers
(TorchRL's ``MLP``, optionally behind :class:`~torchrl_dicurl.modules.NormalizedInputs`) the
stacked parameters can be used as they are: ``x_{l+1} = act(b_l + x_l W_l^T)`` for all critics
at once with ``torch.baddbmm``. Only the critic call changes; every loss term, target and
reduction is ``SACLoss``'s own.
"""
from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.modules import MLP
from torchrl.objectives import SACLoss

from torchrl_dicurl.modules.normalization import NormalizedInputs

__all__ = ["StackedCritics", "StackedCriticSACLoss"]


class StackedCritics:
    """Evaluates ``n`` critics of one MLP shape from their stacked parameters.

    Called as ``critics(td, params)`` with ``params`` of batch size ``[n]`` (the layout of
    ``SACLoss.qvalue_network_params``), it returns a TensorDict of batch size ``[n, *td.batch_size]``
    holding the critics' output under the module's out key, as ``SACLoss``'s vmapped call does
    for the key it reads.

    Args:
        qvalue_network: the critic, a :class:`~tensordict.nn.TensorDictModule` around TorchRL's
            ``MLP`` (or an ``nn.Sequential``) of ``nn.Linear`` layers with parameter-free layers
            (activations) between them, optionally behind
            :class:`~torchrl_dicurl.modules.NormalizedInputs`.

    Raises:
        TypeError: if the network holds a layer with parameters other than ``nn.Linear`` (a
            norm layer, say), or does not end in a ``nn.Linear``.

    Examples:
        >>> from torchrl.modules import ValueOperator
        >>> qvalue = ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8]), in_keys=["obs", "action"])
        >>> params = TensorDict.from_module(qvalue).expand(2).clone()
        >>> td = TensorDict({"obs": torch.randn(4, 3), "action": torch.randn(4, 2)}, [4])
        >>> StackedCritics(qvalue)(td, params)["state_action_value"].shape
        torch.Size([2, 4, 1])
    """

    def __init__(self, qvalue_network: TensorDictModule) -> None:
        net, prefix = qvalue_network.module, ("module",)
        self.inputs: NormalizedInputs | None = None
        if isinstance(net, NormalizedInputs):
            self.inputs, net, prefix = net, net.net, (*prefix, "net")
        self.layers = _layers(net, prefix)
        self.in_keys = list(qvalue_network.in_keys)
        self.out_key = qvalue_network.out_keys[0]

    def __call__(self, td: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        inputs = [td.get(key) for key in self.in_keys]
        x = torch.cat(inputs if self.inputs is None else self.inputs.normalize(*inputs), -1)
        n = params.batch_size[0]
        x = x.reshape(1, -1, x.shape[-1]).expand(n, -1, -1)
        for layer in self.layers:
            if isinstance(layer, nn.Module):
                x = layer(x)
            else:
                weight, bias = params.get(layer[0]), params.get(layer[1])
                x = torch.baddbmm(bias.unsqueeze(1), x, weight.transpose(1, 2))
        value = x.reshape(n, *td.batch_size, x.shape[-1])
        return TensorDict({self.out_key: value}, batch_size=[n, *td.batch_size], device=td.device)


def _layers(net: nn.Module, prefix: tuple[str, ...]) -> list[tuple[tuple[str, ...], tuple[str, ...]] | nn.Module]:
    """The critic's layers in order: a ``nn.Linear`` as the keys of its weight and bias in the
    stacked parameters, a parameter-free layer (an activation) as the module itself."""
    if not isinstance(net, (MLP, nn.Sequential)):
        raise TypeError(f"StackedCritics needs an MLP or nn.Sequential critic, got {type(net).__name__}")
    layers: list = []
    for name, layer in net.named_children():
        if isinstance(layer, nn.Linear) and layer.bias is not None:
            layers.append(((*prefix, name, "weight"), (*prefix, name, "bias")))
        elif next(layer.parameters(), None) is None and next(layer.buffers(), None) is None:
            layers.append(layer)
        else:
            raise TypeError(f"StackedCritics evaluates nn.Linear layers (with bias) and parameter-free "
                            f"layers between them; layer {name} is {type(layer).__name__}")
    if not layers or not isinstance(layers[-1], tuple):
        raise TypeError("StackedCritics needs a critic that ends in a nn.Linear layer")
    return layers


class StackedCriticSACLoss(SACLoss):
    """TorchRL's :class:`~torchrl.objectives.SACLoss` (v2) with the critics evaluated by
    :class:`StackedCritics` instead of ``vmap`` or a loop.

    It takes ``SACLoss``'s arguments; the critic must be an MLP of ``nn.Linear`` layers (what
    :func:`~torchrl_dicurl.trainers.make_sac_networks` builds; see :class:`StackedCritics`).
    Losses, targets and their gradients are ``SACLoss``'s to floating-point rounding
    (``tests/test_sac_loss.py``).

    Examples:
        >>> from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SoftUpdate
        >>> from tensordict.nn import NormalParamExtractor, TensorDictSequential
        >>> actor = ProbabilisticActor(TensorDictSequential(
        ...     TensorDictModule(MLP(in_features=3, out_features=4, num_cells=[8]), ["observation"], ["p"]),
        ...     TensorDictModule(NormalParamExtractor(), ["p"], ["loc", "scale"])),
        ...     in_keys=["loc", "scale"], distribution_class=TanhNormal)
        >>> qvalue = ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8]), in_keys=["observation", "action"])
        >>> loss = StackedCriticSACLoss(actor, qvalue, target_entropy=-2.0)
        >>> updater = SoftUpdate(loss, tau=0.005)  # the target critics' update, as with SACLoss
        >>> td = TensorDict({"observation": torch.randn(4, 3), "action": torch.rand(4, 2),
        ...     ("next", "observation"): torch.randn(4, 3), ("next", "reward"): torch.randn(4, 1),
        ...     ("next", "done"): torch.zeros(4, 1, dtype=torch.bool),
        ...     ("next", "terminated"): torch.zeros(4, 1, dtype=torch.bool)}, [4])
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss"))
        ['loss_actor', 'loss_alpha', 'loss_qvalue']
    """

    def _make_vmap(self) -> None:
        if self._version == 1:
            raise ValueError("StackedCriticSACLoss is SAC v2 only: pass no value_network")
        self._vmap_qnetworkN0 = StackedCritics(self.qvalue_network)
