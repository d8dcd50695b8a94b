"""The benchmark tools: sample-efficiency tables from run dirs, the grid command, throughput.

The table generator runs on fake run dirs (``summary.json`` and ``metrics.csv`` written
here, with today's nested configs and with the flat ones of the committed runs); the grid
command is checked as a string (``run --dry-run``), through Hydra's compose API and by one
tiny real Fetch grid; the throughput breakdown on synthetic timers and on one tiny real run.
"""
from __future__ import annotations

import csv
import json
import math
import shlex
import sys
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))  # benchmarks/ holds scripts, not a package

import sample_efficiency as se  # noqa: E402
import throughput as tp  # noqa: E402
from paper_numbers import PAPER_STEPS_TO_SUCCESS  # noqa: E402
from conftest import TINY_MAZE  # noqa: E402
from torchrl_dicurl.envs import get_maze, gym_envs  # noqa: E402

TINY_FETCH = (
    "agent.hidden_dim=16", "agent.num_layers=2", "agent.batch_size=16", "agent.updates_per_step=0.1",
    "agent.buffer_capacity=1000", "curriculum.pool_trajectories=10", "curriculum.n_desired_goals=2",
    "curriculum.every_episodes=1", "curriculum.pool_min_displacement=0.0", "eval_every_steps=50", "eval_episodes=1",
)
"""A Fetch run for the grid tests, smaller than conftest's (a random policy seldom moves the
object: pool every episode)."""

BUDGET = 60_000
FAKE_RUNS = {  # (env, method, seed): (steps to 0.3, steps to 1.0)
    ("PointUMaze", "dicurl", 0): (10_000, 20_000),
    ("PointUMaze", "dicurl", 1): (14_000, 30_000),
    ("PointUMaze", "dicurl", 2): (18_000, None),
    ("PointUMaze", "sac", 0): (50_000, None),
    ("PointUMaze", "sac", 1): (None, None),
}


def write_fake_run(run_dir: Path, env: str, method: str, seed: int, to_03: int | None, to_10: int | None,
                   *, flat: bool = False) -> Path:
    """A finished run dir as ``train`` writes it (only the fields the tables read); ``flat``:
    with the flat config of the runs written before the config was nested."""
    run_dir.mkdir(parents=True)
    config = {"method": method, "seed": seed, "env": env if flat else {"name": env}}
    summary = {"env": env, "method": method, "seed": seed, "env_steps": BUDGET, "steps_to_success_0.3": to_03,
               "steps_to_success_1.0": to_10, "final_success_rate": 1.0 if to_10 else 0.2,
               "wall_clock_s": 600.0 + seed, "config": config}
    (run_dir / "summary.json").write_text(json.dumps(summary))
    rows = ["env_steps,success_rate,mean_final_distance,wall_clock_s"]
    rows += [f"{s},{0.1 * k},1.0,{s / 100}" for k, s in enumerate(range(10_000, BUDGET + 1, 10_000))]
    (run_dir / "metrics.csv").write_text("\n".join(rows) + "\n")
    return run_dir


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    root = tmp_path / "grid"
    for (env, method, seed), (to_03, to_10) in FAKE_RUNS.items():
        write_fake_run(root / env / method / f"seed{seed}", env, method, seed, to_03, to_10)
    unfinished = root / "PointUMaze" / "sac" / "seed2"
    unfinished.mkdir()
    (unfinished / "metrics.csv").write_text("env_steps,success_rate\n1000,0.0\n")
    return root


def _cell(rows, algorithm: str, env: str, source: str) -> dict:
    (row,) = [r for r in rows if (r["algorithm"], r["env"], r["source"]) == (algorithm, env, source)]
    return row


def test_find_runs_skips_unfinished_runs(grid, caplog):
    runs = se.find_runs([grid])
    assert len(runs) == len(FAKE_RUNS)
    assert "seed2" in caplog.text and "has not finished" in caplog.text
    assert se.find_runs([grid / "PointUMaze" / "sac" / "seed0"]) == [grid / "PointUMaze" / "sac" / "seed0"]
    with pytest.raises(se.UsageError, match="no finished run"):
        se.find_runs([grid / "PointUMaze" / "sac" / "seed2"])


def test_tables_mean_std_not_reached_and_paper_columns(grid):
    summaries = [json.loads((d / "summary.json").read_text()) for d in se.find_runs([grid])]
    groups = se.group_summaries(summaries)
    table2, table4 = se.paper_table_rows(groups, 1.0), se.paper_table_rows(groups, 0.3)

    dicurl = _cell(table2, "DiCuRL", "PointUMaze", "ours")
    assert (dicurl["mean"], dicurl["std"], dicurl["seeds"], dicurl["seeds_reached"]) == (25_000, 5_000, 3, 2)
    assert dicurl["text"] == "25,000 +- 5,000 (2 of 3 seeds reached)"
    sac = _cell(table2, "SAC + HER + AIM", "PointUMaze", "ours")
    assert sac["mean"] is None and sac["text"] == "not reached (0 of 2 seeds in 60,000 steps)"
    assert _cell(table4, "DiCuRL", "PointUMaze", "ours")["text"] == "14,000 +- 3,266"  # population std
    assert _cell(table4, "SAC + HER + AIM", "PointUMaze", "ours")["text"] == "50,000 +- 0 (1 of 2 seeds reached)"
    assert _cell(table2, "DiCuRL", "PointNMaze", "ours")["text"] == se.NOT_RUN

    paper = _cell(table2, "DiCuRL", "PointUMaze", "paper")
    assert (paper["mean"], paper["std"], paper["text"]) == (28_333, 3_036, "28,333 +- 3,036")
    assert _cell(table2, "HGG", "PointNMaze", "paper")["text"] == "not reached"
    assert {r["algorithm"] for r in table2 if r["source"] == "paper"} == set(PAPER_STEPS_TO_SUCCESS[1.0])
    assert {r["algorithm"] for r in table4 if r["source"] == "paper"} == set(PAPER_STEPS_TO_SUCCESS[0.3])
    assert _cell(table4, "GRADIENT", "PointNMaze", "paper")["text"] == "755,573 +- 65,967"

    markdown = se.paper_table_markdown(table2)
    assert markdown.splitlines()[0] == (
        "| algorithm | PointUMaze (ours) | PointUMaze (paper) | PointNMaze (ours) | PointNMaze (paper) "
        "| PointSpiralMaze (ours) | PointSpiralMaze (paper) |"
    )
    assert ("| DiCuRL (`dicurl`) | 25,000 +- 5,000 (2 of 3 seeds reached) | 28,333 +- 3,036 | — "
            "| 108,428 +- 34,718 | — | 305,833 +- 43,225 |") in markdown
    assert "| OUTPACE (`outpace`) | — | 29,800 +- 4,166 |" in markdown
    assert "| SAC + HER + AIM (`sac`) | not reached (0 of 2 seeds in 60,000 steps) | — |" in markdown


