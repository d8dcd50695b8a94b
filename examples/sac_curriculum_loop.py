"""DiCuRL's curriculum in a plain TorchRL SAC loop, on gymnasium-robotics' ``PointMaze_UMaze-v3``.

What it shows: a hand-written SAC loop (no ``torchrl.trainers.Trainer``, no hooks) on an
environment the library knows nothing about, with the whole curriculum added by
:class:`torchrl_dicurl.DiCuRLCurriculum`. The seven lines the curriculum adds end in a
``+ curriculum`` comment:

* the import, and a ``--curriculum`` option for its settings;
* ``DiCuRLCurriculum(train_env, sac_loss, ...)``, which appends the curriculum transform
  to the training env (curriculum goals at each reset) and builds the goal diffusion
  model, the AIM potential and their schedules;
* ``replay_buffer = curriculum.replay_buffer``: HER with the AIM reward, in place of a
  plain ``ReplayBuffer``;
* ``curriculum.observe(batch, frames)`` after storing each batch: refreshes the curriculum
  (Eq. 11-12) every few finished episodes and the AIM potential (Eq. 4) every few env steps.

Everything else is TorchRL's SAC as its sota script builds it (env, networks, loss, target
updates, collector, loop). Evaluation runs on a second env built the same way, without the
curriculum: the policy is conditioned on the env's own desired goal and acts
deterministically.

Run it from the repository root (the defaults take a couple of minutes on one CPU core)::

    python examples/sac_curriculum_loop.py
    python examples/sac_curriculum_loop.py --total-steps 100000 --hidden-dim 256 --num-layers 3 \\
        --batch-size 256 --updates-per-step 1 --max-episode-steps 300 \\
        --curriculum '{"refresh_every": 25, "diffusion_iterations": 300, "denoiser_hidden_dim": 256}'

The env is gymnasium-robotics' point maze, not the paper's: 1 m cells, a force-driven ball,
4-D observations ``[x, y, vx, vy]``, goals anywhere in the free cells of
``[-1.5, 1.5]^2`` (the curriculum's goal box) and a success radius of 0.45 that the env
hard-codes (so the curriculum is told it). ``continuing_task=False`` makes the env end an
episode on its own goal, which the evaluation counts as success; while training the
curriculum decides termination (on the curriculum goal). Rewards for the agent are the
AIM rewards the curriculum's replay buffer computes.
"""
from __future__ import annotations

import argparse
import json  # + curriculum
import logging
import math
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium_robotics  # noqa: F401  (importing it registers PointMaze_* with gymnasium)
import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    EnvBase,
    ExplorationType,
    GymEnv,
    StepCounter,
    TransformedEnv,
    set_exploration_type,
)
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from torchrl_dicurl import DiCuRLCurriculum  # + curriculum

logger = logging.getLogger("sac_curriculum_loop")

ENV_NAME = "PointMaze_UMaze-v3"


# ---------------------------------------------------------------------------- configuration
def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Command-line settings; the defaults are a short demo, not a converged run."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add = p.add_argument
    add("--seed", type=int, default=0)
    add("--total-steps", type=int, default=3000, help="env steps to collect")
    add("--frames-per-batch", type=int, default=100, help="env steps per collector batch")
    add("--init-random-steps", type=int, default=500, help="uniform-random steps before SAC")
    add("--max-episode-steps", type=int, default=100, help="episode length (the env's own: 300)")
    # SAC (authors: 3 x 512, batch 512, one update per step)
    add("--hidden-dim", type=int, default=64)
    add("--num-layers", type=int, default=2)
    add("--batch-size", type=int, default=128)
    add("--updates-per-step", type=float, default=0.5, help="SAC updates per env step")
    add("--lr", type=float, default=3e-4)
    add("--gamma", type=float, default=0.99)
    add("--tau", type=float, default=0.005)
    add("--buffer-capacity", type=int, default=100_000)
    add("--curriculum", type=json.loads, default={}, help="DiCuRLCurriculum settings, JSON")  # + curriculum
    # evaluation
    add("--eval-every-steps", type=int, default=1000)
    add("--eval-episodes", type=int, default=5)
    return p.parse_args(argv)


# ---------------------------------------------------------------------------- environment and agent
def make_env(max_episode_steps: int, seed: int) -> TransformedEnv:
    """PointMaze as TorchRL sees it.

    ``DoubleToFloat``: the maze observes in float64, the networks are float32.
    ``StepCounter``: a shorter episode than the env's 300 steps.
    """
    env = TransformedEnv(
        GymEnv(ENV_NAME, continuing_task=False),
        Compose(DoubleToFloat(), StepCounter(max_steps=max_episode_steps)),
    )
    env.set_seed(seed)
    return env


def make_sac(env: EnvBase, args: argparse.Namespace) -> tuple[ProbabilisticActor, SACLoss, SoftUpdate]:
    """A goal-conditioned SAC agent: actor and twin critics read ``[observation, desired_goal]``."""
    obs_dim = env.observation_spec["observation"].shape[-1] + env.observation_spec["desired_goal"].shape[-1]
    action_spec = env.action_spec
    act_dim = action_spec.shape[-1]
    cells = [args.hidden_dim] * args.num_layers
    actor = ProbabilisticActor(
        TensorDictSequential(
            # MLP concatenates its inputs: observation and goal
            TensorDictModule(
                MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=cells, activation_class=nn.ReLU),
                in_keys=["observation", "desired_goal"], out_keys=["param"],
            ),
            TensorDictModule(NormalParamExtractor(), in_keys=["param"], out_keys=["loc", "scale"]),
        ),
        in_keys=["loc", "scale"],
        spec=action_spec,
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
    )
    qvalue = ValueOperator(
        MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=cells, activation_class=nn.ReLU),
        in_keys=["observation", "desired_goal", "action"],
    )
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2)
    loss.make_value_estimator(gamma=args.gamma)
    return actor, loss, SoftUpdate(loss, tau=args.tau)


