"""The Fetch peer (``benchmarks/fetch_peer.py``): SB3's HER runs in our runs' layout, resumable.

One tiny real SB3 DDPG + HER run on our FetchPush is stopped with SIGTERM after its first
checkpoint and resumed by the same command; its files must then read as one whole run to the
table generator, beside our own runs. Folder checks run on hand-written state files.
"""
from __future__ import annotations

import csv
import doctest
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")  # the [bench] extra (also in [test])

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

import fetch_peer as fp  # noqa: E402
import sample_efficiency as se  # noqa: E402

TINY = ["--total-steps", "600", "--eval-every", "200", "--eval-episodes", "1", "--checkpoint-every", "400"]


def _run(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(REPO / "benchmarks" / "fetch_peer.py"), "run", "--peer", "sb3_ddpg",
                             "--output-dir", str(out), *TINY, *extra], cwd=REPO, stderr=subprocess.PIPE, text=True)


def _wait_for_first_evaluation(out: Path, process: subprocess.Popen, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not (out / fp.METRICS_FILE).exists():
        assert process.poll() is None, process.stderr.read()
        assert time.monotonic() < deadline, "no evaluation written"
        time.sleep(0.2)


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def test_a_stopped_peer_run_resumes_to_one_whole_run(tmp_path):
    out = tmp_path / "FetchPush_standard" / "sb3_ddpg_her" / "seed0"
    first = _run(out)
    _wait_for_first_evaluation(out, first)  # at 200 steps, before the first checkpoint (400)
    assert not (out / fp.STATE_FILE).exists()
    first.send_signal(signal.SIGTERM)
    assert first.wait(timeout=120) == 0, first.stderr.read()
    assert not (out / "summary.json").exists()  # stopped, not finished
    stopped_at = json.loads((out / fp.STATE_FILE).read_text())["env_steps"]
    assert 200 <= stopped_at < 600
    assert [int(r["env_steps"]) for r in _rows(out / "metrics.csv")] == list(range(200, stopped_at + 1, 200))

    second = _run(out)
    assert second.wait(timeout=300) == 0, second.stderr.read()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == summary["budget_steps"] == 600
    assert [int(r["env_steps"]) for r in _rows(out / "metrics.csv")] == [200, 400, 600]
    assert summary["evaluations"] == 3 and summary["method"] == "sb3_ddpg_her"
    assert summary["config"]["agent"]["buffer_size"] == 600  # capped at the budget
    assert [(s["from_env_steps"], s["to_env_steps"]) for s in summary["segments"]] == [(0, stopped_at), (stopped_at, 600)]

    # the table generator reads it as a standard-area FetchPush run, beside ours
    written = se.write_report([tmp_path], tmp_path / "tables", plot=False)
    honest = _rows(tmp_path / "tables" / "honest_steps.csv")
    assert [(r["env"], r["method"], r["runs"]) for r in honest] == [("FetchPush (standard area)", "sb3_ddpg_her", "1")]
    assert any(p.name == "sample_efficiency.md" for p in written)

    # a finished run is not trained again
    with pytest.raises(fp.PeerRunError, match="finished run"):
        fp.RunFolder(out).load_state(fp.RunState({}).settings)


def _state_folder(tmp_path: Path, settings: dict) -> fp.RunFolder:
    folder = fp.RunFolder(tmp_path)
    folder.state.write_text(json.dumps({"settings": settings, "env_steps": 200}))
    return folder


def test_a_run_folder_refuses_another_runs_settings(tmp_path):
    settings = {"peer": "sb3_ddpg", "goal_area": "standard", "seed": 0, "eval_every": 2500, "eval_episodes": 10}
    folder = _state_folder(tmp_path, settings)
    assert folder.load_state(settings).env_steps == 200
    with pytest.raises(fp.PeerRunError, match=r"seed"):
        folder.load_state({**settings, "seed": 1})
    (tmp_path / fp.STATE_FILE).unlink()
    (tmp_path / fp.METRICS_FILE).write_text("env_steps\n")
    with pytest.raises(fp.PeerRunError, match="no peer_state.json"):
        folder.load_state(settings)


def test_bad_arguments_are_refused_before_training(tmp_path):
    with pytest.raises(ValueError, match="peer must be one of"):
        fp.run_peer("sb3_sac", "standard", 0, 100, tmp_path)
    with pytest.raises(ValueError, match="must be positive"):
        fp.run_peer("sb3_ddpg", "standard", 0, 0, tmp_path)
    with pytest.raises(ValueError, match="goal_area must be one of"):
        fp.make_env("far", 0)


def test_the_grid_puts_ours_and_the_peers_in_the_table_layout():
    commands = fp.grid_commands(Path("r"), [0, 1], ["standard", "hard"], 300_000, ["ddpg_her", "sb3_tqc"])
    assert len(commands) == 8
    ours = [c for c in commands if "train_fetch.py" in c]
    assert "output_dir=r/FetchPush/ddpg_her/seed1" in ours[-1] and "env.goal_area=hard" in ours[-1]
    assert all("eval_every_steps=2500" in c and "eval_episodes=10" in c for c in ours)
    peers = [c for c in commands if "fetch_peer.py" in c]
    assert "--output-dir r/FetchPush_standard/sb3_tqc_her/seed0" in peers[0]


def test_the_tqc_peer_is_rl_zoo3s_fetchpush_recipe():
    tqc = fp.PEERS["sb3_tqc"]
    assert (tqc.kwargs["batch_size"], tqc.kwargs["gamma"], tqc.kwargs["tau"]) == (2048, 0.95, 0.05)
    assert tqc.policy_kwargs == {"net_arch": [512, 512, 512], "n_critics": 2} and tqc.her_goals == 4


def test_the_scripts_examples_run():
    result = doctest.testmod(fp)
    assert result.attempted >= 2 and result.failed == 0
