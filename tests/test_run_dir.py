"""Runs that never lie: a run dir holds one run, checkpoints are verified, a clean start is clean."""
from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import pytest
import torch

from torchrl_dicurl.trainers import build_run, train
from torchrl_dicurl.trainers.run_dir import RunDirError, VerifiedCheckpointRotation
from torchrl_dicurl.trainers.hooks import EpisodeInProgress
from torchrl_dicurl.trainers.runner import resume_if_possible, train_run


def _steps(output_dir: str) -> list[int]:
    with (Path(output_dir) / "metrics.csv").open() as f:
        return [int(row["env_steps"]) for row in csv.DictReader(f)]


@pytest.mark.parametrize("change, named", [("seed=5", "seed: 0 there, 5 asked"),
                                           ("env=PointNMaze", "env.name: 'PointUMaze' there, 'PointNMaze' asked"),
                                           ("agent.hidden_dim=64", "agent.hidden_dim: 32 there, 64 asked"),
                                           ("method=sac", "method: 'dicurl' there, 'sac' asked")])
def test_a_rerun_with_another_config_is_refused_by_name(tiny_config, change, named):
    train(tiny_config("total_steps=100"))
    with pytest.raises(RunDirError, match=named.replace("(", r"\(")):
        build_run(tiny_config("total_steps=200", change))
    resumed = build_run(tiny_config("total_steps=200", "progress_bar=true"))  # how it runs is not what it is
    assert resume_if_possible(resumed) and resumed.trainer.collected_frames == 100


def test_a_run_from_before_a_setting_was_added_resumes_at_its_default_only(tiny_config):
    train(tiny_config("total_steps=100"))
    identity = Path(tiny_config().output_dir) / "run.json"
    stored = json.loads(identity.read_text())
    del stored["config"]["curriculum"]["pool_min_state_std"]  # a run.json written before it existed
    identity.write_text(json.dumps(stored))
    with pytest.raises(RunDirError, match=r"curriculum.pool_min_state_std: None there, 3.0 asked"):
        build_run(tiny_config("total_steps=200", "curriculum.pool_min_state_std=3"))
    assert resume_if_possible(build_run(tiny_config("total_steps=200")))  # at its default: the same run


def test_resume_false_moves_the_old_run_aside_and_starts_over(tiny_config):
    cfg = tiny_config("total_steps=200")
    train(cfg)
    fresh = tiny_config("total_steps=100", "seed=1", "resume=false")
    summary = train(fresh)
    assert summary["seed"] == 1 and _steps(fresh.output_dir) == [100]
    aside = Path(f"{cfg.output_dir}.previous-1")
    assert json.loads((aside / "summary.json").read_text())["env_steps"] == 200 and _steps(str(aside)) == [100, 200]
    # a later plain rerun continues the new run, not the old one
    again = build_run(tiny_config("total_steps=300", "seed=1"))
    assert resume_if_possible(again) and again.trainer.collected_frames == 100


def test_a_run_without_a_checkpoint_starts_clean(tiny_config):
    cfg = tiny_config("total_steps=200", "checkpoint_every_steps=100000")
    out = Path(cfg.output_dir)
    build_run(cfg)  # claims the dir; as if killed before its first checkpoint, leaving rows behind
    (out / "metrics.csv").write_text("env_steps,success_rate,mean_final_distance,wall_clock_s\n100,0,1,1\n")
    (out / "summary.json").write_text("{}")
    (out / "provenance.json").write_text(json.dumps({"segments": [{"from_env_steps": 0, "to_env_steps": None}]}))
    summary = train(cfg)
    assert _steps(cfg.output_dir) == [100, 200]  # no row of the attempt before it
    assert [(s["from_env_steps"], s["to_env_steps"]) for s in summary["segments"]] == [(0, 200)]  # nor its segment


def test_each_segment_of_a_resumed_run_records_its_steps_commit_and_machine(tiny_config):
    import os
    import subprocess

    train(tiny_config("total_steps=100"))
    summary = train(tiny_config("total_steps=200"))
    segments = summary["segments"]
    assert [(s["from_env_steps"], s["to_env_steps"]) for s in segments] == [(0, 100), (100, 200)]
    repo = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    for segment in segments:
        assert segment["commit"] == (head or None) and segment["wall_clock_s"] > 0
        assert segment["versions"]["torch"] == torch.__version__
        assert segment["machine"]["logical_cpus"] == os.cpu_count()
        assert segment["machine"]["torch_threads"] == torch.get_num_threads()
    assert segments[0]["started_utc"] <= segments[1]["started_utc"]
    assert str(repo) not in json.dumps(segments) and str(tiny_config().output_dir) not in json.dumps(segments)