def test_table_command_writes_markdown_csv_and_figure(grid, tmp_path, capsys):
    out = tmp_path / "report"
    assert se.main(["table", str(grid), "--out", str(out)]) == 0
    names = {Path(line).name for line in capsys.readouterr().out.split()}
    assert names == {"sample_efficiency.md", "table2_steps_to_1.0.csv", "table4_steps_to_0.3.csv",
                     "honest_steps.csv", "per_seed.csv", "curriculum_progress.csv", "success_curves.png"}
    text = (out / "sample_efficiency.md").read_text()
    assert "## Table 2" in text and "## Table 4 (Supp. C)" in text and "![success curves](success_curves.png)" in text
    assert "## Every run counted (the honest protocol)" in text
    assert f"table {grid} --out {out}" in text
    with (out / "per_seed.csv").open() as f:
        per_seed = list(csv.DictReader(f))
    assert len(per_seed) == len(FAKE_RUNS)
    first = per_seed[0]
    assert (first["method"], first["seed"], first["steps_to_success_0.3"], first["steps_to_success_1.0"]) == (
        "dicurl", "0", "10000", "20000")
    assert per_seed[2]["steps_to_success_1.0"] == ""  # not reached: an empty cell
    assert len({r["run"] for r in per_seed}) == len(per_seed)
    with (out / "table2_steps_to_1.0.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert _cell(rows, "DiCuRL", "PointUMaze", "ours")["mean"] == "25000"
    assert (out / "success_curves.png").stat().st_size > 0


def test_table_command_refuses_a_folder_without_runs(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        se.main(["table", str(tmp_path), "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and "no finished run" in capsys.readouterr().err


def _dry_run(capsys, *args: str) -> list[str]:
    assert se.main(["run", "--dry-run", *args]) == 0
    return shlex.split(capsys.readouterr().out.strip())


def test_run_dry_run_prints_the_hydra_multirun_command(tmp_path, capsys):
    root = tmp_path / "grid"
    cmd = _dry_run(capsys, "--methods", "dicurl,sac", "--envs", "PointUMaze,PointNMaze", "--seeds", "0,1,2",
                   "--root", str(root), "--n-jobs", "2", "total_steps=500", "agent.hidden_dim=64")
    assert cmd[1] == str(REPO / "examples" / "train_dicurl.py") and cmd[2] == "-m"
    for override in ("method=dicurl,sac", "env=PointUMaze,PointNMaze", "seed=0,1,2", "hydra/launcher=joblib",
                     f"hydra.sweep.dir={root}", "hydra.sweep.subdir=${env.name}/${method}/seed${seed}",
                     f"output_dir={root}/${{env.name}}/${{method}}/seed${{seed}}", "hydra.launcher.n_jobs=2",
                     "num_threads=1", "progress_bar=false", "total_steps=500", "agent.hidden_dim=64"):
        assert override in cmd, override
    assert not root.exists()  # a dry run launches nothing

    slurm = _dry_run(capsys, "--launcher", "slurm", "--root", str(root), "num_threads=4")
    assert "hydra/launcher=dicurl_slurm" in slurm and "seed=0,1,2,3,4" in slurm
    assert [o for o in slurm if o.startswith("num_threads=")] == ["num_threads=4"]  # the user's value wins


def test_run_dry_run_of_a_fetch_grid_runs_train_fetch_over_methods(tmp_path, capsys):
    root = tmp_path / "fig16"
    cmd = _dry_run(capsys, "--methods", "ddpg_her,hgg,dicurl", "--envs", "FetchPush,FetchPickAndPlace",
                   "--root", str(root), "total_steps=500000", "env.goal_area=standard")
    assert cmd[1] == str(REPO / "examples" / "train_fetch.py")
    for override in ("method=ddpg_her,hgg,dicurl", "env=FetchPush,FetchPickAndPlace", "seed=0,1,2,3,4",
                     "hydra.sweep.subdir=${env.name}/${method}/seed${seed}",
                     f"output_dir={root}/${{env.name}}/${{method}}/seed${{seed}}", "total_steps=500000",
                     "env.goal_area=standard"):
        assert override in cmd, override
    assert not any("learner" in o for o in cmd)
    assert not root.exists()
    with pytest.raises(SystemExit) as exit_info:
        se.main(["run", "--dry-run", "--envs", "PointUMaze,FetchPush"])
    assert exit_info.value.code == 2 and "mixes mazes and Fetch tasks" in capsys.readouterr().err


def test_a_fetch_grid_runs_and_tabulates_from_one_command_each(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher")
    root = tmp_path / "fig16"
    assert se.main(["run", "--envs", "FetchPush", "--methods", "ddpg_her,hgg", "--seeds", "0", "--root", str(root),
                    "--n-jobs", "2", *TINY_FETCH, "total_steps=100"]) == 0
    se.main(["table", str(root), "--out", str(tmp_path / "out"), "--no-plot"])
    with open(tmp_path / "out" / "per_seed.csv") as f:
        rows = {(r["env"], r["method"], r["seed"], r["env_steps"]) for r in csv.DictReader(f)}
    assert rows == {("FetchPush", "ddpg_her", "0", "100"), ("FetchPush", "hgg", "0", "100")}
    assert (root / "FetchPush" / "hgg" / "seed0" / "curriculum_goals.csv").is_file()
    for method in ("ddpg_her", "hgg"):  # every job ran the Fetch recipe with the grid's nested overrides
        config = json.loads((root / "FetchPush" / method / "seed0" / "summary.json").read_text())["config"]
        assert (config["method"], config["env"]["name"], config["agent"]["algorithm"]) == (method, "FetchPush", "ddpg")
        settings = (config["agent"]["hidden_dim"], config["curriculum"]["every_episodes"], config["num_threads"])
        assert settings == (16, 1, 1)


@pytest.mark.parametrize("override", ["seed=3", "output_dir=x", "env=PointNMaze", "env.name=PointNMaze",
                                      "curriculum.xi_q=0,10", "learner=hgg"])
def test_run_refuses_overrides_that_break_the_layout(capsys, override):
    with pytest.raises(SystemExit) as exit_info:
        se.main(["run", "--dry-run", override])
    assert exit_info.value.code == 2 and override in capsys.readouterr().err


@pytest.mark.parametrize("override, nested", [
    ("hidden_dim=256", "agent.hidden_dim=256"), ("batch_size=64", "agent.batch_size=64"),
    ("curriculum_batch_size=64", "curriculum.batch_size=64"), ("curriculum_iterations=50", "curriculum.iterations=50"),
    ("curriculum_every_episodes=5", "curriculum.every_episodes=5"), ("xi_q=0", "curriculum.xi_q=0"),
    ("aim_lambda=50", "curriculum.aim_lambda=50"), ("goal_area=standard", "env.goal_area=standard"),
    ("distance_threshold=0.1", "its env's own distance_threshold")])
def test_run_names_the_nested_setting_of_a_flat_override(capsys, override, nested):
    with pytest.raises(SystemExit) as exit_info:
        se.main(["run", "--dry-run", override])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and override in err and nested in err


@pytest.mark.parametrize("args, message", [
    (["curriculum.xi_q=-1"], "method=dicurl env=PointUMaze: curriculum.xi_q must be >= 0"),
    (["--methods", "hgg"], "method=hgg env=PointUMaze: method=hgg values trajectories with DDPG's critic"),
    (["--envs", "PointUMaze,PointNMaze", "--methods", "sac", "agent.hiden_dim=3"],
     "Could not override 'agent.hiden_dim'"),
    (["--envs", "PointUMaze,PointSpiral"], "Could not find 'env/PointSpiral'"),
    (["--envs", "FetchPush", "--methods", "hgg", "agent.polyak=2"], "agent.polyak must be in [0, 1]"),
])
def test_run_refuses_a_bad_job_config_before_printing_or_launching(tmp_path, capsys, args, message):
    root = tmp_path / "grid"
    with pytest.raises(SystemExit) as exit_info:
        se.main(["run", "--dry-run", "--root", str(root), *args])
    out, err = capsys.readouterr()
    assert exit_info.value.code == 2 and message in err
    assert out == "" and not root.exists()  # refused before the command is printed or run


@pytest.mark.parametrize("method, env", [("sac", "PointNMaze"), ("dicurl", "PointSpiralMaze"),
                                         ("hgg", "FetchPickAndPlace")])
def test_grid_jobs_compose_into_their_own_folders(method, env):
    """A job of the grid, composed as its training script composes it: its ``output_dir`` and
    Hydra's ``sweep.subdir`` resolve to the job's own folder, with the env group's settings."""
    from hydra import compose, initialize_config_module
    from omegaconf import OmegaConf

    from torchrl_dicurl.trainers import compose_config
    from torchrl_dicurl.trainers.config import register_schema

    script, config_name = se.grid_script([env])
    command = se.sweep_command([method], [env], [1], "/runs", python="python")
    assert command[1] == str(script)
    job = [o for o in command[3:] if not o.startswith("hydra/launcher")]
    cfg = compose_config(config_name, [o for o in job if not o.startswith("hydra")])
    assert (cfg.method, cfg.env.name, cfg.seed, cfg.output_dir) == (method, env, 1, f"/runs/{env}/{method}/seed1")
    assert cfg.curriculum.aim_lambda == (50.0 if env == "PointSpiralMaze" else 25.0)  # the env group's own
    assert cfg.agent.algorithm == ("ddpg" if env.startswith("Fetch") else "sac")
    register_schema()
    with initialize_config_module("torchrl_dicurl.configs", version_base=None):
        hydra_cfg = compose(config_name=config_name, overrides=job, return_hydra_config=True)
    assert OmegaConf.select(hydra_cfg, "hydra.sweep.subdir") == f"{env}/{method}/seed1"
    assert OmegaConf.select(hydra_cfg, "hydra.sweep.dir") == "/runs"


def test_slurm_launcher_config_composes():
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    from hydra import compose, initialize_config_module

    from torchrl_dicurl.trainers.config import register_schema

    register_schema()
    with initialize_config_module("torchrl_dicurl.configs", version_base=None):
        cfg = compose(config_name="train_dicurl", overrides=["hydra/launcher=dicurl_slurm"], return_hydra_config=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert launcher.cpus_per_task == int(se.SUBMITIT_DEFAULTS["num_threads"]) and launcher.max_num_timeout > 0


def test_breakdown_of_synthetic_timers():
    timers = {"collection": 2.0, "sac_update": 3.0, "hook/sample": 1.0, "hook/CurriculumHook": 4.0,
              "goal_proposal": 1.5, "hook/EvaluationHook": 0.5, "hook/log": 0.1}
    parts = tp.breakdown(timers, wall_s=12.0)
    assert list(parts) == [*tp.CATEGORIES, tp.OTHER]
    assert parts["SAC update"] == 4.0 and parts["diffusion update (Eq. 11)"] == 2.5
    assert parts["goal proposal + selection (Eq. 12)"] == 1.5 and parts["AIM update"] == 0.0
    assert parts[tp.OTHER] == pytest.approx(1.5)  # includes the uncategorised hook/log
    assert sum(parts.values()) == pytest.approx(12.0)
    assert tp.breakdown(timers, wall_s=5.0)[tp.OTHER] == 0.0  # timer overlap never goes negative

    runs = [tp.Measurement("a", 100, 12.0, timers), tp.Measurement("a", 100, 10.0, {"collection": 1.0})]
    totals, steps, wall = tp.total_breakdown(runs)
    assert (steps, wall, totals["env step (collection)"]) == (200, 22.0, 3.0)
    assert tp.overhead_ratio({"a": runs, "b": [tp.Measurement("b", 100, 5.5, {})]}, "a", "b") == pytest.approx(2.0)


def test_throughput_config_is_the_training_scripts():
    cfg = tp.make_config(["env=PointSpiralMaze", *TINY_MAZE, "method=sac", "agent.hidden_dim=48"], "/tmp/tp")
    assert (cfg.env.name, cfg.method, cfg.agent.hidden_dim) == ("PointSpiralMaze", "sac", 48)
    assert cfg.curriculum.iterations == 3  # the shared overrides reach the config too
    assert cfg.curriculum.aim_buffer_capacity == 20_000  # PointSpiralMaze's config group, as on the command line
    assert (cfg.output_dir, cfg.resume, cfg.progress_bar) == ("/tmp/tp", False, False)
    with pytest.raises(SystemExit):  # a bad variant is refused before any variant trains
        tp.main(["--steps", "10", "--repeats", "1", "--variant", "method=sac", "--variant",
                 "method=dicurl curriculum.xi_q=-1", *TINY_MAZE])


def test_throughput_of_a_tiny_run_has_every_part(tmp_path):
    overrides = [*TINY_MAZE, "num_threads=1"]
    results = tp.alternate(["method=dicurl"], overrides, steps=200, repeats=1)
    (measurement,) = results["method=dicurl"]
    assert measurement.env_steps >= 200 and measurement.wall_s > 0
    for timer in ("collection", "sac_update", "hook/sample", "hook/AIMHook", "hook/CurriculumHook",
                  "goal_proposal", "hook/EvaluationHook", "checkpoint"):
        assert measurement.timers.get(timer, 0.0) > 0.0, timer
    # the goal selection runs inside the curriculum refresh, after its Eq. 11 steps
    assert measurement.timers["goal_proposal"] < measurement.timers["hook/CurriculumHook"]
    parts = tp.breakdown(measurement.timers, measurement.wall_s)
    assert set(parts) == {*tp.CATEGORIES, tp.OTHER} and all(v >= 0.0 for v in parts.values())
    assert sum(parts.values()) == pytest.approx(measurement.wall_s, rel=1e-6)
    assert parts[tp.OTHER] < 0.2 * measurement.wall_s  # the timers cover the loop

    text = tp.report(results, command="python benchmarks/throughput.py", baseline="method=dicurl",
                     overrides=overrides, load=(0.0, 0.0))
    assert "Git commit:" in text and "CPU cores" in text and "| `method=dicurl` | 1 | 200 |" in text
    assert "- Shared settings: PointUMaze, SAC 2 x 32, batch 32" in text
    assert "curriculum 3 Eq. 11 steps at batch 64" in text
    assert all(part in text for part in tp.CATEGORIES)


def _with_config(run: Path, **settings) -> Path:
    """Sets ``settings`` in a fake run's config: by nested name (``curriculum__xi_q`` for
    ``curriculum.xi_q``) in a nested config, by flat name in a flat one."""
    summary = json.loads((run / "summary.json").read_text())
    config = summary["config"]
    config["output_dir"] = str(run)
    for key, value in settings.items():
        node, _, name = key.rpartition("__")
        (config.setdefault(node, {}) if node else config)[name] = value
    (run / "summary.json").write_text(json.dumps(summary))
    return run


def test_report_warns_when_a_group_pools_different_settings(tmp_path):
    root = tmp_path / "grid"
    for seed, lam in ((0, 10.0), (1, 50.0)):
        _with_config(write_fake_run(root / f"seed{seed}", "PointUMaze", "dicurl", seed, 10_000, None),
                     curriculum__aim_lambda=lam, agent__hidden_dim=256)
    report, *_ = se.write_report([root], tmp_path / "out", plot=False)
    warnings = [line for line in report.read_text().splitlines() if line.startswith("- Warning")]
    assert warnings == [
        "- Warning, pooled runs with different settings: "
        "PointUMaze / dicurl: curriculum.aim_lambda differs (10.0, 50.0)"]


def test_flat_and_nested_configs_are_compared_setting_by_setting(tmp_path):
    """A run of the committed kind (flat config) pooled with one of today's (nested config):
    only the setting that really differs is reported, under its nested name."""
    root = tmp_path / "grid"
    _with_config(write_fake_run(root / "old", "PointUMaze", "dicurl", 0, 10_000, None, flat=True),
                 hidden_dim=256, batch_size=256, curriculum_batch_size=700, curriculum_iterations=50, aim_lambda=25.0)
    _with_config(write_fake_run(root / "new", "PointUMaze", "dicurl", 1, 12_000, None),
                 agent__hidden_dim=256, agent__batch_size=256, curriculum__batch_size=700, curriculum__iterations=300,
                 curriculum__aim_lambda=25.0, curriculum__pool_order="uniform", agent__tau=0.01)
    report, *_ = se.write_report([root], tmp_path / "out", plot=False)
    warnings = [line for line in report.read_text().splitlines() if line.startswith("- Warning")]
    assert warnings == [  # settings the old run predates are one line, not a difference each
        "- Warning, pooled runs with different settings: "
        "PointUMaze / dicurl: curriculum.iterations differs (300, 50)",
        "- Warning, pooled runs with different settings: PointUMaze / dicurl: 2 settings only some runs record "
        "(the library added or dropped them between the runs): agent.tau, curriculum.pool_order"]


def test_report_says_what_the_runs_ran_on(tmp_path):
    root = tmp_path / "grid"
    for seed, cpu in ((0, "AMD EPYC"), (1, "Intel Xeon")):
        run = write_fake_run(root / f"seed{seed}", "PointUMaze", "dicurl", seed, 10_000, None)
        summary = json.loads((run / "summary.json").read_text())
        summary["segments"] = [{"commit": f"{seed}" * 40, "uncommitted_changes": bool(seed),
                                "machine": {"cpu": cpu, "logical_cpus": 2, "torch_threads": 1}}]
        (run / "summary.json").write_text(json.dumps(summary))
    write_fake_run(root / "seed2", "PointUMaze", "dicurl", 2, 10_000, None)  # from before segments
    report, *_ = se.write_report([root], tmp_path / "out", plot=False)
    (line,) = [line for line in report.read_text().splitlines() if line.startswith("- Ran on")]
    assert line == ("- Ran on: AMD EPYC, 2 CPUs, 1 torch thread (1 segment); Intel Xeon, 2 CPUs, 1 torch thread "
                    "(1 segment); commits 0000000, 1111111 with uncommitted changes; "
                    "1 run from before segments were recorded")


@pytest.mark.parametrize("flat", [False, True], ids=["nested", "flat"])
def test_ablations_are_rows_of_their_own(tmp_path, flat):
    root = tmp_path / "grid"
    prefix = "" if flat else "curriculum__"
    for name, (to_10, weights) in {"full": (20_000, {}), "no_q": (40_000, {"xi_q": 0.0}),
                                   "no_aim": (None, {"xi_r": 0}), "sac": (30_000, {"xi_q": 0.0})}.items():
        method = "sac" if name == "sac" else "dicurl"
        weights = {f"{prefix}{k}": v for k, v in {"xi_q": 10.0, "xi_r": 1.0, **weights}.items()}
        _with_config(write_fake_run(root / name, "PointUMaze", method, 0, 10_000, to_10, flat=flat), **weights)
    report, table2, *_ = se.write_report([root], tmp_path / "out", plot=False)
    text = report.read_text()
    assert "Warning" not in text  # nothing pooled: each ablation is its own method
    assert "| DiCuRL (`dicurl`) | 20,000 +- 0 |" in text
    assert "| DiCuRL, no Q in Eq. 11 (xi_q=0) (`dicurl_no_q`) | 40,000 +- 0 |" in text
    assert "| DiCuRL, no AIM in Eq. 11 (xi_r=0) (`dicurl_no_aim`) | not reached (0 of 1 seeds in 60,000 steps) |" in text
    assert "| SAC + HER + AIM (`sac`) | 30,000 +- 0 |" in text  # SAC has no Eq. 11 to ablate
    with open(tmp_path / "out" / "per_seed.csv") as f:
        assert {r["run"]: r["method"] for r in csv.DictReader(f)} == {
            "full": "dicurl", "no_q": "dicurl_no_q", "no_aim": "dicurl_no_aim", "sac": "sac"}


def test_success_by_window_pools_a_groups_runs_up_to_its_smallest_budget(tmp_path, capsys):
    """``table --windows``: per (env, method), the evaluations of each window pooled over the runs,
    windows cut at the group's smallest budget, then that whole span."""
    root = tmp_path / "grid"
    for seed in (0, 1):
        write_fake_run(root / f"ours{seed}", "FetchPush", "ddpg_her", seed, None, None)  # success 0.0, 0.1, ... at 10k, 20k, ...
    short = json.loads((root / "ours1" / "summary.json").read_text())
    (root / "ours1" / "summary.json").write_text(json.dumps({**short, "budget_steps": 40_000}))
    write_fake_run(root / "peer0", "FetchPush", "sb3_ddpg_her", 0, None, None)
    assert se.main(["table", str(root), "--out", str(tmp_path / "out"), "--no-plot", "--windows", "25000"]) == 0
    with open(tmp_path / "out" / "success_by_window.csv") as f:
        rows = {(r["method"], r["from_steps"], r["to_steps"]): r for r in csv.DictReader(f)}
    assert set(rows) == {("ddpg_her", "0", "25000"), ("ddpg_her", "25000", "40000"), ("ddpg_her", "0", "40000"),
                         ("sb3_ddpg_her", "0", "25000"), ("sb3_ddpg_her", "25000", "50000"),
                         ("sb3_ddpg_her", "50000", "60000"), ("sb3_ddpg_her", "0", "60000")}
    first, second, whole = (rows[("ddpg_her", lo, hi)] for lo, hi in (("0", "25000"), ("25000", "40000"), ("0", "40000")))
    assert (first["evaluations"], float(first["mean_success"]), float(first["best_success"])) == ("4", 0.05, 0.1)
    assert (second["evaluations"], float(second["mean_success"])) == ("4", 0.25)  # 30k and 40k of both seeds
    assert (whole["whole_span"], whole["runs"], whole["evaluations"], float(whole["mean_success"])) == ("True", "2", "8", 0.15)
    assert float(whole["mean_final_distance"]) == 1.0
    text = (tmp_path / "out" / "sample_efficiency.md").read_text()
    assert "| FetchPush | DDPG + HER (Fetch) | **0-40,000** | 2 | 8 | **0.150** | **0.3** | **1.000** |" in text
    assert "| FetchPush | DDPG + HER (Fetch) | 25,000-40,000 | 2 | 4 | 0.250 | 0.3 | 1.000 |" in text
    with pytest.raises(SystemExit):
        se.main(["table", str(root), "--out", str(tmp_path / "bad"), "--windows", "0"])
    assert "--windows must be a positive number of env steps, got 0" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()  # refused before anything is written


@pytest.mark.parametrize("flat", [False, True], ids=["nested", "flat"])
def test_standard_area_fetch_runs_are_a_task_of_their_own(tmp_path, flat):
    root = tmp_path / "grid"
    key = "goal_area" if flat else "env__goal_area"
    for name, (area, to_10) in {"hard": ("hard", None), "standard": ("standard", 20_000)}.items():
        _with_config(write_fake_run(root / name, "FetchPush", "ddpg_her", 0, 10_000, to_10, flat=flat), **{key: area})
    report, *_ = se.write_report([root], tmp_path / "out", plot=False)
    assert "Warning" not in report.read_text()  # not pooled: two tasks, one run each
    with open(tmp_path / "out" / "per_seed.csv") as f:
        assert {r["run"]: r["env"] for r in csv.DictReader(f)} == {
            "hard": "FetchPush", "standard": "FetchPush (standard area)"}


def test_progress_table_reads_each_maze_runs_training_goals(tmp_path):
    """The curriculum-progress table: one row per maze run with a ``curriculum_episodes.csv``, the
    last 10 % of its goals' median progress along the maze and the farthest goal it reached."""
    root = tmp_path / "grid"
    maze = write_fake_run(root / "u", "PointUMaze", "alp_gmm", 0, 20_000, None)
    # 10 episodes: the first nine at the corner (8, 0), reached, the last one at the goal, missed
    lines = ["env_steps,episode,goal_id,success,goal_0,goal_1"]
    lines += [f"{1000 * k},{k},-1,{int(k < 10)},{8.0 if k < 10 else 0.0},{0.0 if k < 10 else 8.0}" for k in range(1, 11)]
    (maze / "curriculum_episodes.csv").write_text("\n".join(lines) + "\n")
    write_fake_run(root / "n", "PointNMaze", "sac", 0, 20_000, None)  # no episodes table: no row
    fetch = write_fake_run(root / "f", "FetchPush", "dicurl", 0, None, None)
    (fetch / "curriculum_episodes.csv").write_text("env_steps,episode,goal_id,success,goal_0,goal_1,goal_2\n")
    report, *files = se.write_report([root], tmp_path / "out", plot=False)
    with open(tmp_path / "out" / "curriculum_progress.csv") as f:
        (row,) = list(csv.DictReader(f))
    corner = get_maze("PointUMaze").path_progress([8.0, 0.0])
    assert (row["run"], row["method"], row["episodes"], float(row["reached"])) == ("u", "alp_gmm", "10", 0.9)
    assert float(row["goal_progress_last_10pct"]) == 1.0  # the last tenth holds the one episode at the goal
    assert float(row["farthest_reached"]) == pytest.approx(corner, abs=1e-3)  # the goal itself was missed
    assert "| u | PointUMaze | alp_gmm | 0 | 10 | 0.90 | 1.00 |" in report.read_text()


COMMITTED_GRIDS = sorted(p.parent for p in (REPO / "benchmarks" / "results").glob("**/runs")
                         if (p.parent / "tables").is_dir())


@pytest.mark.parametrize("results", COMMITTED_GRIDS, ids=lambda p: p.relative_to(REPO / "benchmarks" / "results").as_posix())
def test_committed_tables_are_what_the_table_command_prints_from_the_committed_runs(results, tmp_path):
    """A results folder with ``runs/`` (their summaries and metrics) and ``tables/``: rerunning
    the table command on the runs gives the committed CSV tables, number for number."""
    names = ["table2_steps_to_1.0.csv", "table4_steps_to_0.3.csv", "honest_steps.csv", "per_seed.csv",
             "curriculum_progress.csv"]
    window = None
    if (results / "tables" / "success_by_window.csv").is_file():  # written with --windows: its widest window
        names.append("success_by_window.csv")
        with open(results / "tables" / "success_by_window.csv") as f:
            window = max(int(r["to_steps"]) - int(r["from_steps"]) for r in csv.DictReader(f) if r["whole_span"] == "False")
    se.write_report([results / "runs"], tmp_path, plot=False, window=window)
    for name in names:
        assert (tmp_path / name).read_text() == (results / "tables" / name).read_text(), name


@pytest.mark.parametrize("module", [se, tp, sys.modules["paper_numbers"]], ids=lambda m: m.__name__)
def test_docstring_examples_run(module):
    import doctest

    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0 and result.attempted > 0


def test_fetch_contact_reads_a_fetch_run_checkpoint(tmp_path, capsys):
    import fetch_contact as fc

    from torchrl_dicurl.trainers import Run, compose_config, train
    from torchrl_dicurl.viz.runs import load_run

    cfg = compose_config("train_fetch", ["method=hgg", "env=FetchPickAndPlace", *TINY_FETCH,
                                         "checkpoint_every_steps=100", "progress_bar=false",
                                         f"output_dir={tmp_path / 'run'}", "total_steps=300"])
    train(cfg)
    with load_run(cfg.output_dir) as run:
        assert isinstance(run, Run) and run.trainer.collected_frames == 300
        assert (run.cfg.method, run.cfg.env.name) == ("hgg", "FetchPickAndPlace")
        assert type(run.proposer).__name__ == "HGGGoalProposer"
        obs = run.eval_env.reset()
        # the slice read as "object relative to gripper" is that: object position - gripper position
        torch.testing.assert_close(obs["observation"][..., fc.OBJECT_REL_POS],
                                   obs["achieved_goal"] - obs["observation"][..., :3])
        stats = fc.contact_stats(run, episodes=3)
        table_z = gym_envs(run.eval_env)[0].height_offset
        starts, episode_stats = [], fc.episode_stats
        with pytest.MonkeyPatch.context() as patch:  # what each grasped test episode started from
            patch.setattr(fc, "episode_stats", lambda rollout, *args: starts.append(rollout["achieved_goal"][0, 2])
                          or episode_stats(rollout, *args))
            grasped = fc.contact_stats(run, episodes=3, grasp_start=1.0)
        assert len(starts) == 3 and all(z > table_z + 0.05 for z in starts)  # every one in the gripper
        assert all(env.grasp_start == 0.0 for env in gym_envs(run.eval_env))  # and the eval envs as they were
        assert 0.0 <= grasped["held"] <= 1.0 and stats["held"] <= stats["lifted"] + 1e-9  # from the table: lift first
    assert 0.0 <= stats["lifted"] <= stats["moved"] <= 1.0 and 0.0 <= stats["success_rate"] <= 1.0
    assert 0.0 <= stats["closest"] <= 0.25  # the hard area's object starts at most ~0.21 m from the gripper
    assert stats["final_distance"] > 0.05 or stats["success_rate"] > 0
    text = fc.report([cfg.output_dir], episodes=2)
    assert text.splitlines()[2].startswith(f"| {Path(cfg.output_dir).as_posix()} | 300 |")
    with pytest.raises(SystemExit):
        fc.main([cfg.output_dir, "--grasp-start", "1.5"])
    summary = json.loads((Path(cfg.output_dir) / "summary.json").read_text())
    (tmp_path / "push").mkdir()
    (tmp_path / "push" / "summary.json").write_text(json.dumps({**summary, "env": "FetchPush"}))
    (tmp_path / "push" / "metrics.csv").write_text((Path(cfg.output_dir) / "metrics.csv").read_text())
    with pytest.raises(SystemExit):  # refused by name, before any checkpoint is read
        fc.main([str(tmp_path / "push"), "--grasp-start", "1.0"])
    assert "--grasp-start needs FetchPickAndPlace runs" in capsys.readouterr().err


def test_fetch_contact_tells_a_touched_and_a_lifted_object_from_an_untouched_one():
    import fetch_contact as fc

    from torchrl_dicurl.envs import make_env

    env = make_env("FetchPickAndPlace", seed=0)
    still = env.rollout(5, lambda td: td.set("action", torch.zeros(env.action_spec.shape)))
    start = still["achieved_goal"][0]
    still["next", "achieved_goal"] = start.expand(5, 3).clone()  # the object never left its start
    pushed, lifted = still.clone(), still.clone()
    pushed["next", "achieved_goal"][-1] += torch.tensor([0.03, 0.0, 0.0])
    lifted["next", "achieved_goal"][-1] += torch.tensor([0.0, 0.0, 0.03])
    lifted["desired_goal"][-1] = lifted["next", "achieved_goal"][-1] + torch.tensor([0.04, 0.0, 0.0])
    carried = lifted.clone()
    carried["next", "achieved_goal"][-1, 2] = start[2] + 0.1  # in the air at the end
    table_z = float(start[2])
    stats = [fc.episode_stats(rollout, distance_threshold=0.05, table_z=table_z) for rollout in (still, pushed, lifted)]
    assert [(s["moved"], s["lifted"], s["held"]) for s in stats] == [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (1.0, 1.0, 0.0)]
    assert fc.episode_stats(carried, 0.05, table_z)["held"] == 1.0
    assert math.isnan(fc.episode_stats(carried, 0.05)["held"])  # no table height, no verdict
    from types import SimpleNamespace
    push = SimpleNamespace(eval_env=make_env("FetchPush", seed=0),
                           cfg=SimpleNamespace(env=SimpleNamespace(name="FetchPush")))
    with pytest.raises(ValueError, match="grasp_start=1.0 needs FetchPickAndPlace"):
        fc.contact_stats(push, episodes=1, grasp_start=1.0)
    assert stats[2]["success"] == 1.0 and stats[2]["final_distance"] == pytest.approx(0.04, abs=1e-6)
    assert stats[0]["success"] == 0.0  # the hard area's goal is far from the object's start
    gripper_to_object = (still["next", "achieved_goal"] - still["next", "observation"][:, :3]).norm(dim=-1).min()
    assert stats[0]["closest"] == pytest.approx(gripper_to_object.item(), abs=1e-5)


def test_curriculum_lift_counts_goals_above_the_table_per_window_of_a_running_run(tmp_path):
    import curriculum_lift as cl

    table, radius = cl.table_and_radius("FetchPickAndPlace")
    assert table == pytest.approx(0.4247, abs=1e-3) and radius == 0.05  # the object's resting height
    run = tmp_path / "FetchPickAndPlace" / "dicurl" / "seed0"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"config": {"env": {"name": "FetchPickAndPlace"}, "method": "dicurl",
                                                         "seed": 0}}))  # still going: no summary.json
    (run / "metrics.csv").write_text("env_steps,success_rate\n2500,0.0\n")
    heights = {2500: [0.0, 0.04, 0.06, 0.30], 5000: [0.0, 0.0], 30000: [0.051]}  # metres above the table
    with (run / "curriculum_goals.csv").open("w", newline="") as f:
        csv.writer(f).writerows([["env_steps", "update", "goal_0", "goal_1", "goal_2"],
                                 *([steps, 1, 1.3, 1.0, table + h] for steps, hs in heights.items() for h in hs)])
    # (env steps, goal height, success, the object's height at the episode's start and at its end)
    episodes = [(50, 0.1, 1, 0.11, 0.1), (100, 0.0, 1, 0.0, 0.0), (150, 0.0, 0, 0.0, 0.06), (26000, 0.2, 0, 0.0, 0.0)]
    achieved = [f"{when}_achieved_{j}" for when in ("initial", "final") for j in range(3)]
    with (run / "curriculum_episodes.csv").open("w", newline="") as f:
        header = ["env_steps", "episode", "goal_id", "success", "goal_0", "goal_1", "goal_2", *achieved]
        csv.writer(f).writerows([header,
                                 *([steps, i, 0, ok, 1.3, 1.0, table + h, 1.3, 0.7, table + z0, 1.3, 0.7, table + z1]
                                   for i, (steps, h, ok, z0, z1) in enumerate(episodes))])

    first, second = cl.lift_by_window(run, table, radius, window=25_000)
    assert (first["start"], first["goals"], first["share_high"], first["episodes"]) == (0, 6, 2 / 6, 3)
    assert first["highest_cm"] == pytest.approx(30.0, abs=1e-4)
    assert (first["share_episodes_high"], first["success_high"], first["success_low"]) == (1 / 3, 1.0, 0.5)
    assert (first["share_started_high"], first["share_ended_high"]) == (1 / 3, 2 / 3)  # started held; lifted
    assert (second["start"], second["goals"], second["share_high"], second["success_high"]) == (25_000, 1, 1.0, 0.0)
    text = cl.main([str(run), "--window", "25000"])
    assert text.splitlines()[2] == "| seed0 | 0-25k | 6 | 0.33 | 30.0 | 3 | 0.33 | 1.00 | 0.50 | 0.33 | 0.67 |"
    # a run without a curriculum has the episodes' table only; an older table has no achieved goals
    (run / "curriculum_goals.csv").unlink()
    with (run / "curriculum_episodes.csv").open("w", newline="") as f:
        csv.writer(f).writerows([["env_steps", "episode", "goal_id", "success", "goal_0", "goal_1", "goal_2"],
                                 [50, 1, -1, 0, 1.3, 1.0, table + 0.2]])
    (only,) = cl.lift_by_window(run, table, radius, window=25_000)
    assert only["goals"] == 0 and only["episodes"] == 1 and only["share_episodes_high"] == 1.0
    assert math.isnan(only["share_started_high"]) and math.isnan(only["share_ended_high"])
    row = cl.markdown({"r": [only]}, 25_000, radius).splitlines()[2]
    assert row == "| r | 0-25k | 0 | - | - | 1 | 1.00 | 0.00 | - | - | - |"  # nothing to count: '-'
    (run / "curriculum_episodes.csv").unlink()
    with pytest.raises(SystemExit):
        cl.main([str(run)])
    with pytest.raises(SystemExit):
        cl.main([str(run), "--window", "0"])


def test_goal_height_probe_reads_the_newest_checkpoint_without_touching_the_run(tmp_path):
    """Eq. 11's steering terms by goal height, on the stored transitions whose task goal is lifted."""
    import goal_height_probe as ghp

    from tests.conftest import TINY_FETCH
    from torchrl_dicurl.trainers import compose_config, train
    from torchrl_dicurl.viz.runs import load_run

    run_dir = tmp_path / "FetchPickAndPlace" / "dicurl" / "seed0"
    train(compose_config("train_fetch", [*TINY_FETCH, "env=FetchPickAndPlace", "method=dicurl", "total_steps=200",
                                         f"output_dir={run_dir}"]))
    before = sorted(p.name for p in run_dir.rglob("*"))
    text = ghp.main([str(run_dir), "--heights", "0,0.2,0.45"])
    assert sorted(p.name for p in run_dir.rglob("*")) == before  # the run itself is not touched
    rows = [line for line in text.splitlines() if line.startswith("| ") and line[2].isdigit()]
    assert [row.split("|")[1].strip() for row in rows] == ["0", "20", "45"]

    with load_run(run_dir) as run:
        stored = run.replay_buffer.storage[:len(run.replay_buffer)]
        task_z, achieved_z = stored["task_goal"][:, 2], stored["achieved_goal"][:, 2]
        below_all = ghp.probe(run, [0.0], table_z=float(achieved_z.min()) - 1.0, above=0.05)
        assert below_all["stored_share_high"] == 1.0 and below_all["rows"] == len(stored) == 200
        assert below_all["diffusion_share_high_held"] == 1.0  # every state held, every goal above a bar below all
        assert math.isnan(ghp._share_generated_high(run, stored["observation"][:0], 0.0))
        bar = float(task_z.median())  # about half the task goals above it
        sampled, sample = [], run.diffusion.sample
        run.diffusion.sample = lambda states, **kwargs: sampled.append(states) or sample(states, **kwargs)
        half = ghp.probe(run, [0.0, 0.1], table_z=bar - 0.05, above=0.05)
        assert half["rows"] == int((task_z > bar).sum())
        held = stored["observation"][achieved_z > bar]  # the diffusion's goals are asked for the held states too
        assert [len(s) for s in sampled] == [half["rows"], len(held)] and half["rows"] != len(held)
        torch.testing.assert_close(sampled[1], held)
        assert half["stored_share_high"] == float((achieved_z > bar).float().mean())
        assert [r["height"] for r in half["by_height"]] == [0.0, 0.1]
        with pytest.raises(ValueError, match="no stored transition has a lifted task goal"):
            ghp.probe(run, [0.0], table_z=float(task_z.max()) + 1.0, above=0.05)

    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer

    ring = ReplayBuffer(storage=LazyTensorStorage(5))
    ring.extend(TensorDict({"x": torch.arange(8)}, [8]))  # wrapped round: slots hold 5, 6, 7, 3, 4
    assert ghp.newest(ring, 3)["x"].tolist() == [5, 6, 7] and ghp.newest(ring, 9)["x"].tolist() == [3, 4, 5, 6, 7]


def test_gpu_check_trains_and_finds_a_tensor_off_the_device(tmp_path):
    """The device check passes a run whose parts are all on the device and names one that is not."""
    import gpu_check

    from tests.conftest import TINY_MAZE
    from torchrl_dicurl.trainers import build_run, compose_config

    out = tmp_path / "check.json"
    assert gpu_check.main(["--device", "cpu", "--steps", "300", "--no-baseline", "--output", str(out), *TINY_MAZE]) == 0
    result = json.loads(out.read_text())
    assert result["misplaced_before"] == result["misplaced_after"] == [] and result["env_steps_per_s"] > 0
    run = build_run(compose_config("train_dicurl", [*TINY_MAZE, f"output_dir={tmp_path / 'run'}"]))
    run.diffusion.register_buffer("stray", torch.zeros(1, device="meta"))
    assert gpu_check.misplaced(run, torch.device("cpu")) == ["proposer.diffusion.stray on meta"]


def test_whole_runs_ratio_reads_the_last_evaluation(tmp_path):
    import whole_runs

    for name, clock in (("slow", "30.0"), ("fast", "20.0")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metrics.csv").write_text(
            "env_steps,success_rate,mean_final_distance,wall_clock_s\n1000,0.0,5.0,1.0\n2000,1.0,0.1," + clock + "\n")
    result = whole_runs.main(["--pair", "r", str(tmp_path / "slow"), str(tmp_path / "fast")])
    assert result["r"]["ratio"] == 1.5
    assert result["r"]["runs"][str(tmp_path / "slow")] == {"ms_per_env_step": 15.0, "env_steps": 2000}


def test_sac_update_times_both_updates(tmp_path):
    """The update benchmark runs both updates on one batch and reports their ratio."""
    import sac_update

    out = tmp_path / "update.json"
    result = sac_update.main(["--steps", "2", "--repeats", "1", "--output", str(out),
                              "agent.hidden_dim=16", "agent.batch_size=16"])
    assert json.loads(out.read_text()) == result
    assert result["library_ms_per_update"] > 0 and result["pure_torch_ms_per_update"] > 0
    assert result["update_ratio_vs_pure_torch"] == pytest.approx(
        result["library_ms_per_update"] / result["pure_torch_ms_per_update"], rel=1e-2)


def test_evaluation_cost_times_both_evaluations_of_the_same_episodes(tmp_path):
    """The evaluation benchmark times the batched and the one-by-one evaluation and reports their ratio."""
    import evaluation_cost

    out = tmp_path / "evaluation.json"
    result = evaluation_cost.main(["--repeats", "1", "--output", str(out), "eval_episodes=2", "agent.hidden_dim=16"])
    assert json.loads(out.read_text()) == result
    assert (result["episodes"], result["max_steps"]) == (2, 100)
    seconds = result["seconds_per_evaluation"]
    assert result["one_by_one_over_batched"] == pytest.approx(seconds["one_by_one"] / seconds["batched"], rel=1e-2)


def test_the_tables_read_the_keys_that_summaries_are_written_with():
    from torchrl_dicurl.trainers import success_summary

    written = success_summary([{"env_steps": 1000, "success_rate": 1.0}], run_complete=True)
    assert set(se.HONEST_KEYS.values()) <= set(written)
    assert {k for k in se.PER_SEED_FIELDS if "success" in k} <= set(written)


def test_the_two_protocols_differ_only_in_the_runs_that_never_reach():
    """The paper's protocol drops a run that never reaches; the honest one counts it at its budget."""
    def summary(first_hit, sustained):
        return {"env": "PointUMaze", "method": "acl", "seed": 0, "env_steps": 8000, "budget_steps": 9000,
                "steps_to_success_1.0": first_hit, "steps_to_success_0.3": first_hit,
                "steps_to_sustained_success_0.9": sustained, "final_success_rate": 1.0 if first_hit else 0.0,
                "mean_success_last_10pct": 0.5, "config": {"total_steps": 9000}}

    groups = {("PointUMaze", "acl"): [summary(1000, 3000), summary(None, None)]}
    paper = next(r for r in se.paper_table_rows(groups, 1.0) if r["method"] == "acl" and r["env"] == "PointUMaze")
    assert (paper["mean"], paper["seeds_reached"], paper["seeds"]) == (1000, 1, 2)
    (honest,) = se.honest_rows(groups)
    assert (honest["1.0_mean"], honest["1.0_std"], honest["1.0_reached"]) == (5000, 4000, 1)
    assert (honest["sustained_0.9_mean"], honest["runs"], honest["final_success_mean"]) == (6000, 2, 0.5)
    assert "5,000 +- 4,000 (1 of 2)" in se.honest_markdown([honest])


def test_teacher_cost_times_every_kind_of_call(tmp_path, monkeypatch):
    import teacher_cost as tc

    out = tmp_path / "cost.json"
    monkeypatch.setattr(sys, "argv", ["teacher_cost.py", "--episodes", "60", "--teachers", "currot,plr", "--output", str(out)])
    tc.main()
    results = json.loads(out.read_text())["results"]
    assert set(results) == {"currot", "plr"}
    assert results["currot"]["refresh_s_per_10k_steps"] > 0  # 60 episodes: one refresh every 50
    assert "refresh_s_per_10k_steps" not in results["plr"] and results["plr"]["update_s_per_10k_steps"] > 0


def test_paper_figures_draw_the_committed_runs_and_name_the_missing(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt
    import paper_figures as pf

    results = tmp_path / "results"
    for seed, (folder, rates) in enumerate([("grid", [0, 1, 1]), ("grid", [0, 0, 1]), ("later", [0, 1, 1])]):
        run = results / folder / "dicurl" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "metrics.csv").write_text("env_steps,success_rate\n" + "".join(f"{1000 * i},{r}\n" for i, r in enumerate(rates, 1)))
        (run / "summary.json").write_text(json.dumps({"env": "PointUMaze", "method": "dicurl", "seed": seed}))
    (results / "grid" / "dicurl" / "seed0" / "curriculum_goals.csv").write_text(
        "env_steps,update,goal_0,goal_1\n1000,1,0.0,1.0\n2000,2,5.0,5.0\n3000,3,8.0,8.0\n")
    figure = pf.PaperFigure("fig_test", "a test figure", [
        pf.CurvePanel("U", {"DiCuRL": ("grid/dicurl", "later/dicurl"), "plain SAC": "grid/plain_sac"}),
        pf.CurvePanel("Spiral", {"DiCuRL": "spiral/dicurl"}),
        pf.GoalsPanel("DiCuRL goals", "PointUMaze", "grid/dicurl/seed0"),
    ])
    fig = pf.draw_figure(figure, results)
    curves, spiral, goals = fig.axes[:3]
    assert [t.get_text() for t in curves.get_legend().get_texts()] == ["DiCuRL (3 seeds, 0 held >= 0.9)"]
    assert any(t.get_text() == "not run: plain SAC" for t in curves.texts)
    assert not spiral.axison and any("no committed runs:\nDiCuRL" == t.get_text() for t in spiral.texts)
    assert len(goals.collections[0].get_offsets()) == 3
    plt.close(fig)
    monkeypatch.setattr(pf, "FIGURES", [figure])
    assert [p.name for p in pf.main(["--out", str(tmp_path / "out"), "--results", str(results)])] == ["fig_test.png"]
    assert (tmp_path / "out" / "fig_test.png").stat().st_size > 0
