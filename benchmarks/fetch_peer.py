"""A trusted peer beside our DDPG + HER on Fetch: Stable-Baselines3's HER with TQC and DDPG.

Our DDPG + HER (``examples/train_fetch.py``) is the Fetch baseline DiCuRL is compared with; a
learner that does not learn the standard FetchPush says nothing about the harder one. This
script trains Stable-Baselines3 (and sb3-contrib's TQC) with HER on *our* Fetch envs --
``DiCuRLFetchPush-v0`` with gymnasium-robotics' own goal area (``--goal-area standard``) or
the paper's harder one -- at the same budget and with the same evaluation as our runs:

* 10 deterministic test episodes every 2,500 env steps, success when the object is within
  5 cm of the goal at the last step (``info["is_success"]`` of the final step);
* each run writes ``metrics.csv`` (``env_steps``, ``success_rate``, ``mean_final_distance``,
  ``wall_clock_s``) and, when it ends, ``summary.json`` with the fields
  ``benchmarks/sample_efficiency.py table`` reads, so one command tabulates and plots ours and
  the peers' side by side (both protocols, success curves).

Two peers (:data:`PEERS`):

* ``sb3_tqc``: TQC + HER with rl-zoo3's published FetchPush-v1 hyperparameters (3 x 512,
  2 critics, batch 2048, gamma 0.95, lr 1e-3, tau 0.05, HER "future" with 4 sampled goals,
  one gradient step per env step);
* ``sb3_ddpg``: SB3's DDPG + HER with the HER paper's values where SB3 has them (3 x 256,
  batch 256, gamma 0.98, lr 1e-3, polyak 0.95, Gaussian noise 0.2, 20 gradient steps per
  50-step episode like ours, inputs normalised with clip 5); SB3's DDPG has no random-action
  probability, action penalty or target clipping.

Stable-Baselines3 is a benchmark-only extra (``pip install -e ".[bench]"``): the library never
imports it. A run checkpoints its model, replay buffer and evaluation rows every
``--checkpoint-every`` steps and on SIGTERM / Ctrl-C; the same command resumes it (from the
checkpoint's step, not bit-exactly: the env's and SB3's random streams restart).

    python benchmarks/fetch_peer.py run --peer sb3_tqc --goal-area standard --seed 0 \\
        --total-steps 300000 --output-dir <root>/FetchPush_standard/sb3_tqc_her/seed0
    python benchmarks/fetch_peer.py commands --root <root> --seeds 0,1     # the whole grid, ours too
    python benchmarks/sample_efficiency.py table <root> --out benchmarks/results/fetch_peer
"""
from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import shlex
import signal
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[1]
ENV_ID = "DiCuRLFetchPush-v0"
"""Our FetchPush (gymnasium-robotics' ``-v4`` with the goal-area switch), for every learner."""
EVAL_EVERY_STEPS = 2_500
EVAL_EPISODES = 10
"""The evaluation of ``examples/train_fetch.py``'s runs (``eval_every_steps``, ``eval_episodes``)."""
EVAL_SEED_OFFSET = 10_000
"""The test env's seed is the run's seed plus this, so test and training episodes differ."""
GOAL_AREAS = ("standard", "hard")
STATE_FILE = "peer_state.json"
METRICS_FILE = "metrics.csv"
METRICS_FIELDS = ("env_steps", "success_rate", "mean_final_distance", "wall_clock_s")


@dataclass(frozen=True)
class Peer:
    """One peer learner: an SB3 algorithm and its settings.

    Attributes:
        method: the run's ``method`` in ``summary.json`` (its row in the tables).
        algorithm: ``"tqc"`` (sb3-contrib) or ``"ddpg"`` (Stable-Baselines3).
        source: where the settings come from.
        kwargs: the algorithm's constructor arguments (HER's are added by :func:`make_model`).
        policy_kwargs: the policy's (network sizes).
        action_noise_std: std of DDPG's Gaussian exploration noise (``None``: none, TQC).
        normalize_inputs: wrap the env in ``VecNormalize`` (observation and goals, clip 5).
        her_goals: HER's ``n_sampled_goal`` ("future" strategy).
    """

    method: str
    algorithm: str
    source: str
    kwargs: dict[str, Any]
    policy_kwargs: dict[str, Any]
    action_noise_std: float | None = None
    normalize_inputs: bool = False
    her_goals: int = 4


