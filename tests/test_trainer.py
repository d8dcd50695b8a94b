"""The DiCuRL loop on TorchRL's Trainer: smoke runs, checkpoint/resume, evaluation goals."""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import TINY_MAZE

from torchrl_dicurl.envs import gym_unwrapped
from torchrl_dicurl.modules import NormalizedInputs
from torchrl_dicurl.trainers import TrainConfig, build_run, compose_config, steps_to_success, train
from torchrl_dicurl.trainers.runner import resume_if_possible
from torchrl_dicurl.transforms import ResidualGoalTransform

def _scalar_log(output_dir: str, name: str) -> list[float]:
    path = Path(output_dir, "logs", "scalars", f"{name}.csv")  # TorchRL's CSVLogger layout
    with path.open() as f:
        return [float(row[-1]) for row in csv.reader(f)]


@pytest.mark.parametrize("env", ["PointUMaze", "PointNMaze", "PointSpiralMaze"])
def test_smoke_run_writes_outputs_with_finite_losses(tiny_config, env):
    cfg = tiny_config(f"env={env}")
    summary = train(cfg)
    out = Path(cfg.output_dir)
    assert summary["env_steps"] >= 300
    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["env_steps"]) for r in rows] == [100, 200, 300]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    assert all(0.0 <= float(r["mean_final_progress"]) <= 1.2 for r in rows)  # how far along the maze
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["config"]["output_dir"] == "."  # no path of this machine in what a run keeps
    assert json.loads((out / "run.json").read_text())["config"]["output_dir"] == "."
    assert on_disk["env"] == on_disk["config"]["env"]["name"] == env and on_disk["final_success_rate"] == float(rows[-1]["success_rate"])
    for name in ("loss_qvalue", "loss_actor", "aim/loss_aim", "curriculum/loss_diffusion"):
        values = _scalar_log(cfg.output_dir, name)
        assert values and all(math.isfinite(v) for v in values), name


@pytest.mark.parametrize(
    "overrides",
    ["method=dicurl_st", "method=sac", "method=sac_random_start", "curriculum.xi_q=0", "curriculum.xi_r=0"],
    ids=["dicurl_st", "sac", "sac_random_start", "no_q", "no_aim"],
)
def test_variants_run(tiny_config, overrides):
    cfg = tiny_config("total_steps=200", overrides)
    summary = train(cfg)
    assert summary["env_steps"] >= 200 and summary["method"] == cfg.method
    has_curriculum = (Path(cfg.output_dir) / "curriculum_goals.csv").exists()
    assert has_curriculum == cfg.uses_curriculum  # SAC baselines train on the desired goal
    if cfg.method == "dicurl":  # an ablated term of Eq. 11 contributes nothing, the other does
        for term, weight in (("loss_q", cfg.curriculum.xi_q), ("loss_aim", cfg.curriculum.xi_r)):
            values = _scalar_log(cfg.output_dir, f"curriculum/{term}")
            assert all(v == 0.0 for v in values) == (weight == 0.0), term


def test_finished_run_is_not_trained_further_when_run_again(tiny_config):
    cfg = tiny_config("total_steps=200")
    first = train(cfg)
    again = train(cfg)
    assert again["env_steps"] == first["env_steps"]
    assert again["steps_to_success_1.0"] == first["steps_to_success_1.0"]
    with (Path(cfg.output_dir) / "metrics.csv").open() as f:
        assert [int(r["env_steps"]) for r in csv.DictReader(f)] == [100, 200]


