"""A short DiCuRL training on one device: every module and buffer on it, and its env steps/s.

Builds the PointUMaze run with ``device=<device>``, checks that the agent's networks, target
networks, the goal diffusion model, the AIM potential, the teacher, the replay storages, the
env's outputs and a sampled (HER-relabelled, AIM-rewarded) batch all sit on that device,
trains ``--steps`` env steps (past the random warm-up, through at least one curriculum
refresh), checks again, and prints env steps/s next to the same run on the CPU.

    python benchmarks/gpu_check.py --device cuda --output benchmarks/results/gpu_check.json
    python benchmarks/gpu_check.py --device cpu --steps 600 --no-baseline   # the CPU path only

Exit status 1 when anything sits on another device.
"""
from __future__ import annotations

import argparse
import logging
import platform
import subprocess
import tempfile
import time
from pathlib import Path

import torch
from tensordict import TensorDictBase

from torchrl_dicurl.trainers import Run, build_run, compose_config
from reporting import report  # benchmarks/ holds scripts, not a package

LOGGER = logging.getLogger(__name__)
REPO = Path(__file__).resolve().parents[1]


def misplaced(run: Run, device: torch.device) -> list[str]:
    """Names of the tensors of ``run`` that are not on ``device``."""
    modules = {"agent_loss": run.agent_loss, "proposer": run.proposer, "curriculum": run.curriculum,
               "diffusion": run.diffusion, "aim": run.aim_loss}
    wrong, seen = [], set()
    for owner, module in modules.items():
        for name, t in (*module.named_parameters(), *module.named_buffers()) if module is not None else ():
            if t.device != device and id(t) not in seen:  # a shared module is named once, by its first owner
                wrong.append(f"{owner}.{name} on {t.device}")
            seen.add(id(t))
    buffers = {"replay_buffer": run.replay_buffer}
    aim_hook = run.trainer._modules.get("aim")
    if aim_hook is not None and aim_hook.replay_buffer is not run.replay_buffer:
        buffers["aim_buffer"] = aim_hook.replay_buffer
    for name, rb in buffers.items():
        if len(rb):
            wrong += _on_device(rb.storage[: len(rb)], device, name)
            wrong += _on_device(rb.sample(8), device, f"{name}.sample")
    wrong += _on_device(run.train_env.reset(), device, "train_env.reset")
    return wrong


def _on_device(td: TensorDictBase, device: torch.device, name: str) -> list[str]:
    return [f"{name}[{key}] on {t.device}" for key, t in td.items(include_nested=True, leaves_only=True)
            if isinstance(t, torch.Tensor) and t.device != device]


def timed_run(device: str, steps: int, overrides: list[str]) -> tuple[float, list[str], list[str]]:
    """(env steps/s, misplaced before training, misplaced after) of one short run."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = compose_config("train_dicurl", [f"device={device}", f"total_steps={steps}", f"output_dir={tmp}",
                                              "progress_bar=false", *overrides])
        run = build_run(cfg)
        target = torch.device(device)
        before = misplaced(run, target)
        start = time.perf_counter()
        run.trainer.train()
        rate = run.trainer.collected_frames / (time.perf_counter() - start)
        return rate, before, misplaced(run, target)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--steps", type=int, default=3000, help="env steps per run (2,000 are random warm-up)")
    parser.add_argument("--no-baseline", action="store_true", help="skip the CPU run")
    parser.add_argument("--output", type=Path, default=None)
    parser.add_argument("overrides", nargs="*", default=["curriculum.every_episodes=5", "eval_every_steps=500"])
    args = parser.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        LOGGER.error("no CUDA device here")
        return 1
    rate, before, after = timed_run(args.device, args.steps, args.overrides)
    result = {
        "device": args.device,
        "device_name": torch.cuda.get_device_name() if args.device.startswith("cuda") else platform.processor(),
        "env_steps_per_s": round(rate, 2), "misplaced_before": before, "misplaced_after": after,
        "steps": args.steps, "overrides": args.overrides,
        "commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True).stdout.strip(),
        "torch": torch.__version__,
    }
    if not args.no_baseline and args.device != "cpu":
        result["cpu_env_steps_per_s"] = round(timed_run("cpu", args.steps, args.overrides)[0], 2)
    report(result, args.output)
    return 1 if before or after else 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    raise SystemExit(main())