# ---------------------------------------------------------------------------- training and evaluation
def sac_update(loss: SACLoss, optimizer: torch.optim.Optimizer, batch: TensorDictBase) -> dict[str, float]:
    """One gradient step on the sum of SAC's ``loss_*`` terms; its scalars, for the log."""
    losses = loss(batch)
    total = sum(value for key, value in losses.items() if key.startswith("loss_"))
    optimizer.zero_grad(set_to_none=True)
    total.backward()
    optimizer.step()
    return {f"sac/{key}": float(value) for key, value in losses.detach().items() if value.numel() == 1}


@torch.no_grad()
def evaluate(
    env: EnvBase, actor: Callable, episodes: int, max_steps: int
) -> tuple[dict[str, float], list[TensorDictBase]]:
    """Deterministic rollouts on the env's own goal (Algorithm 2, lines 15-21).

    Success: the env ended the episode on its goal (within 0.45, ``continuing_task=False``).
    """
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollouts = [env.rollout(max_steps, actor, break_when_any_done=True) for _ in range(episodes)]
    success = [bool(r["next", "terminated"].any()) for r in rollouts]
    distance = [float((r[-1]["next", "achieved_goal"] - r[-1]["next", "desired_goal"]).norm()) for r in rollouts]
    return {"success_rate": sum(success) / episodes, "final_distance": sum(distance) / episodes}, rollouts


def record(metrics: dict[str, list[float]], values: dict[str, float]) -> None:
    """Appends one update's scalars, ``{"sac/loss_qvalue": ...}``."""
    for name, value in values.items():
        metrics[name].append(value)


def log_progress(evaluation: dict[str, float], metrics: dict[str, list[float]], seconds: float) -> None:
    """One line per evaluation: success, then the latest value of every logged scalar."""
    latest = ", ".join(f"{name} {values[-1]:.3g}" for name, values in sorted(metrics.items()) if values)
    logger.info("steps %5d | eval success %.2f, final distance %.2f | %s | %.0f s", evaluation["env_steps"],
                evaluation["success_rate"], evaluation["final_distance"], latest, seconds)


# ---------------------------------------------------------------------------- the loop
@dataclass
class RunResult:
    """What a run leaves behind, for the caller (and the test) to inspect; the envs are open."""

    frames: int
    seconds: float
    metrics: dict[str, list[float]]
    evaluations: list[dict[str, float]]
    last_eval_rollouts: list[TensorDictBase]
    train_env: TransformedEnv
    eval_env: TransformedEnv


def run(args: argparse.Namespace) -> RunResult:
    """Trains SAC on PointMaze with a DiCuRL curriculum in a flat loop; see the module doc."""
    torch.manual_seed(args.seed)
    start = time.perf_counter()
    train_env = make_env(args.max_episode_steps, args.seed)
    eval_env = make_env(args.max_episode_steps, args.seed + 1)
    actor, sac_loss, target_updater = make_sac(train_env, args)
    optimizer = torch.optim.Adam(sac_loss.parameters(), lr=args.lr)
    curriculum = DiCuRLCurriculum(train_env, sac_loss, distance_threshold=0.45, goal_low=-1.5,  # + curriculum
                                  goal_high=1.5, buffer_capacity=args.buffer_capacity, **args.curriculum)  # + curriculum
    replay_buffer = curriculum.replay_buffer  # + curriculum: HER + AIM reward, instead of ReplayBuffer(...)
    collector = Collector(
        train_env, actor, frames_per_batch=args.frames_per_batch, total_frames=args.total_steps,
        init_random_frames=args.init_random_steps,
        auto_register_policy_transforms=False,  # the MLP policy needs no InitTracker
    )

    metrics: dict[str, list[float]] = defaultdict(list)  # "sac/loss_qvalue" -> one value per update
    evaluations: list[dict[str, float]] = []
    rollouts: list[TensorDictBase] = []
    frames, next_eval = 0, args.eval_every_steps
    for batch in collector:
        frames += batch.numel()
        replay_buffer.extend(batch.reshape(-1))
        record(metrics, curriculum.observe(batch, frames))  # + curriculum: refresh and AIM update when due

        if frames >= args.init_random_steps and len(replay_buffer) >= args.batch_size:
            for _ in range(math.ceil(batch.numel() * args.updates_per_step)):
                record(metrics, sac_update(sac_loss, optimizer, replay_buffer.sample(args.batch_size)))
                target_updater.step()

        if frames >= next_eval:
            next_eval += args.eval_every_steps
            scores, rollouts = evaluate(eval_env, actor, args.eval_episodes, args.max_episode_steps)
            evaluations.append({"env_steps": frames, **scores})
            log_progress(evaluations[-1], metrics, time.perf_counter() - start)

    collector.shutdown(close_env=False)  # the envs go back to the caller in RunResult
    return RunResult(frames, time.perf_counter() - start, dict(metrics), evaluations, rollouts, train_env, eval_env)


def main(argv: Sequence[str] | None = None) -> RunResult:
    """Parses the command line, runs, and logs a one-line summary."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)  # small networks: one thread beats several fighting for cores
    result = run(parse_args(argv))
    final = result.evaluations[-1]["success_rate"] if result.evaluations else float("nan")
    logger.info("done: %d env steps in %.0f s, final eval success %.2f", result.frames, result.seconds, final)
    return result


if __name__ == "__main__":
    main()
