"""Curriculum goals over the maze: along training (paper Figs. 3, 7-9) and along the
reverse diffusion chain ``g_N, ..., g_0`` (Figs. 2, 10, 12, 14).
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.axes import Axes
from matplotlib.colors import to_hex
from matplotlib.figure import Figure

from torchrl_dicurl.data import TrajectoryPool
from torchrl_dicurl.envs.layouts import get_maze
from torchrl_dicurl.modules.diffusion import GoalDiffusion
from torchrl_dicurl.viz.maze import draw_maze

logger = logging.getLogger(__name__)

__all__ = [
    "curriculum_progress",
    "diffusion_chain",
    "load_curriculum_episodes",
    "load_curriculum_goals",
    "plot_curriculum_goals",
    "plot_curriculum_progress",
    "plot_diffusion_chain",
    "plot_trained_goals",
    "pool_states",
]

# the paper's curriculum figures run from red (early) to purple (late)
TRAINING_CMAP = "rainbow_r"
CHAIN_CMAP = "plasma"


def load_curriculum_goals(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Reads a run's ``curriculum_goals.csv`` (one row per pooled goal per update).

    Args:
        run_dir: a training run's output directory (method ``dicurl`` or ``dicurl_st``).

    Returns:
        ``{"env_steps": (n,), "update": (n,), "goals": (n, goal_dim)}``.

    Raises:
        FileNotFoundError: the run wrote no curriculum goals.

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "curriculum_goals.csv").write_text(
        ...     "env_steps,update,goal_0,goal_1\\n100,1,0.5,1.0\\n200,2,2.0,3.0\\n")
        >>> data = load_curriculum_goals(d)
        >>> data["goals"].shape, data["env_steps"].tolist()
        ((2, 2), [100.0, 200.0])
    """
    path = Path(run_dir) / "curriculum_goals.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no curriculum_goals.csv in {run_dir}: only dicurl / dicurl_st runs write one")
    return _goal_table(path, ("env_steps", "update"))


