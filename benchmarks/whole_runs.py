"""Whole-run speed from pairs of runs trained side by side: time per env step, as a ratio.

Each pair is two run folders (``metrics.csv`` and ``summary.json`` as training writes them)
that trained at the same time on the same machine, so both saw the same load. A run's time per
env step is its wall clock at its last evaluation over the env steps it had then: the whole
run, random warm-up, curriculum refreshes, evaluations and checkpoints included.

    python benchmarks/whole_runs.py --pair whole_run_ratio_vs_sac RUNS/dicurl RUNS/sac \\
        --pair speedup_vs_previous_main RUNS/old RUNS/new --output benchmarks/results/whole_runs.json

For ``--pair NAME A B`` the JSON holds ``NAME = (A's time per env step) / (B's)``: above 1, A
is slower.
"""
from __future__ import annotations

import argparse
import csv
import logging
from pathlib import Path
from reporting import report  # benchmarks/ holds scripts, not a package

LOGGER = logging.getLogger(__name__)


def seconds_per_step(run_dir: Path) -> tuple[float, int]:
    """(wall clock per env step, env steps) at the run's last evaluation."""
    with (Path(run_dir) / "metrics.csv").open() as f:
        last = list(csv.DictReader(f))[-1]
    steps = int(float(last["env_steps"]))
    return float(last["wall_clock_s"]) / steps, steps


def pair_ratio(slow: Path, fast: Path) -> dict:
    """The two runs' time per env step and their ratio."""
    (a, a_steps), (b, b_steps) = seconds_per_step(slow), seconds_per_step(fast)
    return {"ratio": round(a / b, 3), "runs": {str(slow): {"ms_per_env_step": round(1000 * a, 2), "env_steps": a_steps},
                                              str(fast): {"ms_per_env_step": round(1000 * b, 2), "env_steps": b_steps}}}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pair", nargs=3, action="append", metavar=("NAME", "A", "B"), required=True)
    parser.add_argument("--output", type=Path, default=None)
    args = parser.parse_args(argv)
    result = {name: pair_ratio(Path(a), Path(b)) for name, a, b in args.pair}
    return report(result, args.output)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
