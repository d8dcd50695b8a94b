"""Wall-clock env steps/s of the full DiCuRL loop against plain SAC, and where the time goes.

Every variant (default: ``method=dicurl`` and ``method=sac``) is composed from the mazes'
Hydra config with the same overrides (:func:`torchrl_dicurl.trainers.compose_config`, exactly
as ``examples/train_dicurl.py`` reads its command line) and built with
:func:`torchrl_dicurl.trainers.build_run` in this one process, so both share networks, batch
size, update ratio, threads and evaluation; they train back to back for ``--steps`` env
steps, ``--repeats`` times alternating. Reported: env steps/s of
each (median over repeats), DiCuRL's wall clock per env step as a ratio to SAC's (the issue's
target: <= 1.10x), and a breakdown of the loop's time.

The breakdown reads TorchRL's ``timeit`` registry. TorchRL's ``Trainer`` times every
registered hook itself (``hook/AIMHook``, ``hook/CurriculumHook``, ``hook/EvaluationHook``,
``hook/sample``, ...); this script adds ``timeit`` around the four calls the Trainer does not
time: the collector's rollout (env steps and the policy), the SAC optimisation step, the
teacher's goal selection (``select``: diffusion sampling + Eq. 12, nested in its refresh,
which the curriculum hook runs after the Eq. 11 steps) and checkpoint saving.

    python benchmarks/throughput.py --steps 10000 --repeats 2 --output benchmarks/results/throughput.md
    python benchmarks/throughput.py --steps 10000 agent.hidden_dim=256 agent.batch_size=256   # smaller SAC
    python benchmarks/throughput.py --variant method=dicurl --variant "method=sac agent.reward=sparse"
    python benchmarks/throughput.py --steps 10000 env=PointNMaze curriculum.iterations=50
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import platform
import shlex
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import torch
from hydra.errors import HydraException
from torchrl._utils import timeit

from torchrl_dicurl.trainers import Run, TrainConfig, build_run, compose_config

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VARIANTS = ("method=dicurl", "method=sac")
TARGET_RATIO = 1.10
"""The issue's target: DiCuRL's wall clock per env step at most 1.10x plain SAC's."""

CATEGORIES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "env step (collection)": (("collection",), ()),
    "SAC update": (("sac_update", "hook/sample", "hook/TargetNetUpdaterHook"), ()),
    "AIM update": (("hook/AIMHook",), ()),
    "diffusion update (Eq. 11)": (("hook/CurriculumHook",), ("goal_proposal",)),
    "goal proposal + selection (Eq. 12)": (("goal_proposal",), ()),
    "evaluation": (("hook/EvaluationHook",), ()),
    "replay buffer + trajectory pool writes": (("hook/extend",), ()),
    "checkpoint": (("checkpoint",), ()),
}
"""Breakdown part -> (timers added, timers subtracted). The proposer refresh runs inside the
curriculum hook, so it is taken out of the diffusion update."""

OTHER = "other (loop, logging)"

TIMERS = {
    "collection": "Collector.rollout: env steps, policy, curriculum goal at reset",
    "sac_update": "SAC loss, backward, Adam step (the Trainer's optimization stepper)",
    "hook/sample": "replay sample: HER relabelling + AIM reward",
    "hook/TargetNetUpdaterHook": "soft target update",
    "hook/AIMHook": "AIM potential updates (Eq. 4)",
    "hook/CurriculumHook": "curriculum refreshes: Eq. 11 steps + goal selection",
    "goal_proposal": "the teacher's select (DiffusionGoalProposer: reverse chain + Eq. 12)",
    "hook/EvaluationHook": "test rollouts",
    "hook/extend": "replay buffer and trajectory pool extend",
    "checkpoint": "Trainer.save_trainer",
    "hook/log": "hooks' metric logging",
}
"""What each timer covers (for the report)."""


@dataclass
class Measurement:
    """One timed training run of one variant."""

    variant: str
    env_steps: int
    wall_s: float
    timers: dict[str, float]  # timer -> total seconds
    calls: dict[str, int] = field(default_factory=dict)

    @property
    def steps_per_s(self) -> float:
        return self.env_steps / self.wall_s


CONFIG_NAME = "train_dicurl"
"""The Hydra config the variants are composed from (the mazes')."""


