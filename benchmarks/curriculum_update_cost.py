"""Cost of training the curriculum diffusion model: one optimiser step of Eq. 11.

DiCuRL's proposer update is ``iterations`` steps of ``DiffusionGoalLoss`` (the authors:
300 steps at batch 700, every 25 episodes), each back-propagating through the whole
10-step reverse chain and through the SAC actor and critics. This times one step at the
given batch for the authors' SAC size and a smaller one, with every term and with the
diffusion term alone, all in the same run so the ratios compare like with like.

    python benchmarks/curriculum_update_cost.py --repeats 20 --output benchmarks/results/curriculum_update_cost.md
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import statistics
import sys
import time
from pathlib import Path

import torch

from torchrl_dicurl.envs import make_env
from torchrl_dicurl.modules import AIMPotential, GoalDenoiser, GoalDiffusion
from torchrl_dicurl.objectives import AIMLoss, DiffusionGoalLoss
from torchrl_dicurl.trainers.builders import make_sac_loss, make_sac_networks


def batch_of_states(env, batch: int):
    """Random replay-like batch: states in the maze, goals at the states, the task goal."""
    data = env.rollout(batch, break_when_any_done=False)
    data["task_goal"] = data["desired_goal"]
    return data.select("observation", "achieved_goal", "desired_goal", "task_goal")


def time_step(loss: DiffusionGoalLoss, optimizer, data, repeats: int) -> float:
    times = []
    for _ in range(repeats + 2):  # two warm-up steps
        start = time.perf_counter()
        losses = loss(data)
        optimizer.zero_grad()
        sum(v for k, v in losses.items() if k.startswith("loss_")).backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    return statistics.median(times[2:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=700, help="states per step (authors: 700)")
    parser.add_argument("--iterations", type=int, default=300, help="steps per curriculum update (authors: 300)")
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--output", type=Path)
    args = parser.parse_args()
    torch.manual_seed(0)
    env = make_env("PointUMaze", seed=0)
    data = batch_of_states(env, args.batch)
    rows = []
    for sac_width in (512, 256):
        actor, qvalue = make_sac_networks(env, hidden_dim=sac_width)
        sac_loss, _ = make_sac_loss(actor, qvalue)
        for label, weights in (("all terms (xi 1/10/1)", (1.0, 10.0, 1.0)), ("diffusion term only", (1.0, 0.0, 0.0))):
            diffusion = GoalDiffusion(GoalDenoiser(2, 6), goal_low=[-2, -2], goal_high=[10, 10])
            loss = DiffusionGoalLoss(diffusion, sac_loss, AIMLoss(AIMPotential(2)), xi_d=weights[0], xi_q=weights[1], xi_r=weights[2])
            seconds = time_step(loss, torch.optim.Adam(loss.parameters(), lr=3e-4), data, args.repeats)
            rows.append((sac_width, label, seconds))
    base = rows[0][2]
    lines = [
        "# Curriculum update cost: one DiffusionGoalLoss step (Eq. 11)",
        "",
        f"- Command: `python {' '.join(shlex.quote(a) for a in sys.argv)}`",
        f"- Date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
        f"- Machine: {os.cpu_count()} CPU cores, {platform.processor() or platform.machine()}, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), no GPU; load average {os.getloadavg()[0]:.2f}",
        f"- Batch {args.batch} states, N = 10 reverse steps, denoiser 3 x 256; median of {args.repeats} steps.",
        "",
        f"| SAC width | terms | one step (s) | one update of {args.iterations} steps (s) | ratio to first row |",
        "|---:|---|---:|---:|---:|",
    ]
    lines += [f"| {w} | {label} | {s:.3f} | {s * args.iterations:.1f} | {s / base:.2f} |" for w, label, s in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.output:
        args.output.write_text(text)


if __name__ == "__main__":
    main()
