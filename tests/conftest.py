"""Shared pytest configuration."""
from __future__ import annotations

import os

# Plots in tests render off-screen; set before anything imports pyplot.
os.environ.setdefault("MPLBACKEND", "Agg")

import torch  # noqa: E402

# Tests use small tensors: on a shared 2-core machine one thread is several times faster
# than two fighting over the cores.
torch.set_num_threads(1)

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

TINY_MAZE = (
    "agent.hidden_dim=32", "agent.num_layers=2", "agent.batch_size=32", "agent.init_random_steps=100",
    "agent.frames_per_batch=50", "agent.updates_per_step=0.2", "agent.buffer_capacity=5000",
    "curriculum.denoiser_hidden_dim=32",
    "curriculum.every_episodes=1", "curriculum.iterations=3", "curriculum.batch_size=64",
    "curriculum.pool_trajectories=10", "curriculum.n_desired_goals=5", "curriculum.aim_every_steps=100",
    "curriculum.aim_batch_size=32", "eval_every_steps=100", "eval_episodes=2", "checkpoint_every_steps=100",
    "progress_bar=false",
)
"""A maze run small enough for a test: every part of Algorithm 2 runs within a few hundred steps."""

TINY_FETCH = (
    "agent.hidden_dim=32", "agent.num_layers=2", "agent.batch_size=32", "agent.frames_per_batch=50",
    "agent.updates_per_step=0.2", "agent.buffer_capacity=5000", "curriculum.pool_trajectories=20",
    "curriculum.n_desired_goals=5", "curriculum.every_episodes=2", "curriculum.denoiser_hidden_dim=32",
    "curriculum.iterations=2", "curriculum.batch_size=64", "curriculum.aim_every_steps=100",
    "curriculum.aim_batch_size=32", "eval_every_steps=100", "eval_episodes=2", "checkpoint_every_steps=100",
    "progress_bar=false",
    "curriculum.pool_min_displacement=0.0",  # random policies seldom move the object in 300 steps
)
"""The same for the Fetch recipe."""


@pytest.fixture
def tiny_config(tmp_path: Path):
    """``tiny_config(*overrides, script="train_dicurl")``: a tiny run config in ``tmp_path/run``,
    composed as the example script composes it (later overrides win)."""
    from torchrl_dicurl.trainers import compose_config

    def make(*overrides: str, script: str = "train_dicurl"):
        tiny = TINY_FETCH if script == "train_fetch" else TINY_MAZE
        base = (*tiny, f"output_dir={tmp_path / 'run'}", "total_steps=300")
        return compose_config(script, _last_wins([*base, *overrides]))

    return make


def _last_wins(overrides: list[str]) -> list[str]:
    """Hydra refuses a key given twice: keep the last value of each."""
    by_key = {o.split("=", 1)[0]: o for o in overrides}
    return list(by_key.values())
