"""How high does a Fetch curriculum go? Its goals above the table, window by window.

FetchPickAndPlace lifts half of its task goals by ``U(0, 0.45)`` m. A goal more than the
success radius (5 cm) above the table cannot be reached by an object resting on it: only
such goals ask the agent to pick the object up. A curriculum that never hands them out gives
it no reason to, and a pushing policy then solves about half of the task's goals (issue #21).

For each window of ``--window`` env steps this script reports, from each run's
``curriculum_goals.csv`` (the goals each refresh selected), how many goals were selected, the
share of them above the bar and the highest; and from ``curriculum_episodes.csv`` (every
training episode's goal and success), the share of training episodes whose goal was above the
bar, and the success rate on those and on the others; and, where the table has each episode's
first and last achieved goal (runs from 2026-12-24 on), the share of episodes that started with
the object above the bar (``env.grasp_start``) and the share that ended with it there (the agent
lifted it, or held it). A run without a curriculum (``ddpg_her``) has the episodes' table only.
Nothing else is read, so it works on runs still going. Heights count from the table surface, the
object's resting height in the task's env.

    python benchmarks/curriculum_lift.py runs/FetchPickAndPlace/dicurl/seed0 \\
        runs/FetchPickAndPlace/dicurl_aimtask/seed0 --window 25000
"""
from __future__ import annotations

import argparse
import csv
import logging
import math
from collections.abc import Sequence
from pathlib import Path

from torchrl_dicurl.envs import gym_unwrapped, make_env
from torchrl_dicurl.trainers.run_logger import EPISODES_TABLE, GOALS_TABLE
from torchrl_dicurl.viz.runs import load_summary, run_names

LOGGER = logging.getLogger(__name__)


def table_and_radius(env_name: str) -> tuple[float, float]:
    """The z of the table surface (the object's resting height) and the success radius of ``env_name``."""
    env = make_env(env_name)
    try:
        fetch = gym_unwrapped(env)
        return float(fetch.height_offset), float(fetch.distance_threshold)
    finally:
        env.close()


def _by_window(table: Path, window: int) -> dict[int, list[dict[str, str]]]:
    rows: dict[int, list[dict[str, str]]] = {}
    if table.is_file():
        with table.open() as f:
            for row in csv.DictReader(f):
                rows.setdefault(int(row["env_steps"]) // window, []).append(row)
    return rows


def _rate(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


def _share_above(rows: list[dict[str, str]], column: str, bar: float) -> float:
    """The share of ``rows`` whose ``column`` exceeds ``bar`` (NaN where the table has no such column,
    or a resumed run's earlier rows left it empty)."""
    values = [float(r[column]) for r in rows if r.get(column)]
    return _rate([v > bar for v in values])


def lift_by_window(run_dir: Path, table_z: float, above: float, window: int) -> list[dict[str, float]]:
    """A run's curriculum goals above the table, window by window.

    Args:
        run_dir: the run (its ``curriculum_goals.csv`` and ``curriculum_episodes.csv``, either of
            them may be missing; goals in ``goal_0``.. ``goal_2``, z last).
        table_z: the table surface's z.
        above: the bar, in metres above the table (the success radius).
        window: env steps per row.

    Returns:
        One row per window: ``start`` (its first env step); ``goals``, ``share_high`` (the
        share above the bar) and ``highest_cm`` of the selected goals (NaN without any);
        ``episodes``, ``share_episodes_high``, ``success_high`` and ``success_low`` of the
        training episodes (NaN without any); ``share_started_high`` and ``share_ended_high``, the
        share of them whose object started and ended above the bar (NaN without those columns).

    Examples:
        >>> rows = lift_by_window(Path("runs/FetchPickAndPlace/dicurl/seed0"),
        ...                       *table_and_radius("FetchPickAndPlace"), window=25_000)  # doctest: +SKIP
    """
    goals = _by_window(run_dir / f"{GOALS_TABLE}.csv", window)
    episodes = _by_window(run_dir / f"{EPISODES_TABLE}.csv", window)
    out = []
    for k in sorted(set(goals) | set(episodes)):
        heights = [float(r["goal_2"]) - table_z for r in goals.get(k, [])]
        trained = [(float(r["goal_2"]) - table_z > above, float(r["success"])) for r in episodes.get(k, [])]
        out.append({
            "start": k * window, "goals": len(heights), "share_high": _rate([h > above for h in heights]),
            "highest_cm": 100 * max(heights) if heights else float("nan"), "episodes": len(trained),
            "share_episodes_high": _rate([high for high, _ in trained]),
            "success_high": _rate([s for high, s in trained if high]),
            "success_low": _rate([s for high, s in trained if not high]),
            "share_started_high": _share_above(episodes.get(k, []), "initial_achieved_2", table_z + above),
            "share_ended_high": _share_above(episodes.get(k, []), "final_achieved_2", table_z + above),
        })
    return out


def markdown(rows_by_run: dict[str, list[dict[str, float]]], window: int, above: float) -> str:
    """The rows of every run as one markdown table."""
    bar = f"{100 * above:.0f} cm"
    lines = [f"| run | env steps | goals selected | > {bar} above the table | highest (cm) | training episodes "
             f"| on goals > {bar} up | their success | success on the others | started up | ended up |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, rows in rows_by_run.items():
        for r in rows:
            span = f"{r['start'] / 1000:g}-{(r['start'] + window) / 1000:g}k"
            shares = (r[key] for key in ("share_episodes_high", "success_high", "success_low", "share_started_high",
                                         "share_ended_high"))
            lines.append(f"| {name} | {span} | {r['goals']} | {_cell(r['share_high'])} | {_cell(r['highest_cm'], 1)} "
                         f"| {r['episodes']} | " + " | ".join(_cell(x) for x in shares) + " |")
    return "\n".join(lines)


def _cell(value: float, digits: int = 2) -> str:
    """A table cell: ``-`` where there is nothing to count (NaN)."""
    return "-" if math.isnan(value) else f"{value:.{digits}f}"


def main(argv: Sequence[str] | None = None) -> str:
    """Reads the runs named in ``argv`` and logs (and returns) their table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run_dirs", nargs="+", type=Path)
    parser.add_argument("--window", type=int, default=25_000, help="env steps per row")
    args = parser.parse_args(argv)
    if args.window <= 0:
        parser.error(f"--window must be positive, got {args.window}")
    rows_by_run, envs = {}, {}
    for name, run_dir in zip(run_names(args.run_dirs), args.run_dirs):
        env = load_summary(run_dir)["env"]
        if not env.startswith("Fetch"):
            parser.error(f"{run_dir} is a {env} run: heights above the table need a Fetch task")
        if not any((run_dir / f"{table}.csv").is_file() for table in (GOALS_TABLE, EPISODES_TABLE)):
            parser.error(f"{run_dir} has neither {GOALS_TABLE}.csv nor {EPISODES_TABLE}.csv")
        if env not in envs:
            envs[env] = table_and_radius(env)
        rows_by_run[name] = lift_by_window(run_dir, *envs[env], args.window)
    radii = {radius for _, radius in envs.values()}
    if len(radii) > 1:
        parser.error(f"the runs' tasks have different success radii {sorted(radii)}: report them apart")
    text = markdown(rows_by_run, args.window, radii.pop())
    LOGGER.info("%s", text)
    return text


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