def make_config(overrides: Sequence[str], output_dir: str | Path) -> TrainConfig:
    """The :class:`~torchrl_dicurl.trainers.TrainConfig` that ``examples/train_dicurl.py``
    would run with these Hydra overrides (config groups included, e.g. ``env=PointSpiralMaze``),
    in ``output_dir``, not resuming, without a progress bar. Later overrides win.

    Examples:
        >>> cfg = make_config(["method=sac", "agent.hidden_dim=64", "env=PointSpiralMaze"], "/tmp/x")
        >>> cfg.agent.hidden_dim, cfg.curriculum.aim_lambda, cfg.output_dir, cfg.resume
        (64, 50.0, '/tmp/x', False)
    """
    cfg = compose_config(CONFIG_NAME, overrides)
    return dataclasses.replace(cfg, output_dir=str(output_dir), resume=False, progress_bar=False)


def _time_calls(obj: object, name: str, timer: str) -> None:
    """Wraps ``obj.name`` (a bound method) in ``timeit(timer)`` on this instance only."""
    setattr(obj, name, timeit(timer)(getattr(obj, name)))


def instrument(run: Run) -> None:
    """Adds ``timeit`` timers around the calls the Trainer does not time itself.

    A teacher's ``refresh`` (run by the curriculum hook) trains first (DiCuRL: Eq. 11) and
    then selects its goals; only the selection is timed here, as ``goal_proposal``.
    """
    trainer = run.trainer
    _time_calls(trainer.collector, "rollout", "collection")
    _time_calls(trainer.optimization_stepper, "step", "sac_update")
    _time_calls(trainer, "save_trainer", "checkpoint")
    if hasattr(run.proposer, "select"):  # the pool teachers: DiCuRL, its s_T strategy, HGG
        _time_calls(run.proposer, "select", "goal_proposal")


def measure(variant: str, overrides: Sequence[str]) -> Measurement:
    """Builds one run in a scratch folder, trains it and reads the timers.

    Only ``trainer.train()`` is timed (not building the networks or envs).
    """
    with tempfile.TemporaryDirectory(prefix="dicurl-throughput-") as scratch:
        run = build_run(make_config(overrides, scratch))
        instrument(run)
        timeit.erase()
        start = time.perf_counter()
        run.trainer.train()
        wall = time.perf_counter() - start
        totals, means = timeit.todict(percall=False), timeit.todict(percall=True)
    calls = {k: round(totals[k] / means[k]) for k in totals if means.get(k)}
    return Measurement(variant, run.trainer.collected_frames, wall, {k: v for k, v in totals.items() if v}, calls)


def breakdown(timers: dict[str, float], wall_s: float) -> dict[str, float]:
    """Seconds per part of the loop (:data:`CATEGORIES`), plus the rest as :data:`OTHER`.

    Args:
        timers: timer name -> total seconds (``timeit.todict(percall=False)``).
        wall_s: the loop's wall clock.

    Returns:
        Part -> seconds, every part of :data:`CATEGORIES` present (0 when not timed), all
        non-negative.

    Examples:
        >>> parts = breakdown({"collection": 2.0, "hook/CurriculumHook": 3.0, "goal_proposal": 1.0}, 7.0)
        >>> parts["diffusion update (Eq. 11)"], parts["goal proposal + selection (Eq. 12)"], parts[OTHER]
        (2.0, 1.0, 2.0)
    """
    parts = {
        name: max(0.0, sum(timers.get(k, 0.0) for k in added) - sum(timers.get(k, 0.0) for k in subtracted))
        for name, (added, subtracted) in CATEGORIES.items()
    }
    parts[OTHER] = max(0.0, wall_s - sum(parts.values()))
    return parts


def total_breakdown(measurements: Sequence[Measurement]) -> tuple[dict[str, float], int, float]:
    """Parts summed over several runs of a variant: (part -> seconds, env steps, wall clock)."""
    steps = sum(m.env_steps for m in measurements)
    wall = sum(m.wall_s for m in measurements)
    parts: dict[str, float] = {}
    for m in measurements:
        for name, seconds in breakdown(m.timers, m.wall_s).items():
            parts[name] = parts.get(name, 0.0) + seconds
    return parts, steps, wall


