"""How high does a Fetch curriculum go? Its goals above the table, window by window.

FetchPickAndPlace lifts half of its task goals by ``U(0, 0.45)`` m. A curriculum whose goals
never leave the table gives the agent no reason to pick the object up, and a pushing policy
then solves about half of the task's goals (issue #21). This script reads each run's
``curriculum_goals.csv`` (the goals each refresh selected; nothing else is read, so it works
on runs still going) and reports, for each window of ``--window`` env steps: how many goals
the refreshes selected, the share of them more than 2 cm above the table (the ``lifted`` bar
of ``fetch_contact.py``) and the highest. Heights are measured from the table surface, the
object's resting height in the task's env.

    python benchmarks/curriculum_lift.py runs/FetchPickAndPlace/dicurl/seed0 \\
        runs/FetchPickAndPlace/dicurl_aimtask/seed0 --window 25000
"""
from __future__ import annotations

import argparse
import csv
import logging
from collections.abc import Sequence
from pathlib import Path

from fetch_contact import LIFTED  # benchmarks/ holds scripts, not a package
from torchrl_dicurl.envs import gym_unwrapped, make_env
from torchrl_dicurl.trainers.run_logger import GOALS_TABLE
from torchrl_dicurl.viz.runs import load_summary, run_names

LOGGER = logging.getLogger(__name__)


def table_height(env_name: str) -> float:
    """The z of the table surface (the object's resting height) in ``env_name``."""
    env = make_env(env_name)
    try:
        return float(gym_unwrapped(env).height_offset)
    finally:
        env.close()


def lift_by_window(goals_csv: Path, table_z: float, window: int) -> list[dict[str, float]]:
    """The curriculum's goals above the table, window by window.

    Args:
        goals_csv: a run's curriculum goals (``env_steps``, ``goal_0``.. ``goal_2``; z last).
        table_z: the table surface's z.
        window: env steps per row.

    Returns:
        One row per window that holds goals: ``start`` (its first env step), ``goals`` (how
        many), ``share_lifted`` (the share more than 2 cm above the table) and ``highest_cm``.

    Examples:
        >>> rows = lift_by_window(Path("runs/FetchPickAndPlace/dicurl/seed0/curriculum_goals.csv"),
        ...                       table_height("FetchPickAndPlace"), window=25_000)  # doctest: +SKIP
    """
    heights: dict[int, list[float]] = {}
    with goals_csv.open() as f:
        for row in csv.DictReader(f):
            heights.setdefault(int(row["env_steps"]) // window, []).append(float(row["goal_2"]) - table_z)
    return [
        {"start": k * window, "goals": len(h), "share_lifted": sum(z > LIFTED for z in h) / len(h),
         "highest_cm": 100 * max(h)}
        for k, h in sorted(heights.items())
    ]


def markdown(rows_by_run: dict[str, list[dict[str, float]]], window: int) -> str:
    """The rows of every run as one markdown table."""
    lines = [f"| run | env steps | goals selected | > {100 * LIFTED:.0f} cm above the table | highest (cm) |",
             "|---|---|---:|---:|---:|"]
    for name, rows in rows_by_run.items():
        for r in rows:
            span = f"{r['start'] / 1000:g}-{(r['start'] + window) / 1000:g}k"
            lines.append(f"| {name} | {span} | {r['goals']} | {r['share_lifted']:.2f} | {r['highest_cm']:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> str:
    """Reads the runs named in ``argv`` and logs (and returns) their table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--window", type=int, default=25_000, help="env steps per row")
    args = parser.parse_args(argv)
    if args.window <= 0:
        parser.error(f"--window must be positive, got {args.window}")
    rows_by_run, heights = {}, {}
    for name, run_dir in zip(run_names(args.run_dirs), args.run_dirs):
        env = load_summary(run_dir)["env"]
        if not env.startswith("Fetch"):
            parser.error(f"{run_dir} is a {env} run: heights above the table need a Fetch task")
        goals_csv = run_dir / f"{GOALS_TABLE}.csv"
        if not goals_csv.is_file():
            parser.error(f"{run_dir} has no {goals_csv.name} (a method without a curriculum?)")
        if env not in heights:
            heights[env] = table_height(env)
        rows_by_run[name] = lift_by_window(goals_csv, heights[env], args.window)
    text = markdown(rows_by_run, args.window)
    LOGGER.info("%s", text)
    return text


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
