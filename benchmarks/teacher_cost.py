"""What each baseline teacher costs per 10,000 env steps on PointUMaze, call by call.

Every teacher (``uniform``, ``alp_gmm``, ``acl``, ``currot``, ``plr``, ``goal_gan``, ``gradient``, ``outpace``,
as the maze recipe builds them; GoalGAN's pre-training at construction is not counted) is driven through ``--episodes`` synthetic 100-step episodes, one at a time as the
single-env maze recipe feeds them: ``propose_with_ids`` at each reset, ``update`` with the
episode's feedback, and ``refresh`` whenever ``refresh_every`` episodes have passed. An
episode succeeds with probability 0.8 when its goal is within 4 of the start and 0.1
otherwise, so buffers and fits see both outcomes. An episode's achieved goals run straight from
the start to where it ended (its goal, or a point short of it), which is the trajectory pool and
the stored achieved goals that OUTPACE reads, with an untrained AIM potential. The time of each kind of call is summed and
scaled to 100 episodes (10,000 env steps). DiCuRL's refresh (Eq. 11 steps and the selection)
is timed by ``curriculum_update_cost.py`` and ``selection_cost.py``.

Example:
    python benchmarks/teacher_cost.py --episodes 1500 --output benchmarks/results/teacher_cost.json
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import sys
import time
from collections import defaultdict
from pathlib import Path

import torch

from torchrl_dicurl.curriculum import EpisodeFeedback, GoalProposer
from torchrl_dicurl.modules import AIMPotential
from torchrl_dicurl.envs.point_maze import PointMazeEnv
from torchrl_dicurl.trainers import METHOD_TEACHERS, compose_config
from torchrl_dicurl.trainers.assemble import make_task

TEACHERS = ("uniform", "alp_gmm", "acl", "currot", "plr", "goal_gan", "gradient", "outpace")
HORIZON, OBS_DIM = 100, 6
EPISODES_PER_10K_STEPS = 10_000 / HORIZON


class SyntheticContext:
    """The refresh context a baseline reads: the task's desired goals, the episodes' achieved
    goals (pooled, and as stored transitions), an AIM potential and the env steps."""

    def __init__(self, maze: PointMazeEnv, pool_size: int = 700) -> None:
        self.maze, self.pool_size = maze, pool_size
        self.pool = type("Pool", (), {"episodes": [], "__len__": lambda pool: len(pool.episodes)})()
        self.replay_buffer: list[torch.Tensor] = []  # achieved goals, one row a step
        self.aim_potential = AIMPotential(2)
        self.env_steps = 0

    def add(self, fb: EpisodeFeedback) -> None:
        end = fb.final_achieved[0]
        achieved = torch.linspace(0, 1, int(fb.lengths[0]))[:, None] * end
        self.pool.episodes = [*self.pool.episodes[-self.pool_size + 1:], {"achieved_goal": achieved}]
        self.replay_buffer.extend(achieved)
        self.env_steps += len(achieved)

    def sample_stored(self, n: int) -> dict[str, torch.Tensor]:
        stored = torch.stack(self.replay_buffer)
        return {"achieved_goal": stored[torch.randint(len(stored), (n,))]}

    def desired_goals(self, n: int) -> torch.Tensor:
        return torch.as_tensor(self.maze.sample_desired_goals(n), dtype=torch.float32)


def episode(goal: torch.Tensor, goal_id: torch.Tensor, generator: torch.Generator) -> EpisodeFeedback:
    """One synthetic finished episode on ``goal`` (1, 2): success likelier near the start."""
    p = 0.8 if float(goal.norm()) < 4.0 else 0.1
    success = bool(torch.rand((), generator=generator) < p)
    steps = int(torch.randint(10, HORIZON, (), generator=generator)) if success else HORIZON
    ret = torch.tensor([-(steps - 1.0) if success else -float(HORIZON)])
    return EpisodeFeedback(
        goals=goal, goal_ids=goal_id, task_goals=goal, initial_achieved=torch.zeros(1, 2),
        final_achieved=goal if success else goal * torch.rand((), generator=generator),
        initial_observations=torch.zeros(1, OBS_DIM), success=torch.tensor([success]),
        final_success=torch.tensor([success]), returns=ret, discounted_returns=-(1 - 0.99 ** -ret) / 0.01,
        lengths=torch.tensor([steps]), env_ids=torch.zeros(1, dtype=torch.long), batch_size=[1],
        observations=torch.randn(1, steps, OBS_DIM, generator=generator),
    )


def time_teacher(teacher: GoalProposer, maze: PointMazeEnv, episodes: int, seed: int) -> dict[str, float]:
    """Seconds spent in each kind of call over ``episodes`` episodes."""
    generator = torch.Generator().manual_seed(seed)
    spent: dict[str, float] = defaultdict(float)
    ctx = SyntheticContext(maze)
    for n in range(1, episodes + 1):
        start = time.perf_counter()
        goal, goal_id = teacher.propose_with_ids(torch.zeros(1, 2))
        spent["propose"] += time.perf_counter() - start
        fb = episode(goal, goal_id, generator)
        ctx.add(fb)
        start = time.perf_counter()
        teacher.update(fb)
        spent["update"] += time.perf_counter() - start
        if teacher.refresh_every is not None and n % teacher.refresh_every == 0:
            start = time.perf_counter()
            teacher.refresh(ctx)
            spent["refresh"] += time.perf_counter() - start
    return dict(spent)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=400, help="synthetic episodes per teacher")
    parser.add_argument("--teachers", default=",".join(TEACHERS), help="comma-separated method names")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", type=Path, default=None, help="JSON report (printed too)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    results = {}
    for method in args.teachers.split(","):
        cfg = compose_config("train_dicurl", [f"method={method}", f"seed={args.seed}"])
        task = make_task(cfg)
        teacher = METHOD_TEACHERS[method](cfg, task, None)
        spent = time_teacher(teacher, task.gym, args.episodes, args.seed)
        scale = EPISODES_PER_10K_STEPS / args.episodes
        results[method] = {f"{kind}_s_per_10k_steps": round(seconds * scale, 4) for kind, seconds in spent.items()}
        results[method]["total_s_per_10k_steps"] = round(sum(spent.values()) * scale, 4)
        task.close()
    report = {
        "command": shlex.join(["python", "benchmarks/teacher_cost.py", *sys.argv[1:]]),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "machine": f"{os.cpu_count()} CPU cores, {platform.machine()}, torch {torch.__version__}, "
                   f"{args.threads} thread(s); load average {os.getloadavg()[0]:.2f}",
        "episodes": args.episodes, "results": results,
    }
    text = json.dumps(report, indent=2)
    print(text)
    if args.output is not None:
        args.output.write_text(text + "\n")


if __name__ == "__main__":
    main()