def alternate(variants: Sequence[str], overrides: Sequence[str], steps: int, repeats: int,
              run: Callable[[str, Sequence[str]], Measurement] = measure) -> dict[str, list[Measurement]]:
    """Measures every variant ``repeats`` times, alternating, repeat ``r`` with ``seed=r``."""
    results: dict[str, list[Measurement]] = {v: [] for v in variants}
    for repeat in range(repeats):
        for variant in variants:
            full = [*overrides, f"total_steps={steps}", f"seed={repeat}", *shlex.split(variant)]
            measurement = run(variant, full)
            results[variant].append(measurement)
            print(f"repeat {repeat}, {variant}: {measurement.env_steps} env steps in {measurement.wall_s:.1f} s "
                  f"({measurement.steps_per_s:.1f} steps/s)", file=sys.stderr)
    return results


def overhead_ratio(results: dict[str, list[Measurement]], variant: str, baseline: str) -> float:
    """Median wall clock per env step of ``variant`` over that of ``baseline``.

    Examples:
        >>> m = lambda v, wall: Measurement(v, 100, wall, {})
        >>> overhead_ratio({"a": [m("a", 3.0), m("a", 5.0)], "b": [m("b", 2.0)]}, "a", "b")
        2.0
    """
    per_step = {v: statistics.median(m.wall_s / m.env_steps for m in ms) for v, ms in results.items()}
    return per_step[variant] / per_step[baseline]


# ----------------------------------------------------------------------------- report