def test_checkpoint_reloads_identical_state_and_training_continues(tiny_config):
    first = build_run(tiny_config("total_steps=200", "curriculum.aim_buffer_capacity=150"))
    first.trainer.train()
    saved_aim_rb = first.trainer._modules["aim"].replay_buffer.storage[:150].clone()
    saved_actor = {k: v.clone() for k, v in first.trainer.loss_module.actor_network_params.flatten_keys().items()}
    saved_diffusion = {k: v.clone() for k, v in first.diffusion.state_dict().items()}
    saved_pool = first.proposer.pool.clone()
    saved_rb = len(first.trainer._modules["replay_buffer"].replay_buffer)

    second = build_run(tiny_config("total_steps=400", "curriculum.aim_buffer_capacity=150"))
    assert resume_if_possible(second)
    assert (second.trainer._modules["aim"].replay_buffer.storage[:150] == saved_aim_rb).all()
    assert second.trainer.collected_frames == first.trainer.collected_frames
    for k, v in second.trainer.loss_module.actor_network_params.flatten_keys().items():
        torch.testing.assert_close(v, saved_actor[k], rtol=0, atol=0)
    for k, v in second.diffusion.state_dict().items():
        torch.testing.assert_close(v, saved_diffusion[k], rtol=0, atol=0)
    torch.testing.assert_close(second.proposer.pool, saved_pool)
    assert len(second.trainer._modules["replay_buffer"].replay_buffer) == saved_rb
    assert len(second.evaluation.history) == len(first.evaluation.history)

    second.trainer.train()
    assert second.trainer.collected_frames >= 400
    assert [row["env_steps"] for row in second.evaluation.history] == [100, 200, 300, 400]
    with (Path(second.cfg.output_dir) / "metrics.csv").open() as f:
        assert [int(r["env_steps"]) for r in csv.DictReader(f)] == [100, 200, 300, 400]
    changed = any(
        not torch.equal(v, saved_actor[k])
        for k, v in second.trainer.loss_module.actor_network_params.flatten_keys().items()
    )
    assert changed, "training after the resume did not update the actor"


def test_evaluation_uses_true_desired_goal_while_training_uses_curriculum(tiny_config):
    run = build_run(tiny_config("total_steps=300"))
    run.trainer.train()
    task_goal = torch.tensor([0.0, 8.0])
    eval_rollout = run.eval_env.rollout(20, run.trainer.loss_module.actor_network)
    assert torch.equal(eval_rollout["desired_goal"], task_goal.expand_as(eval_rollout["desired_goal"]))
    train_td = run.train_env.reset()
    assert torch.equal(train_td["task_goal"], task_goal)
    assert not torch.equal(train_td["desired_goal"], task_goal)


def _first_curriculum(tiny_config, *overrides):
    # one real-size diffusion update on random-exploration data around the start
    cfg = tiny_config(
        "total_steps=1000", "agent.init_random_steps=1000", "curriculum.every_episodes=10",
        "curriculum.iterations=200", "curriculum.batch_size=256", "curriculum.denoiser_hidden_dim=128",
        "curriculum.pool_trajectories=10", "curriculum.n_desired_goals=10", "eval_every_steps=1000", *overrides,
    )
    run = build_run(cfg)
    run.trainer.train()
    return run, run.train_env.base_env._env.unwrapped


def test_early_curriculum_goals_differ_from_desired_goal_inside_the_maze(tiny_config):
    run, maze = _first_curriculum(tiny_config)
    pool = run.proposer.pool.numpy()
    assert len(pool) == 10
    assert np.linalg.norm(pool - maze.goal, axis=-1).min() > 0.5  # not the desired goal yet
    assert (pool >= maze.goal_low).all() and (pool <= maze.goal_high).all()
    rows = list(csv.DictReader((Path(run.cfg.output_dir) / "curriculum_goals.csv").open()))
    assert len(rows) == 10 and {r["update"] for r in rows} == {"1"}
    proposed = run.train_env.reset()["desired_goal"]
    assert not torch.equal(proposed, torch.as_tensor(maze.goal, dtype=torch.float32))


def test_diffusion_term_alone_proposes_feasible_goals_near_visited_states(tiny_config):
    # L_d alone fits p(g | s) on visited (state, achieved goal) pairs: goals in free space
    # (a goal may lie closer to a wall than the agent's radius, as the env accepts)
    run, maze = _first_curriculum(tiny_config, "curriculum.xi_q=0", "curriculum.xi_r=0")
    pool = run.proposer.pool.numpy()
    assert (~maze.maze.in_wall(pool)).mean() >= 0.9
    assert np.linalg.norm(pool - maze.goal, axis=-1).min() > 2.0


