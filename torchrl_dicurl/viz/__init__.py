"""Matplotlib drawings: mazes, success curves, curricula, diffusion chains, reward maps.

``python -m torchrl_dicurl.viz RUN_DIR ... --out PLOTS_DIR`` writes them all for a set of
training runs (see :func:`~torchrl_dicurl.viz.report.write_plots`).
"""
from __future__ import annotations

from torchrl_dicurl.viz.curriculum import (
    curriculum_progress,
    diffusion_chain,
    load_curriculum_episodes,
    load_curriculum_goals,
    plot_curriculum_goals,
    plot_curriculum_progress,
    plot_diffusion_chain,
    plot_trained_goals,
    pool_states,
)
from torchrl_dicurl.viz.curves import load_metrics, plot_success_curves, success_band, sustained_steps
from torchrl_dicurl.viz.maps import (
    aim_reward_map,
    goal_grid,
    goal_map,
    plot_contour_map,
    plot_maps,
    q_value_map,
    rest_state,
    run_maps,
    sac_q_function,
)
from torchrl_dicurl.viz.maze import draw_maze
from torchrl_dicurl.viz.report import plot_success_by_env, write_plots
from torchrl_dicurl.viz.runs import (
    NotARunDirError,
    check_run_dir,
    group_runs,
    load_run,
    load_summary,
    run_env,
    run_method,
)

__all__ = [
    "NotARunDirError",
    "aim_reward_map",
    "check_run_dir",
    "curriculum_progress",
    "diffusion_chain",
    "draw_maze",
    "goal_grid",
    "goal_map",
    "group_runs",
    "load_curriculum_episodes",
    "load_curriculum_goals",
    "load_metrics",
    "load_run",
    "load_summary",
    "plot_contour_map",
    "plot_curriculum_goals",
    "plot_curriculum_progress",
    "plot_diffusion_chain",
    "plot_maps",
    "plot_success_by_env",
    "plot_success_curves",
    "plot_trained_goals",
    "pool_states",
    "q_value_map",
    "rest_state",
    "run_maps",
    "run_env",
    "run_method",
    "sac_q_function",
    "success_band",
    "sustained_steps",
    "write_plots",
]