def git_commit() -> str:
    """``HEAD``'s hash, marked when tracked files have uncommitted changes."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True).stdout.strip()

    commit = git("rev-parse", "HEAD") or "unknown"
    return commit + (" (with uncommitted changes)" if git("status", "--porcelain", "--untracked-files=no") else "")


def machine() -> str:
    """Cores, CPU model, GPU, torch version and threads."""
    model = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        lines = cpuinfo.read_text().splitlines()
        names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
        model = names[0] if names else model
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    threads = torch.get_num_threads()
    return f"{os.cpu_count()} CPU cores ({model}), {gpu}; torch {torch.__version__}, intra-op threads: {threads}"


def _load_line(start: float, end: float) -> str:
    cores = os.cpu_count() or 1
    line = f"- Load average (1 min): {start:.2f} at start, {end:.2f} at end, on {cores} cores"
    if max(start, end) > 0.5 * cores:
        line += " — other processes shared the CPU: the absolute numbers are not representative"
    return line


def results_table(results: dict[str, list[Measurement]], baseline: str) -> str:
    lines = ["| variant | runs | env steps / run | wall clock / run (s) | env steps/s (median) | range | "
             f"time per env step vs `{baseline}` |", "|---|---:|---:|---:|---:|---:|---:|"]
    for variant, ms in results.items():
        rates = [m.steps_per_s for m in ms]
        lines.append(
            f"| `{variant}` | {len(ms)} | {statistics.median(m.env_steps for m in ms):,.0f} "
            f"| {statistics.median(m.wall_s for m in ms):.1f} | {statistics.median(rates):.1f} "
            f"| {min(rates):.1f}–{max(rates):.1f} | {overhead_ratio(results, variant, baseline):.2f}x |"
        )
    return "\n".join(lines) + "\n"


def breakdown_table(results: dict[str, list[Measurement]]) -> str:
    totals = {v: total_breakdown(ms) for v, ms in results.items()}
    header = "| part | " + " | ".join(f"`{v}` ms / env step | share" for v in results) + " |"
    lines = [header, "|---|" + "---:|---:|" * len(results)]
    for part in [*CATEGORIES, OTHER]:
        cells = []
        for parts, steps, wall in totals.values():
            cells += [f"{1000 * parts[part] / steps:.2f}", f"{100 * parts[part] / wall:.1f} %"]
        lines.append(f"| {part} | " + " | ".join(cells) + " |")
    cells = []
    for _, steps, wall in totals.values():
        cells += [f"{1000 * wall / steps:.2f}", "100 %"]
    lines.append("| **total (wall clock)** | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def timers_table(results: dict[str, list[Measurement]]) -> str:
    names = sorted({k for ms in results.values() for m in ms for k in m.timers})
    lines = ["| timer | what | " + " | ".join(f"`{v}` total s (calls)" for v in results) + " |",
             "|---|---|" + "---:|" * len(results)]
    for name in names:
        cells = [f"{sum(m.timers.get(name, 0.0) for m in ms):.2f} ({sum(m.calls.get(name, 0) for m in ms)})"
                 for ms in results.values()]
        lines.append(f"| `{name}` | {TIMERS.get(name, '')} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def report(results: dict[str, list[Measurement]], *, command: str, baseline: str, overrides: Sequence[str],
           load: tuple[float, float]) -> str:
    """The Markdown report: provenance, throughput and ratio, breakdown, raw timers."""
    cfg = make_config([*overrides, *shlex.split(next(iter(results)))], "unused")
    a, c = cfg.agent, cfg.curriculum
    lines = [
        "# Throughput: the full DiCuRL loop against plain SAC",
        "",
        f"- Command: `{command}`",
        f"- Git commit: {git_commit()}",
        f"- Date: {datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')}",
        f"- Machine: {machine()}",
        _load_line(*load),
        f"- Shared settings: {cfg.env.name}, {a.algorithm.upper()} {a.num_layers} x {a.hidden_dim}, batch "
        f"{a.batch_size}, {a.updates_per_step:g} update per env step after {a.init_random_steps:,} random steps; "
        f"curriculum {c.iterations} Eq. 11 steps at batch {c.batch_size} every {c.every_episodes} episodes; "
        f"AIM {c.aim_iterations} steps every {c.aim_every_steps:,} env steps; {cfg.eval_episodes} test episodes "
        f"every {cfg.eval_every_steps:,} env steps"
        + (f"; overrides: `{' '.join(overrides)}`" if overrides else ""),
        "",
        "## Env steps per second",
        "",
        results_table(results, baseline),
    ]
    for variant in results:
        if variant == baseline:
            continue
        ratio = overhead_ratio(results, variant, baseline)
        line = f"`{variant}` takes **{ratio:.2f}x** the wall clock of `{baseline}` per env step"
        if make_config([*overrides, *shlex.split(variant)], "unused").uses_curriculum:
            line += f" (the issue's target: <= {TARGET_RATIO:.2f}x, {'met' if ratio <= TARGET_RATIO else 'not met'})"
        lines.append(line + ".\n")
    lines += ["## Where the time goes", "",
              "Summed over the repeats; ms per env step and share of the loop's wall clock. "
              f"`{OTHER}` is the wall clock not covered by a timer.", "",
              breakdown_table(results), "## Timers", "", timers_table(results)]
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The CLI.

    Examples:
        >>> args = build_parser().parse_args(["--steps", "300", "agent.hidden_dim=32"])
        >>> args.steps, args.overrides, args.variant
        (300, ['agent.hidden_dim=32'], None)
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="See docs/benchmarks.md for what the parts mean and the expected cost.")
    parser.add_argument("--steps", type=int, default=10_000,
                        help="env steps per training run (default: %(default)s)")
    parser.add_argument("--repeats", type=int, default=2,
                        help="runs of each variant, alternating (default: %(default)s)")
    parser.add_argument("--variant", action="append", metavar="OVERRIDES",
                        help="a variant's own overrides, quoted, repeatable "
                             f"(default: {' and '.join(DEFAULT_VARIANTS)})")
    parser.add_argument("--baseline", default="method=sac",
                        help="the variant the others are compared with (default: %(default)s)")
    parser.add_argument("--output", type=Path, help="also write the Markdown report to this file")
    parser.add_argument("overrides", nargs="*", metavar="OVERRIDE",
                        help="Hydra overrides of examples/train_dicurl.py shared by every variant, by nested "
                             "name, e.g. agent.hidden_dim=256 num_threads=1 env=PointNMaze")
    return parser


def main(argv: Sequence[str] | None = None) -> str:
    """Runs the benchmark; prints (and optionally writes) the report and returns it."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    variants = args.variant or list(DEFAULT_VARIANTS)
    if args.baseline not in variants:
        parser.error(f"--baseline {args.baseline!r} is not one of the variants {variants}")
    for variant in variants:  # every variant's config is checked before the first one trains
        try:
            make_config([*args.overrides, *shlex.split(variant)], "unused")
        except (HydraException, ValueError) as error:
            parser.error(f"{variant}: {error}")
    start_load = os.getloadavg()[0]
    results = alternate(variants, args.overrides, args.steps, args.repeats)
    text = report(results, command=shlex.join(["python", "benchmarks/throughput.py", *argv]),
                  baseline=args.baseline, overrides=args.overrides, load=(start_load, os.getloadavg()[0]))
    print(text)
    if args.output:
        args.output.write_text(text)
    return text


if __name__ == "__main__":
    main()