def load_curriculum_episodes(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Reads a run's ``curriculum_episodes.csv`` (one row per finished training episode, any teacher).

    Returns:
        ``{"env_steps": (n,), "episode": (n,), "goal_id": (n,), "success": (n,), "goals": (n, goal_dim)}``,
        and ``"initial_achieved"`` and ``"final_achieved"`` (``(n, goal_dim)``: where each episode
        started and ended) when the table has them (runs from 2026-12-24 on).

    Raises:
        FileNotFoundError: the run wrote no such table (no teacher, or a run older than the table).

    Examples:
        >>> import tempfile, pathlib
        >>> d = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (d / "curriculum_episodes.csv").write_text(
        ...     "env_steps,episode,goal_id,success,goal_0,goal_1\\n100,1,-1,0,0.5,1.0\\n200,2,3,1,2.0,3.0\\n")
        >>> data = load_curriculum_episodes(d)
        >>> data["goals"].tolist(), data["success"].tolist()
        ([[0.5, 1.0], [2.0, 3.0]], [0.0, 1.0])
        >>> "final_achieved" in data  # a table written before the achieved goals were logged
        False
    """
    path = Path(run_dir) / "curriculum_episodes.csv"
    if not path.is_file():
        raise FileNotFoundError(f"no curriculum_episodes.csv in {run_dir}: the run had no teacher or predates the table")
    return _goal_table(path, ("env_steps", "episode", "goal_id", "success"),
                       vectors=("initial_achieved", "final_achieved"))


def _goal_table(path: Path, columns: tuple[str, ...], vectors: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """``columns`` of a run's goal table as floats, its ``goal_0, goal_1, ...`` as ``goals``, and each
    of ``vectors`` whose ``<name>_0, <name>_1, ...`` the table has, under its name."""
    data = np.genfromtxt(path, delimiter=",", names=True, ndmin=1)
    out = {name: np.asarray(data[name], dtype=float) for name in columns}
    for key, prefix in (("goals", "goal"), *((name, name) for name in vectors)):
        names = sorted((n for n in data.dtype.names if n.startswith(f"{prefix}_") and n[len(prefix) + 1:].isdigit()),
                       key=lambda n: int(n[len(prefix) + 1:]))
        if names:
            out[key] = np.stack([np.asarray(data[n], dtype=float) for n in names], axis=-1)
    return out


def plot_trained_goals(maze: Any, episodes: dict[str, np.ndarray], moments: int = 3, *, title: str | None = None,
                       point_size: float = 8.0) -> Figure:
    """The goals a teacher's episodes trained on, one panel per stretch of training.

    The episodes are cut into ``moments`` stretches of equal episode count; each panel shows
    its goals over the maze, green where the episode reached its goal, red where it did not.

    Args:
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv``.
        episodes: :func:`load_curriculum_episodes`'s columns.
        moments: panels (stretches of training).
        title: the figure's title.
        point_size: marker size.

    Examples:
        >>> import numpy as np
        >>> goals = np.random.default_rng(0).uniform(-2, 10, size=(30, 2))
        >>> episodes = {"env_steps": np.arange(30.0) * 100, "success": np.arange(30) % 2, "goals": goals}
        >>> [len(ax.collections[0].get_offsets()) for ax in plot_trained_goals("PointUMaze", episodes).axes]
        [10, 10, 10]
    """
    fig, axes = plt.subplots(1, moments, figsize=(4.2 * moments, 4.0), squeeze=False, layout="constrained")
    for ax, stretch in zip(axes.flat, np.array_split(np.arange(len(episodes["goals"])), moments)):
        steps = episodes["env_steps"][stretch]
        label = f"{steps.min():,.0f}-{steps.max():,.0f} steps" if len(stretch) else "no episode"
        draw_maze(maze, ax, points=episodes["goals"][stretch], values=episodes["success"][stretch], cmap="RdYlGn",
                  point_size=point_size, title=f"{label}: {np.mean(episodes['success'][stretch]) if len(stretch) else 0:.0%} reached")
        for collection in ax.collections:
            collection.set_clim(0, 1)
    if title:
        fig.suptitle(title)
    return fig


def curriculum_progress(maze: Any, episodes: dict[str, np.ndarray], windows: int = 20) -> dict[str, np.ndarray]:
    """How far along the maze the goals of a teacher's episodes lie, window by window.

    A goal's progress is :meth:`~torchrl_dicurl.envs.layouts.MazeSpec.path_progress`: the
    length of the way to it through the maze as a share of the way to the task's goal (0 at the
    start, 1 at the goal). The run's env steps are cut into ``windows`` stretches of equal
    length; for each, the numbers the paper's curriculum pictures (Figs. 3, 7-9) show by eye.

    Args:
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv``.
        episodes: :func:`load_curriculum_episodes`'s columns.
        windows: stretches of training.

    Returns:
        One ``(windows,)`` array each: ``env_steps`` (the stretch's end), ``episodes`` (that
        ended in it), ``median`` (progress of their goals; walls left out), ``farthest_reached``
        (the farthest goal an episode reached; ``nan`` if none did), ``reached`` (the share of
        episodes that reached their goal) and ``in_wall`` (the share of goals in a wall).

    Examples:
        >>> episodes = {"env_steps": np.array([100.0, 200.0, 300.0, 400.0]), "success": np.array([1, 0, 1, 0]),
        ...             "goals": np.array([[4.0, 0.0], [8.0, 8.0], [8.0, 4.0], [0.0, 4.0]])}
        >>> progress = curriculum_progress("PointUMaze", episodes, windows=2)
        >>> progress["farthest_reached"].round(2), progress["in_wall"]
        (array([0.21, 0.54]), array([0. , 0.5]))
    """
    steps, success = episodes["env_steps"], np.asarray(episodes["success"], dtype=bool)
    progress = get_maze(maze).path_progress(episodes["goals"])
    edges = np.linspace(0.0, steps.max() if len(steps) else 0.0, windows + 1)
    which = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, windows - 1)
    walled = np.isnan(progress)
    table: dict[str, list[float]] = {k: [] for k in ("episodes", "median", "farthest_reached", "reached", "in_wall")}
    for w in range(windows):
        here = which == w
        table["episodes"].append(here.sum())
        table["median"].append(np.median(progress[here & ~walled]) if (here & ~walled).any() else np.nan)
        reached = progress[here & success & ~walled]
        table["farthest_reached"].append(reached.max() if len(reached) else np.nan)
        table["reached"].append(success[here].mean() if here.any() else np.nan)
        table["in_wall"].append(walled[here].mean() if here.any() else np.nan)
    return {"env_steps": edges[1:], **{k: np.asarray(v, dtype=float) for k, v in table.items()}}


def plot_curriculum_progress(progress: dict[str, np.ndarray], ax: Axes | None = None, *,
                             title: str | None = None) -> Axes:
    """Draws :func:`curriculum_progress` over env steps: the goals' median and the farthest reached.

    Examples:
        >>> progress = {"env_steps": np.array([1e3, 2e3]), "median": np.array([0.2, 0.4]),
        ...             "farthest_reached": np.array([0.1, np.nan])}
        >>> [line.get_label() for line in plot_curriculum_progress(progress).get_lines()]
        ['goals trained on (median)', 'farthest goal reached', 'task goal']
    """
    if ax is None:
        ax = plt.subplots(figsize=(5.0, 3.2), layout="constrained")[1]
    steps = progress["env_steps"]
    ax.plot(steps, progress["median"], marker=".", label="goals trained on (median)")
    ax.plot(steps, progress["farthest_reached"], marker=".", label="farthest goal reached")
    ax.axhline(1.0, color="grey", linestyle="--", label="task goal")
    ax.set(xlabel="env steps", ylabel="share of the way to the goal", ylim=(-0.05, 1.15), title=title)
    ax.legend(loc="upper left", fontsize="small")
    return ax


def plot_curriculum_goals(
    maze: Any,
    goals: Any,
    env_steps: Any,
    ax: Axes | None = None,
    *,
    title: str | None = None,
    point_size: float = 10.0,
) -> Axes:
    """Draws curriculum goals over the maze, coloured by when they were proposed (Fig. 3).

    Args:
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv`` (see :func:`draw_maze`).
        goals: ``(n, 2)`` curriculum goals.
        env_steps: ``(n,)`` env steps at the curriculum update of each goal.
        ax: axes to draw on; a new figure if omitted.
        title: axes title; the maze name when ``None``.
        point_size: marker size.

    Returns:
        The axes; the goals are its only scatter collection.

    Examples:
        >>> import numpy as np
        >>> goals = np.random.default_rng(0).uniform(-2, 10, size=(30, 2))
        >>> ax = plot_curriculum_goals("PointUMaze", goals, np.repeat([1e3, 2e3, 3e3], 10))
        >>> len(ax.collections[0].get_offsets())
        30
    """
    return draw_maze(
        maze, ax, points=goals, values=env_steps, cmap=TRAINING_CMAP, point_size=point_size,
        colorbar=True, colorbar_label="env steps", title=title,
    )


def pool_states(pool: TrajectoryPool) -> torch.Tensor:
    """Every state of the pooled episodes, unpadded, as ``(n, state_dim)``.

    Examples:
        >>> states = pool_states(run.trainer._modules["curriculum"].pool)  # doctest: +SKIP
    """
    if not len(pool):
        raise RuntimeError("the trajectory pool is empty: no episode has finished yet")
    return torch.cat([episode[pool.state_key] for episode in pool.episodes])


@torch.no_grad()
def diffusion_chain(diffusion: GoalDiffusion, states: torch.Tensor, *, max_states: int = 500,
                    seed: int = 0) -> np.ndarray:
    """Samples the reverse chain ``g_N, ..., g_0`` conditioned on (up to ``max_states``) states.

    Args:
        diffusion: the trained goal diffusion model.
        states: ``(n, state_dim)`` conditioning states, e.g. :func:`pool_states`.
        max_states: at most this many states, drawn without replacement, are used.
        seed: seed of the subsample and of the diffusion noise.

    Returns:
        ``(N + 1, min(n, max_states), goal_dim)``, ordered ``g_N, ..., g_0`` (Eq. 7).

    Examples:
        >>> import torch
        >>> from torchrl_dicurl.modules import GoalDenoiser, GoalDiffusion
        >>> diffusion = GoalDiffusion(GoalDenoiser(2, 6, hidden_dim=16), n_steps=5)
        >>> diffusion_chain(diffusion, torch.randn(40, 6), max_states=32).shape
        (6, 32, 2)
    """
    generator = torch.Generator().manual_seed(seed)
    states = states.reshape(-1, states.shape[-1]).float()
    if len(states) > max_states:
        states = states[torch.randperm(len(states), generator=generator)[:max_states]]
    device_states = states.to(diffusion.betas.device)
    _, chain = diffusion.sample(device_states, return_chain=True, generator=_like(generator, device_states))
    return chain.cpu().numpy()


def _like(generator: torch.Generator, tensor: torch.Tensor) -> torch.Generator:
    """A generator on ``tensor``'s device, seeded from ``generator``."""
    if tensor.device.type == "cpu":
        return generator
    seed = int(torch.randint(2**62, (), generator=generator))
    return torch.Generator(device=tensor.device).manual_seed(seed)


