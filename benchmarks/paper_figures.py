"""The paper's figures 1, 3, 4, 5, 6, 16 and 17, drawn from the runs committed under ``benchmarks/results/``.

Each figure names the committed run folders it draws (``FIGURES``); a panel whose runs are not
committed says so on the figure instead of leaving it out, so the gap shows. Success curves
are the mean over seeds with a +-1 std band; a triangle marks where a seed's success starts
to hold at 0.9 or more for 5 evaluations (``torchrl_dicurl.viz.sustained_steps``), and the
legend counts those seeds.

    python benchmarks/paper_figures.py --out docs/figures

``docs/figures.md`` shows the result. The paper ran its figures 1, 4 and 5 to 10^6 steps (the
U maze to 10^5) on 5 seeds with its authors' code; the runs here are this library's, on this
project's CPU budget (50,000 steps on U, 150,000 on N, stopped 5,000 after their first success
1.0 where the harness says so), so the curves end where the runs stopped.
"""
from __future__ import annotations

import argparse
import logging
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from torchrl_dicurl.viz import (  # noqa: E402
    load_curriculum_episodes, load_curriculum_goals, plot_curriculum_goals, plot_success_curves,
)

LOGGER = logging.getLogger(__name__)
RESULTS = Path(__file__).resolve().parent / "results"

U_GRID = "pointumaze_grid_cpu/runs"
U_TEACHERS = "pointumaze_teachers_cpu/runs"
N_TEACHERS = "pointnmaze_teachers_cpu/runs"
# DiCuRL's three PointNMaze seeds on the teachers' harness: seeds 0-1, then seed 2 in a later folder
N_DICURL = ("pointnmaze_q_term_cpu/dicurl/runs", "pointnmaze_harness_cpu/runs/dicurl")
FETCH = "fetch_cpu/runs"
# the 3-seed, 250k-step hard FetchPush grid; runs not yet at 250k wait in fetch_push_grid_cpu/in_progress, out of the figure
PUSH_GRID = "fetch_push_grid_cpu/runs/FetchPush"
PICK = "fetch_pickandplace_cpu/runs/FetchPickAndPlace"
TEACHER_LABELS = {"outpace": "OUTPACE", "gradient": "GRADIENT", "currot": "CURROT", "alp_gmm": "ALP-GMM",
                  "goal_gan": "GoalGAN", "vds": "VDS", "plr": "PLR", "acl": "ACL", "uniform": "uniform"}


@dataclass(frozen=True)
class CurvePanel:
    """Success curves: label -> the folders (relative to the results) holding one run folder per seed.

    A label's seeds may lie in more than one results folder (runs committed in different
    sessions): give a tuple of folders and its curve is drawn over all their runs.
    """

    title: str
    groups: dict[str, str | tuple[str, ...]]


@dataclass(frozen=True)
class GoalsPanel:
    """The goals one run trained on (``curriculum_episodes.csv``) or pooled (``curriculum_goals.csv``)."""

    title: str
    env: str
    run: str


@dataclass(frozen=True)
class PaperFigure:
    name: str
    caption: str
    panels: list[CurvePanel | GoalsPanel] = field(default_factory=list)


