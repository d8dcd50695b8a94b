"""The plots of training runs: the CLI, the curriculum and diffusion-chain plots, the AIM / Q maps.

One tiny training run (module-scoped, about 10 s) feeds every test.
"""
from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import torch
from conftest import TINY_MAZE

from torchrl_dicurl.envs import get_maze
from torchrl_dicurl.trainers import compose_config, train
from torchrl_dicurl.viz import (
    NotARunDirError,
    check_run_dir,
    curriculum_progress,
    diffusion_chain,
    group_runs,
    load_curriculum_episodes,
    load_curriculum_goals,
    load_run,
    load_summary,
    plot_curriculum_goals,
    plot_diffusion_chain,
    plot_success_by_env,
    plot_trained_goals,
    pool_states,
    run_maps,
    write_plots,
)
from torchrl_dicurl.viz.__main__ import main

PER_RUN = ("curriculum", "trained_goals", "progress", "diffusion_chain", "aim_q_maps")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("viz") / "umaze_seed0"
    train(compose_config("train_dicurl", [*TINY_MAZE, "total_steps=300", f"output_dir={out}"]))
    return out


def _copy_results(run_dir: Path, dest: Path, **summary_changes) -> Path:
    """A checkpoint-less copy of a run's metrics and summary, e.g. to fake another seed."""
    dest.mkdir(parents=True)
    shutil.copy(run_dir / "metrics.csv", dest)
    summary = {**json.loads((run_dir / "summary.json").read_text()), **summary_changes}
    (dest / "summary.json").write_text(json.dumps(summary))
    return dest


