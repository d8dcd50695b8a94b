"""Shared pytest configuration."""
from __future__ import annotations

import os

# Plots in tests render off-screen; set before anything imports pyplot.
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

# Tests use small tensors: on a shared 2-core machine one thread is several times faster
# than two fighting over the cores.
torch.set_num_threads(1)
