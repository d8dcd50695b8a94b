"""Cost of one evaluation (the run's ``eval_episodes`` test episodes): all at once against one by one.

Both evaluations run the same run's actor on the task's goal in this one process, timed
interleaved (``--repeats`` rounds of one evaluation each, alternating), at one thread:

* ``batched``: :class:`~torchrl_dicurl.trainers.EvaluationHook` over
  :func:`~torchrl_dicurl.envs.make_serial_env`'s ``eval_episodes`` envs (``batched_eval=true``,
  the Hydra configs' default): one actor call per step for every episode;
* ``one_by_one``: the same hook over one env, episode after episode (``batched_eval=false``).

The actor is the untrained one of a fresh run: it reaches no goal, so every episode runs the
maze's whole horizon, as most evaluations of a run do before its first success.

    python benchmarks/evaluation_cost.py --output benchmarks/results/speed/evaluation_cost.json
"""
from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from pathlib import Path

import torch

from torchrl_dicurl.envs import make_env, make_serial_env
from torchrl_dicurl.trainers import EvaluationHook, build_run, compose_config
from reporting import report  # benchmarks/ holds scripts, not a package

LOGGER = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds of each")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--output", type=Path, default=None, help="write the result as JSON")
    parser.add_argument("overrides", nargs="*", default=[])
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose_config("train_dicurl", [f"output_dir={tmp}", *args.overrides])
        run = build_run(cfg)
        kwargs = cfg.env.make_kwargs()
        envs = {"batched": make_serial_env(cfg.env.name, cfg.eval_episodes, seed=0, **kwargs),
                "one_by_one": make_env(cfg.env.name, seed=0, **kwargs)}
        hooks = {name: EvaluationHook(env, run.evaluation.policy, episodes=cfg.eval_episodes,
                                      max_steps=run.evaluation.max_steps) for name, env in envs.items()}
        times: dict[str, list[float]] = {name: [] for name in hooks}
        for hook in hooks.values():  # warm-up
            hook.evaluate()
        for _ in range(args.repeats):
            for name, hook in hooks.items():
                start = time.perf_counter()
                hook.evaluate()
                times[name].append(time.perf_counter() - start)
    seconds = {name: statistics.median(t) for name, t in times.items()}
    result = {
        "one_by_one_over_batched": round(seconds["one_by_one"] / seconds["batched"], 3),
        "seconds_per_evaluation": {name: round(s, 4) for name, s in seconds.items()},
        "rounds_s": {name: [round(x, 4) for x in t] for name, t in times.items()},
        "env": cfg.env.name, "episodes": cfg.eval_episodes, "max_steps": run.evaluation.max_steps,
        "overrides": args.overrides, "threads": args.threads, "repeats": args.repeats,
    }
    return report(result, args.output)


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    main()