def test_the_commit_is_only_the_checkout_that_holds_the_library(tmp_path):
    import subprocess

    from torchrl_dicurl.trainers.provenance import code_commit

    nowhere = {"commit": None, "uncommitted_changes": None}
    assert code_commit(tmp_path / "torchrl_dicurl") == nowhere  # not in a git checkout
    package = tmp_path / "project" / ".venv" / "torchrl_dicurl"  # installed inside another repository
    package.mkdir(parents=True)
    git = ["git", "-C", str(tmp_path / "project"), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(tmp_path / "project")], check=True)
    subprocess.run([*git, "commit", "-q", "--allow-empty", "-m", "theirs"], check=True)
    assert code_commit(package) == nowhere


def test_a_damaged_newest_checkpoint_is_named_and_the_older_one_is_used(tiny_config, caplog):
    cfg = tiny_config("total_steps=200")
    train(cfg)
    rotation = VerifiedCheckpointRotation(Path(cfg.output_dir) / "checkpoints")
    older, newest = rotation.checkpoints()  # the last two are kept
    damaged = max((p for p in newest.rglob("*") if p.is_file() and p.name != "sha256.json"), key=lambda p: p.stat().st_size)
    damaged.write_bytes(damaged.read_bytes()[:100])  # cut short, as by a full disk
    run = build_run(tiny_config("total_steps=300"))
    with caplog.at_level(logging.ERROR):
        assert resume_if_possible(run)
    assert run.trainer.collected_frames == int(older.name.split("-")[-1]) < 200
    assert str(newest) in caplog.text and "does not match its checksum" in caplog.text
    for checkpoint in rotation.checkpoints():
        (checkpoint / "sha256.json").unlink()
    with pytest.raises(RunDirError, match="no checkpoint .* is whole"):
        resume_if_possible(build_run(tiny_config("total_steps=300")))


def test_staging_leftovers_of_interrupted_saves_are_removed(tiny_config):
    cfg = tiny_config()
    leftover = Path(cfg.output_dir) / "checkpoints" / ".checkpoint-100.stage-abc"
    leftover.mkdir(parents=True)
    (leftover / "half-written").write_text("x")
    build_run(cfg)
    assert not leftover.exists()


def _metrics(output_dir) -> list[dict[str, str]]:
    with (Path(output_dir) / "metrics.csv").open() as f:
        return [{k: v for k, v in row.items() if k != "wall_clock_s"} for row in csv.DictReader(f)]


@pytest.mark.parametrize("script", ["train_dicurl", "train_fetch"])
def test_a_run_stopped_mid_episode_and_resumed_is_the_uninterrupted_run(tiny_config, tmp_path, script):
    def config(out, steps):  # 100-step maze episodes, 50-step Fetch ones: 150 cuts one
        return tiny_config(f"output_dir={tmp_path / out}", f"total_steps={steps}", "checkpoint_every_steps=150",
                           script=script)

    whole = build_run(config("whole", 300))
    train_run(whole)
    train_run(build_run(config("resumed", 150)))
    resumed = build_run(config("resumed", 300))
    assert resume_if_possible(resumed) and resumed.trainer.collected_frames == 150
    train_run(resumed)

    assert _metrics(tmp_path / "resumed") == _metrics(tmp_path / "whole")  # every digit of every evaluation
    stored, stored_whole = resumed.replay_buffer.storage[:300], whole.replay_buffer.storage[:300]
    for key in ("observation", "action", "desired_goal", ("next", "done"), ("collector", "traj_ids")):
        torch.testing.assert_close(stored.get(key), stored_whole.get(key))
    for (name, p), (_, q) in zip(resumed.agent_loss.named_parameters(), whole.agent_loss.named_parameters()):
        torch.testing.assert_close(p, q, msg=name)


