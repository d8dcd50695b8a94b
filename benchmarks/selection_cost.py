"""Cost of DiCuRL's curriculum-goal selection (Eq. 12) and of refilling the teacher's pool.

Two measurements:

1. One selection, ``select_curriculum_goals``, at the paper's scale (700 stored
   trajectories x horizon 100 -> 700 candidate sets of 100 generated goals, 100 desired
   goals), with the networkx min-cost max-flow and the dense assignment solver side by
   side, for both edge costs.
2. One ``DiffusionGoalProposer.select``, the pool refill that ends each refresh (after its
   Eq. 11 steps, which ``curriculum_update_cost.py`` times): reverse diffusion (N = 10, the
   authors' 3 x 256 denoiser) on every state, then selection, at the paper's scale and at a
   smaller scale.

Writes a Markdown report (command, date, machine) to ``--output``.

Example:
    python benchmarks/selection_cost.py --repeats 3
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import shlex
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch

from torchrl_dicurl.curriculum import DiffusionGoalProposer, select_curriculum_goals
from torchrl_dicurl.modules.diffusion import GoalDenoiser, GoalDiffusion

GOAL_LOW, GOAL_HIGH = -2.0, 10.0  # PointUMaze extents
STATE_DIM, GOAL_DIM = 6, 2


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trajectories", type=int, default=700, help="paper scale: stored trajectories M")
    parser.add_argument("--horizon", type=int, default=100, help="paper scale: states per trajectory T")
    parser.add_argument("--desired-goals", type=int, default=100, help="desired-goal samples K")
    parser.add_argument("--small-trajectories", type=int, default=100, help="smaller scale: M")
    parser.add_argument("--small-horizon", type=int, default=50, help="smaller scale: T")
    parser.add_argument("--hidden-dim", type=int, default=256, help="denoiser width (authors: 256)")
    parser.add_argument("--diffusion-steps", type=int, default=10, help="N (authors: 10)")
    parser.add_argument("--repeats", type=int, default=3, help="timed repeats per measurement (median kept)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=Path(__file__).parent / "results" / "selection_cost.md")
    return parser.parse_args()


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, object]:
    """Median wall time of ``fn`` over ``repeats`` calls, and the last result."""
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def maze_like_goals(m: int, t: int, gen: torch.Generator) -> torch.Tensor:
    """Candidate goal sets shaped like generated ones: random walks inside the maze box."""
    start = torch.rand(m, 1, GOAL_DIM, generator=gen) * 4
    steps = torch.randn(m, t, GOAL_DIM, generator=gen) * 0.1
    return (start + steps.cumsum(1)).clamp(GOAL_LOW, GOAL_HIGH)


def desired_goals(k: int, gen: torch.Generator) -> torch.Tensor:
    """The U-maze goal (0, 8) with uniform noise, as the paper samples it."""
    return torch.tensor([0.0, 8.0]) + torch.rand(k, GOAL_DIM, generator=gen) - 0.5


def bench_selection(args: argparse.Namespace, gen: torch.Generator) -> list[dict]:
    candidates = maze_like_goals(args.trajectories, args.horizon, gen)
    desired = desired_goals(args.desired_goals, gen)
    rows = []
    for cost in ("spread", "distance"):
        row = {"cost": cost}
        for solver in ("networkx", "assignment"):
            seconds, res = median_time(
                lambda: select_curriculum_goals(candidates, desired, cost=cost, solver=solver), args.repeats
            )
            row[solver] = seconds
            row[f"{solver}_total"] = res.total_cost
        rows.append(row)
    return rows


def bench_select(args: argparse.Namespace, gen: torch.Generator, m: int, t: int) -> dict:
    torch.manual_seed(args.seed)
    denoiser = GoalDenoiser(GOAL_DIM, STATE_DIM, hidden_dim=args.hidden_dim)
    diffusion = GoalDiffusion(denoiser, n_steps=args.diffusion_steps, goal_low=GOAL_LOW, goal_high=GOAL_HIGH)
    proposer = DiffusionGoalProposer(diffusion, capacity=max(1024, args.desired_goals))
    states = torch.randn(m, t, STATE_DIM, generator=gen)
    desired = desired_goals(args.desired_goals, gen)
    refresh, _ = median_time(lambda: proposer.select(states, desired), args.repeats)
    sample, candidates = median_time(lambda: diffusion.sample(states), args.repeats)
    select, _ = median_time(lambda: select_curriculum_goals(candidates, desired), args.repeats)
    return {"M": m, "T": t, "refresh": refresh, "sample": sample, "select": select}


def machine_description() -> str:
    model = "unknown"
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in lscpu.splitlines() if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        pass
    cores = len(os.sched_getaffinity(0))  # what `nproc` reports
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return (
        f"{cores} CPU cores (nproc), {model}; torch {torch.__version__} with "
        f"{torch.get_num_threads()} intra-op threads; Python {platform.python_version()}; no GPU used; "
        f"load average at the end of the run {load} (other jobs shared the machine)"
    )


def report(args: argparse.Namespace, selection: list[dict], refreshes: list[dict]) -> str:
    command = "python " + " ".join(shlex.quote(a) for a in [os.path.relpath(sys.argv[0])] + sys.argv[1:])
    lines = [
        "# Selection cost (Eq. 12) and proposer refresh",
        "",
        f"- Command: `{command}`",
        f"- Date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- Machine: {machine_description()}",
        f"- Median of {args.repeats} runs each, wall time in seconds.",
        "",
        f"## One selection: {args.trajectories} candidate sets x {args.horizon} goals, "
        f"{args.desired_goals} desired goals",
        "",
        "| cost | networkx (s) | assignment (s) | networkx / assignment | total cost networkx | total cost assignment |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in selection:
        lines.append(
            f"| {row['cost']} | {row['networkx']:.3f} | {row['assignment']:.4f} | "
            f"{row['networkx'] / row['assignment']:.0f}x | {row['networkx_total']:.4f} | {row['assignment_total']:.4f} |"
        )
    lines += [
        "",
        f"## One `DiffusionGoalProposer.select`: the pool refill of a refresh (N = {args.diffusion_steps}, "
        f"denoiser 3 x {args.hidden_dim}, {args.desired_goals} desired goals, solver auto = assignment, cost spread)",
        "",
        "| trajectories M | horizon T | states | select (s) | of which diffusion sampling (s) | selection (s) |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for row in refreshes:
        lines.append(
            f"| {row['M']} | {row['T']} | {row['M'] * row['T']} | {row['refresh']:.3f} | "
            f"{row['sample']:.3f} | {row['select']:.4f} |"
        )
    lines += [
        "",
        "Notes:",
        "",
        "- Selection times include building the cost matrix and picking the nearest goal per pair; "
        "the ratio is dominated by the solver. `solver=\"auto\"` uses the assignment path: the graph of "
        "Eq. 12 is always dense and complete, where min-cost max-flow with unit capacities is exactly the "
        "rectangular assignment problem.",
        "- networkx works on integer weights (costs scaled to `NETWORKX_COST_LEVELS` = 10^6 levels over "
        "the cost range), hence equal totals up to rounding.",
        "- The refill is dominated by the reverse diffusion chain over every stored state; the authors "
        "refresh every 25 episodes (each refresh first runs its Eq. 11 steps: `curriculum_update_cost.py`).",
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    args = parse_args()
    gen = torch.Generator().manual_seed(args.seed)
    selection = bench_selection(args, gen)
    refreshes = [
        bench_select(args, gen, args.small_trajectories, args.small_horizon),
        bench_select(args, gen, args.trajectories, args.horizon),
    ]
    text = report(args, selection, refreshes)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
