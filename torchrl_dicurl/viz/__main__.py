"""``python -m torchrl_dicurl.viz RUN_DIR [RUN_DIR ...] --out PLOTS_DIR``: the paper's plots.

Writes ``success_curves.png`` (all runs, grouped by env and method) and, per run,
``<run>_curriculum.png``, ``<run>_diffusion_chain.png`` and ``<run>_aim_q_maps.png``
(see :func:`torchrl_dicurl.viz.report.write_plots`), then prints the files it wrote.
"""
from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence
from pathlib import Path

from torchrl_dicurl.viz.report import write_plots
from torchrl_dicurl.viz.runs import NotARunDirError

DESCRIPTION = """\
Draw DiCuRL's plots from training run directories (written by torchrl_dicurl.trainers.train
or examples/train_dicurl.py): success_curves.png with every run grouped by (env, method),
mean and +-1 std over seeds; and for each run <name>_curriculum.png (curriculum goals
coloured by env steps, paper Figs. 3, 7-9), <name>_diffusion_chain.png (the reverse
diffusion chain g_N..g_0 on the pooled states, Figs. 2, 10) and <name>_aim_q_maps.png
(AIM reward r(g, g_d) and Q(s_0, g, pi(s_0, g)) contour maps, Figs. 11-15) from its
newest checkpoint. <name> is the run's folder name (with parents when names clash)."""


def build_parser() -> argparse.ArgumentParser:
    """The CLI's argument parser.

    Examples:
        >>> build_parser().parse_args(["runs/u_s0", "--out", "plots"]).out
        PosixPath('plots')
    """
    parser = argparse.ArgumentParser(prog="python -m torchrl_dicurl.viz", description=DESCRIPTION,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dirs", nargs="+", type=Path, metavar="RUN_DIR",
                        help="a training run's output dir (metrics.csv and summary.json, or run.json while it runs)")
    parser.add_argument("--out", type=Path, required=True, metavar="PLOTS_DIR",
                        help="directory the PNG files are written to (created if missing)")
    parser.add_argument("--dpi", type=int, default=120, help="PNG resolution (default: %(default)s)")
    parser.add_argument("--resolution", type=int, default=60,
                        help="goal-grid points per axis of the AIM / Q maps (default: %(default)s)")
    parser.add_argument("--max-states", type=int, default=500,
                        help="most pooled states the diffusion chain is sampled from (default: %(default)s)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress at INFO level")
    return parser


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """Runs the CLI and returns the files it wrote.

    Args:
        argv: the arguments; ``sys.argv[1:]`` when ``None``.

    Returns:
        The written PNG paths, also printed one per line.

    Raises:
        SystemExit: with status 2 and argparse's usage message when a ``RUN_DIR`` is not a
            run dir (nothing is written then).

    Examples:
        >>> main(["runs/u_s0", "runs/u_s1", "--out", "plots"])  # doctest: +SKIP
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(message)s")
    try:
        written = write_plots(args.run_dirs, args.out, dpi=args.dpi, resolution=args.resolution,
                              max_states=args.max_states)
    except NotARunDirError as error:
        parser.error(str(error))
    for path in written:
        print(path)
    return written


if __name__ == "__main__":
    main()