def _snapshot(directory: Path) -> dict[str, tuple[int, int]]:
    return {str(p.relative_to(directory)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in directory.rglob("*") if p.is_file()}


def test_cli_writes_every_png(run_dir, tmp_path, capsys):
    out = tmp_path / "plots"
    written = main([str(run_dir), "--out", str(out), "--resolution", "20", "--dpi", "60"])
    expected = {"success_curves.png", *(f"umaze_seed0_{kind}.png" for kind in PER_RUN)}
    assert {p.name for p in written} == expected == {p.name for p in out.iterdir()}
    assert capsys.readouterr().out.split() == [str(p) for p in written]
    images = {p.name: mpimg.imread(p) for p in written}
    for name, image in images.items():
        assert (out / name).stat().st_size > 0
        assert image.ndim == 3 and image.shape[2] == 4 and min(image.shape[:2]) > 100, name
        assert image[..., :3].std() > 0.05, f"{name} is blank"
    height, width = images["umaze_seed0_diffusion_chain.png"].shape[:2]
    assert width > 2 * height  # 11 panels, 6 per row
    height, width = images["umaze_seed0_aim_q_maps.png"].shape[:2]
    assert width > 1.5 * height  # AIM and Q side by side


def test_a_run_still_going_plots_from_its_run_json(run_dir, tmp_path):
    going = tmp_path / "umaze_seed0"  # what a run has written before it finishes: no summary.json
    shutil.copytree(run_dir, going, ignore=shutil.ignore_patterns("summary.json"))
    summary = load_summary(going)
    assert (summary["env"], summary["method"], summary["seed"], summary["finished"]) == ("PointUMaze", "dicurl", 0, False)
    written = main([str(going), "--out", str(tmp_path / "plots"), "--resolution", "20", "--dpi", "40"])
    assert {p.name for p in written} == {"success_curves.png", *(f"umaze_seed0_{kind}.png" for kind in PER_RUN)}


def test_cli_help_runs_as_a_module():
    result = subprocess.run([sys.executable, "-m", "torchrl_dicurl.viz", "--help"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "RUN_DIR" in result.stdout and "--out PLOTS_DIR" in result.stdout


def test_maps_are_finite_on_the_goal_grid(run_dir):
    with load_run(run_dir) as run:
        maps = run_maps(run, resolution=9)
        maze = run.train_env.base_env._env.unwrapped
    assert set(maps) == {"aim", "q"}
    for name, (X, Y, Z) in maps.items():
        assert X.shape == Y.shape == Z.shape == (9, 9), name
        assert np.isfinite(Z).all(), name
        assert Z.max() > Z.min(), f"{name} map is constant"
    X, Y, _ = maps["q"]
    assert (X[0, 0], Y[0, 0], X[-1, -1], Y[-1, -1]) == (*maze.goal_low, *maze.goal_high)


def test_curriculum_plot_has_one_point_per_csv_row(run_dir):
    with (run_dir / "curriculum_goals.csv").open() as f:
        rows = list(csv.DictReader(f))
    data = load_curriculum_goals(run_dir)
    ax = plot_curriculum_goals("PointUMaze", data["goals"], data["env_steps"])
    (points,) = ax.collections
    assert len(rows) > 0 and len(points.get_offsets()) == len(rows)
    np.testing.assert_allclose(points.get_offsets(), [[float(r["goal_0"]), float(r["goal_1"])] for r in rows])
    np.testing.assert_allclose(points.get_array(), [float(r["env_steps"]) for r in rows])


def test_trained_goals_plot_has_every_fed_back_episode_once(run_dir):
    with (run_dir / "curriculum_episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1)) and len(rows) >= 2
    fig = plot_trained_goals("PointUMaze", load_curriculum_episodes(run_dir), moments=2)
    offsets = np.concatenate([ax.collections[0].get_offsets() for ax in fig.axes if ax.collections])
    np.testing.assert_allclose(offsets, [[float(r["goal_0"]), float(r["goal_1"])] for r in rows])


def test_episode_table_records_where_each_episode_started_and_ended(run_dir):
    episodes = load_curriculum_episodes(run_dir)
    with load_run(run_dir) as run:
        stored = run.replay_buffer.storage[:len(run.replay_buffer)]
    ends = stored["next", "done"].squeeze(-1).nonzero().squeeze(-1)
    starts = torch.cat([torch.zeros(1, dtype=ends.dtype), ends[:-1] + 1])
    assert len(episodes["success"]) == len(ends) >= 2  # every episode the run finished, in order
    np.testing.assert_allclose(episodes["initial_achieved"], stored["achieved_goal"][starts].numpy(), rtol=1e-6)
    np.testing.assert_allclose(episodes["final_achieved"], stored["next", "achieved_goal"][ends].numpy(), rtol=1e-6)
    assert not np.allclose(episodes["initial_achieved"], episodes["final_achieved"])  # the agent moved


def test_progress_counts_every_episode_once_and_reads_reached_goals_only(run_dir):
    episodes = load_curriculum_episodes(run_dir)
    progress = curriculum_progress("PointUMaze", episodes, windows=3)
    assert progress["episodes"].sum() == len(episodes["success"])
    assert progress["env_steps"][-1] == episodes["env_steps"].max()
    np.testing.assert_allclose(np.nansum(progress["reached"] * progress["episodes"]), episodes["success"].sum())
    # the farthest goal reached is the farthest of the reached ones, however far the others lie
    made_up = {"env_steps": np.array([10.0, 20.0, 30.0]), "success": np.array([1, 0, 0]),
               "goals": np.array([[0.0, 0.0], [8.0, 0.0], [0.0, 8.0]])}  # the start, the corner, the goal
    one = curriculum_progress("PointUMaze", made_up, windows=1)
    corner = get_maze("PointUMaze").path_progress([8.0, 0.0])
    assert (one["farthest_reached"][0], one["median"][0], one["reached"][0]) == (0.0, corner, pytest.approx(1 / 3))
    made_up["success"] = np.array([0, 0, 1])
    assert curriculum_progress("PointUMaze", made_up, windows=1)["farthest_reached"][0] == pytest.approx(1.0)


def test_diffusion_chain_runs_from_noise_to_goals(run_dir):
    with load_run(run_dir) as run:
        states = pool_states(run.trainer._modules["curriculum"].pool)
        chain = diffusion_chain(run.diffusion, states, max_states=40)
        again = diffusion_chain(run.diffusion, states, max_states=40)
        n_steps, low, high = run.diffusion.n_steps, run.diffusion.goal_low.numpy(), run.diffusion.goal_high.numpy()
    assert chain.shape == (n_steps + 1, 40, 2) and np.isfinite(chain).all()
    np.testing.assert_array_equal(chain, again)  # seeded
    assert ((chain[-1] >= low - 1e-5) & (chain[-1] <= high + 1e-5)).all()  # g_0 in the goal space
    fig = plot_diffusion_chain("PointUMaze", chain)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == [f"$g_{{{k}}}$" for k in range(n_steps, -1, -1)]


def test_loading_a_run_writes_nothing_into_its_dir(run_dir):
    before = _snapshot(run_dir)
    with load_run(run_dir) as run:
        assert run.trainer.collected_frames >= 300
    assert _snapshot(run_dir) == before


def test_success_curves_group_seeds_by_env_and_method(run_dir, tmp_path):
    dirs = [
        _copy_results(run_dir, tmp_path / "a" / "run"),
        _copy_results(run_dir, tmp_path / "b" / "run", seed=1),
        _copy_results(run_dir, tmp_path / "c" / "run", method="sac"),
    ]
    assert group_runs(dirs) == {("PointUMaze", "dicurl"): dirs[:2], ("PointUMaze", "sac"): dirs[2:]}
    (ax,) = plot_success_by_env(dirs).axes
    assert [line.get_label() for line in ax.get_lines()] == ["dicurl (2 seeds, 0 held >= 0.9)", "sac (1 seed, 0 held >= 0.9)"]
    written = write_plots(dirs, tmp_path / "plots", dpi=40)  # no checkpoints, no curriculum file
    assert [p.name for p in written] == ["success_curves.png"]


@pytest.mark.parametrize("make", ["missing", "empty", "metrics_only"])
def test_not_a_run_dir_gives_a_clear_error(tmp_path, capsys, make):
    bad = tmp_path / "bad"
    if make != "missing":
        bad.mkdir()
    if make == "metrics_only":
        (bad / "metrics.csv").write_text("env_steps,success_rate\n100,0.0\n")
    message = "is not a directory" if make == "missing" else "is not a training run dir: no summary.json"
    with pytest.raises(NotARunDirError, match=message):
        check_run_dir(bad)
    with pytest.raises(SystemExit) as exit_info:
        main([str(bad), "--out", str(tmp_path / "plots")])
    assert exit_info.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "plots").exists()


def test_success_band_holds_a_run_that_stopped_at_success_and_cuts_at_an_unfinished_one(tmp_path):
    from torchrl_dicurl.viz import success_band

    def run(name, rows):
        d = tmp_path / name
        d.mkdir()
        (d / "metrics.csv").write_text("env_steps,success_rate\n" + "".join(f"{s},{r}\n" for s, r in rows))
        return d

    solved = run("solved", [(1000, 0.0), (2000, 1.0)])  # ended by stop_at_success
    longer = run("longer", [(1000, 0.0), (2000, 0.0), (3000, 0.5), (4000, 0.5)])
    steps, mean, _ = success_band([solved, longer])
    assert steps.tolist() == [1000, 2000, 3000, 4000]
    assert mean.tolist() == [0.0, 0.5, 0.75, 0.75]  # the solved run counts as 1.0 after 2000
    short = run("short", [(1000, 0.0), (2000, 0.2), (3000, 0.4)])  # unfinished: it cuts the curve
    steps, mean, _ = success_band([solved, longer, short])
    assert steps.tolist() == [1000, 2000, 3000]
    assert np.allclose(mean, [0.0, 0.4, 0.6333333])


def _metrics_run(directory: Path, rates, summary: dict | None = None) -> Path:
    """A run dir with one evaluation per 1,000 steps at ``rates`` and, if given, a summary."""
    directory.mkdir(parents=True)
    (directory / "metrics.csv").write_text(
        "env_steps,success_rate\n" + "".join(f"{1000 * i},{r}\n" for i, r in enumerate(rates, 1)))
    base = {"env": "PointUMaze", "method": "dicurl", "seed": 0}
    (directory / "summary.json").write_text(json.dumps({**base, **(summary or {})}))
    return directory


def test_sustained_steps_read_the_summary_and_compute_what_it_lacks(tmp_path):
    from torchrl_dicurl.viz import sustained_steps

    held = [0, 1, 0, 1, 1, 1, 1, 1]
    recorded = _metrics_run(tmp_path / "recorded", held, {"steps_to_sustained_success_0.9": 7000})
    older = _metrics_run(tmp_path / "older", held)  # no field: computed from metrics.csv, from 4,000
    fell_back = _metrics_run(tmp_path / "fell_back", [0, 1, 1, 1, 1, 0])  # 4 in a row, then 0
    stopped = _metrics_run(tmp_path / "stopped", [0, 0, 1, 1, 1])  # stopped after 3: its future is unknown
    assert sustained_steps([recorded, older, fell_back, stopped]) == [7000, 4000, None, None]


def test_success_curves_mark_where_each_seed_starts_to_hold(tmp_path):
    import matplotlib.pyplot as plt

    from torchrl_dicurl.viz import plot_success_curves

    holds = _metrics_run(tmp_path / "holds", [0, 0, 1, 1, 1, 1, 1, 1])  # holds from 3,000
    falls = _metrics_run(tmp_path / "falls", [0, 1, 0, 0, 0, 0, 0, 0])  # a first hit that falls back
    ax = plot_success_curves({"DiCuRL": [holds, falls]})
    curve, marks = ax.get_lines()
    assert marks.get_marker() == "v" and marks.get_xdata().tolist() == [3000]
    assert marks.get_ydata().tolist() == [0.5]  # on the mean curve: one seed at 1, one at 0
    assert marks.get_color() == curve.get_color()
    assert ax.get_legend().get_texts()[0].get_text() == "DiCuRL (2 seeds, 1 held >= 0.9)"
    plt.close(ax.figure)