def test_steps_to_success_and_bad_config():
    history = [{"env_steps": 1000, "success_rate": 0.1}, {"env_steps": 2000, "success_rate": 1.0}]
    assert steps_to_success(history, 0.3) == 2000 and steps_to_success(history, 1.0) == 2000
    assert steps_to_success(history[:1], 0.3) is None
    with pytest.raises(ValueError, match="method"):
        TrainConfig(method="ppo")
    with pytest.raises(ValueError, match="total_steps"):
        TrainConfig(total_steps=0)


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
@pytest.mark.parametrize("bad", ["agent.batch_size=0", "agent.frames_per_batch=-1", "eval_every_steps=0",
                                 "eval_episodes=0", "logger=mlflow", "agent.gamma=2", "curriculum.aim_lambda=-1",
                                 "stop_at_success=2"], ids=lambda bad: bad.split("=")[0])
def test_both_recipes_refuse_a_bad_setting_by_name(script, bad):
    with pytest.raises(ValueError, match=bad.split("=")[0].replace(".", r"\.")):
        compose_config(script, [bad])


def test_every_bad_setting_is_named_at_once():
    with pytest.raises(ValueError) as error:
        compose_config("train_dicurl", ["agent.hidden_dim=0", "curriculum.xi_q=-1"])
    assert "agent.hidden_dim must be positive" in str(error.value)
    assert "curriculum.xi_q must be >= 0" in str(error.value)


def test_the_spiral_maze_takes_its_aim_settings_from_its_config_group():
    spiral, u = compose_config("train_dicurl", ["env=PointSpiralMaze"]), compose_config("train_dicurl")
    assert (spiral.curriculum.aim_lambda, spiral.curriculum.aim_buffer_capacity) == (50.0, 20_000)
    assert (u.curriculum.aim_lambda, u.curriculum.aim_buffer_capacity) == (25.0, 10_000)
    # a setting given on the command line still wins over the group's
    assert compose_config("train_dicurl", ["env=PointSpiralMaze", "curriculum.aim_lambda=30"]).curriculum.aim_lambda == 30


