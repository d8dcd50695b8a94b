"""Input normalisation inside the networks, so the TensorDict keeps world coordinates.

Two normalisers, one wrapper:

* :class:`FixedNormalizer`: ``(x - loc) / scale`` with a known box (the mazes: the authors
  map the maze extents to [-1, 1] for SAC and the AIM potential).
* :class:`RunningNormalizer`: ``clip((x - mean) / std, -5, 5)`` with running statistics
  (DDPG + HER on Fetch, as in the HER paper's code), updated from *collected* batches (a
  trainer hook calls :meth:`RunningNormalizer.update`), never from inside a forward pass.
* :class:`NormalizedInputs` applies one normaliser per input of a network.

The replay buffer, HER relabelling and the curriculum all keep raw coordinates.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor, nn

__all__ = ["FixedNormalizer", "NormalizedInputs", "RunningNormalizer"]


class FixedNormalizer(nn.Module):
    """``(x - loc) / scale`` with a fixed ``loc`` and ``scale`` (saved as buffers).

    Args:
        loc: the value mapped to 0, broadcast against the last dimension of the inputs.
        scale: the (positive) distance mapped to 1.

    Examples:
        >>> norm = FixedNormalizer(torch.tensor([4.0, 8.0]), torch.tensor([6.0, 10.0]))
        >>> norm(torch.tensor([[-2.0, 18.0]]))
        tensor([[-1.,  1.]])
    """

    def __init__(self, loc: Tensor, scale: Tensor) -> None:
        super().__init__()
        loc, scale = (torch.as_tensor(x, dtype=torch.float32) for x in (loc, scale))
        if (scale <= 0).any():
            raise ValueError(f"scale must be positive, got {scale.tolist()}.")
        self.register_buffer("loc", loc)
        self.register_buffer("scale", scale)

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.loc) / self.scale


class RunningNormalizer(nn.Module):
    """Running mean and std of a feature vector; calling it normalises and clips.

    Sums are kept in float64 buffers (``count``, ``sum``, ``sum_sq``), so the statistics
    are exact over everything seen and are saved by ``state_dict()``. Before any update
    the mean is 0 and the std 1.

    Args:
        size: feature dimension.
        clip: normalised values are clipped to ``[-clip, clip]``. Defaults to 5.
        eps: floor of the std. Defaults to 0.01 (the HER code's).

    Examples:
        >>> norm = RunningNormalizer(2)
        >>> norm.update(torch.tensor([[0.0, 10.0], [2.0, 10.0]]))
        >>> norm.mean, norm.std
        (tensor([ 1., 10.]), tensor([1.0000, 0.0100]))
        >>> norm(torch.tensor([[3.0, 10.0], [100.0, 10.0]]))
        tensor([[2., 0.],
                [5., 0.]])
    """

    def __init__(self, size: int, *, clip: float = 5.0, eps: float = 1e-2) -> None:
        super().__init__()
        if clip <= 0 or eps <= 0:
            raise ValueError(f"clip and eps must be positive, got clip={clip}, eps={eps}")
        self.size, self.clip, self.eps = int(size), float(clip), float(eps)
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("sum", torch.zeros(self.size, dtype=torch.float64))
        self.register_buffer("sum_sq", torch.zeros(self.size, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        """Adds the rows of ``x`` (``(..., size)``) to the statistics, in place."""
        if x.shape[-1] != self.size:
            raise ValueError(f"expected (..., {self.size}) inputs, got shape {tuple(x.shape)}")
        x = x.detach().reshape(-1, self.size).to(self.sum)
        self.count += x.shape[0]
        self.sum += x.sum(0)
        self.sum_sq += x.square().sum(0)

    @property
    def mean(self) -> Tensor:
        """The running mean (float32)."""
        return (self.sum / self.count.clamp_min(1)).float()

    @property
    def std(self) -> Tensor:
        """The running std, at least ``eps`` (float32); 1 before any update."""
        if self.count == 0:
            return torch.ones(self.size, device=self.sum.device)
        mean = self.sum / self.count
        var = (self.sum_sq / self.count - mean.square()).clamp_min(0)
        return var.sqrt().clamp_min(self.eps).float()

    def forward(self, x: Tensor) -> Tensor:
        mean, std = self.mean.to(x), self.std.to(x)
        return ((x - mean) / std).clamp(-self.clip, self.clip)

    def extra_repr(self) -> str:
        return f"size={self.size}, clip={self.clip}, count={int(self.count)}"


class _Shared:
    """Holds a module by reference; ``deepcopy`` keeps the reference (no stale copy)."""

    def __init__(self, module: nn.Module) -> None:
        self.module = module

    def __deepcopy__(self, memo: dict) -> _Shared:
        return self


class NormalizedInputs(nn.Module):
    """Feeds ``normalizer_i(x_i)`` of each input to ``net``; inputs past the list pass as is.

    The normalisers are **referenced, not owned**: they are not submodules, so they are
    not in ``parameters()`` / ``state_dict()`` of the network, TorchRL losses do not copy
    them into their target networks, and one set of statistics serves the actor, the
    critic and their targets (as in the HER code). Checkpoint them separately (the Fetch
    trainer's normaliser hook does) and keep them on the networks' device.

    Args:
        net: the wrapped network (e.g. TorchRL's ``MLP``, which concatenates its inputs).
        normalizers: one normaliser (:class:`RunningNormalizer`, :class:`FixedNormalizer`
            or ``None`` to pass the input as is) per leading input.

    Examples:
        >>> norm = RunningNormalizer(1)
        >>> norm.update(torch.tensor([[1.0], [3.0]]))
        >>> net = NormalizedInputs(torch.nn.Identity(), [norm])
        >>> net(torch.tensor([[4.0]]))
        tensor([[2.]])
        >>> list(net.state_dict())  # the statistics live with the normaliser only
        []
    """

    def __init__(self, net: nn.Module, normalizers: Sequence[nn.Module | None]) -> None:
        super().__init__()
        self.net = net
        self._normalizers = [None if n is None else _Shared(n) for n in normalizers]

    @property
    def normalizers(self) -> list[nn.Module | None]:
        """The referenced normalisers."""
        return [None if n is None else n.module for n in self._normalizers]

    def normalize(self, *inputs: Tensor) -> list[Tensor]:
        """The inputs as ``net`` receives them: each through its normaliser, if it has one."""
        normalizers = self.normalizers
        return [x if i >= len(normalizers) or normalizers[i] is None else normalizers[i](x)
                for i, x in enumerate(inputs)]

    def forward(self, *inputs: Tensor) -> Tensor:
        return self.net(*self.normalize(*inputs))

