"""OUTPACE's refresh cost over the maze at a run's newest checkpoint (a one-off diagnosis).

Draws the three terms of ``outpace_cost`` on a grid of goals: the uncertainty ``-log p_NML(1 | g)``,
the AIM "temporal distance" from the maze's start ``-f(a_0, g)``, and the cost that ranks the pool.

    python benchmarks/results/pointnmaze_teachers_cpu/outpace_cost_maps.py <run dir> <out.png>
"""
from __future__ import annotations

import sys

import matplotlib
import numpy as np
import torch

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from torchrl_dicurl.curriculum.teachers.outpace import outpace_cost  # noqa: E402
from torchrl_dicurl.envs import gym_unwrapped  # noqa: E402
from torchrl_dicurl.viz.maps import goal_grid  # noqa: E402
from torchrl_dicurl.viz.maze import draw_maze  # noqa: E402
from torchrl_dicurl.viz.runs import load_run  # noqa: E402


def main(run_dir: str, out: str) -> None:
    torch.set_num_threads(1)
    with load_run(run_dir) as run:
        env = gym_unwrapped(run.train_env)
        X, Y = goal_grid(env.maze, 60)
        goals = torch.tensor(np.stack([X.ravel(), Y.ravel()], -1), dtype=torch.float32)
        teacher = run.proposer
        with torch.no_grad():
            probability = teacher.classifier.nml_probability(goals)
            start = torch.tensor(env.maze.start, dtype=torch.float32).expand(len(goals), -1)
            distance = -run.aim_loss.potential(start, goals).flatten()
        maps = {"-log p_NML(1 | g)": -torch.log(probability.clamp(min=1e-12)),
                "temporal distance from the start, -f(a_0, g)": distance,
                f"cost (AIM weight {teacher.aim_weight:.4f})": outpace_cost(probability, distance, teacher.aim_weight)}
        fig, axes = plt.subplots(1, 3, figsize=(15, 5))
        for ax, (title, values) in zip(axes, maps.items()):
            filled = ax.contourf(X, Y, values.reshape(X.shape).numpy(), levels=30)
            draw_maze(env.maze, ax=ax)
            fig.colorbar(filled, ax=ax)
            ax.set_title(title, fontsize="small")
        fig.suptitle(f"OUTPACE at {run_dir.rstrip('/').split('/')[-1]}'s last checkpoint")
        fig.savefig(out, dpi=80)


if __name__ == "__main__":
    main(*sys.argv[1:3])