FIGURES = [
    PaperFigure("fig1_success", "Fig. 1: test success of DiCuRL and the baselines of Table 2 on the three mazes "
                "(HGG is not run on the mazes here; SAC + HER + AIM, no curriculum, for reference)", [
        CurvePanel("PointUMaze", {"DiCuRL": f"{U_GRID}/dicurl", "OUTPACE": f"{U_TEACHERS}/outpace",
                                  "GRADIENT": f"{U_TEACHERS}/gradient", "SAC + HER + AIM": f"{U_GRID}/sac"}),
        CurvePanel("PointNMaze", {"DiCuRL": N_DICURL, "OUTPACE": f"{N_TEACHERS}/outpace",
                                  "GRADIENT": f"{N_TEACHERS}/gradient", "SAC + HER + AIM": "pointnmaze_harness_cpu/runs/sac"}),
        CurvePanel("PointSpiralMaze", {"DiCuRL": "pointspiralmaze_cpu/runs/dicurl"}),
    ]),
    PaperFigure("fig17_teachers", "Fig. 17: the nine baseline teachers on DiCuRL's harness (SAC + HER + AIM reward + residual "
                "goals), beside DiCuRL", [
        CurvePanel("PointUMaze", {"DiCuRL": f"{U_GRID}/dicurl",
                                  **{label: f"{U_TEACHERS}/{name}" for name, label in TEACHER_LABELS.items()}}),
        CurvePanel("PointNMaze", {"DiCuRL": N_DICURL,
                                  **{label: f"{N_TEACHERS}/{name}" for name, label in TEACHER_LABELS.items()}}),
    ]),
    PaperFigure("fig3_curricula", "Fig. 3: the goals of DiCuRL, GRADIENT and OUTPACE over training (seed 0; the paper: "
                "DiCuRL, GRADIENT, HGG on PointSpiralMaze)", [
        GoalsPanel("DiCuRL (pooled goals)", "PointUMaze", f"{U_GRID}/dicurl/seed0"),
        GoalsPanel("GRADIENT (goals trained on)", "PointUMaze", f"{U_TEACHERS}/gradient/seed0"),
        GoalsPanel("OUTPACE (goals trained on)", "PointUMaze", f"{U_TEACHERS}/outpace/seed0"),
    ]),
    PaperFigure("fig4_ablations", "Fig. 4: DiCuRL without Eq. 11's Q term or its AIM term (the paper: on "
                "PointSpiralMaze), and the curriculum goals of each", [
        CurvePanel("PointUMaze", {"DiCuRL": f"{U_GRID}/dicurl", "no Q term (xi_q = 0)": f"{U_GRID}/dicurl_no_q",
                                  "no AIM term (xi_r = 0)": f"{U_GRID}/dicurl_no_aim"}),
        CurvePanel("PointNMaze", {"DiCuRL": N_DICURL, "no Q term (xi_q = 0)": "pointnmaze_q_term_cpu/dicurl_xi_q0/runs",
                                  "no AIM term (xi_r = 0)": "pointnmaze_q_term_cpu/dicurl_xi_r0/runs"}),
        GoalsPanel("Q term only (xi_r = 0), seed 0", "PointUMaze", f"{U_GRID}/dicurl_no_aim/seed0"),
        GoalsPanel("AIM term only (xi_q = 0), seed 0", "PointUMaze", f"{U_GRID}/dicurl_no_q/seed0"),
    ]),
    PaperFigure("fig5_sac", "Fig. 5: DiCuRL against SAC from the fixed start and from a random start "
                "(SAC + HER + AIM reward + residual goals, and the paper's plain SAC: sparse reward, no HER)", [
        CurvePanel("PointUMaze", {"DiCuRL": f"{U_GRID}/dicurl", "SAC + HER + AIM, fixed start": f"{U_GRID}/sac",
                                  "SAC + HER + AIM, random start": f"{U_GRID}/sac_random_start",
                                  "plain SAC (Fig. 5's)": "pointumaze_plain_sac_cpu/runs"}),
        CurvePanel("PointNMaze", {"DiCuRL": N_DICURL,
                                  "SAC + HER + AIM, fixed start": "pointnmaze_harness_cpu/runs/sac",
                                  "plain SAC (Fig. 5's)": "pointnmaze_plain_sac_cpu/runs"}),
    ]),
    PaperFigure("fig16_fetch", "Fig. 16: DiCuRL, HGG and DDPG + HER on FetchPush and FetchPickAndPlace with the "
                "goals in the harder area (the paper: 5 seeds; here the committed runs, each drawn to where it stopped)", [
        CurvePanel("FetchPush, hard goals (250k grid)", {"DiCuRL": f"{PUSH_GRID}/dicurl", "HGG": f"{PUSH_GRID}/hgg",
                                                         "DDPG + HER": f"{PUSH_GRID}/ddpg_her"}),
        CurvePanel("FetchPickAndPlace, hard goals", {
            "DiCuRL, preset=pickandplace_lift": f"{PICK}/dicurl_grasp_aimtask_xir20",
            "DDPG + HER, env.grasp_start=0.5": f"{PICK}/ddpg_her_grasp",
            "DiCuRL": f"{FETCH}/FetchPickAndPlace/dicurl", "HGG": f"{FETCH}/FetchPickAndPlace/hgg",
            "DDPG + HER": f"{FETCH}/FetchPickAndPlace/ddpg_her"}),
    ]),
    PaperFigure("fig6_st", "Fig. 6: DiCuRL against its s_T strategy (Supp. B)", [
        CurvePanel("PointUMaze", {"DiCuRL": f"{U_GRID}/dicurl", "s_T strategy": f"{U_GRID}/dicurl_st"}),
    ]),
]


