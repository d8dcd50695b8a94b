"""Per-seed table of training runs: env steps to eval success 0.3 and 1.0, wall clock.

Reads each run's ``summary.json`` (written by ``examples/train_dicurl.py``) and prints a
Markdown table, one row per run, then mean +- std over the runs of each (env, method).

    python benchmarks/summarize_runs.py runs/u_s0 runs/u_s1 ... [--out benchmarks/results/x.md]
"""
from __future__ import annotations

import argparse
import json
import statistics
from collections import defaultdict
from pathlib import Path


def load_summary(run_dir: Path) -> dict:
    path = run_dir / "summary.json"
    if not path.exists():
        raise SystemExit(f"{run_dir} has no summary.json: did the run finish?")
    return json.loads(path.read_text())


def fmt_steps(value: int | None) -> str:
    return "not reached" if value is None else f"{value:,}"


def mean_std(values: list[int | None]) -> str:
    reached = [v for v in values if v is not None]
    if not reached:
        return "not reached"
    std = statistics.pstdev(reached) if len(reached) > 1 else 0.0
    missing = len(values) - len(reached)
    suffix = f" ({missing} of {len(values)} not reached)" if missing else ""
    return f"{statistics.mean(reached):,.0f} +- {std:,.0f}{suffix}"


def table(summaries: list[tuple[Path, dict]]) -> str:
    lines = [
        "| run | env | method | seed | steps to 0.3 | steps to 1.0 | final success | env steps | wall clock (min) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for run_dir, s in summaries:
        groups[(s["env"], s["method"])].append(s)
        lines.append(
            f"| {run_dir.name} | {s['env']} | {s['method']} | {s['seed']} | {fmt_steps(s['steps_to_success_0.3'])} "
            f"| {fmt_steps(s['steps_to_success_1.0'])} | {s['final_success_rate']:.2f} | {s['env_steps']:,} "
            f"| {s['wall_clock_s'] / 60:.1f} |"
        )
    lines += ["", "| env | method | runs | steps to 0.3 | steps to 1.0 |", "|---|---|---:|---:|---:|"]
    for (env, method), group in sorted(groups.items()):
        lines.append(
            f"| {env} | {method} | {len(group)} | {mean_std([s['steps_to_success_0.3'] for s in group])} "
            f"| {mean_std([s['steps_to_success_1.0'] for s in group])} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", type=Path, help="training output directories")
    parser.add_argument("--out", type=Path, help="also write the table to this file")
    args = parser.parse_args(argv)
    text = table([(d, load_summary(d)) for d in args.run_dirs])
    print(text)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
