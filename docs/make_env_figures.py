"""Draw each point maze with ``draw_maze`` into ``docs/_static/`` (the pictures of docs/envs.md).

Usage:
    python docs/make_env_figures.py
"""
from __future__ import annotations

import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_dicurl.envs import MAZES, PointMazeEnv  # noqa: E402
from torchrl_dicurl.viz.maze import draw_maze  # noqa: E402

OUT = Path(__file__).parent / "_static"
FILE_NAMES = {
    "PointUMaze": "point_u_maze.png",
    "PointNMaze": "point_n_maze.png",
    "PointSpiralMaze": "point_spiral_maze.png",
}


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    OUT.mkdir(exist_ok=True)
    for name, maze in MAZES.items():
        env = PointMazeEnv(name)
        env.reset(seed=0)
        # the free space the agent's centre may occupy (0.4 from the walls), as light dots
        points = env.sample_feasible_points(1500)
        rows, cols = maze.shape
        fig, ax = plt.subplots(figsize=(0.6 * cols, 0.6 * rows))
        draw_maze(maze, ax, points=points, point_size=1.0, point_color="0.75")
        ax.set_title(f"{name}: goal {maze.goal}", fontsize=9)
        ax.tick_params(labelsize=7)
        fig.tight_layout()
        path = OUT / FILE_NAMES[name]
        fig.savefig(path, dpi=100)
        plt.close(fig)
        logging.info("wrote %s (%d bytes)", path, path.stat().st_size)


if __name__ == "__main__":
    main()