def test_config_survives_its_summary_round_trip(tiny_config):
    cfg = tiny_config("curriculum.xi_q=0", "env=PointNMaze")
    again = TrainConfig(**json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.env.name == "PointNMaze" and again.curriculum.xi_q == 0


def test_aim_buffer_takes_its_her_strategy_and_the_agent_keeps_future(tiny_config):
    run = build_run(tiny_config("curriculum.aim_her_strategy=episode"))
    assert run.trainer._modules["aim"].replay_buffer.strategy.value == "episode"
    assert run.trainer._modules["replay_buffer"].replay_buffer.strategy.value == "future"  # SAC's keeps HER's
    with pytest.raises(ValueError, match="aim_her_strategy"):
        tiny_config("curriculum.aim_her_strategy=past")


def test_aim_hook_updates_the_reward_statistics_used_by_the_replay_buffer(tiny_config):
    run = build_run(tiny_config("total_steps=200", "method=sac"))
    assert run.aim_loss.training  # appending the reward transform to the buffer must not freeze it
    run.trainer.train()
    assert run.aim_loss.reward_mean.item() != 0.0 and run.aim_loss.reward_std.item() != 1.0
    rb = run.trainer._modules["replay_buffer"].replay_buffer
    batch = rb.sample(16)
    expected = run.aim_loss.reward(batch["next", "achieved_goal"], batch["desired_goal"])
    torch.testing.assert_close(batch["next", "reward"], expected)


def test_multirun_jobs_without_an_output_dir_get_their_own(tmp_path):
    """``train_dicurl.py -m seed=0,1``: two runs in two job folders, neither resuming the other."""
    import subprocess
    import sys

    overrides = [*TINY_MAZE, "num_threads=1"]
    script = Path(__file__).parents[1] / "examples" / "train_dicurl.py"
    subprocess.run([sys.executable, str(script), "-m", "seed=0,1", "total_steps=150", *overrides,
                    f"hydra.sweep.dir={tmp_path / 'sweep'}", "hydra.sweep.subdir=job${hydra.job.num}"],
                   check=True, capture_output=True, timeout=300, cwd=tmp_path)
    summaries = [json.loads((tmp_path / "sweep" / f"job{n}" / "summary.json").read_text()) for n in (0, 1)]
    assert [(s["seed"], s["env_steps"]) for s in summaries] == [(0, 150), (1, 150)]
    assert not (tmp_path / "outputs").exists()  # nothing went to the shared default folder


def test_killed_training_script_resumes_from_the_interrupt(tmp_path, tiny_config):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    overrides = [o for o in TINY_MAZE if not o.startswith("checkpoint_every_steps")] + [
        f"output_dir={out}", "checkpoint_every_steps=100000", "num_threads=1",
    ]
    script = Path(__file__).parents[1] / "examples" / "train_dicurl.py"
    proc = subprocess.Popen([sys.executable, str(script), "total_steps=5000", *overrides],
                            stdout=open(tmp_path / "log.txt", "w"), stderr=subprocess.STDOUT)
    metrics = out / "metrics.csv"
    deadline = time.time() + 120
    while time.time() < deadline and (not metrics.exists() or len(metrics.read_text().splitlines()) < 3):
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=120) == 130
    assert not (out / "summary.json").exists()  # an interrupted run is not a finished one
    (checkpoint,) = (out / "checkpoints").iterdir()  # written by the interrupt, not on schedule
    interrupted_at = int(checkpoint.name.split("-")[-1])
    assert interrupted_at >= 200
    (segment,) = json.loads((out / "provenance.json").read_text())["segments"]  # the interrupted one, ended
    assert (segment["from_env_steps"], segment["to_env_steps"]) == (0, interrupted_at)

    cfg = tiny_config(f"output_dir={out}", f"total_steps={interrupted_at + 200}")
    resumed = build_run(cfg)
    assert resume_if_possible(resumed) and resumed.trainer.collected_frames == interrupted_at
    assert len(resumed.trainer._modules["replay_buffer"].replay_buffer) == interrupted_at
    resumed.trainer.train()
    with metrics.open() as f:
        steps = [int(r["env_steps"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] >= interrupted_at + 100


def test_stop_at_success_ends_the_run_at_the_first_such_evaluation(tiny_config):
    # every success rate is >= 0, so the first evaluation (at 100 steps) stops the run
    cfg = tiny_config("total_steps=1000", "stop_at_success=0.0")
    summary = train(cfg)
    assert summary["env_steps"] < 200
    with (Path(cfg.output_dir) / "metrics.csv").open() as f:
        assert [int(r["env_steps"]) for r in csv.DictReader(f)] == [100]
    # the run counts as finished: training it again adds nothing
    assert train(cfg)["env_steps"] == summary["env_steps"]


def test_sac_and_aim_see_the_maze_box_scaled_to_unit_range(tmp_path, tiny_config):
    run = build_run(tiny_config())
    maze = run.train_env.base_env._env.unwrapped
    scaler = run.trainer.loss_module.qvalue_network.module
    corners = torch.as_tensor(np.stack([maze.goal_low, maze.goal_high]), dtype=torch.float32)
    unit_corners = torch.tensor([[-1.0, -1.0], [1.0, 1.0]])
    torch.testing.assert_close(scaler.normalizers[1](corners), unit_corners)
    torch.testing.assert_close(run.aim_loss.potential.goal_normalizer(corners), unit_corners)
    unscaled = build_run(tiny_config("agent.scale_inputs=false", f"output_dir={tmp_path / 'raw'}"))
    assert not isinstance(unscaled.trainer.loss_module.qvalue_network.module, NormalizedInputs)
    assert unscaled.aim_loss.potential.goal_normalizer is None


def test_aim_trains_on_the_most_recent_transitions_only(tmp_path, tiny_config):
    run = build_run(tiny_config("total_steps=300", "curriculum.aim_buffer_capacity=120"))
    run.trainer.train()
    aim_rb, sac_rb = run.trainer._modules["aim"].replay_buffer, run.trainer._modules["replay_buffer"].replay_buffer
    assert len(aim_rb) == 120 and len(sac_rb) == 300
    recent = sac_rb.storage[180:300]["observation"]  # the last 120 written, in storage order
    stored = aim_rb.storage[:120]["observation"]
    # a circular buffer: the same transitions, rotated by where the write cursor stands
    assert torch.equal(torch.sort(stored.reshape(-1)).values, torch.sort(recent.reshape(-1)).values)
    shared = build_run(tiny_config("curriculum.aim_buffer_capacity=0", f"output_dir={tmp_path / 'shared'}"))
    assert shared.trainer._modules["aim"].replay_buffer is shared.trainer._modules["replay_buffer"].replay_buffer


def test_training_episodes_run_to_the_time_limit_with_residual_goals(tiny_config):
    run = build_run(tiny_config("total_steps=400"))
    assert not run.curriculum.terminate_on_success
    assert any(isinstance(t, ResidualGoalTransform) for t in run.train_env.transform)
    run.trainer.train()
    stored = run.trainer._modules["replay_buffer"].replay_buffer[:]
    assert not stored["next", "terminated"].any()  # reaching a goal no longer ends the episode
    ends = stored["next", "done"].squeeze(-1).nonzero().squeeze(-1)
    horizon = gym_unwrapped(run.train_env).maze.horizon
    assert len(ends) >= 3 and (ends.diff() == horizon).all()


def test_without_residual_goals_training_episodes_end_at_the_curriculum_goal(tiny_config):
    run = build_run(tiny_config("curriculum.residual_goals=false"))
    assert run.curriculum.terminate_on_success
    assert not any(isinstance(t, ResidualGoalTransform) for t in run.train_env.transform)


@pytest.mark.parametrize("choice, key", [("pursued", "desired_goal"), ("task", "task_goal")])
def test_curriculum_aim_goal_chooses_the_goal_of_the_aim_term(tiny_config, choice, key):
    run = build_run(tiny_config(f"curriculum.aim_goal={choice}"))
    assert run.proposer.training_step.loss.tensor_keys.task_goal == key


def test_an_aim_fitted_to_task_goals_cannot_reward_the_agent(tiny_config):
    with pytest.raises(ValueError, match="aim_train_goal=task fits the AIM towards the task goal only"):
        tiny_config("curriculum.aim_train_goal=task")  # the maze recipe rewards SAC with the AIM
    assert tiny_config("curriculum.aim_train_goal=task", "agent.reward=sparse").curriculum.aim_train_goal == "task"


@pytest.mark.parametrize("name", ["curriculum.aim_goal", "curriculum.aim_train_goal", "curriculum.selection_pick"])
def test_unknown_curriculum_choice_raises(tiny_config, name):
    with pytest.raises(ValueError, match=name):
        tiny_config(f"{name}=final")


@pytest.mark.parametrize("method", ["dicurl", "dicurl_st", "sac", "sac_random_start"])
def test_every_maze_method_trains_with_her_the_aim_reward_and_residual_goals(tiny_config, method):
    """What the committed maze results ran with: any of these silently off would change them."""
    run = build_run(tiny_config(f"method={method}"))
    assert run.replay_buffer.her_ratio == 0.8 and run.replay_buffer.strategy.value == "future"
    assert run.replay_buffer.aim_reward is not None and run.replay_buffer.aim_reward.aim_loss is run.aim_loss
    assert run.replay_buffer.success_distance == 0.5  # relabelled transitions end where they reach their goal
    assert "aim" in run.trainer._modules  # the potential trains (Eq. 4)
    assert any(isinstance(t, ResidualGoalTransform) for t in run.train_env.transform)
    assert not run.curriculum.terminate_on_success


def test_the_agent_trains_on_her_relabelled_batches(tiny_config):
    """SAC's batches come from HER: most of their goals are goals the episode reached later."""
    run = build_run(tiny_config("total_steps=200"))
    seen = []
    run.trainer.register_op("process_optim_batch", lambda batch: seen.append(batch.clone()) or batch)
    run.trainer.train()
    assert seen and len(seen[-1]) == run.cfg.agent.batch_size
    stored = run.replay_buffer.storage[: len(run.replay_buffer)]
    reached = stored["next", "achieved_goal"]
    batch = seen[-1]
    is_reached = (batch["desired_goal"][:, None] == reached[None]).all(-1).any(-1).float().mean()
    assert is_reached > 0.5  # her_ratio 0.8; the stored goals (pool goals plus noise) are never reached exactly


@pytest.mark.parametrize("q_action, q_critic, mode", [("deterministic", "min", "deterministic"),
                                                      ("sampled", "first", "random")])
def test_the_q_term_switches_reach_eq11(tiny_config, q_action, q_critic, mode):
    loss = build_run(tiny_config(f"curriculum.q_action={q_action}", f"curriculum.q_critic={q_critic}")).proposer
    assert (loss.training_step.loss.action_mode, loss.training_step.loss.q_reduction) == (mode, q_critic)


@pytest.mark.parametrize("preset, expected", [
    ("paper", ("beta", "deterministic", "min", "task_goal", "2sigma", "mean", False, "uniform", "achieved")),
    ("authors", ("posterior", "random", "first", "desired_goal", "variance", "members", True, "cyclic", "samples")),
])
def test_presets_reach_every_part_they_switch(tiny_config, preset, expected):
    run = build_run(tiny_config(f"preset={preset}"))
    loss = run.proposer.training_step.loss
    residual = any(isinstance(t, ResidualGoalTransform) for t in run.train_env.transform)
    got = (run.diffusion.reverse_variance, loss.action_mode, loss.q_reduction, loss.tensor_keys.task_goal,
           loss.aim_scale, run.aim_loss.fit, residual, run.proposer.order, loss.denoise_target)
    assert got == expected


@pytest.mark.parametrize("method", ["dicurl", "plr"])
def test_the_harness_preset_keeps_the_recipe_and_sets_budget_evaluation_and_stop(method):
    """preset=harness changes only the run's budget, evaluation and stop: every teacher keeps the
    maze recipe's agent and curriculum settings, so teachers differ only in their goals."""
    from torchrl_dicurl.trainers import compose_config

    plain, harness = compose_config("train_dicurl", [f"method={method}"]), compose_config(
        "train_dicurl", [f"method={method}", "preset=harness"])
    assert (harness.agent, harness.curriculum, harness.env) == (plain.agent, plain.curriculum, plain.env)
    assert (harness.total_steps, harness.eval_every_steps, harness.eval_episodes, harness.stop_at_success,
            harness.stop_margin_steps) == (50000, 1000, 10, 1.0, 5000)


def test_success_metrics_of_a_history():
    """First hit, sustained success and late success read the history as documented."""
    from torchrl_dicurl.trainers import success_summary, sustained_success_step

    rates = [0.0, 1.0, 0.0, 0.9, 1.0, 1.0, 1.0, 1.0, 0.8, 1.0]
    history = [{"env_steps": 1000 * i, "success_rate": r} for i, r in enumerate(rates, 1)]
    assert sustained_success_step(history, 0.9, 5) == 4000  # 4k..8k hold; the 1.0 at 2k does not
    assert sustained_success_step(history, 1.0, 5) == 10000  # the 0.8 at 9k breaks 5k; 10k ends the run
    assert sustained_success_step(history, 1.0, 5, run_complete=False) is None
    assert sustained_success_step(history[:8], 1.0, 5, run_complete=True) == 5000  # the rest of the run holds
    assert sustained_success_step(history[:8], 1.0, 5, run_complete=False) is None
    summary = success_summary(history, run_complete=True)
    assert summary["steps_to_success_1.0"] == 2000 and summary["steps_to_success_0.3"] == 2000
    assert summary["steps_to_sustained_success_0.9"] == 4000
    assert summary["final_success_rate"] == 1.0 and summary["evaluations"] == 10
    assert summary["mean_success_last_10pct"] == pytest.approx(0.9)  # 9k and 10k: the last 10 % of 10k steps
    assert success_summary(history[:9], run_complete=True)["mean_success_last_10pct"] == 0.8


def test_stop_margin_runs_past_the_first_hit():
    """With a margin the run goes on after the first hit and stops at hit + margin."""
    from torchrl_dicurl.trainers.hooks import EvaluationHook

    hook = EvaluationHook(None, None, stop_at_success=1.0, stop_margin_steps=2000)
    hook.history = [{"env_steps": 1000, "success_rate": 1.0}, {"env_steps": 2000, "success_rate": 0.0}]
    assert not hook.reached_stop()
    hook.history.append({"env_steps": 3000, "success_rate": 0.0})
    assert hook.reached_stop()  # the margin counts from the first hit, whatever follows
    assert not EvaluationHook(None, None, stop_at_success=1.0).reached_stop()
    hook.stop_margin_steps = 0
    hook.history = hook.history[:1]
    assert hook.reached_stop()


def test_plain_sac_is_the_papers_fig5_sac(tiny_config):
    """preset=plain_sac: the sparse reward on the stored goals, no AIM, no residual goals."""
    run = build_run(tiny_config("preset=plain_sac", "total_steps=200"))
    assert run.cfg.method == "plain_sac" and run.aim_loss is None and "aim" not in run.trainer._modules
    assert run.replay_buffer.aim_reward is None
    assert not any(isinstance(t, ResidualGoalTransform) for t in run.train_env.transform)
    seen = []
    run.trainer.register_op("process_optim_batch", lambda batch: seen.append(batch.clone()) or batch)
    run.trainer.train()
    batch = seen[-1]
    stored_goals = run.replay_buffer.storage[: len(run.replay_buffer)]["desired_goal"]
    assert (batch["desired_goal"][:, None] == stored_goals[None]).all(-1).any(-1).all()  # nothing relabelled
    reached = (batch["next", "achieved_goal"] - batch["desired_goal"]).norm(dim=-1, keepdim=True) <= 0.5
    torch.testing.assert_close(batch["next", "reward"], reached.float() - 1.0)  # sparse: 0 at the goal, else -1


def test_plain_sac_refuses_the_maze_recipe(tiny_config):
    with pytest.raises(ValueError, match="preset=plain_sac"):
        tiny_config("method=plain_sac")


def test_foreach_soft_update_is_torchrls_soft_update():
    """One fused lerp over every target tensor gives what TorchRL's per-tensor SoftUpdate gives."""
    from torchrl.objectives import SoftUpdate

    from torchrl_dicurl.envs import make_env
    from torchrl_dicurl.trainers.builders import ForeachSoftUpdate, make_sac_loss, make_sac_networks

    actor, qvalue = make_sac_networks(make_env("PointUMaze"), hidden_dim=16, num_layers=2)
    loss, updater = make_sac_loss(actor, qvalue, tau=0.1)
    assert isinstance(updater, ForeachSoftUpdate)
    with torch.no_grad():
        for p in loss.qvalue_network_params.values(True, True):
            p.add_(torch.randn_like(p))
    before = loss.target_qvalue_network_params.clone()
    updater.step()
    ours = loss.target_qvalue_network_params.clone()
    loss.target_qvalue_network_params.update_(before)
    SoftUpdate.step(updater)  # TorchRL's own step, one lerp_ per tensor, from the same targets
    assert (ours != before).any()
    torch.testing.assert_close(ours, loss.target_qvalue_network_params.clone(), rtol=0, atol=1e-6)
    expected = before.apply(lambda t, s: t + 0.1 * (s - t), loss.qvalue_network_params.detach())
    torch.testing.assert_close(ours, expected, rtol=0, atol=1e-6)


def test_the_pool_filters_and_the_training_schedule_reach_their_parts(tiny_config):
    from torchrl_dicurl.trainers.hooks import CurriculumHook

    run = build_run(tiny_config("curriculum.pool_min_state_std=3.0", "curriculum.pool_min_displacement=0.2",
                                "curriculum.train_every_refreshes=25"))
    hooks = [m for m in vars(run.trainer)["_modules"].values() if isinstance(m, CurriculumHook)]
    assert len(hooks) == 1
    assert (hooks[0].pool.min_state_std, hooks[0].pool.min_displacement) == (3.0, 0.2)
    assert run.proposer.training_step.every_refreshes == 25
