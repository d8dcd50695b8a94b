"""Raw env steps/s of our point mazes vs gymnasium-robotics' ``PointMaze_UMaze-v3``.

Both sides are built with ``gym.make`` (same wrapper stack: TimeLimit, OrderEnforcing,
PassiveEnvChecker), step through pre-sampled random actions (sampling is not timed) and
reset when an episode ends (resets are timed). Each measurement is repeated and the
median reported. Optionally also times the TorchRL env from ``make_env``
(``env.rollout`` with random actions), to show the wrapper's cost.

Usage:
    python benchmarks/env_throughput.py --steps 20000 --output benchmarks/results/env_throughput.md
"""
from __future__ import annotations

import argparse
import datetime
import logging
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass

import gymnasium as gym
import mujoco

import torchrl_dicurl.envs  # noqa: F401  (registers the mazes)

logger = logging.getLogger(__name__)

OURS = ["PointUMaze-v0", "PointNMaze-v0", "PointSpiralMaze-v0"]
THEIRS = "PointMaze_UMaze-v3"
WARMUP_STEPS = 200


@dataclass
class Timing:
    name: str
    steps: int
    seconds: float

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.seconds


def time_gym_env(env_id: str, steps: int, seed: int) -> float:
    """Seconds for ``steps`` random-action steps of ``gym.make(env_id)``."""
    env = gym.make(env_id)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps + WARMUP_STEPS)]
    env.reset(seed=seed)
    start = 0.0
    for k, action in enumerate(actions):
        if k == WARMUP_STEPS:
            start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed


def time_torchrl_env(env_id: str, steps: int, seed: int) -> float:
    """Seconds for a ``steps``-long random rollout of ``make_env(env_id)``."""
    import torch

    from torchrl_dicurl.envs import make_env

    torch.manual_seed(seed)
    env = make_env(env_id, seed=seed)
    env.rollout(WARMUP_STEPS, break_when_any_done=False)
    start = time.perf_counter()
    env.rollout(steps, break_when_any_done=False)
    return time.perf_counter() - start


def measure(names: list[str], timer, steps: int, repeats: int, seed: int) -> list[Timing]:
    """Median seconds per env; repeats go round-robin so load from other processes
    (a shared machine) hits every env alike and the ratios stay fair."""
    seconds: dict[str, list[float]] = {name: [] for name in names}
    for r in range(repeats):
        for name in names:
            seconds[name].append(timer(name, steps, seed + r))
            logger.info("%s, repeat %d: %.0f steps/s", name, r, steps / seconds[name][-1])
    return [Timing(name, steps, statistics.median(seconds[name])) for name in names]


def machine_description() -> str:
    def run(command: str) -> str:
        try:
            return subprocess.run(command, shell=True, capture_output=True, text=True).stdout.strip()
        except OSError:
            return "unknown"

    model = run("lscpu | grep 'Model name'").split(":", 1)[-1].strip() or platform.processor()
    return (
        f"{run('nproc')} CPU cores (`nproc`), {model} (`lscpu | grep 'Model name'`); "
        f"Python {platform.python_version()}, mujoco {mujoco.__version__}, gymnasium {gym.__version__}"
    )


def to_markdown(rows: list[Timing], reference: Timing, torchrl_rows: list[Timing], command: str,
                load: tuple[float, float]) -> str:
    lines = [
        "# Env throughput: our point mazes vs gymnasium-robotics PointMaze_UMaze-v3",
        "",
        f"- command: `{command}`",
        f"- date: {datetime.date.today().isoformat()}",
        f"- machine: {machine_description()}",
        f"- 1-min load average at start / end: {load[0]:.2f} / {load[1]:.2f} (other jobs on a shared "
        "machine slow every env alike; trust the ratios more than the absolute steps/s)",
        "- random actions, pre-sampled; resets included; single process; median of the repeats, "
        "which run round-robin over the envs",
        "",
        "| env | steps | seconds | steps/s | ratio ours / theirs |",
        "|---|---:|---:|---:|---:|",
    ]
    for row in [*rows, reference]:
        ratio = row.steps_per_s / reference.steps_per_s
        lines.append(f"| `{row.name}` | {row.steps} | {row.seconds:.3f} | {row.steps_per_s:,.0f} | {ratio:.2f} |")
    if torchrl_rows:
        lines += [
            "",
            "Through TorchRL (`make_env(...)`, `env.rollout` with random actions: GymEnv + "
            "info reader + DoubleToFloat + StepCounter):",
            "",
            "| env | steps | seconds | steps/s | ratio vs raw gym env |",
            "|---|---:|---:|---:|---:|",
        ]
        raw = {row.name: row for row in rows}
        for row in torchrl_rows:
            ratio = row.steps_per_s / raw[row.name].steps_per_s
            cells = f"{row.steps} | {row.seconds:.3f} | {row.steps_per_s:,.0f} | {ratio:.2f}"
            lines.append(f'| `make_env("{row.name}")` | {cells} |')
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="timed env steps per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="measurements per env (median reported)")
    parser.add_argument("--torchrl-steps", type=int, default=5_000, help="steps for the TorchRL rows; 0 skips them")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--output", default=None, help="also write the Markdown to this file")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")

    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    load_start = os.getloadavg()[0]
    *rows, reference = measure([*OURS, THEIRS], time_gym_env, args.steps, args.repeats, args.seed)
    torchrl_rows = []
    if args.torchrl_steps > 0:
        torchrl_rows = measure(OURS, time_torchrl_env, args.torchrl_steps, args.repeats, args.seed)
    command = "python " + " ".join(["benchmarks/env_throughput.py", *(argv if argv is not None else sys.argv[1:])])
    markdown = to_markdown(rows, reference, torchrl_rows, command, (load_start, os.getloadavg()[0]))
    sys.stdout.write(markdown)
    if args.output:
        with open(args.output, "w") as handle:
            handle.write(markdown)
    return markdown


if __name__ == "__main__":
    main()
