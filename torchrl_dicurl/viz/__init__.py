"""Matplotlib drawings: mazes, success curves, curricula, diffusion chains, reward maps."""
from __future__ import annotations

from torchrl_dicurl.viz.curves import load_metrics, plot_success_curves, success_band
from torchrl_dicurl.viz.maze import draw_maze

__all__ = ["draw_maze", "load_metrics", "plot_success_curves", "success_band"]