PEERS: dict[str, Peer] = {
    "sb3_tqc": Peer(
        method="sb3_tqc_her", algorithm="tqc", source="rl-zoo3 hyperparams/tqc.yml, FetchPush-v1",
        kwargs={"buffer_size": 1_000_000, "batch_size": 2048, "gamma": 0.95, "learning_rate": 1e-3, "tau": 0.05},
        policy_kwargs={"net_arch": [512, 512, 512], "n_critics": 2},
    ),
    "sb3_ddpg": Peer(
        method="sb3_ddpg_her", algorithm="ddpg", source="the HER paper's DDPG values, in SB3's DDPG",
        kwargs={"buffer_size": 1_000_000, "batch_size": 256, "gamma": 0.98, "learning_rate": 1e-3, "tau": 0.05,
                "train_freq": (1, "episode"), "gradient_steps": 20},
        policy_kwargs={"net_arch": [256, 256, 256]},
        action_noise_std=0.2, normalize_inputs=True,
    ),
}
"""``--peer`` -> its learner."""

OURS = "ddpg_her"
"""Our DDPG + HER's ``method=`` (``examples/train_fetch.py``)."""


class PeerRunError(RuntimeError):
    """A run folder this script refuses to write into (another run's, or a broken one)."""


@dataclass
class RunState:
    """What a checkpoint holds besides SB3's files: where the run stands.

    Attributes:
        settings: the run's identity (peer, goal area, seed); a resume must match it.
        env_steps: env steps trained at the checkpoint.
        wall_clock_s: training wall clock up to the checkpoint (resumes add theirs).
        next_eval: the env step of the next evaluation (0: the first, one interval in).
        history: the evaluations so far (``metrics.csv``'s rows).
    """

    settings: dict[str, Any]
    env_steps: int = 0
    wall_clock_s: float = 0.0
    next_eval: int = 0
    history: list[dict[str, float]] = field(default_factory=list)


# ------------------------------------------------------------------------------ envs and model
def make_env(goal_area: str, seed: int) -> Any:
    """Our FetchPush as a gymnasium env (50-step ``TimeLimit``), seeded."""
    import gymnasium as gym

    import torchrl_dicurl.envs  # noqa: F401  (registers DiCuRLFetchPush-v0)

    if goal_area not in GOAL_AREAS:
        raise ValueError(f"goal_area must be one of {GOAL_AREAS}, got {goal_area!r}")
    env = gym.make(ENV_ID, goal_area=goal_area)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    return env


def make_model(peer: Peer, goal_area: str, seed: int, total_steps: int, device: str = "auto") -> Any:
    """The SB3 model with HER on a one-env ``DummyVecEnv`` (``VecNormalize``d if the peer says so).

    The replay buffer holds ``min(buffer_size, total_steps)`` transitions: the same learner
    within the budget (nothing is ever evicted), and SB3 allocates (and checkpoints) all of it.
    """
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    vec_env = DummyVecEnv([lambda: make_env(goal_area, seed)])
    if peer.normalize_inputs:
        vec_env = VecNormalize(vec_env, norm_obs=True, norm_reward=False, clip_obs=5.0, gamma=peer.kwargs["gamma"])
    kwargs = budget_kwargs(peer, total_steps)
    if peer.action_noise_std is not None:
        n = vec_env.action_space.shape[-1]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), peer.action_noise_std * np.ones(n))
    algorithm = DDPG if peer.algorithm == "ddpg" else _tqc()
    return algorithm("MultiInputPolicy", vec_env, replay_buffer_class=HerReplayBuffer,
                     replay_buffer_kwargs={"n_sampled_goal": peer.her_goals, "goal_selection_strategy": "future"},
                     policy_kwargs=dict(peer.policy_kwargs), seed=seed, device=device, verbose=0, **kwargs)


