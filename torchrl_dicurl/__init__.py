"""torchrl_dicurl: diffusion-based curriculum reinforcement learning on TorchRL."""
from __future__ import annotations

__version__ = "0.1.0"