def run_dirs(results: Path, folders: str | tuple[str, ...]) -> list[Path]:
    """The run folders (one per seed) under ``results / folder`` for each folder; none if not committed."""
    folders = (folders,) if isinstance(folders, str) else folders
    return sorted(p.parent for folder in folders for p in (results / folder).glob("*/metrics.csv"))


def _missing(ax: plt.Axes, title: str, what: str) -> None:
    ax.text(0.5, 0.5, f"no committed runs:\n{what}", ha="center", va="center", transform=ax.transAxes, wrap=True)
    ax.set_title(title)
    ax.set_axis_off()


def draw_curves(ax: plt.Axes, panel: CurvePanel, results: Path) -> list[str]:
    """Draws the panel's committed groups; returns the labels of those with no runs."""
    groups = {label: dirs for label, folder in panel.groups.items() if (dirs := run_dirs(results, folder))}
    missing = [label for label in panel.groups if label not in groups]
    if not groups:
        _missing(ax, panel.title, ", ".join(missing))
        return missing
    ax.set_prop_cycle(color=[*plt.cm.tab10.colors, "black"])  # 11 methods without a repeated colour
    plot_success_curves(groups, ax, title=panel.title)
    if missing:
        ax.text(0.01, 0.99, "not run: " + ", ".join(missing), transform=ax.transAxes, va="top", fontsize="x-small")
    return missing


def draw_goals(ax: plt.Axes, panel: GoalsPanel, results: Path) -> None:
    """The goals of one run coloured by env steps, red (early) to purple (late)."""
    run = results / panel.run
    if (run / "curriculum_episodes.csv").is_file():
        data = load_curriculum_episodes(run)
    elif (run / "curriculum_goals.csv").is_file():
        data = load_curriculum_goals(run)
    else:
        _missing(ax, panel.title, panel.run)
        return
    plot_curriculum_goals(panel.env, data["goals"], data["env_steps"], ax, title=panel.title, point_size=6.0)


def draw_figure(figure: PaperFigure, results: Path) -> Figure:
    fig, axes = plt.subplots(1, len(figure.panels), figsize=(5.2 * len(figure.panels), 4.4), squeeze=False,
                             layout="constrained")
    for ax, panel in zip(axes.flat, figure.panels):
        if isinstance(panel, CurvePanel):
            draw_curves(ax, panel, results)
        else:
            draw_goals(ax, panel, results)
    fig.suptitle(textwrap.fill(figure.caption, 65 * len(figure.panels)), fontsize="medium")
    return fig


def main(argv: list[str] | None = None) -> list[Path]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="folder the PNGs go to")
    parser.add_argument("--results", type=Path, default=RESULTS, help="the committed results (default: ours)")
    parser.add_argument("--dpi", type=int, default=100)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    written = []
    for figure in FIGURES:
        fig = draw_figure(figure, args.results)
        path = args.out / f"{figure.name}.png"
        fig.savefig(path, dpi=args.dpi)
        plt.close(fig)
        LOGGER.info("wrote %s", path)
        written.append(path)
    return written


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