def test_a_resume_that_cannot_continue_the_episode_ends_it_and_restores_the_envs_generators(tiny_config, monkeypatch):
    from torchrl_dicurl.envs import gym_envs, gym_unwrapped

    # an env without get_state / set_state
    monkeypatch.setattr(EpisodeInProgress, "supported", property(lambda self: False))
    first = build_run(tiny_config("total_steps=150", "checkpoint_every_steps=150"))  # 100-step episodes
    first.trainer.train()  # the checkpoint at 150 cuts the second episode after 50 steps
    eval_rng = [env.np_random.bit_generator.state for env in gym_envs(first.eval_env)]
    train_rng = gym_unwrapped(first.train_env).np_random.bit_generator.state
    assert not first.replay_buffer.storage.get(149)["next", "done"].any()

    episodes_csv = Path(first.cfg.output_dir) / "curriculum_episodes.csv"
    with episodes_csv.open("a") as f:  # what a crash after the checkpoint would leave
        f.write("160,2,0,0,1.0,1.0\n")

    second = build_run(tiny_config("total_steps=300", "checkpoint_every_steps=150"))
    assert resume_if_possible(second) and second.trainer.collected_frames == 150
    assert [env.np_random.bit_generator.state for env in gym_envs(second.eval_env)] == eval_rng
    assert gym_unwrapped(second.train_env).np_random.bit_generator.state == train_rng
    cut = second.replay_buffer.storage.get(149)
    assert cut["next", "truncated"].all() and cut["next", "done"].all()  # HER will not join it to the next
    second.trainer.train()
    pool = second.trainer._modules["curriculum"].pool
    horizon = gym_unwrapped(second.train_env).maze.horizon
    assert [len(ep["observation"]) for ep in pool.episodes] == [horizon, horizon]  # 0-100 and 150-250; 100-150 dropped
    stored = second.replay_buffer.storage[:300]
    assert stored["next", "done"].squeeze(-1).nonzero().squeeze(-1).tolist() == [99, 149, 249]
    rows = list(csv.DictReader(episodes_csv.open()))  # the cut episode is not fed back, the crash's row is gone
    assert [(r["env_steps"], r["episode"]) for r in rows] == [("100", "1"), ("250", "2")]


def test_a_full_disk_is_reported_as_such_and_the_last_good_checkpoint_stays(tmp_path, monkeypatch):
    import errno

    from torchrl.checkpoint import Checkpoint, CheckpointRotation

    rotation = VerifiedCheckpointRotation(tmp_path)
    good = rotation.save(Checkpoint(value={"step": 1}), step=1)

    def disk_full(self, checkpoint, *, step, **kwargs):
        (self.directory / f".checkpoint-{step}.stage-x").mkdir()  # what a cut save leaves
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(CheckpointRotation, "save", disk_full)
    with pytest.raises(RunDirError, match=f"disk .* is full.*the last good one is {good}"):
        rotation.save(Checkpoint(value={"step": 2}), step=2)
    assert rotation.latest_verified() == good and not list(tmp_path.glob(".*.stage-*"))


def test_checkpoints_land_on_the_checkpoint_period(tiny_config):
    from torchrl_dicurl.trainers.run_dir import VerifiedCheckpointRotation

    cfg = tiny_config("total_steps=300", "checkpoint_every_steps=100", "curriculum.iterations=0")  # 50-step batches
    saved = []
    run = build_run(cfg)
    rotation = run.trainer.checkpoint_rotation
    original = rotation.save
    rotation.save = lambda checkpoint, *, step, **kwargs: saved.append(step) or original(checkpoint, step=step, **kwargs)
    run.trainer.train()
    assert saved[:3] == [100, 200, 300]
    assert isinstance(rotation, VerifiedCheckpointRotation)


def test_a_table_deleted_under_a_running_logger_is_refused_not_restarted(tmp_path):
    """Rows would be lost without a word if the logger started the file again."""
    import shutil

    from torchrl.record.loggers import CSVLogger

    from torchrl_dicurl.trainers.run_dir import RunDirError
    from torchrl_dicurl.trainers.run_logger import RunLogger

    out = tmp_path / "run"
    out.mkdir()
    logger = RunLogger(CSVLogger("logs", log_dir=str(out)), out)
    logger.log_rows("metrics", [{"env_steps": 1000, "success_rate": 0.0}])
    logger.log_rows("metrics", [{"env_steps": 2000, "success_rate": 0.5}])
    (out / "metrics.csv").unlink()
    with pytest.raises(RunDirError, match="held 2 rows and is gone"):
        logger.log_rows("metrics", [{"env_steps": 3000, "success_rate": 1.0}])
    shutil.rmtree(out)
    with pytest.raises(RunDirError):
        logger.log_rows("metrics", [{"env_steps": 3000, "success_rate": 1.0}])
    logger.log_rows("curriculum_goals", [])  # nothing to write, nothing refused


def test_a_checkpoint_written_before_episodes_were_checkpointed_still_resumes(tiny_config):
    old = build_run(tiny_config("total_steps=150", "checkpoint_every_steps=150"))
    # what the trainer registered before commit 14674bf
    del old.trainer._modules["episode_in_progress"]
    old.trainer.checkpoint._components.pop("trainer_module.episode_in_progress", None)
    old.trainer.train()

    resumed = build_run(tiny_config("total_steps=300", "checkpoint_every_steps=150"))
    assert resume_if_possible(resumed) and resumed.trainer.collected_frames == 150
    assert not resumed.episode.restored
    cut = resumed.replay_buffer.storage.get(149)
    assert cut["next", "truncated"].all() and cut["next", "done"].all()  # the cut episode is ended