def budget_kwargs(peer: Peer, total_steps: int) -> dict[str, Any]:
    """The peer's constructor arguments for a run of ``total_steps`` (the buffer capped at it)."""
    return {**peer.kwargs, "buffer_size": min(peer.kwargs["buffer_size"], total_steps)}


def _tqc() -> Any:
    from sb3_contrib import TQC

    return TQC


# ------------------------------------------------------------------------------ evaluation
def evaluate(model: Any, env: Any, episodes: int = EVAL_EPISODES) -> tuple[float, float]:
    """``(success rate, mean final object-goal distance)`` of ``episodes`` deterministic episodes.

    Success is ``info["is_success"]`` at the last step, as our Fetch runs (``eval_success:
    final``) and HER report it. Observations go through the model's ``VecNormalize`` if it has one.
    """
    normalize = getattr(model.get_env(), "normalize_obs", None)
    successes, distances = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        done, info = False, {}
        while not done:
            action, _ = model.predict(normalize(obs) if normalize else obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
        successes.append(float(info["is_success"]))
        distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
    return float(np.mean(successes)), float(np.mean(distances))


# ------------------------------------------------------------------------------ the run folder
class RunFolder:
    """The run's files: SB3's model, replay buffer and normaliser, :class:`RunState`, the tables.

    Every file of a checkpoint is written next to its final name and moved over it, and the
    state file last, so an interrupted checkpoint leaves the previous one whole.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.model, self.replay, self.normalizer = (path / name for name in
                                                    ("peer_model.zip", "peer_replay.pkl", "peer_vecnormalize.pkl"))
        self.state, self.metrics, self.summary = path / STATE_FILE, path / METRICS_FILE, path / "summary.json"

    def load_state(self, settings: dict[str, Any]) -> RunState | None:
        """The checkpoint's state, or ``None`` for a new run.

        Raises:
            PeerRunError: the folder holds another run (other settings), a finished run, or
                files without a checkpoint.
        """
        if self.summary.exists():
            raise PeerRunError(f"{self.path} holds a finished run (summary.json); use another --output-dir")
        if not self.state.exists():
            if self.metrics.exists() or self.model.exists():
                raise PeerRunError(f"{self.path} has run files but no {STATE_FILE}: not a resumable peer run")
            return None
        state = RunState(**json.loads(self.state.read_text()))
        if state.settings != settings:
            differing = sorted(k for k in settings.keys() | state.settings.keys()
                               if settings.get(k) != state.settings.get(k))
            raise PeerRunError(f"{self.path} holds a run with other settings ({', '.join(differing)}: "
                               f"{ {k: state.settings.get(k) for k in differing} }); use another --output-dir")
        return state

    def save(self, model: Any, state: RunState) -> None:
        """One whole checkpoint, then the metrics table cut to it."""
        self.path.mkdir(parents=True, exist_ok=True)
        _replace(self.model, lambda tmp: model.save(tmp))
        _replace(self.replay, lambda tmp: model.save_replay_buffer(tmp))
        if hasattr(model.get_env(), "obs_rms"):
            _replace(self.normalizer, lambda tmp: model.get_env().save(tmp))
        _replace(self.state, lambda tmp: tmp.write_text(json.dumps(asdict(state), indent=2)))
        self.write_metrics(state.history)

    def write_metrics(self, history: Sequence[dict[str, float]]) -> None:
        """``metrics.csv``: the evaluations so far (after each one, and cut back at a resume)."""
        self.path.mkdir(parents=True, exist_ok=True)

        def write(tmp: Path) -> None:
            with tmp.open("w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=METRICS_FIELDS)
                writer.writeheader()
                writer.writerows(history)

        _replace(self.metrics, write)

    def restore(self, peer: Peer, goal_area: str, seed: int, device: str = "auto") -> Any:
        """The checkpointed model, its replay buffer and (if any) its input normaliser."""
        from stable_baselines3 import DDPG
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        vec_env = DummyVecEnv([lambda: make_env(goal_area, seed)])
        if self.normalizer.exists():
            vec_env = VecNormalize.load(str(self.normalizer), vec_env)
        algorithm = DDPG if peer.algorithm == "ddpg" else _tqc()
        model = algorithm.load(str(self.model), env=vec_env, device=device)
        model.load_replay_buffer(str(self.replay))  # gives HER the env; drops the cut episode
        return model


def _replace(path: Path, write: Any) -> None:
    tmp = path.with_name(path.name + ".tmp" + path.suffix)
    write(tmp)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ training
def _evaluating_callback(state: RunState, folder: RunFolder, eval_env: Any, *, started: float,
                         total_steps: int, eval_every: int, eval_episodes: int, checkpoint_every: int,
                         stop: dict[str, bool]) -> Any:
    """The SB3 callback that evaluates, checkpoints, and stops on a signal or at ``total_steps``
    (SB3 finishes its episode first when it trains once per episode; a resumed run's episodes
    do not line up with the budget)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Evaluating(BaseCallback):
        def _on_step(self) -> bool:
            steps = int(self.num_timesteps)
            state.env_steps, state.wall_clock_s = steps, state.wall_clock_s + time.perf_counter() - self._clock
            self._clock = time.perf_counter()
            if steps >= (state.next_eval or eval_every):
                success, distance = evaluate(self.model, eval_env, eval_episodes)
                state.history.append({"env_steps": steps, "success_rate": success,
                                      "mean_final_distance": distance, "wall_clock_s": state.wall_clock_s})
                state.next_eval = steps + eval_every
                folder.write_metrics(state.history)  # visible now; a resume cuts it back to its checkpoint
                logger.info("%s: %d steps, test success %.2f (final distance %.3f)", folder.path, steps, success,
                            distance)
            if stop["now"] or steps % checkpoint_every == 0:
                folder.save(self.model, state)
            return not stop["now"] and steps < total_steps

        def _on_training_start(self) -> None:
            self._clock = started

    return Evaluating()


def run_peer(peer_name: str, goal_area: str, seed: int, total_steps: int, output_dir: Path,
             *, eval_every: int = EVAL_EVERY_STEPS, eval_episodes: int = EVAL_EPISODES,
             checkpoint_every: int = 25_000, device: str = "auto") -> dict[str, Any] | None:
    """Trains one peer run (or resumes it) to ``total_steps``.

    Args:
        peer_name: a key of :data:`PEERS`.
        goal_area: ``"standard"`` or ``"hard"``.
        seed: the run's seed.
        total_steps: the env-step budget.
        output_dir: the run's folder.
        eval_every: env steps between evaluations (ours: 2,500).
        eval_episodes: test episodes per evaluation (ours: 10).
        checkpoint_every: env steps between checkpoints (also written on SIGTERM / Ctrl-C).
        device: SB3's ``device`` (``"auto"``: CUDA when there is one). The TQC peer's updates
            (batch 2048 through 3 x 512 critics) took about 1 s each on this project's shared
            2-core CPU: its 300k-step budget needs a GPU.

    Returns:
        The run's ``summary.json`` contents, or ``None`` if a signal stopped it first (its
        checkpoint saved; run the same command to go on).

    Raises:
        PeerRunError: ``output_dir`` holds another run (see :meth:`RunFolder.load_state`).
        ValueError: an unknown peer or goal area, or a budget that is not positive.
    """
    if peer_name not in PEERS:
        raise ValueError(f"peer must be one of {sorted(PEERS)}, got {peer_name!r}")
    if min(total_steps, eval_every, eval_episodes, checkpoint_every) <= 0:
        raise ValueError("total_steps, eval_every, eval_episodes and checkpoint_every must be positive, got "
                         f"{total_steps}, {eval_every}, {eval_episodes}, {checkpoint_every}")
    from torchrl_dicurl.trainers.provenance import PROVENANCE_FILE, recorded_segment

    peer = PEERS[peer_name]
    settings = {"peer": peer_name, "goal_area": goal_area, "seed": seed, "eval_every": eval_every,
                "eval_episodes": eval_episodes}
    folder = RunFolder(Path(output_dir))
    state = folder.load_state(settings)
    if state is None:  # a fresh start: no segment of an attempt that left no checkpoint
        (folder.path / PROVENANCE_FILE).unlink(missing_ok=True)
        state, model = RunState(settings), make_model(peer, goal_area, seed, total_steps, device)
    else:
        logger.info("%s: resuming at %d env steps", folder.path, state.env_steps)
        folder.write_metrics(state.history)  # rows evaluated after the checkpoint are gone
        model = folder.restore(peer, goal_area, seed, device)
    stop = {"now": False}
    previous = {sig: signal.signal(sig, lambda *_: stop.update(now=True)) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        if state.env_steps < total_steps:
            callback = _evaluating_callback(state, folder, make_env(goal_area, seed + EVAL_SEED_OFFSET),
                                            started=time.perf_counter(), total_steps=total_steps, eval_every=eval_every,
                                            eval_episodes=eval_episodes, checkpoint_every=checkpoint_every, stop=stop)
            with recorded_segment(folder.path, lambda: state.env_steps):
                model.learn(total_steps - state.env_steps, callback=callback, reset_num_timesteps=False)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    folder.save(model, state)
    if stop["now"]:
        logger.info("%s: stopped at %d env steps, checkpoint saved", folder.path, state.env_steps)
        return None
    summary = make_summary(peer, settings, total_steps, state, folder.path)
    folder.summary.write_text(json.dumps(summary, indent=2))
    return summary


def make_summary(peer: Peer, settings: dict[str, Any], total_steps: int, state: RunState,
                 folder: Path) -> dict[str, Any]:
    """``summary.json``: our runs' fields, and the peer's settings under ``config``."""
    seed = settings["seed"]
    from importlib.metadata import version

    from torchrl_dicurl.trainers.provenance import read_segments
    from torchrl_dicurl.trainers.success import success_summary

    library = {"stable-baselines3": version("stable-baselines3")}
    if peer.algorithm == "tqc":
        library["sb3-contrib"] = version("sb3-contrib")
    return {
        "env": "FetchPush", "method": peer.method, "seed": seed, "env_steps": state.env_steps,
        "budget_steps": total_steps, "wall_clock_s": state.wall_clock_s,
        **success_summary(state.history, run_complete=True), "segments": read_segments(folder),
        "config": {"env": {"name": "FetchPush", "goal_area": settings["goal_area"], "eval_success": "final"},
                   "eval_every_steps": settings["eval_every"], "eval_episodes": settings["eval_episodes"],
                   "agent": {"algorithm": peer.algorithm, "source": peer.source, **_jsonable(budget_kwargs(peer, total_steps)),
                             "policy_kwargs": peer.policy_kwargs, "action_noise_std": peer.action_noise_std,
                             "normalize_inputs": peer.normalize_inputs, "her_n_sampled_goal": peer.her_goals,
                             "her_strategy": "future"},
                   "library": library, "seed": seed, "total_steps": total_steps},
    }


def _jsonable(kwargs: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in kwargs.items()}


# ------------------------------------------------------------------------------ the grid
def grid_commands(root: Path, seeds: Sequence[int], goal_areas: Sequence[str], total_steps: int,
                  learners: Sequence[str]) -> list[str]:
    """One shell command per run of the side-by-side grid: ours (``ddpg_her``) and the peers.

    Folders follow ``sample_efficiency.py``'s layout, ``ROOT/<task>/<method>/seed<k>``, with
    ``FetchPush_standard`` for the standard area.

    Examples:
        >>> print(grid_commands(Path("r"), [0], ["standard"], 300000, ["ddpg_her", "sb3_tqc"])[1])
        python benchmarks/fetch_peer.py run --peer sb3_tqc --goal-area standard --seed 0 --total-steps 300000 --output-dir r/FetchPush_standard/sb3_tqc_her/seed0
    """
    commands = []
    for goal_area in goal_areas:
        task = "FetchPush" if goal_area == "hard" else "FetchPush_standard"
        for learner in learners:
            for seed in seeds:
                method = OURS if learner == OURS else PEERS[learner].method
                out = root / task / method / f"seed{seed}"
                if learner == OURS:
                    args = ["python", "examples/train_fetch.py", f"method={OURS}", f"env.goal_area={goal_area}",
                            f"seed={seed}", f"total_steps={total_steps}", f"eval_every_steps={EVAL_EVERY_STEPS}",
                            f"eval_episodes={EVAL_EPISODES}", "num_threads=1", "progress_bar=false",
                            f"output_dir={out}"]
                else:
                    args = ["python", "benchmarks/fetch_peer.py", "run", "--peer", learner, "--goal-area", goal_area,
                            "--seed", str(seed), "--total-steps", str(total_steps), "--output-dir", str(out)]
                commands.append(shlex.join(args))
    return commands


# ------------------------------------------------------------------------------ CLI
def _run(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(args.num_threads)
    summary = run_peer(args.peer, args.goal_area, args.seed, args.total_steps, args.output_dir,
                       eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                       checkpoint_every=args.checkpoint_every, device=args.device)
    if summary is not None:
        print(args.output_dir / "summary.json")
    return 0


def _commands(args: argparse.Namespace) -> int:
    for command in grid_commands(args.root, args.seeds, args.goal_areas, args.total_steps, args.learners):
        print(command)
    return 0


def _names(text: str) -> list[str]:
    return [name.strip() for name in text.split(",") if name.strip()]


def build_parser() -> argparse.ArgumentParser:
    """The CLI: ``run`` (one peer run) and ``commands`` (the grid; ``sample_efficiency.py
    table`` tabulates it).

    Examples:
        >>> args = build_parser().parse_args(["run", "--peer", "sb3_tqc", "--output-dir", "r"])
        >>> args.goal_area, args.total_steps, args.seed
        ('standard', 300000, 0)
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="train (or resume) one peer run")
    run.add_argument("--peer", choices=sorted(PEERS), required=True)
    run.add_argument("--goal-area", choices=GOAL_AREAS, default="standard")
    run.add_argument("--seed", type=int, default=0)
    run.add_argument("--total-steps", type=int, default=300_000)
    run.add_argument("--output-dir", type=Path, required=True)
    run.add_argument("--eval-every", type=int, default=EVAL_EVERY_STEPS, help="env steps between evaluations")
    run.add_argument("--eval-episodes", type=int, default=EVAL_EPISODES, help="test episodes per evaluation")
    run.add_argument("--checkpoint-every", type=int, default=25_000, help="env steps between checkpoints")
    run.add_argument("--num-threads", type=int, default=1, help="torch threads (default: %(default)s)")
    run.add_argument("--device", default="auto", help="SB3's device: auto, cpu or cuda (default: %(default)s)")
    run.set_defaults(func=_run)
    commands = sub.add_parser("commands", help="print the grid's commands, ours and the peers'")
    commands.add_argument("--root", type=Path, required=True)
    commands.add_argument("--seeds", type=lambda t: [int(s) for s in _names(t)], default="0,1")
    commands.add_argument("--goal-areas", type=_names, default="standard,hard")
    commands.add_argument("--learners", type=_names, default=",".join([OURS, *PEERS]))
    commands.add_argument("--total-steps", type=int, default=300_000)
    commands.set_defaults(func=_commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the CLI; returns the exit status."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "commands":
        unknown = [name for name in args.learners if name != OURS and name not in PEERS]
        if unknown:
            parser.error(f"unknown learners {unknown}; choose from {[OURS, *PEERS]}")
    try:
        return args.func(args)
    except PeerRunError as error:
        parser.error(str(error))


if __name__ == "__main__":
    sys.exit(main())