def plot_diffusion_chain(
    maze: Any,
    chain: Any,
    *,
    ncols: int = 6,
    panel_size: float = 2.4,
    point_size: float = 4.0,
    title: str | None = None,
) -> Figure:
    """One maze panel per reverse-diffusion step, ``g_N`` (noise) to ``g_0`` (Figs. 2, 10).

    Args:
        maze: a maze name, ``MazeSpec`` or ``PointMazeEnv``.
        chain: ``(N + 1, n, 2)`` goals ordered ``g_N, ..., g_0`` (:func:`diffusion_chain`).
        ncols: panels per row.
        panel_size: inches per panel.
        point_size: marker size.
        title: figure title.

    Returns:
        The figure; its first ``N + 1`` axes are the panels, titled ``g_k``.

    Examples:
        >>> import numpy as np
        >>> chain = np.random.default_rng(0).normal(size=(4, 50, 2))
        >>> fig = plot_diffusion_chain("PointUMaze", chain)
        >>> [ax.get_title() for ax in fig.axes if ax.get_visible()]
        ['$g_{3}$', '$g_{2}$', '$g_{1}$', '$g_{0}$']
    """
    chain = np.asarray(chain, dtype=np.float64)
    n_panels = chain.shape[0]
    ncols = min(ncols, n_panels)
    nrows = -(-n_panels // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(panel_size * ncols, panel_size * nrows + 0.4),
                             squeeze=False, layout="constrained")
    colors = plt.get_cmap(CHAIN_CMAP)(np.linspace(0.0, 0.85, n_panels))
    for i, ax in enumerate(axes.flat):
        if i >= n_panels:
            ax.set_visible(False)
            continue
        k = n_panels - 1 - i
        draw_maze(maze, ax, points=chain[i], point_color=to_hex(colors[i]), point_size=point_size, title=f"$g_{{{k}}}$")
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title)
    return fig
