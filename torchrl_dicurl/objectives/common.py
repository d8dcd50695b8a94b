"""What this project's loss modules share."""
from __future__ import annotations

from tensordict import TensorDictBase
from torch import Tensor
from torchrl.objectives.common import LossModule


def get_required(loss: LossModule, tensordict: TensorDictBase, name: str) -> Tensor:
    """The entry of ``tensordict`` at the loss's ``tensor_keys.<name>``, or a clear error.

    Raises:
        ValueError: naming the loss, the key and how to change it with ``set_keys``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_dicurl.modules import AIMPotential
        >>> from torchrl_dicurl.objectives import AIMLoss
        >>> loss = AIMLoss(AIMPotential(2))
        >>> get_required(loss, TensorDict({"desired_goal": torch.zeros(3, 2)}, [3]), "goal").shape
        torch.Size([3, 2])
    """
    key = getattr(loss.tensor_keys, name)
    value = tensordict.get(key, None)
    if value is None:
        raise ValueError(
            f"{type(loss).__name__}: key {key!r} ({name}) is missing from the input tensordict "
            f"(keys: {list(tensordict.keys(True, True))}); change it with set_keys({name}=...)."
        )
    return value
