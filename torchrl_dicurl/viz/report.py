"""All the paper's plots of a set of training runs, written as PNG files.

:func:`write_plots` is what ``python -m torchrl_dicurl.viz`` runs: success curves of every
run grouped by ``(env, method)``, and per run the curriculum goals along training, the
reverse diffusion chain and the AIM-reward / Q maps of its last checkpoint.
"""
from __future__ import annotations

import logging
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from torchrl_dicurl.envs import gym_unwrapped
from torchrl_dicurl.envs.layouts import MAZES, get_maze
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
from torchrl_dicurl.viz.curves import plot_success_curves
from torchrl_dicurl.viz.maps import plot_maps, run_maps
from torchrl_dicurl.viz.runs import check_run_dir, group_runs, latest_checkpoint, load_run, load_summary, run_names

logger = logging.getLogger(__name__)

__all__ = ["plot_success_by_env", "write_plots"]


def _save(fig: Figure, path: Path, dpi: int) -> Path:
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    logger.info("wrote %s", path)
    return path


def plot_success_by_env(run_dirs: Sequence[str | Path]) -> Figure:
    """Success-rate curves, one panel per env and one mean +- std band per method (Fig. 1).

    Examples:
        >>> fig = plot_success_by_env(["runs/u_s0", "runs/u_s1", "runs/n_s0"])  # doctest: +SKIP
    """
    by_env: dict[str, dict[str, list[Path]]] = defaultdict(dict)
    for (env, method), dirs in sorted(group_runs(run_dirs).items()):
        by_env[env][method] = dirs
    fig, axes = plt.subplots(1, len(by_env), figsize=(5 * len(by_env), 3.8), squeeze=False, layout="constrained")
    for ax, (env, groups) in zip(axes.flat, by_env.items()):
        plot_success_curves(groups, ax, title=env)
    return fig


def _curriculum_figure(run_dir: Path, title: str) -> Figure:
    summary = load_summary(run_dir)
    data = load_curriculum_goals(run_dir)
    rows, cols = get_maze(summary["env"]).shape
    fig, ax = plt.subplots(figsize=(5.0, 4.2 * rows / cols), layout="constrained")
    plot_curriculum_goals(summary["env"], data["goals"], data["env_steps"], ax, title=title)
    return fig


def _checkpoint_figures(run_dir: Path, title: str, resolution: int, max_states: int) -> dict[str, Figure]:
    """The diffusion-chain and map figures of a run's newest checkpoint."""
    figures = {}
    with load_run(run_dir) as run:
        env = gym_unwrapped(run.train_env)
        steps = f"{title}, {run.trainer.collected_frames:,} env steps"
        pool = run.trainer._modules["curriculum"].pool if run.diffusion is not None else None
        if pool is not None and len(pool):
            chain = diffusion_chain(run.diffusion, pool_states(pool), max_states=max_states, seed=run.cfg.seed)
            figures["diffusion_chain"] = plot_diffusion_chain(env, chain, title=f"reverse diffusion: {steps}")
        elif pool is not None:
            logger.warning("%s: the checkpoint's trajectory pool is empty, no diffusion chain drawn", run_dir)
        figures["aim_q_maps"] = plot_maps(env, run_maps(run, resolution), title=steps)
    return figures


def write_plots(
    run_dirs: Sequence[str | Path],
    out_dir: str | Path,
    *,
    dpi: int = 120,
    resolution: int = 60,
    max_states: int = 500,
) -> list[Path]:
    """Writes every plot of ``run_dirs`` into ``out_dir`` and returns the files written.

    ``success_curves.png`` groups all runs; each run ``<name>`` (its folder name, with
    parent folders when names clash) adds ``<name>_curriculum.png`` when it has a
    ``curriculum_goals.csv``, ``<name>_trained_goals.png`` (the goals of its episodes at three
    stretches of training, any teacher) and ``<name>_progress.png`` (how far along the maze
    those goals lie, :func:`~torchrl_dicurl.viz.curriculum.curriculum_progress`) when it has a
    ``curriculum_episodes.csv``,
    ``<name>_diffusion_chain.png`` (curriculum methods) and
    ``<name>_aim_q_maps.png`` when it has a checkpoint.

    Args:
        run_dirs: finished training run directories.
        out_dir: where the PNGs go (created if needed).
        dpi: resolution of the PNGs.
        resolution: goal-grid points per axis of the AIM / Q maps.
        max_states: most pooled states the diffusion chain is conditioned on.

    Raises:
        NotARunDirError: one of ``run_dirs`` is not a run dir (checked before any plot).

    Examples:
        >>> files = write_plots(["runs/u_s0", "runs/u_s1"], "plots")  # doctest: +SKIP
    """
    run_dirs = [check_run_dir(d) for d in run_dirs]
    if not run_dirs:
        raise ValueError("no run dirs given")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [_save(plot_success_by_env(run_dirs), out / "success_curves.png", dpi)]
    for run_dir, name in zip(run_dirs, run_names(run_dirs)):
        summary = load_summary(run_dir)
        title = f"{summary['env']} {summary['method']} seed {summary['seed']}"
        if summary["env"] not in MAZES:  # the curriculum and map figures draw a maze
            logger.warning("%s is not a maze run: only its success curve is drawn", run_dir)
            continue
        if (run_dir / "curriculum_goals.csv").is_file():
            written.append(_save(_curriculum_figure(run_dir, title), out / f"{name}_curriculum.png", dpi))
        if (run_dir / "curriculum_episodes.csv").is_file():
            episodes = load_curriculum_episodes(run_dir)
            fig = plot_trained_goals(summary["env"], episodes, title=f"{title}: goals trained on")
            written.append(_save(fig, out / f"{name}_trained_goals.png", dpi))
            ax = plot_curriculum_progress(curriculum_progress(summary["env"], episodes), title=f"{title}: along the maze")
            written.append(_save(ax.figure, out / f"{name}_progress.png", dpi))
        if latest_checkpoint(run_dir) is None:
            logger.warning("%s has no checkpoint: no diffusion chain or AIM/Q maps", run_dir)
            continue
        for kind, fig in _checkpoint_figures(run_dir, title, resolution, max_states).items():
            written.append(_save(fig, out / f"{name}_{kind}.png", dpi))
    return written
